#include "calib/synthetic/scene.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "calib/core/so3.h"
#include "calib/synthetic/random.h"

namespace eurocalib::synthetic {
namespace {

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
  const Eigen::Quaterniond dq = so3::Exp<double>(RandomUnit(rng) * rng.Uniform(0.3, 1.0) * rot_rad);
  const Eigen::Vector3d dt(rng.Uniform(-trans_m, trans_m), rng.Uniform(-trans_m, trans_m),
                           rng.Uniform(-trans_m, trans_m));
  return Rigid3d(dq * T.rotation, T.translation + dt);
}

// EuRoC's cam0 / cam1 (V1_01_easy mav0/cam*/sensor.yaml), the rig our defaults resemble.
const double kEurocRBC0[9] = {0.0148655429818,  -0.999880929698,  0.00414029679422,
                              0.999557249008,   0.0149672133247,  0.025715529948,
                              -0.0257744366974, 0.00375618835797, 0.999660727178};
const Eigen::Vector3d kEurocTBC0(-0.0216401454975, -0.064676986768, 0.00981073058949);
const double kEurocRBC1[9] = {0.0125552670891,  -0.999755099723, 0.0182237714554,
                              0.999598781151,   0.0130119051815, 0.0251588363115,
                              -0.0253898008918, 0.0179005838253, 0.999517347078};
const Eigen::Vector3d kEurocTBC1(-0.0198435579556, 0.0453689425024, 0.00786212447038);
// EuRoC's vicon0 marker (V2_03 mav0/vicon0/sensor.yaml) and leica0 prism offsets.
const double kEurocRBMarker[9] = {0.33638,  -0.01749, 0.94156,  -0.02078, -0.99972,
                                  -0.01114, 0.94150,  -0.01582, -0.33665};
const Eigen::Vector3d kEurocTBMarker(0.06901, -0.02781, -0.12395);
const Eigen::Vector3d kEurocPrismInBody(0.0748903, -0.0184772, -0.120209);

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

void AddTerms(std::vector<SinusoidTerm>* terms, Rng& rng, const Eigen::Vector3d& amplitude, double f_lo_hz,
              double f_hi_hz) {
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
  const Rigid3d& b_from_c = scene.cameras.empty()
                                ? Rigid3d(Eigen::Quaterniond(RotationFromRowMajor(kEurocRBC0)), kEurocTBC0)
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
    tr.rotation_terms.push_back(
        {R_bc * Eigen::Vector3d(look_off[0], 0, 0), 2 * M_PI * 3 * k_cycles / D, rng.Uniform(0, 2 * M_PI)});
    tr.rotation_terms.push_back(
        {R_bc * Eigen::Vector3d(0, look_off[1], 0), 2 * M_PI * 4 * k_cycles / D, rng.Uniform(0, 2 * M_PI)});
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
SinusoidTrajectory FlightTrajectory(const Scene& scene, std::uint64_t seed) {
  const bool hall = scene.spec->tracker == Tracker::kLeica;
  Rng rng(StreamSeed(seed, kStreamTrajectory));
  SinusoidTrajectory tr;
  const double tilt = 15.0 * M_PI / 180.0;
  const Eigen::Vector3d x_b(std::sin(tilt), 0, std::cos(tilt));   // up, leaning forward
  const Eigen::Vector3d z_b(std::cos(tilt), 0, -std::sin(tilt));  // forward, down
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
  AddTerms(&tr.position_terms, rng, {0.03, 0.03, 0.03}, 1.0, 2.0);                           // gusts
  AddTerms(&tr.rotation_terms, rng, R.transpose() * Eigen::Vector3d(0, 0, 1.2), 0.03, 0.1);  // yaw
  AddTerms(&tr.rotation_terms, rng, R.transpose() * Eigen::Vector3d(0, 0, 0.4), 0.1, 0.3);
  AddTerms(&tr.rotation_terms, rng, R.transpose() * Eigen::Vector3d(0.15, 0, 0), 0.1, 0.5);
  AddTerms(&tr.rotation_terms, rng, R.transpose() * Eigen::Vector3d(0, 0.15, 0), 0.1, 0.5);
  AddTerms(&tr.rotation_terms, rng, R.transpose() * Eigen::Vector3d(0.05, 0.05, 0), 0.8, 2.0);
  return tr;
}

// Board centre at (0, 0, 1.5), target x = world x, target y = world z, target z = -world y.
void PlaceTarget(Scene* scene) {
  const ScenarioSpec& spec = *scene->spec;
  io::TargetConfig& tg = scene->target;
  tg = spec.checkerboard ? io::TargetConfig::Checkerboard(7, 6, 0.06, 0.06)
                         : io::TargetConfig::AprilGrid(6, 6, 0.088, 0.3);
  Eigen::Matrix3d R_wt;
  R_wt << 1, 0, 0, 0, 0, -1, 0, 1, 0;
  Eigen::Vector3d centre_t;
  if (spec.checkerboard) {
    centre_t << 0.5 * (tg.target_cols - 1) * tg.col_spacing_m, 0.5 * (tg.target_rows - 1) * tg.row_spacing_m,
        0;
  } else {
    const double w = tg.tag_cols * tg.tag_size + (tg.tag_cols - 1) * tg.tag_spacing * tg.tag_size;
    const double h = tg.tag_rows * tg.tag_size + (tg.tag_rows - 1) * tg.tag_spacing * tg.tag_size;
    centre_t << 0.5 * w, 0.5 * h, 0;
  }
  scene->world_from_target = Rigid3d(Eigen::Quaterniond(R_wt), Eigen::Vector3d(0, 0, 1.5) - R_wt * centre_t);
}

void SetUpImu(const SynthOptions& o, Scene* scene) {
  scene->imu_noise_nominal = kEurocImuNoise;
  scene->imu_noise_used = o.ideal ? io::ImuNoise{} : scene->imu_noise_nominal;
  if (scene->spec->has_imu && !o.ideal) {
    Rng rng(StreamSeed(o.seed, kStreamImuParams));
    // Turn-on biases of EuRoC's size (its ground truth: ~0.01-0.08 rad/s, ~0.02-0.1 m/s^2).
    for (int i = 0; i < 3; ++i) scene->gyro_bias0[i] = 0.01 * rng.Normal();
    for (int i = 0; i < 3; ++i) scene->accel_bias0[i] = 0.05 * rng.Normal();
  }
}

TrackerSetup MakeTracker(const SynthOptions& o, Tracker kind) {
  Rng rng(StreamSeed(o.seed, kStreamTracker));
  TrackerSetup t;
  t.kind = kind;
  const bool vicon = kind == Tracker::kVicon;
  t.name = vicon ? "vicon0" : "leica0";
  t.rate_hz = vicon ? 100.0 : 20.0;
  t.offset_mid_s = o.time_offset_s.value_or(0.2);
  if (std::abs(t.offset_mid_s) > 0.5)
    throw std::invalid_argument("tracker time offset must be within +-0.5 s");
  if (!o.ideal) {
    t.drift = (rng.Uniform() < 0.5 ? -1 : 1) * rng.Uniform(10e-6, 30e-6);
    t.jitter_s = vicon ? 0.3e-3 : 1.0e-3;
    t.position_noise_m = vicon ? 0.5e-3 : 1.0e-3;
    t.rotation_noise_rad = vicon ? 0.1 * M_PI / 180.0 : 0.0;
  }
  // The tracker frame: a yaw anywhere, a tilt of up to 1 degree, an offset of up to 2 m.
  const Eigen::Quaterniond yaw(Eigen::AngleAxisd(rng.Uniform(-M_PI, M_PI), Eigen::Vector3d::UnitZ()));
  const Eigen::Vector3d axis(rng.Normal(), rng.Normal(), 0.0);
  const Eigen::Quaterniond tilt = so3::Exp<double>(axis.normalized() * rng.Uniform(0.0, M_PI / 180.0));
  t.world_from_tracker =
      Rigid3d(tilt * yaw, Eigen::Vector3d(rng.Uniform(-2, 2), rng.Uniform(-2, 2), rng.Uniform(-0.2, 0.2)));
  if (vicon) {
    t.body_from_sensor =
        Perturb(Rigid3d(Eigen::Quaterniond(RotationFromRowMajor(kEurocRBMarker)), kEurocTBMarker), rng,
                5.0 * M_PI / 180.0, 0.02);
  } else {
    t.body_from_sensor = Perturb(Rigid3d(Eigen::Quaterniond::Identity(), kEurocPrismInBody), rng, 0.0, 0.02);
    t.body_from_sensor.rotation = Eigen::Quaterniond::Identity();
  }
  return t;
}

}  // namespace

const std::vector<ScenarioSpec>& Specs() {
  static const std::vector<ScenarioSpec> specs = {
      // name, target, checkerboard, IMU, tracker, default duration (s), excitation, trajectory
      {"cam_april", true, false, false, Tracker::kNone, 30.0, false, BoardTrajectory},
      {"cam_checkerboard", true, true, false, Tracker::kNone, 30.0, false, BoardTrajectory},
      {"imu_april", true, false, true, Tracker::kNone, 60.0, true, BoardTrajectory},
      {"vicon_room", false, false, true, Tracker::kVicon, 60.0, false, FlightTrajectory},
      {"machine_hall", false, false, true, Tracker::kLeica, 60.0, false, FlightTrajectory},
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

Scene MakeScene(const SynthOptions& o) {
  Scene scene;
  scene.spec = &FindSpec(o.scenario);
  const ScenarioSpec& spec = *scene.spec;
  scene.duration_s = o.duration_s > 0 ? o.duration_s : spec.default_duration_s;
  const int n_cams = o.num_cameras >= 0 ? o.num_cameras : (spec.has_target ? 2 : 0);
  if (!spec.has_target && n_cams > 0) {
    throw std::invalid_argument("scenario " + spec.name + " has no target to film: use --cameras 0");
  }
  if (spec.has_target && n_cams < 1) {
    throw std::invalid_argument("scenario " + spec.name + " needs at least one camera");
  }
  if (n_cams > 4) throw std::invalid_argument("at most 4 cameras");
  scene.cameras = MakeCameras(n_cams, o.seed);
  if (spec.has_target) PlaceTarget(&scene);
  scene.trajectory = spec.trajectory(scene, o.seed);

  // Cameras and an IMU: a camera-IMU clock offset.
  if (spec.has_target && spec.has_imu) {
    scene.camera_offset_s = o.time_offset_s.value_or(0.004);
    if (std::abs(scene.camera_offset_s) > 0.1) {
      throw std::invalid_argument("camera-IMU time offset must be within +-0.1 s");
    }
  } else if (spec.has_target && o.time_offset_s && *o.time_offset_s != 0.0) {
    throw std::invalid_argument(
        "scenario " + spec.name +
        " has no IMU: --time-offset applies to imu_april, vicon_room and machine_hall");
  }
  scene.gravity_world = Eigen::Vector3d(0, 0, -o.gravity_magnitude);
  SetUpImu(o, &scene);
  if (spec.tracker != Tracker::kNone) scene.tracker = MakeTracker(o, spec.tracker);
  return scene;
}

}  // namespace eurocalib::synthetic
