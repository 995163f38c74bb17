#include "calib/synthetic/generator.h"

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <memory>
#include <stdexcept>
#include <string>

#include <opencv2/imgcodecs.hpp>

#include "calib/core/thread_pool.h"
#include "calib/io/csv.h"
#include "calib/io/dataset.h"
#include "calib/io/sensor_yaml.h"
#include "calib/io/target_yaml.h"
#include "calib/synthetic/imu_simulator.h"
#include "calib/synthetic/random.h"
#include "calib/synthetic/scene.h"
#include "calib/synthetic/target_texture.h"
#include "calib/synthetic/truth_writers.h"

namespace eurocalib::synthetic {

namespace fs = std::filesystem;

namespace {

// OUT/mav0 and OUT/truth/mav0, created after the output policy (PrepareOutputFolder).
OutputLayout MakeOutputFolder(const std::string& output) {
  PrepareOutputFolder(output);
  OutputLayout d;
  d.out = output;
  d.mav0 = d.out / "mav0";
  d.truth = d.out / "truth" / "mav0";
  fs::create_directories(d.mav0);
  fs::create_directories(d.truth);
  return d;
}

// The IMU on the body clock over [t0, t0 + duration]; the ground truth has the same stamps, so
// this runs for every scenario (its noise only matters when the scenario has an IMU).
ImuSimulation SimulateBodyImu(const SynthOptions& options, const Scene& scene) {
  const TimestampNs period = static_cast<TimestampNs>(std::llround(1e9 / options.imu_rate_hz));
  const int n = static_cast<int>((scene.EndNs() - kT0Ns) / period) + 1;
  ImuSensorModel sensor = ImuSensorModel::FromNoise(scene.imu_noise_used);
  sensor.gyro_bias0 = scene.gyro_bias0;
  sensor.accel_bias0 = scene.accel_bias0;
  if (options.imu_correlated_error_sigma > 0 && !options.ideal) {
    const double dt = 1e-9 * static_cast<double>(period);
    const io::ImuNoise& noise = scene.imu_noise_nominal;
    BiasInstability& correlated = sensor.instability;
    correlated.sigma.head<3>().setConstant(options.imu_correlated_error_sigma *
                                           noise.gyroscope_noise_density / std::sqrt(dt));
    correlated.sigma.tail<3>().setConstant(options.imu_correlated_error_sigma *
                                           noise.accelerometer_noise_density / std::sqrt(dt));
    correlated.correlation_time_s.setConstant(options.imu_correlated_error_time_s);
  }
  return SimulateImu(scene.trajectory, kT0Ns, kT0Ns, period, n, scene.gravity_world, sensor,
                     StreamSeed(options.seed, kStreamImu));
}

// Camera stamps on the camera clock: a common trigger, mid-exposure, 0.1 s in from both ends so
// that body times stay inside the IMU span.
std::vector<TimestampNs> CameraStamps(const SynthOptions& options, const Scene& scene) {
  std::vector<TimestampNs> cam_t;
  if (scene.cameras.empty()) return cam_t;
  const TimestampNs period = static_cast<TimestampNs>(std::llround(1e9 / options.camera_rate_hz));
  const TimestampNs offset_ns = static_cast<TimestampNs>(std::llround(scene.camera_offset_s * 1e9));
  const TimestampNs end_ns = scene.EndNs();
  for (TimestampNs t = kT0Ns + 100000000LL; t + offset_ns <= end_ns - 100000000LL + 1; t += period)
    cam_t.push_back(t);
  if (cam_t.empty()) throw std::invalid_argument("duration too short for one camera frame (need > 0.2 s)");
  return cam_t;
}

// Renders image j of camera c: the target seen at n_time instants of the exposure (motion
// blur), with a seed of its own, written as PNG through a temporary name.
class FrameRenderer {
 public:
  FrameRenderer(const SynthOptions& options, const Scene& scene, const OutputLayout& dirs,
                const std::vector<TimestampNs>& cam_t, const TargetTexture* texture)
      : options_(options), scene_(scene), dirs_(dirs), cam_t_(cam_t), render_(options.render) {
    if (options.ideal) render_.noise = false;
    n_time_ = options.motion_blur ? render_.supersampling * render_.supersampling : 1;
    // DN per unit reflectance: white paper (0.85) at 200 DN for the mean exposure of cam0 at gain 1.
    dn_scale_ = 200.0 / (0.85 * scene.cameras[0].exposure_base_s);
    for (const CameraSetup& c : scene.cameras)
      renderers_.push_back(std::make_unique<CameraRenderer>(c.model, texture));
  }

