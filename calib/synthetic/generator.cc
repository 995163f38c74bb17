#include "calib/synthetic/generator.h"

#include <algorithm>
#include <atomic>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <memory>
#include <mutex>
#include <thread>

#include <opencv2/imgcodecs.hpp>

#include "calib/io/csv.h"
#include "calib/io/dataset.h"
#include "calib/io/sensor_yaml.h"
#include "calib/io/target_yaml.h"
#include "calib/synthetic/imu_simulator.h"
#include "calib/synthetic/random.h"
#include "calib/synthetic/target_texture.h"
#include "calib/synthetic/trajectory.h"

namespace eurocalib::synthetic {

namespace fs = std::filesystem;

namespace {

// First camera timestamp of every sequence: an EuRoC-like epoch (July 2014) in ns.
constexpr TimestampNs kT0Ns = 1404730000000000000LL;
constexpr double kGravity = 9.81;  // m/s^2 (the issue fixes it; Kalibr uses 9.80655)

// Stream ids of StreamSeed(seed, id, ...): every random quantity has its own stream, so adding
// one never changes the others.
enum Stream : std::uint64_t {
  kStreamCameras = 1,
  kStreamTrajectory = 2,
  kStreamImuParams = 3,
  kStreamImu = 4,
  kStreamTracker = 5,
  kStreamTrackerNoise = 6,
  kStreamExposure = 7,
  kStreamImage = 100,  // + camera index
};

enum class Tracker { kNone, kVicon, kLeica };

struct ScenarioSpec {
  std::string name;
  bool has_target;
  bool checkerboard;
  bool has_imu;
  Tracker tracker;
  double default_duration_s;
  bool excitation;  // fast rotations and accelerations for camera-IMU calibration
};

const std::vector<ScenarioSpec>& Specs() {
  static const std::vector<ScenarioSpec> specs = {
      {"cam_april", true, false, false, Tracker::kNone, 30.0, false},
      {"cam_checkerboard", true, true, false, Tracker::kNone, 30.0, false},
      {"imu_april", true, false, true, Tracker::kNone, 60.0, true},
      {"vicon_room", false, false, true, Tracker::kVicon, 60.0, false},
      {"machine_hall", false, false, true, Tracker::kLeica, 60.0, false},
  };
  return specs;
}

const ScenarioSpec& FindSpec(const std::string& name) {
  for (const auto& s : Specs())
    if (s.name == name) return s;
  std::string list;
  for (const auto& s : Specs()) list += (list.empty() ? "" : ", ") + s.name;
  throw std::invalid_argument("unknown scenario '" + name + "' (expected one of " + list + ")");
}

Eigen::Matrix3d RotationFromRowMajor(const double* m) {
  Eigen::Matrix3d R;
  R << m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8];
  return io::NearestRotation(R);
}

Eigen::Vector3d RandomUnit(Rng& rng) {
  Eigen::Vector3d v(rng.Normal(), rng.Normal(), rng.Normal());
  return v.normalized();
}

Rigid3d Perturb(const Rigid3d& T, Rng& rng, double rot_rad, double trans_m) {
  const Eigen::Quaterniond dq = ExpSo3(RandomUnit(rng) * rng.Uniform(0.3, 1.0) * rot_rad);
  const Eigen::Vector3d dt(rng.Uniform(-trans_m, trans_m), rng.Uniform(-trans_m, trans_m),
                           rng.Uniform(-trans_m, trans_m));
  return Rigid3d(dq * T.rotation, T.translation + dt);
}

// EuRoC's cam0 / cam1 (V1_01_easy mav0/cam*/sensor.yaml), the rig our defaults resemble.
const double kEurocRBC0[9] = {0.0148655429818, -0.999880929698, 0.00414029679422,
                              0.999557249008,  0.0149672133247, 0.025715529948,
                              -0.0257744366974, 0.00375618835797, 0.999660727178};
const Eigen::Vector3d kEurocTBC0(-0.0216401454975, -0.064676986768, 0.00981073058949);
const double kEurocRBC1[9] = {0.0125552670891, -0.999755099723, 0.0182237714554,
                              0.999598781151,  0.0130119051815, 0.0251588363115,
                              -0.0253898008918, 0.0179005838253, 0.999517347078};
const Eigen::Vector3d kEurocTBC1(-0.0198435579556, 0.0453689425024, 0.00786212447038);
// EuRoC's vicon0 marker (V2_03 mav0/vicon0/sensor.yaml) and leica0 prism offsets.
const double kEurocRBMarker[9] = {0.33638, -0.01749, 0.94156, -0.02078, -0.99972,
                                  -0.01114, 0.94150, -0.01582, -0.33665};
const Eigen::Vector3d kEurocTBMarker(0.06901, -0.02781, -0.12395);
const Eigen::Vector3d kEurocPrismInBody(0.0748903, -0.0184772, -0.120209);

struct CameraSetup {
  CameraModel model;
  Rigid3d body_from_camera;
  double exposure_base_s;     // auto-exposure mean
  double exposure_ae_amp;     // relative amplitude of the auto-exposure drift
  double exposure_ae_omega;   // rad/s
  double exposure_ae_phase;
  double gain;                // relative analogue gain
  double Exposure(double t) const {
    return exposure_base_s * (1.0 + exposure_ae_amp * std::sin(exposure_ae_omega * t + exposure_ae_phase));
  }
};

struct TrackerSetup {
  Tracker kind = Tracker::kNone;
  std::string name;
  double rate_hz = 0.0;
  Rigid3d world_from_tracker;
  Rigid3d body_from_sensor;  // marker frame (vicon) or prism (leica, rotation identity)
  double offset_mid_s = 0.0;  // t_body = t_sensor + offset_mid + drift (t_sensor - t_mid_sensor)
  double drift = 0.0;         // s/s
  double jitter_s = 0.0;      // timestamp jitter sigma
  double position_noise_m = 0.0;
  double rotation_noise_rad = 0.0;
};

struct Scene {
  const ScenarioSpec* spec = nullptr;
  double duration_s = 0.0;
  io::TargetConfig target;
  Rigid3d world_from_target;
  SinusoidTrajectory trajectory;  // world_from_body, trajectory time = (t_body - kT0Ns) s
  std::vector<CameraSetup> cameras;
  double camera_offset_s = 0.0;   // t_body = t_cam + camera_offset_s
  io::ImuNoise imu_noise_nominal;  // EuRoC imu0; what the dataset's sensor.yaml states
  io::ImuNoise imu_noise_used;     // zero when ideal
  Eigen::Vector3d gyro_bias0 = Eigen::Vector3d::Zero(), accel_bias0 = Eigen::Vector3d::Zero();
  Eigen::Vector3d gravity_world = Eigen::Vector3d(0, 0, -kGravity);
  TrackerSetup tracker;
};

io::ImuNoise EurocImuNoise() {
  io::ImuNoise n;
  n.gyroscope_noise_density = 1.6968e-04;
  n.gyroscope_random_walk = 1.9393e-05;
  n.accelerometer_noise_density = 2.0000e-3;
  n.accelerometer_random_walk = 3.0000e-3;
  return n;
}

std::vector<CameraSetup> MakeCameras(int n, std::uint64_t seed) {
  std::vector<CameraSetup> cams;
  const Rigid3d b_from_c0(Eigen::Quaterniond(RotationFromRowMajor(kEurocRBC0)), kEurocTBC0);
  const Rigid3d b_from_c1(Eigen::Quaterniond(RotationFromRowMajor(kEurocRBC1)), kEurocTBC1);
  for (int k = 0; k < n; ++k) {
    Rng rng(StreamSeed(seed, kStreamCameras, k));
    CameraSetup c;
    c.model.type = CameraModelType::kPinholeRadtan;
    c.model.width = 752;
    c.model.height = 480;
    // EuRoC-sized values, drawn per seed so that nothing downstream can be tuned to one set.
    const double fu = 458.0 + rng.Uniform(-4.0, 4.0);
    c.model.params = {fu,
                      fu * (1.0 + rng.Uniform(-0.004, 0.0)),
                      (k == 0 ? 367.2 : 380.0) + rng.Uniform(-4.0, 4.0),
                      (k == 0 ? 248.4 : 255.2) + rng.Uniform(-4.0, 4.0),
                      -0.283 + rng.Uniform(-0.01, 0.01),
                      0.074 + rng.Uniform(-0.006, 0.006),
                      rng.Uniform(-4e-4, 4e-4),
                      rng.Uniform(-4e-4, 4e-4)};
    Rigid3d nominal = k == 0 ? b_from_c0 : b_from_c1;
    if (k >= 2) nominal.translation += (k - 1) * (kEurocTBC1 - kEurocTBC0);
    c.body_from_camera = Perturb(nominal, rng, /*rot_rad=*/0.006, /*trans_m=*/0.003);
    c.exposure_base_s = rng.Uniform(0.002, 0.005);
    c.exposure_ae_amp = rng.Uniform(0.1, 0.3);
    c.exposure_ae_omega = 2 * M_PI / rng.Uniform(6.0, 15.0);
    c.exposure_ae_phase = rng.Uniform(0, 2 * M_PI);
    c.gain = k == 0 ? 1.0 : rng.Uniform(0.75, 1.25);
    cams.push_back(c);
  }
  return cams;
}

// Printed width of the target along its x axis, m (AprilGrid: tags and gaps; checkerboard: the
// inner corners' span plus the two outer squares).
double TargetWidth(const io::TargetConfig& t) {
  if (t.type == io::TargetConfig::Type::kAprilGrid) {
    return t.tag_cols * t.tag_size + (t.tag_cols - 1) * t.tag_spacing * t.tag_size;
  }
  return (t.target_cols + 1) * t.col_spacing_m;
}

void AddTerms(std::vector<SinusoidTerm>* terms, Rng& rng, const Eigen::Vector3d& amplitude,
              double f_lo_hz, double f_hi_hz) {
  SinusoidTerm t;
  t.amplitude = amplitude;
  t.omega = 2 * M_PI * rng.Uniform(f_lo_hz, f_hi_hz);
  t.phase = rng.Uniform(0, 2 * M_PI);
  terms->push_back(t);
}

// Hand-held waving in front of a board on a wall. World: z up, gravity -z. The board hangs in
// the plane y = 0 facing -y with its centre 1.5 m up; the rig stands 0.5-2 m in front of it
// (for the EuRoC AprilGrid; scaled with the target's size, see `scale`).
// Rotations are composed in the nominal camera frame (looking along +y) and mapped into the
// body: R_WB = R_WC0 Exp(theta_c) R_CB = R_WB0 Exp(R_BC theta_c). Part of the rotation follows
// the lateral and vertical motion (looking back at the board, theta_y = -k x / d,
// theta_x = -k z / d), part is independent, so that the board sweeps the image corners and is
// seen under tilts up to about 60 degrees.
SinusoidTrajectory BoardTrajectory(const Scene& scene, std::uint64_t seed) {
  Rng rng(StreamSeed(seed, kStreamTrajectory));
  SinusoidTrajectory tr;
  Eigen::Matrix3d R_wc0;
  R_wc0 << 1, 0, 0, 0, 0, 1, 0, -1, 0;  // cam x = world x, cam y = -world z, cam z = world y
  const Rigid3d& b_from_c = scene.cameras.empty() ? Rigid3d(Eigen::Quaterniond(RotationFromRowMajor(kEurocRBC0)), kEurocTBC0)
                                                  : scene.cameras[0].body_from_camera;
  const Eigen::Matrix3d R_bc = b_from_c.rotation.toRotationMatrix();
  const Eigen::Matrix3d R_wb0 = R_wc0 * R_bc.transpose();
  tr.R0 = Eigen::Quaterniond(R_wb0);
  // The scene scales with the target, as a user holds a board so that it fills about a third
  // of the view: the EuRoC 6x6 AprilGrid (0.66 m wide) is filmed from 1.2 m, any other target
  // from 1.2 m x its width / 0.66 m, and every translation amplitude scales alike.
  const double scale = TargetWidth(scene.target) / TargetWidth(io::TargetConfig::AprilGrid(6, 6, 0.088, 0.3));
  const double d0 = 1.2 * scale;
  const Eigen::Vector3d cam_nominal(0.0, -d0, 1.5);
  tr.p0 = cam_nominal - R_wb0 * b_from_c.translation;

  const bool fast = scene.spec->excitation;
  const double f_lo = 0.07, f_hi = 0.2;
  const double k_look = 1.0;
  auto add_position = [&](const Eigen::Vector3d& a) {
    AddTerms(&tr.position_terms, rng, scale * a, f_lo, f_hi);
    const SinusoidTerm& p = tr.position_terms.back();
    // Look back at the board: rotation terms with the same frequency and phase.
    const Eigen::Vector3d theta_c(-k_look * p.amplitude.z() / d0, -k_look * p.amplitude.x() / d0, 0.0);
    if (theta_c.norm() > 0) tr.rotation_terms.push_back({R_bc * theta_c, p.omega, p.phase});
  };
  add_position({0.6, 0, 0});
  add_position({0.3, 0, 0});
  add_position({0, 0, 0.4});
  add_position({0, 0, 0.15});
  add_position({0, 0.45, 0});
  add_position({0, 0.25, 0});
  auto add_rotation_c = [&](const Eigen::Vector3d& a_c, double lo, double hi) {
    AddTerms(&tr.rotation_terms, rng, R_bc * a_c, lo, hi);
  };
  // Look-off: a Lissajous figure with 3 k and 4 k cycles over the sequence sweeps the board
  // through all four image corners whatever the seed (independent random terms leave corners
  // empty on a 30 s sequence); random frequencies only when the sequence is too short for it.
  // A rotation a about camera x (y) moves the board's centre by the angle a vertically
  // (horizontally). An AprilGrid is detected in part, so pointing its centre 0.3 / 0.38 rad off
  // brings its outer tags into the corners. A checkerboard is detected only whole: its centre
  // must go to the angle of the image edge minus the board's half angle at the nominal
  // distance, a = atan(edge / z) - atan(half extent / d0), for the whole board to reach the edges
  // (the nearer image edge of each axis, so that both sides stay whole).
  Eigen::Vector2d look_off(0.3, 0.38);  // about camera x, y, rad
  if (scene.spec->checkerboard && !scene.cameras.empty()) {
    const CameraModel& cam = scene.cameras[0].model;
    const io::TargetConfig& tg = scene.target;
    const double cu = cam.params[2], cv = cam.params[3];
    auto edge_angle = [&](const Eigen::Vector2d& uv, int axis) {
      Eigen::Vector3d ray;
      if (!cam.Unproject(uv, &ray)) throw std::logic_error("synthetic camera cannot unproject its edge");
      return std::atan(std::abs(ray[axis] / ray.z()));
    };
    const double horizontal = std::min(edge_angle({0.0, cv}, 0), edge_angle({cam.width - 1.0, cv}, 0));
    const double vertical = std::min(edge_angle({cu, 0.0}, 1), edge_angle({cu, cam.height - 1.0}, 1));
    // Outer squares included: the classic detector needs them whole.
    const double half_w = 0.5 * (tg.target_cols + 1) * tg.col_spacing_m;
    const double half_h = 0.5 * (tg.target_rows + 1) * tg.row_spacing_m;
    look_off << vertical - std::atan(half_h / d0), horizontal - std::atan(half_w / d0);
  }
  const double D = scene.duration_s;
  const int k_cycles = std::max(1, static_cast<int>(std::lround(0.1 * D / 3.5)));
  if (3.0 * k_cycles / D <= 0.25) {
    tr.rotation_terms.push_back({R_bc * Eigen::Vector3d(look_off[0], 0, 0), 2 * M_PI * 3 * k_cycles / D, rng.Uniform(0, 2 * M_PI)});
    tr.rotation_terms.push_back({R_bc * Eigen::Vector3d(0, look_off[1], 0), 2 * M_PI * 4 * k_cycles / D, rng.Uniform(0, 2 * M_PI)});
  } else {
    add_rotation_c({look_off[0], 0, 0}, f_lo, f_hi);
    add_rotation_c({0, look_off[1], 0}, f_lo, f_hi);
  }
  add_rotation_c({0.08, 0.1, 0}, f_lo, f_hi);
  add_rotation_c({0, 0, 0.45}, f_lo, f_hi);
  if (fast) {
    // Excitation for camera-IMU calibration: about 1-2 rad/s and 2-6 m/s^2 on every axis.
    add_rotation_c({0.16, 0, 0}, 0.7, 1.5);
    add_rotation_c({0, 0.16, 0}, 0.7, 1.5);
    add_rotation_c({0, 0, 0.2}, 0.7, 1.5);
    AddTerms(&tr.position_terms, rng, scale * Eigen::Vector3d{0.06, 0, 0}, 0.7, 1.4);
    AddTerms(&tr.position_terms, rng, scale * Eigen::Vector3d{0, 0.05, 0}, 0.7, 1.4);
    AddTerms(&tr.position_terms, rng, scale * Eigen::Vector3d{0, 0, 0.06}, 0.7, 1.4);
  }
  return tr;
}

// A flight through a room (vicon_room) or hall (machine_hall). The IMU is mounted like the
// VI-sensor on the EuRoC MAV: body x up, body z forward and 15 degrees down.
SinusoidTrajectory FlightTrajectory(bool hall, std::uint64_t seed) {
  Rng rng(StreamSeed(seed, kStreamTrajectory));
  SinusoidTrajectory tr;
  const double tilt = 15.0 * M_PI / 180.0;
  const Eigen::Vector3d x_b(std::sin(tilt), 0, std::cos(tilt));    // up, leaning forward
  const Eigen::Vector3d z_b(std::cos(tilt), 0, -std::sin(tilt));   // forward, down
  Eigen::Matrix3d R;
  R.col(0) = x_b;
  R.col(2) = z_b;
  R.col(1) = z_b.cross(x_b);
  tr.R0 = Eigen::Quaterniond(R);
  const double scale = hall ? 3.0 : 1.0;
  tr.p0 = Eigen::Vector3d(0, 0, hall ? 2.0 : 1.3);
  AddTerms(&tr.position_terms, rng, {1.6 * scale, 0, 0}, 0.03, 0.12);
  AddTerms(&tr.position_terms, rng, {0.4 * scale, 0, 0}, 0.1, 0.3);
  AddTerms(&tr.position_terms, rng, {0, 1.4 * scale, 0}, 0.03, 0.12);
  AddTerms(&tr.position_terms, rng, {0, 0.4 * scale, 0}, 0.1, 0.3);
  AddTerms(&tr.position_terms, rng, {0, 0, 0.4}, 0.05, 0.2);
  AddTerms(&tr.position_terms, rng, {0, 0, 0.1}, 0.3, 0.8);
  AddTerms(&tr.position_terms, rng, {0.03, 0.03, 0.03}, 1.0, 2.0);  // gusts
  AddTerms(&tr.rotation_terms, rng, R.transpose() * Eigen::Vector3d(0, 0, 1.2), 0.03, 0.1);  // yaw
  AddTerms(&tr.rotation_terms, rng, R.transpose() * Eigen::Vector3d(0, 0, 0.4), 0.1, 0.3);
  AddTerms(&tr.rotation_terms, rng, R.transpose() * Eigen::Vector3d(0.15, 0, 0), 0.1, 0.5);
  AddTerms(&tr.rotation_terms, rng, R.transpose() * Eigen::Vector3d(0, 0.15, 0), 0.1, 0.5);
  AddTerms(&tr.rotation_terms, rng, R.transpose() * Eigen::Vector3d(0.05, 0.05, 0), 0.8, 2.0);
  return tr;
}

Scene MakeScene(const SynthOptions& o) {
  Scene scene;
  scene.spec = &FindSpec(o.scenario);
  const ScenarioSpec& spec = *scene.spec;
  scene.duration_s = o.duration_s > 0 ? o.duration_s : spec.default_duration_s;
  int n_cams = o.num_cameras >= 0 ? o.num_cameras : (spec.has_target ? 2 : 0);
  if (!spec.has_target && n_cams > 0) {
    throw std::invalid_argument("scenario " + spec.name + " has no target to film: use --cameras 0");
  }
  if (spec.has_target && n_cams < 1) {
    throw std::invalid_argument("scenario " + spec.name + " needs at least one camera");
  }
  if (n_cams > 4) throw std::invalid_argument("at most 4 cameras");
  scene.cameras = MakeCameras(n_cams, o.seed);

  if (spec.has_target) {
    if (spec.checkerboard) {
      scene.target = io::TargetConfig::Checkerboard(7, 6, 0.06, 0.06);
    } else {
      scene.target = io::TargetConfig::AprilGrid(6, 6, 0.088, 0.3);
    }
    // Board centre at (0, 0, 1.5), target x = world x, target y = world z, target z = -world y.
    Eigen::Matrix3d R_wt;
    R_wt << 1, 0, 0, 0, 0, -1, 0, 1, 0;
    Eigen::Vector3d centre_t;
    if (spec.checkerboard) {
      centre_t << 0.5 * (scene.target.target_cols - 1) * scene.target.col_spacing_m,
          0.5 * (scene.target.target_rows - 1) * scene.target.row_spacing_m, 0;
    } else {
      const double w = scene.target.tag_cols * scene.target.tag_size +
                       (scene.target.tag_cols - 1) * scene.target.tag_spacing * scene.target.tag_size;
      const double h = scene.target.tag_rows * scene.target.tag_size +
                       (scene.target.tag_rows - 1) * scene.target.tag_spacing * scene.target.tag_size;
      centre_t << 0.5 * w, 0.5 * h, 0;
    }
    scene.world_from_target = Rigid3d(Eigen::Quaterniond(R_wt), Eigen::Vector3d(0, 0, 1.5) - R_wt * centre_t);
    scene.trajectory = BoardTrajectory(scene, o.seed);
  } else {
    scene.trajectory = FlightTrajectory(spec.tracker == Tracker::kLeica, o.seed);
  }

  if (spec.name == "imu_april") {
    scene.camera_offset_s = o.time_offset_s.value_or(0.004);
    if (std::abs(scene.camera_offset_s) > 0.1) {
      throw std::invalid_argument("camera-IMU time offset must be within +-0.1 s");
    }
  } else if (spec.has_target && o.time_offset_s && *o.time_offset_s != 0.0) {
    throw std::invalid_argument("scenario " + spec.name + " has no IMU: --time-offset applies to imu_april, vicon_room and machine_hall");
  }

  scene.imu_noise_nominal = EurocImuNoise();
  scene.imu_noise_used = o.ideal ? io::ImuNoise{} : scene.imu_noise_nominal;
  if (spec.has_imu && !o.ideal) {
    Rng rng(StreamSeed(o.seed, kStreamImuParams));
    // Turn-on biases of EuRoC's size (its ground truth: ~0.01-0.08 rad/s, ~0.02-0.1 m/s^2).
    for (int i = 0; i < 3; ++i) scene.gyro_bias0[i] = 0.01 * rng.Normal();
    for (int i = 0; i < 3; ++i) scene.accel_bias0[i] = 0.05 * rng.Normal();
  }

  if (spec.tracker != Tracker::kNone) {
    Rng rng(StreamSeed(o.seed, kStreamTracker));
    TrackerSetup& t = scene.tracker;
    t.kind = spec.tracker;
    const bool vicon = spec.tracker == Tracker::kVicon;
    t.name = vicon ? "vicon0" : "leica0";
    t.rate_hz = vicon ? 100.0 : 20.0;
    t.offset_mid_s = o.time_offset_s.value_or(0.2);
    if (std::abs(t.offset_mid_s) > 0.5) throw std::invalid_argument("tracker time offset must be within +-0.5 s");
    if (!o.ideal) {
      t.drift = (rng.Uniform() < 0.5 ? -1 : 1) * rng.Uniform(10e-6, 30e-6);
      t.jitter_s = vicon ? 0.3e-3 : 1.0e-3;
      t.position_noise_m = vicon ? 0.5e-3 : 1.0e-3;
      t.rotation_noise_rad = vicon ? 0.1 * M_PI / 180.0 : 0.0;
    }
    // The tracker frame: a yaw anywhere, a tilt of up to 1 degree, an offset of up to 2 m.
    const Eigen::Quaterniond yaw(Eigen::AngleAxisd(rng.Uniform(-M_PI, M_PI), Eigen::Vector3d::UnitZ()));
    const Eigen::Vector3d axis(rng.Normal(), rng.Normal(), 0.0);
    const Eigen::Quaterniond tilt = ExpSo3(axis.normalized() * rng.Uniform(0.0, M_PI / 180.0));
    t.world_from_tracker = Rigid3d(tilt * yaw, Eigen::Vector3d(rng.Uniform(-2, 2), rng.Uniform(-2, 2), rng.Uniform(-0.2, 0.2)));
    if (vicon) {
      t.body_from_sensor = Perturb(Rigid3d(Eigen::Quaterniond(RotationFromRowMajor(kEurocRBMarker)), kEurocTBMarker),
                                   rng, 5.0 * M_PI / 180.0, 0.02);
    } else {
      t.body_from_sensor = Perturb(Rigid3d(Eigen::Quaterniond::Identity(), kEurocPrismInBody), rng, 0.0, 0.02);
      t.body_from_sensor.rotation = Eigen::Quaterniond::Identity();
    }
  }
  return scene;
}

// --- writing ------------------------------------------------------------------------------

// Shortest round-trip text with a '.' in the mantissa: YAML 1.1 readers (PyYAML, Kalibr) take
// "2e-05" for a string.
std::string Num(double v) {
  char buf[64];
  const auto res = std::to_chars(buf, buf + sizeof(buf), v);
  std::string s(buf, res.ptr);
  if (std::isfinite(v) && s.find('.') == std::string::npos) {
    const size_t e = s.find('e');
    if (e == std::string::npos) {
      s += ".0";
    } else {
      s.insert(e, ".0");
    }
  }
  return s;
}
std::string Vec(const Eigen::Vector3d& v) { return "[" + Num(v.x()) + ", " + Num(v.y()) + ", " + Num(v.z()) + "]"; }
std::string Mat4(const Rigid3d& T, const std::string& indent) {
  const Eigen::Matrix4d m = T.ToMatrix();
  std::string s = indent + "cols: 4\n" + indent + "rows: 4\n" + indent + "data: [";
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) s += Num(m(i, j)) + (i == 3 && j == 3 ? "]\n" : ", ");
  return s;
}

