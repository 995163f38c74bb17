#include "calib/targets/sequence.h"

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <map>
#include <mutex>
#include <stdexcept>
#include <thread>

#include "calib/targets/image.h"

namespace eurocalib::targets {

void SequenceOptions::Check() const {
  if (jobs < 0) throw std::invalid_argument("SequenceOptions.jobs must be >= 0");
  aprilgrid.Check();
  checkerboard.Check();
}

TargetDetector::TargetDetector(const io::TargetConfig& target, const SequenceOptions& options) {
  if (target.type == io::TargetConfig::Type::kAprilGrid)
    april_ = std::make_unique<AprilGridDetector>(target, options.aprilgrid);
  else
    checker_ = std::make_unique<CheckerboardDetector>(target, options.checkerboard);
}

TargetDetector::~TargetDetector() = default;

FrameDetection TargetDetector::Detect(const GreyView& image) {
  return april_ ? april_->Detect(image) : checker_->Detect(image);
}

namespace {

struct Done {
  FrameReport report;
  FrameDetection detection;
};

Done ProcessFrame(TargetDetector* detector, const std::string& path, TimestampNs t, GreyImage* buffer) {
  const auto start = std::chrono::steady_clock::now();
  Done d;
  d.report.t_ns = t;
  d.report.path = path;
  const LoadResult lr = LoadGreyImage(path, buffer);
  if (lr.status != LoadStatus::kOk) {
    d.report.status = lr.status == LoadStatus::kMissing ? FrameStatus::kMissing : FrameStatus::kUnreadable;
    d.report.message = lr.message;
  } else {
    d.report.width = buffer->width;
    d.report.height = buffer->height;
    d.detection = detector->Detect(buffer->View());
    d.report.status = d.detection.status;
    d.report.message = d.detection.message;
    d.report.num_tags = d.detection.num_tags;
    d.report.num_corners = static_cast<int>(d.detection.corners.size());
    d.report.stats = d.detection.stats;
  }
  d.report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return d;
}

}  // namespace

SequenceResult DetectSequence(const std::vector<std::string>& image_paths, const std::vector<TimestampNs>& t_ns,
                              const io::TargetConfig& target, const SequenceOptions& options,
                              const std::function<bool(int, int)>& progress) {
  if (image_paths.size() != t_ns.size())
    throw std::invalid_argument("DetectSequence: image_paths and t_ns differ in length");
  options.Check();
  target.Check();
  const int total = static_cast<int>(image_paths.size());
  int jobs = options.jobs > 0 ? options.jobs : static_cast<int>(std::thread::hardware_concurrency());
  jobs = std::max(1, std::min(jobs, std::max(total, 1)));
  const int window = 4 * jobs;  // finished frames allowed to wait for the in-order hand-over

  // Detectors are built before the threads start, so a bad target throws here, not in a worker.
  std::vector<std::unique_ptr<TargetDetector>> detectors;
  for (int j = 0; j < jobs; ++j) detectors.push_back(std::make_unique<TargetDetector>(target, options));

  SequenceResult result;
  result.jobs = jobs;
  const auto start = std::chrono::steady_clock::now();

  std::mutex mu;
  std::condition_variable cv_done, cv_space;
  std::map<int, Done> finished;
  int next_emit = 0;
  std::atomic<int> next_take{0};
  std::atomic<bool> stop{false};
  std::string worker_error;

  auto worker = [&](int j) {
    GreyImage buffer;
    while (!stop) {
      const int i = next_take.fetch_add(1);
      if (i >= total) break;
      {
        std::unique_lock<std::mutex> lock(mu);
        cv_space.wait(lock, [&] { return stop || i < next_emit + window; });
        if (stop) break;
      }
      Done d;
      try {
        d = ProcessFrame(detectors[j].get(), image_paths[i], t_ns[i], &buffer);
      } catch (const std::exception& e) {
        std::lock_guard<std::mutex> lock(mu);
        if (worker_error.empty()) worker_error = image_paths[i] + ": " + e.what();
        stop = true;
        cv_done.notify_all();
        cv_space.notify_all();
        break;
      }
      std::lock_guard<std::mutex> lock(mu);
      finished.emplace(i, std::move(d));
      cv_done.notify_all();
    }
  };

  std::vector<std::thread> threads;
  for (int j = 0; j < jobs; ++j) threads.emplace_back(worker, j);

  std::vector<std::pair<int, Eigen::Vector2d>> rows;  // corner rows, appended in frame order
  for (int i = 0; i < total; ++i) {
    Done d;
    {
      std::unique_lock<std::mutex> lock(mu);
      cv_done.wait(lock, [&] { return stop || finished.count(i); });
      if (!finished.count(i)) break;  // stopped by an error
      d = std::move(finished[i]);
      finished.erase(i);
      next_emit = i + 1;
      cv_space.notify_all();
    }
    if (d.report.status == FrameStatus::kOk) {
      for (size_t k = 0; k < d.detection.corners.size(); ++k) {
        result.detections.t_ns.push_back(d.report.t_ns);
        result.detections.corner_id.push_back(d.detection.corner_ids[k]);
        rows.emplace_back(d.detection.corner_ids[k], d.detection.corners[k]);
      }
    }
    result.frames.push_back(std::move(d.report));
    bool go_on = true;
    if (progress) {
      try {
        go_on = progress(i + 1, total);
      } catch (...) {  // stop and join the workers before the exception leaves
        {
          std::lock_guard<std::mutex> lock(mu);
          stop = true;
          cv_space.notify_all();
        }
        for (auto& t : threads) t.join();
        throw;
      }
    }
    if (!go_on) {
      result.cancelled = true;
      std::lock_guard<std::mutex> lock(mu);
      stop = true;
      cv_space.notify_all();
      break;
    }
  }
  {
    std::lock_guard<std::mutex> lock(mu);
    stop = true;
    cv_space.notify_all();
  }
  for (auto& t : threads) t.join();
  if (!worker_error.empty()) throw std::runtime_error("DetectSequence: " + worker_error);

  result.detections.uv.resize(static_cast<Eigen::Index>(rows.size()), 2);
  for (size_t k = 0; k < rows.size(); ++k) result.detections.uv.row(static_cast<Eigen::Index>(k)) = rows[k].second.transpose();
  result.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace eurocalib::targets
