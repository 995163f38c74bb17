#include "calib/targets/sequence.h"

#include <chrono>
#include <stdexcept>

#include "calib/core/thread_pool.h"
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

SequenceResult DetectSequence(const std::vector<std::string>& image_paths,
                              const std::vector<TimestampNs>& t_ns, const io::TargetConfig& target,
                              const SequenceOptions& options, const std::function<bool(int, int)>& progress) {
  if (image_paths.size() != t_ns.size())
    throw std::invalid_argument("DetectSequence: image_paths and t_ns differ in length");
  options.Check();
  target.Check();
  const int total = static_cast<int>(image_paths.size());
  const int jobs = ResolveThreads(options.jobs, total);

  // One detector and one image buffer per worker, built before the threads start, so a bad
  // target throws here, not in a worker.
  std::vector<std::unique_ptr<TargetDetector>> detectors;
  for (int j = 0; j < jobs; ++j) detectors.push_back(std::make_unique<TargetDetector>(target, options));
  std::vector<GreyImage> buffers(jobs);

  SequenceResult result;
  result.jobs = jobs;
  const auto start = std::chrono::steady_clock::now();
  std::vector<std::pair<int, Eigen::Vector2d>> rows;  // corner rows, appended in frame order
  auto produce = [&](int i, int worker) {
    try {
      return ProcessFrame(detectors[worker].get(), image_paths[i], t_ns[i], &buffers[worker]);
    } catch (const std::exception& e) {
      throw std::runtime_error("DetectSequence: " + image_paths[i] + ": " + e.what());
    }
  };
  auto consume = [&](int i, Done&& d) {
    if (d.report.status == FrameStatus::kOk) {
      for (size_t k = 0; k < d.detection.corners.size(); ++k) {
        result.detections.t_ns.push_back(d.report.t_ns);
        result.detections.corner_id.push_back(d.detection.corner_ids[k]);
        rows.emplace_back(d.detection.corner_ids[k], d.detection.corners[k]);
      }
    }
    result.frames.push_back(std::move(d.report));
    return !progress || progress(i + 1, total);
  };
  // At most 4 finished frames per worker wait for the in-order hand-over.
  result.cancelled = !RunOrdered<Done>(total, jobs, 4 * jobs, produce, consume);

  result.detections.uv.resize(static_cast<Eigen::Index>(rows.size()), 2);
  for (size_t k = 0; k < rows.size(); ++k)
    result.detections.uv.row(static_cast<Eigen::Index>(k)) = rows[k].second.transpose();
  result.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace eurocalib::targets