  void Render(int j, int c) const {
    const CameraSetup& cs = scene_.cameras[c];
    const double tb = SecondsSince(cam_t_[j], kT0Ns) + scene_.camera_offset_s;
    const double exposure = cs.Exposure(tb);
    std::vector<Rigid3d> poses;
    for (int s = 0; s < n_time_; ++s) {
      const double ts = n_time_ == 1 ? tb : tb + exposure * ((s + 0.5) / n_time_ - 0.5);
      poses.push_back(scene_.TargetFromCamera(c, ts));
    }
    const cv::Mat img = renderers_[c]->Render(poses, dn_scale_ * exposure * cs.gain, render_,
                                              StreamSeed(options_.seed, kStreamImage + c, j));
    const fs::path dir = dirs_.mav0 / ("cam" + std::to_string(c)) / "data";
    const fs::path final_path = dir / (std::to_string(cam_t_[j]) + ".png");
    // Encoded in memory, written by our writer: a full disk is an io::FileError naming the file,
    // and libpng (which cv::imwrite leaves printing to stderr) never sees the disk.
    std::vector<uchar> png;
    if (!cv::imencode(".png", img, png,
                      {cv::IMWRITE_PNG_COMPRESSION, 1, cv::IMWRITE_PNG_STRATEGY,
                       cv::IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY})) {
      throw std::runtime_error("cannot encode " + final_path.string());
    }
    io::WriteFileAtomic(final_path.string(), std::string(png.begin(), png.end()), /*sync=*/false);
  }

 private:
  const SynthOptions& options_;
  const Scene& scene_;
  const OutputLayout& dirs_;
  const std::vector<TimestampNs>& cam_t_;
  RenderOptions render_;
  int n_time_ = 1;
  double dn_scale_ = 1.0;
  std::vector<std::unique_ptr<CameraRenderer>> renderers_;  // Render() is const: shared by threads
};

// mav0/camN/{sensor.yaml, data/*.png, data.csv}: one job per (frame, camera) on the shared pool;
// each job has its own seed, so the images do not depend on the threads. data.csv is written
// last, when every image exists.
void RenderImages(const SynthOptions& options, const Scene& scene, const OutputLayout& dirs,
                  const std::vector<TimestampNs>& cam_t, const TargetTexture* texture,
                  const std::function<bool(int, int)>& progress) {
  const int n_cams = static_cast<int>(scene.cameras.size());
  for (int c = 0; c < n_cams; ++c) {
    const fs::path dir = dirs.mav0 / ("cam" + std::to_string(c));
    io::WriteSensorYaml((dir / "sensor.yaml").string(),
                        CameraYaml(scene.cameras[c], options.camera_rate_hz, false, 0.0, c));
    fs::create_directories(dir / "data");
  }
  const FrameRenderer renderer(options, scene, dirs, cam_t, texture);
  const int total = static_cast<int>(cam_t.size()) * n_cams;
  int done = 0;
  const bool completed = RunOrdered<bool>(
      total, options.num_threads, /*window=*/64,
      [&](int job, int) {
        renderer.Render(job / n_cams, job % n_cams);  // its error reaches the caller as it was
        return true;
      },
      [&](int, bool&&) { return !progress || progress(++done, total); });
  if (!completed) {
    throw std::runtime_error("interrupted after " + std::to_string(done) + " of " + std::to_string(total) +
                             " images");
  }
  for (int c = 0; c < n_cams; ++c) {
    io::CameraList list;
    for (const TimestampNs t : cam_t) {
      list.t_ns.push_back(t);
      list.filename.push_back(std::to_string(t) + ".png");
    }
    io::WriteCameraCsv((dirs.mav0 / ("cam" + std::to_string(c)) / "data.csv").string(), list);
  }
}

}  // namespace

const std::vector<std::string>& ScenarioNames() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const auto& s : Specs()) n.push_back(s.name);
    return n;
  }();
  return names;
}