io::SensorYaml CameraYaml(const CameraSetup& c, double rate_hz, bool truth, double offset_s, int index) {
  io::SensorYaml y;
  y.sensor_type = "camera";
  y.comment = truth ? "eurocalib synth: true calibration of cam" + std::to_string(index)
                    : "eurocalib synth: simulated MT9M034-like camera (uncalibrated; T_BS is a placeholder)";
  if (truth) y.set_body_from_sensor(c.body_from_camera);
  y.rate_hz = rate_hz;
  y.resolution = std::array<int, 2>{c.model.width, c.model.height};
  y.camera_model = "pinhole";
  if (truth) {
    y.intrinsics = {c.model.params[0], c.model.params[1], c.model.params[2], c.model.params[3]};
    y.distortion_model = c.model.EurocDistortionModel();
    y.distortion_coefficients = {c.model.params[4], c.model.params[5], c.model.params[6], c.model.params[7]};
    y.time_offset_s = offset_s;
  }
  return y;
}

// Kalibr's corner visibility, approximately: a corner counts when its whole tag (AprilGrid) lies
// in the image at least 4 px from the border, in front of the camera, with the board facing it.
std::vector<std::pair<int, Eigen::Vector2d>> VisibleCorners(const io::TargetConfig& target,
                                                            const std::vector<Eigen::Vector3d>& points,
                                                            const CameraModel& cam,
                                                            const Rigid3d& cam_from_target) {
  std::vector<std::pair<int, Eigen::Vector2d>> out;
  // The board must face the camera: camera centre on the +z side of the board.
  if (cam_from_target.Inverse().translation.z() <= 0) return out;
  const double margin = 4.0;
  std::vector<Eigen::Vector2d> uv(points.size());
  std::vector<char> ok(points.size(), 0);
  for (size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d p = cam_from_target * points[i];
    if (p.z() < 0.05) continue;
    // Far outside the view the radtan polynomial folds back; reject before projecting.
    if (std::abs(p.x() / p.z()) > 1.5 || std::abs(p.y() / p.z()) > 1.5) continue;
    if (!cam.Project(p, &uv[i])) continue;
    ok[i] = uv[i].x() >= margin && uv[i].y() >= margin && uv[i].x() <= cam.width - 1 - margin &&
            uv[i].y() <= cam.height - 1 - margin;
  }
  if (target.type == io::TargetConfig::Type::kAprilGrid) {
    std::vector<char> keep(points.size(), 0);
    for (int k = 0; k < target.NumTags(); ++k) {
      const auto ids = target.TagCornerIds(k);
      bool all = true;
      for (int id : ids) all = all && ok[id];
      if (all)
        for (int id : ids) keep[id] = 1;
    }
    ok.swap(keep);
  }
  for (size_t i = 0; i < points.size(); ++i)
    if (ok[i]) out.emplace_back(static_cast<int>(i), uv[i]);
  return out;
}

void WriteTruthYaml(const std::string& path, const SynthOptions& o, const Scene& s,
                    TimestampNs t_imu0, int n_imu, const ImuSimulation* imu, int frames,
                    TimestampNs t_cam0, TimestampNs t_tracker0, TimestampNs t_tracker_mid, int n_tracker) {
  std::ostringstream y;
  y << "# eurocalib synth: what produced this dataset (data_specs/truth_yaml.md).\n";
  y << "# Frames: W world (z up, gravity -z), B body = IMU, target = Kalibr target frame.\n";
  y << "# Time: t_body = t_sensor + time_offset_s; camera timestamps are mid-exposure.\n";
  y << "format_version: 1\n";
  y << "generator: eurocalib synth\n";
  y << "scenario: " << s.spec->name << "\n";
  y << "seed: " << o.seed << "\n";
  y << "duration_s: " << Num(s.duration_s) << "\n";
  y << "ideal: " << (o.ideal ? "true" : "false") << "\n";
  y << "images: " << (o.write_images && !s.cameras.empty() ? "true" : "false") << "\n";
  y << "gravity_world: " << Vec(s.gravity_world) << "  # m/s^2\n";
  y << "t0_ns: " << kT0Ns << "  # trajectory time origin (body clock)\n";
  if (s.spec->has_target) {
    y << "target_file: target.yaml\n";
    y << "T_W_target:  # world_from_target\n" << Mat4(s.world_from_target, "  ");
  }
  y << "trajectory:\n";
  y << "  model: sum_of_sinusoids  # p = p0 + sum a sin(w t + phi); R = R0 Exp(sum b sin(w t + phi))\n";
  y << "  p0: " << Vec(s.trajectory.p0) << "\n";
  const Eigen::Quaterniond& q0 = s.trajectory.R0;
  y << "  q0_wxyz: [" << Num(q0.w()) << ", " << Num(q0.x()) << ", " << Num(q0.y()) << ", " << Num(q0.z()) << "]\n";
  auto terms = [&](const char* name, const std::vector<SinusoidTerm>& ts) {
    y << "  " << name << ":\n";
    for (const auto& t : ts) {
      y << "    - {amplitude: " << Vec(t.amplitude) << ", omega_rad_s: " << Num(t.omega)
        << ", phase_rad: " << Num(t.phase) << "}\n";
    }
  };
  terms("position_terms", s.trajectory.position_terms);
  terms("rotation_terms", s.trajectory.rotation_terms);
  if (!s.cameras.empty()) {
    y << "cameras:\n";
    for (size_t k = 0; k < s.cameras.size(); ++k) {
      const CameraSetup& c = s.cameras[k];
      y << "  cam" << k << ":\n";
      y << "    sensor_yaml: mav0/cam" << k << "/sensor.yaml\n";
      y << "    time_offset_s: " << Num(s.camera_offset_s) << "\n";
      y << "    frames: " << frames << "\n";
      y << "    first_timestamp_ns: " << t_cam0 << "\n";
      y << "    timestamp_reference: mid-exposure\n";
      y << "    exposure_s: {mean: " << Num(c.exposure_base_s) << ", relative_amplitude: " << Num(c.exposure_ae_amp)
        << ", omega_rad_s: " << Num(c.exposure_ae_omega) << ", phase_rad: " << Num(c.exposure_ae_phase) << "}\n";
      y << "    gain: " << Num(c.gain) << "\n";
      y << "    motion_blur: " << (o.motion_blur ? "true" : "false") << "\n";
      y << "    supersampling: " << o.render.supersampling << "\n";
      y << "    blur_sigma_px: " << Num(o.render.blur_sigma_px) << "\n";
      y << "    vignetting: " << Num(o.render.vignetting) << "\n";
      y << "    read_noise_dn: " << Num(o.ideal || !o.render.noise ? 0.0 : o.render.read_noise_dn) << "\n";
      y << "    shot_noise_gain: " << Num(o.ideal || !o.render.noise ? 0.0 : o.render.shot_noise_gain) << "\n";
      y << "    poses_csv: mav0/cam" << k << "/target_from_camera.csv\n";
      y << "    corners_csv: mav0/cam" << k << "/corners.csv\n";
    }
  }
  if (s.spec->has_imu) {
    const io::ImuNoise& n = s.imu_noise_used;
    y << "imu0:\n";
    y << "  sensor_yaml: mav0/imu0/sensor.yaml\n";
    y << "  rate_hz: " << Num(o.imu_rate_hz) << "\n";
    y << "  samples: " << n_imu << "\n";
    y << "  first_timestamp_ns: " << t_imu0 << "\n";
    y << "  noise_used:  # continuous-time densities actually injected (0 when ideal)\n";
    y << "    gyroscope_noise_density: " << Num(n.gyroscope_noise_density) << "\n";
    y << "    gyroscope_random_walk: " << Num(n.gyroscope_random_walk) << "\n";
    y << "    accelerometer_noise_density: " << Num(n.accelerometer_noise_density) << "\n";
    y << "    accelerometer_random_walk: " << Num(n.accelerometer_random_walk) << "\n";
    y << "  gyroscope_bias_initial: " << Vec(s.gyro_bias0) << "  # rad/s\n";
    y << "  accelerometer_bias_initial: " << Vec(s.accel_bias0) << "  # m/s^2\n";
    if (imu && n_imu > 0) {
      y << "  gyroscope_bias_final: " << Vec(imu->gyro_bias.row(n_imu - 1).transpose()) << "\n";
      y << "  accelerometer_bias_final: " << Vec(imu->accel_bias.row(n_imu - 1).transpose()) << "\n";
    }
    y << "  bias_trajectory_csv: mav0/state_groundtruth_estimate0/data.csv\n";
  }
  if (s.tracker.kind != Tracker::kNone) {
    const TrackerSetup& t = s.tracker;
    y << t.name << ":\n";
    y << "  sensor_yaml: mav0/" << t.name << "/sensor.yaml\n";
    y << "  kind: " << (t.kind == Tracker::kVicon ? "pose" : "position") << "\n";
    y << "  rate_hz: " << Num(t.rate_hz) << "\n";
    y << "  samples: " << n_tracker << "\n";
    y << "  first_timestamp_ns: " << t_tracker0 << "\n";
    y << "  # t_body = t_sensor + time_offset_s + clock_drift * (t_sensor - clock_reference_ns)\n";
    y << "  time_offset_s: " << Num(t.offset_mid_s) << "\n";
    y << "  clock_drift: " << Num(t.drift) << "  # s/s\n";
    y << "  clock_reference_ns: " << t_tracker_mid << "\n";
    y << "  timestamp_jitter_s: " << Num(t.jitter_s) << "\n";
    y << "  position_noise_m: " << Num(t.position_noise_m) << "\n";
    y << "  rotation_noise_rad: " << Num(t.rotation_noise_rad) << "\n";
    y << "  T_W_R:  # world_from_tracker\n" << Mat4(t.world_from_tracker, "    ");
    const Eigen::Vector3d g_r = t.world_from_tracker.rotation.conjugate() * s.gravity_world;
    y << "  gravity_tracker: " << Vec(g_r) << "\n";
    y << "  groundtruth_frame: tracker  # state_groundtruth_estimate0 is expressed in R\n";
  }
  io::WriteFileAtomic(path, y.str());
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
    throw std::invalid_argument(out.string() + ": holds a mav0/ that eurocalib synth did not write (expected a new folder)");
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
  if (!(camera_rate_hz > 0 && camera_rate_hz <= 200)) throw std::invalid_argument("camera rate must be in (0, 200] Hz");
  if (!(imu_rate_hz > 0 && imu_rate_hz <= 2000)) throw std::invalid_argument("IMU rate must be in (0, 2000] Hz");
  if (num_threads < 0) throw std::invalid_argument("num_threads must be >= 0");
  render.Check();
}