void PrepareOutputFolder(const std::string& output) {
  const fs::path out(output);
  const fs::path mav0 = out / "mav0";
  const fs::path truth_yaml = out / "truth" / "truth.yaml";
  bool ours = false;
  if (fs::is_regular_file(truth_yaml)) {
    std::ifstream f(truth_yaml);
    std::string line;
    while (std::getline(f, line)) ours = ours || line == "generator: eurocalib synth";
  }
  if (fs::exists(mav0) && !ours) {
    throw std::invalid_argument(out.string() +
                                ": holds a mav0/ that eurocalib synth did not write (expected a new folder)");
  }
  if (ours) {
    fs::remove_all(mav0);
    fs::remove_all(out / "truth");
    fs::remove(out / "target.yaml");
    fs::remove(out / "preview.png");
  }
}

void SynthOptions::Check() const {
  if (output.empty()) throw std::invalid_argument("no output folder");
  FindSpec(scenario);
  if (duration_s > 3600) throw std::invalid_argument("duration above one hour");
  if (!(camera_rate_hz > 0 && camera_rate_hz <= 200))
    throw std::invalid_argument("camera rate must be in (0, 200] Hz");
  if (!(imu_rate_hz > 0 && imu_rate_hz <= 2000))
    throw std::invalid_argument("IMU rate must be in (0, 2000] Hz");
  if (num_threads < 0) throw std::invalid_argument("num_threads must be >= 0");
  if (!(gravity_magnitude > 0 && gravity_magnitude < 20))
    throw std::invalid_argument("gravity must be in (0, 20) m/s^2");
  if (!(imu_correlated_error_sigma >= 0 && std::isfinite(imu_correlated_error_sigma))) {
    throw std::invalid_argument("IMU correlated error sigma must be finite and >= 0");
  }
  if (!(imu_correlated_error_time_s > 0 && std::isfinite(imu_correlated_error_time_s))) {
    throw std::invalid_argument("IMU correlated error correlation time must be finite and > 0 s");
  }
  render.Check();
}

SynthSummary Generate(const SynthOptions& options, const std::function<bool(int, int)>& progress) {
  const auto wall0 = std::chrono::steady_clock::now();
  options.Check();
  const Scene scene = MakeScene(options);
  const OutputLayout dirs = MakeOutputFolder(options.output);
  SynthSummary summary;
  summary.scenario = scene.spec->name;
  summary.duration_s = scene.duration_s;
  summary.num_cameras = static_cast<int>(scene.cameras.size());

  const ImuSimulation imu = SimulateBodyImu(options, scene);
  StreamStamps stamps;
  stamps.num_imu = static_cast<int>(imu.t_ns.size());
  stamps.imu_t0_ns = kT0Ns;
  WriteGroundTruth(dirs, scene, imu);
  if (scene.spec->has_imu) {
    WriteImu(dirs, options, scene, imu);
    summary.imu_samples = stamps.num_imu;
  }
  if (scene.tracker.kind != Tracker::kNone) {
    WriteTracker(dirs, options, scene, &stamps);
    summary.tracker_samples = stamps.num_tracker;
  }
  stamps.camera_t_ns = CameraStamps(options, scene);
  const int n_frames = static_cast<int>(stamps.camera_t_ns.size());
  summary.frames_per_camera = n_frames;
  std::unique_ptr<TargetTexture> texture;
  if (scene.spec->has_target) {
    texture = std::make_unique<TargetTexture>(scene.target);
    io::WriteTargetYaml((dirs.out / "target.yaml").string(), scene.target);
  }
  const CameraCoverage cover = WriteCameraTruth(dirs, options, scene, stamps.camera_t_ns);
  if (n_frames > 0) {
    summary.mean_corners_per_frame = static_cast<double>(cover.cam0_corners) / n_frames;
    summary.frames_with_target = static_cast<double>(cover.cam0_frames_seen) / n_frames;
  }
  WriteTruthYaml(dirs, options, scene, stamps, &imu);
  if (options.write_images && !scene.cameras.empty()) {
    RenderImages(options, scene, dirs, stamps.camera_t_ns, texture.get(), progress);
  }
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  return summary;
}

}  // namespace eurocalib::synthetic