SynthSummary Generate(const SynthOptions& options, const std::function<bool(int, int)>& progress) {
  const auto wall0 = std::chrono::steady_clock::now();
  options.Check();
  const Scene scene = MakeScene(options);
  const ScenarioSpec& spec = *scene.spec;
  const fs::path out(options.output);
  const fs::path mav0 = out / "mav0";
  const fs::path truth = out / "truth" / "mav0";
  PrepareOutputFolder(options.output);
  fs::create_directories(mav0);
  fs::create_directories(truth);

  SynthSummary summary;
  summary.scenario = spec.name;
  summary.duration_s = scene.duration_s;
  summary.num_cameras = static_cast<int>(scene.cameras.size());

  const TimestampNs end_ns = kT0Ns + static_cast<TimestampNs>(std::llround(scene.duration_s * 1e9));

  // IMU on the body clock over [t0, t0 + duration]; the ground truth at the same stamps.
  const TimestampNs imu_period = static_cast<TimestampNs>(std::llround(1e9 / options.imu_rate_hz));
  const int n_imu = static_cast<int>((end_ns - kT0Ns) / imu_period) + 1;
  Eigen::Vector3d zero = Eigen::Vector3d::Zero();
  const ImuSimulation imu = SimulateImu(scene.trajectory, kT0Ns, kT0Ns, imu_period, n_imu, scene.gravity_world,
                                        scene.imu_noise_used, scene.gyro_bias0, scene.accel_bias0,
                                        StreamSeed(options.seed, kStreamImu));
  (void)zero;
  const bool in_tracker = scene.tracker.kind != Tracker::kNone;
  const Rigid3d tracker_from_world = in_tracker ? scene.tracker.world_from_tracker.Inverse() : Rigid3d();
  {
    Eigen::MatrixXd gt(n_imu, 16);
    for (int k = 0; k < n_imu; ++k) {
      const BodyState st = scene.trajectory.State(SecondsSince(imu.t_ns[k], kT0Ns));
      const Rigid3d r_from_b = tracker_from_world * st.world_from_body;
      const Eigen::Vector3d v = tracker_from_world.rotation * st.velocity_world;
      const Eigen::Quaterniond& q = r_from_b.rotation;
      gt.row(k) << r_from_b.translation.transpose(), q.w(), q.x(), q.y(), q.z(), v.transpose(),
          imu.gyro_bias.row(k), imu.accel_bias.row(k);
    }
    io::WriteTimedTable((truth / "state_groundtruth_estimate0" / "data.csv").string(), io::CsvKind::kGroundTruth,
                        imu.t_ns, gt);
    io::SensorYaml y;
    y.sensor_type = "visual-inertial";
    y.comment = in_tracker ? "eurocalib synth: true body (IMU) trajectory in the tracker frame R, biases in the body frame"
                           : "eurocalib synth: true body (IMU) trajectory in the world frame W, biases in the body frame";
    io::WriteSensorYaml((truth / "state_groundtruth_estimate0" / "sensor.yaml").string(), y);
  }
  if (spec.has_imu) {
    io::SensorYaml y;
    y.sensor_type = "imu";
    y.comment = "eurocalib synth: simulated ADIS16448-like IMU";
    y.rate_hz = options.imu_rate_hz;
    y.imu_noise = scene.imu_noise_nominal;
    io::WriteSensorYaml((mav0 / "imu0" / "sensor.yaml").string(), y);
    io::WriteTimedTable((mav0 / "imu0" / "data.csv").string(), io::CsvKind::kImu, imu.t_ns, imu.measurements);
    y.comment = "eurocalib synth: the IMU is the body frame; noise densities as stated to the user";
    y.time_offset_s = 0.0;
    io::WriteSensorYaml((truth / "imu0" / "sensor.yaml").string(), y);
    summary.imu_samples = n_imu;
  }

  // Tracker (vicon0 / leica0) on its own clock.
  TimestampNs tracker_t0 = 0, tracker_mid = 0;
  int n_tracker = 0;
  if (in_tracker) {
    const TrackerSetup& t = scene.tracker;
    Rng rng(StreamSeed(options.seed, kStreamTrackerNoise));
    const TimestampNs period = static_cast<TimestampNs>(std::llround(1e9 / t.rate_hz));
    // Sensor-clock grid whose body times lie inside [t0 + 0.05 s, end - 0.05 s] even with drift.
    const double span = scene.duration_s - 0.1;
    n_tracker = static_cast<int>(std::floor(span * (1.0 - std::abs(t.drift)) * t.rate_hz)) - 1;
    if (n_tracker < 2) throw std::invalid_argument("duration too short for the tracker (need > 0.2 s)");
    // Start so that the middle of the grid maps to the middle of the body interval.
    const TimestampNs body_mid = kT0Ns + (end_ns - kT0Ns) / 2;
    tracker_mid = body_mid - static_cast<TimestampNs>(std::llround(t.offset_mid_s * 1e9));
    tracker_t0 = tracker_mid - static_cast<TimestampNs>(n_tracker / 2) * period;
    std::vector<TimestampNs> stamps(n_tracker);
    Eigen::MatrixXd values(n_tracker, t.kind == Tracker::kVicon ? 7 : 3);
    for (int i = 0; i < n_tracker; ++i) {
      const TimestampNs ts = tracker_t0 + i * period;  // when the tracker measured, its clock
      const double tb = SecondsSince(ts, kT0Ns) + t.offset_mid_s + t.drift * SecondsSince(ts, tracker_mid);
      const Rigid3d w_from_b = scene.trajectory.Pose(tb);
      const Rigid3d r_from_s = tracker_from_world * w_from_b * t.body_from_sensor;
      Eigen::Vector3d p = r_from_s.translation;
      for (int k = 0; k < 3; ++k) p[k] += t.position_noise_m * rng.Normal();
      const double jitter = t.jitter_s * rng.Normal();
      stamps[i] = ts + static_cast<TimestampNs>(std::llround(jitter * 1e9));
      if (t.kind == Tracker::kVicon) {
        const Eigen::Vector3d dtheta(rng.Normal(), rng.Normal(), rng.Normal());
        Eigen::Quaterniond q = r_from_s.rotation * ExpSo3(dtheta * t.rotation_noise_rad);
        if (q.w() < 0) q.coeffs() *= -1;  // the shipped files keep w >= 0 mostly; cosmetic
        values.row(i) << p.transpose(), q.w(), q.x(), q.y(), q.z();
      } else {
        values.row(i) = p.transpose();
      }
    }
    const io::CsvKind kind = t.kind == Tracker::kVicon ? io::CsvKind::kPose : io::CsvKind::kPosition;
    io::WriteTimedTable((mav0 / t.name / "data.csv").string(), kind, stamps, values);
    io::SensorYaml y;
    y.sensor_type = t.kind == Tracker::kVicon ? "pose" : "position";
    y.comment = t.kind == Tracker::kVicon ? "eurocalib synth: simulated Vicon pose of the marker frame (T_BS is a placeholder)"
                                          : "eurocalib synth: simulated Leica prism position (T_BS is a placeholder)";
    y.rate_hz = t.rate_hz;
    io::WriteSensorYaml((mav0 / t.name / "sensor.yaml").string(), y);
    y.comment = t.kind == Tracker::kVicon ? "eurocalib synth: true marker frame in the body frame, tracker time offset"
                                          : "eurocalib synth: true prism position in the body frame, tracker time offset";
    y.set_body_from_sensor(t.body_from_sensor);
    y.time_offset_s = t.offset_mid_s;
    io::WriteSensorYaml((truth / t.name / "sensor.yaml").string(), y);
    summary.tracker_samples = n_tracker;
  }

  // Cameras: stamps on the camera clock, a common trigger, mid-exposure.
  std::vector<TimestampNs> cam_t;
  TimestampNs cam_t0 = 0;
  if (!scene.cameras.empty()) {
    const TimestampNs period = static_cast<TimestampNs>(std::llround(1e9 / options.camera_rate_hz));
    const TimestampNs offset_ns = static_cast<TimestampNs>(std::llround(scene.camera_offset_s * 1e9));
    cam_t0 = kT0Ns + 100000000LL;  // 0.1 s in, so that body times stay inside the IMU span
    for (TimestampNs t = cam_t0; t + offset_ns <= end_ns - 100000000LL + 1; t += period) cam_t.push_back(t);
    if (cam_t.empty()) throw std::invalid_argument("duration too short for one camera frame (need > 0.2 s)");
  }
  const int n_frames = static_cast<int>(cam_t.size());
  summary.frames_per_camera = n_frames;

  std::unique_ptr<TargetTexture> texture;
  if (spec.has_target) {
    texture = std::make_unique<TargetTexture>(scene.target);
    io::WriteTargetYaml((out / "target.yaml").string(), scene.target);
  }
  const std::vector<Eigen::Vector3d> points = spec.has_target ? scene.target.Points() : std::vector<Eigen::Vector3d>{};
  const Rigid3d target_from_world = scene.world_from_target.Inverse();
  auto target_from_camera = [&](int cam, double t_body_s) {
    return target_from_world * scene.trajectory.Pose(t_body_s) * scene.cameras[cam].body_from_camera;
  };

  // Truth per camera: sensor.yaml, mid-exposure poses, noise-free corner projections.
  long cam0_corners = 0, cam0_frames_seen = 0;
  for (size_t c = 0; c < scene.cameras.size(); ++c) {
    const CameraSetup& cs = scene.cameras[c];
    const std::string name = "cam" + std::to_string(c);
    io::WriteSensorYaml((truth / name / "sensor.yaml").string(),
                        CameraYaml(cs, options.camera_rate_hz, true, scene.camera_offset_s, static_cast<int>(c)));
    Eigen::MatrixXd poses(n_frames, 7);
    io::Detections det;
    std::vector<Eigen::Vector2d> uvs;
    for (int j = 0; j < n_frames; ++j) {
      const double tb = SecondsSince(cam_t[j], kT0Ns) + scene.camera_offset_s;
      const Rigid3d t_from_c = target_from_camera(static_cast<int>(c), tb);
      const Eigen::Quaterniond& q = t_from_c.rotation;
      poses.row(j) << t_from_c.translation.transpose(), q.w(), q.x(), q.y(), q.z();
      const auto vis = VisibleCorners(scene.target, points, cs.model, t_from_c.Inverse());
      for (const auto& [id, uv] : vis) {
        det.t_ns.push_back(cam_t[j]);
        det.corner_id.push_back(id);
        uvs.push_back(uv);
      }
      if (c == 0) {
        cam0_corners += static_cast<long>(vis.size());
        cam0_frames_seen += vis.empty() ? 0 : 1;
      }
    }
    det.uv.resize(static_cast<Eigen::Index>(uvs.size()), 2);
    for (size_t i = 0; i < uvs.size(); ++i) det.uv.row(static_cast<Eigen::Index>(i)) = uvs[i].transpose();
    io::WriteTimedTable((truth / name / "target_from_camera.csv").string(), io::CsvKind::kPose, cam_t, poses);
    io::WriteDetectionsCsv((truth / name / "corners.csv").string(), det);
  }
  if (n_frames > 0) {
    summary.mean_corners_per_frame = static_cast<double>(cam0_corners) / n_frames;
    summary.frames_with_target = static_cast<double>(cam0_frames_seen) / n_frames;
  }
  WriteTruthYaml((out / "truth" / "truth.yaml").string(), options, scene, kT0Ns, n_imu, &imu, n_frames, cam_t0,
                 tracker_t0, tracker_mid, n_tracker);

  // Images: one job per (frame, camera), any thread, a seed per job: output independent of threads.
  if (options.write_images && !scene.cameras.empty()) {
    std::vector<std::unique_ptr<CameraRenderer>> renderers;
    for (size_t c = 0; c < scene.cameras.size(); ++c) {
      const std::string name = "cam" + std::to_string(c);
      io::WriteSensorYaml((mav0 / name / "sensor.yaml").string(),
                          CameraYaml(scene.cameras[c], options.camera_rate_hz, false, 0.0, static_cast<int>(c)));
      fs::create_directories(mav0 / name / "data");
      renderers.push_back(std::make_unique<CameraRenderer>(scene.cameras[c].model, texture.get()));
    }
    RenderOptions render = options.render;
    if (options.ideal) render.noise = false;
    const int n_cams = static_cast<int>(scene.cameras.size());
    const int total = n_frames * n_cams;
    const int n_time = options.motion_blur ? render.supersampling * render.supersampling : 1;
    // DN per unit reflectance: white paper (0.85) at 200 DN for the mean exposure of cam0 at gain 1.
    const double dn_scale = 200.0 / (0.85 * scene.cameras[0].exposure_base_s);
    std::atomic<int> next{0}, done{0};
    std::atomic<bool> abort{false};
    std::exception_ptr error;  // the first worker's, rethrown as it was (an io::FileError stays one)
    std::mutex error_mutex;
    auto worker = [&]() {
      for (;;) {
        const int job = next.fetch_add(1);
        if (job >= total || abort.load()) return;
        const int j = job / n_cams, c = job % n_cams;
        try {
          const CameraSetup& cs = scene.cameras[c];
          const double tb = SecondsSince(cam_t[j], kT0Ns) + scene.camera_offset_s;
          const double exposure = cs.Exposure(tb);
          std::vector<Rigid3d> poses;
          for (int s = 0; s < n_time; ++s) {
            const double ts = n_time == 1 ? tb : tb + exposure * ((s + 0.5) / n_time - 0.5);
            poses.push_back(target_from_camera(c, ts));
          }
          const cv::Mat img = renderers[c]->Render(poses, dn_scale * exposure * cs.gain, render,
                                                   StreamSeed(options.seed, kStreamImage + c, j));
          const std::string name = "cam" + std::to_string(c);
          const fs::path final_path = mav0 / name / "data" / (std::to_string(cam_t[j]) + ".png");
          // Encoded in memory, written by our writer: a full disk is an io::FileError naming the
          // file, and libpng (which cv::imwrite leaves printing to stderr) never sees the disk.
          std::vector<uchar> png;
          if (!cv::imencode(".png", img, png, {cv::IMWRITE_PNG_COMPRESSION, 1, cv::IMWRITE_PNG_STRATEGY, cv::IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY})) {
            throw std::runtime_error("cannot encode " + final_path.string());
          }
          io::WriteFileAtomic(final_path.string(), std::string(png.begin(), png.end()), /*sync=*/false);
        } catch (const std::exception&) {
          std::lock_guard<std::mutex> lock(error_mutex);
          if (!error) error = std::current_exception();
          abort = true;
          return;
        }
        done.fetch_add(1);
      }
    };
    int n_threads = options.num_threads > 0 ? options.num_threads
                                             : std::max(1u, std::thread::hardware_concurrency());
    n_threads = std::min(n_threads, std::max(total, 1));
    std::vector<std::thread> threads;
    for (int i = 0; i < n_threads; ++i) threads.emplace_back(worker);
    // The callback may throw (Ctrl-C in Python): stop and join the workers before rethrowing.
    std::exception_ptr callback_error;
    while (done.load() < total && !abort.load()) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      try {
        if (progress && !progress(done.load(), total)) abort = true;
      } catch (...) {
        callback_error = std::current_exception();
        abort = true;
      }
    }
    for (auto& th : threads) th.join();
    if (callback_error) std::rethrow_exception(callback_error);
    if (error) std::rethrow_exception(error);
    if (abort.load()) throw std::runtime_error("interrupted after " + std::to_string(done.load()) + " of " + std::to_string(total) + " images");
    if (progress) progress(total, total);
    for (int c = 0; c < n_cams; ++c) {
      io::CameraList list;
      for (int j = 0; j < n_frames; ++j) {
        list.t_ns.push_back(cam_t[j]);
        list.filename.push_back(std::to_string(cam_t[j]) + ".png");
      }
      io::WriteCameraCsv((mav0 / ("cam" + std::to_string(c)) / "data.csv").string(), list);
    }
  }
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  return summary;
}

}  // namespace eurocalib::synthetic
