#include "calib/synthetic/truth_writers.h"

#include <charconv>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

#include "calib/core/so3.h"
#include "calib/io/csv.h"
#include "calib/io/dataset.h"
#include "calib/synthetic/random.h"

namespace eurocalib::synthetic {

namespace fs = std::filesystem;

namespace {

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
std::string Vec(const Eigen::Vector3d& v) {
  return "[" + Num(v.x()) + ", " + Num(v.y()) + ", " + Num(v.z()) + "]";
}
std::string Mat4(const Rigid3d& T, const std::string& indent) {
  const Eigen::Matrix4d m = T.ToMatrix();
  std::string s = indent + "cols: 4\n" + indent + "rows: 4\n" + indent + "data: [";
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) s += Num(m(i, j)) + (i == 3 && j == 3 ? "]\n" : ", ");
  return s;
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

// truth.yaml, in sections. Every number through Num(), so the text is the same on every machine.
void TrajectorySection(const Scene& s, std::ostringstream& y) {
  y << "trajectory:\n";
  y << "  model: sum_of_sinusoids  # p = p0 + sum a sin(w t + phi); R = R0 Exp(sum b sin(w t + phi))\n";
  y << "  p0: " << Vec(s.trajectory.p0) << "\n";
  const Eigen::Quaterniond& q0 = s.trajectory.R0;
  y << "  q0_wxyz: [" << Num(q0.w()) << ", " << Num(q0.x()) << ", " << Num(q0.y()) << ", " << Num(q0.z())
    << "]\n";
  auto terms = [&](const char* name, const std::vector<SinusoidTerm>& ts) {
    y << "  " << name << ":\n";
    for (const auto& t : ts) {
      y << "    - {amplitude: " << Vec(t.amplitude) << ", omega_rad_s: " << Num(t.omega)
        << ", phase_rad: " << Num(t.phase) << "}\n";
    }
  };
  terms("position_terms", s.trajectory.position_terms);
  terms("rotation_terms", s.trajectory.rotation_terms);
}

void CamerasSection(const SynthOptions& o, const Scene& s, const StreamStamps& st, std::ostringstream& y) {
  y << "cameras:\n";
  for (size_t k = 0; k < s.cameras.size(); ++k) {
    const CameraSetup& c = s.cameras[k];
    y << "  cam" << k << ":\n";
    y << "    sensor_yaml: mav0/cam" << k << "/sensor.yaml\n";
    y << "    time_offset_s: " << Num(s.camera_offset_s) << "\n";
    y << "    frames: " << st.camera_t_ns.size() << "\n";
    y << "    first_timestamp_ns: " << (st.camera_t_ns.empty() ? 0 : st.camera_t_ns.front()) << "\n";
    y << "    timestamp_reference: mid-exposure\n";
    y << "    exposure_s: {mean: " << Num(c.exposure_base_s)
      << ", relative_amplitude: " << Num(c.exposure_ae_amp) << ", omega_rad_s: " << Num(c.exposure_ae_omega)
      << ", phase_rad: " << Num(c.exposure_ae_phase) << "}\n";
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

void ImuSection(const SynthOptions& o, const Scene& s, const StreamStamps& st, const ImuSimulation* imu,
                std::ostringstream& y) {
  const io::ImuNoise& n = s.imu_noise_used;
  y << "imu0:\n";
  y << "  sensor_yaml: mav0/imu0/sensor.yaml\n";
  y << "  rate_hz: " << Num(o.imu_rate_hz) << "\n";
  y << "  samples: " << st.num_imu << "\n";
  y << "  first_timestamp_ns: " << st.imu_t0_ns << "\n";
  y << "  noise_used:  # continuous-time densities actually injected (0 when ideal)\n";
  y << "    gyroscope_noise_density: " << Num(n.gyroscope_noise_density) << "\n";
  y << "    gyroscope_random_walk: " << Num(n.gyroscope_random_walk) << "\n";
  y << "    accelerometer_noise_density: " << Num(n.accelerometer_noise_density) << "\n";
  y << "    accelerometer_random_walk: " << Num(n.accelerometer_random_walk) << "\n";
  y << "  gyroscope_bias_initial: " << Vec(s.gyro_bias0) << "  # rad/s\n";
  y << "  accelerometer_bias_initial: " << Vec(s.accel_bias0) << "  # m/s^2\n";
  if (imu && st.num_imu > 0) {
    y << "  gyroscope_bias_final: " << Vec(imu->gyro_bias.row(st.num_imu - 1).transpose()) << "\n";
    y << "  accelerometer_bias_final: " << Vec(imu->accel_bias.row(st.num_imu - 1).transpose()) << "\n";
  }
  y << "  bias_trajectory_csv: mav0/state_groundtruth_estimate0/data.csv\n";
  if (o.imu_correlated_error_sigma > 0 && !o.ideal) {
    y << "  correlated_error:  # Gauss-Markov, per axis, not in sensor.yaml (included in the bias "
         "trajectory)\n";
    y << "    sigma_white_units: " << Num(o.imu_correlated_error_sigma) << "  # x density / sqrt(dt)\n";
    y << "    correlation_time_s: " << Num(o.imu_correlated_error_time_s) << "\n";
  }
}

void TrackerSection(const Scene& s, const StreamStamps& st, std::ostringstream& y) {
  const TrackerSetup& t = s.tracker;
  y << t.name << ":\n";
  y << "  sensor_yaml: mav0/" << t.name << "/sensor.yaml\n";
  y << "  kind: " << (t.kind == Tracker::kVicon ? "pose" : "position") << "\n";
  y << "  rate_hz: " << Num(t.rate_hz) << "\n";
  y << "  samples: " << st.num_tracker << "\n";
  y << "  first_timestamp_ns: " << st.tracker_t0_ns << "\n";
  y << "  # t_body = t_sensor + time_offset_s + clock_drift * (t_sensor - clock_reference_ns)\n";
  y << "  time_offset_s: " << Num(t.offset_mid_s) << "\n";
  y << "  clock_drift: " << Num(t.drift) << "  # s/s\n";
  y << "  clock_reference_ns: " << st.tracker_mid_ns << "\n";
  y << "  timestamp_jitter_s: " << Num(t.jitter_s) << "\n";
  y << "  position_noise_m: " << Num(t.position_noise_m) << "\n";
  y << "  rotation_noise_rad: " << Num(t.rotation_noise_rad) << "\n";
  y << "  T_W_R:  # world_from_tracker\n" << Mat4(t.world_from_tracker, "    ");
  const Eigen::Vector3d g_r = t.world_from_tracker.rotation.conjugate() * s.gravity_world;
  y << "  gravity_tracker: " << Vec(g_r) << "\n";
  y << "  groundtruth_frame: tracker  # state_groundtruth_estimate0 is expressed in R\n";
}

}  // namespace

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

void WriteTruthYaml(const OutputLayout& dirs, const SynthOptions& o, const Scene& s, const StreamStamps& st,
                    const ImuSimulation* imu) {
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
  TrajectorySection(s, y);
  if (!s.cameras.empty()) CamerasSection(o, s, st, y);
  if (s.spec->has_imu) ImuSection(o, s, st, imu, y);
  if (s.tracker.kind != Tracker::kNone) TrackerSection(s, st, y);
  io::WriteFileAtomic((dirs.out / "truth" / "truth.yaml").string(), y.str());
}

void WriteGroundTruth(const OutputLayout& dirs, const Scene& scene, const ImuSimulation& imu) {
  const bool in_tracker = scene.tracker.kind != Tracker::kNone;
  const Rigid3d tracker_from_world = in_tracker ? scene.tracker.world_from_tracker.Inverse() : Rigid3d();
  const int n = static_cast<int>(imu.t_ns.size());
  Eigen::MatrixXd gt(n, 16);
  for (int k = 0; k < n; ++k) {
    const BodyState st = scene.trajectory.State(SecondsSince(imu.t_ns[k], kT0Ns));
    const Rigid3d r_from_b = tracker_from_world * st.world_from_body;
    const Eigen::Vector3d v = tracker_from_world.rotation * st.velocity_world;
    const Eigen::Quaterniond& q = r_from_b.rotation;
    gt.row(k) << r_from_b.translation.transpose(), q.w(), q.x(), q.y(), q.z(), v.transpose(),
        imu.gyro_bias.row(k), imu.accel_bias.row(k);
  }
  const fs::path dir = dirs.truth / "state_groundtruth_estimate0";
  io::WriteTimedTable((dir / "data.csv").string(), io::CsvKind::kGroundTruth, imu.t_ns, gt);
  io::SensorYaml y;
  y.sensor_type = "visual-inertial";
  y.comment =
      in_tracker
          ? "eurocalib synth: true body (IMU) trajectory in the tracker frame R, biases in the body frame"
          : "eurocalib synth: true body (IMU) trajectory in the world frame W, biases in the body frame";
  io::WriteSensorYaml((dir / "sensor.yaml").string(), y);
}

void WriteImu(const OutputLayout& dirs, const SynthOptions& options, const Scene& scene,
              const ImuSimulation& imu) {
  io::SensorYaml y;
  y.sensor_type = "imu";
  y.comment = "eurocalib synth: simulated ADIS16448-like IMU";
  y.rate_hz = options.imu_rate_hz;
  y.imu_noise = scene.imu_noise_nominal;
  io::WriteSensorYaml((dirs.mav0 / "imu0" / "sensor.yaml").string(), y);
  io::WriteTimedTable((dirs.mav0 / "imu0" / "data.csv").string(), io::CsvKind::kImu, imu.t_ns,
                      imu.measurements);
  y.comment = "eurocalib synth: the IMU is the body frame; noise densities as stated to the user";
  y.time_offset_s = 0.0;
  io::WriteSensorYaml((dirs.truth / "imu0" / "sensor.yaml").string(), y);
}

// The tracker measures the marker (prism) pose at regular instants of its own clock,
// t_body = t_sensor + offset_mid + drift (t_sensor - t_mid), with position / rotation noise; the
// recorded stamp adds the jitter.
void WriteTracker(const OutputLayout& dirs, const SynthOptions& options, const Scene& scene,
                  StreamStamps* stamps) {
  const TrackerSetup& t = scene.tracker;
  const Rigid3d tracker_from_world = t.world_from_tracker.Inverse();
  Rng rng(StreamSeed(options.seed, kStreamTrackerNoise));
  const TimestampNs period = static_cast<TimestampNs>(std::llround(1e9 / t.rate_hz));
  // Sensor-clock grid whose body times lie inside [t0 + 0.05 s, end - 0.05 s] even with drift.
  const double span = scene.duration_s - 0.1;
  const int n = static_cast<int>(std::floor(span * (1.0 - std::abs(t.drift)) * t.rate_hz)) - 1;
  if (n < 2) throw std::invalid_argument("duration too short for the tracker (need > 0.2 s)");
  // Start so that the middle of the grid maps to the middle of the body interval.
  const TimestampNs body_mid = kT0Ns + (scene.EndNs() - kT0Ns) / 2;
  const TimestampNs mid = body_mid - static_cast<TimestampNs>(std::llround(t.offset_mid_s * 1e9));
  const TimestampNs t0 = mid - static_cast<TimestampNs>(n / 2) * period;
  std::vector<TimestampNs> ts_out(n);
  Eigen::MatrixXd values(n, t.kind == Tracker::kVicon ? 7 : 3);
  for (int i = 0; i < n; ++i) {
    const TimestampNs ts = t0 + i * period;  // when the tracker measured, its clock
    const double tb = SecondsSince(ts, kT0Ns) + t.offset_mid_s + t.drift * SecondsSince(ts, mid);
    const Rigid3d r_from_s = tracker_from_world * scene.trajectory.Pose(tb) * t.body_from_sensor;
    Eigen::Vector3d p = r_from_s.translation;
    for (int k = 0; k < 3; ++k) p[k] += t.position_noise_m * rng.Normal();
    const double jitter = t.jitter_s * rng.Normal();
    ts_out[i] = ts + static_cast<TimestampNs>(std::llround(jitter * 1e9));
    if (t.kind == Tracker::kVicon) {
      const Eigen::Vector3d dtheta(rng.Normal(), rng.Normal(), rng.Normal());
      Eigen::Quaterniond q = r_from_s.rotation * so3::Exp<double>(dtheta * t.rotation_noise_rad);
      if (q.w() < 0) q.coeffs() *= -1;  // the shipped files keep w >= 0 mostly; cosmetic
      values.row(i) << p.transpose(), q.w(), q.x(), q.y(), q.z();
    } else {
      values.row(i) = p.transpose();
    }
  }
  const bool vicon = t.kind == Tracker::kVicon;
  io::WriteTimedTable((dirs.mav0 / t.name / "data.csv").string(),
                      vicon ? io::CsvKind::kPose : io::CsvKind::kPosition, ts_out, values);
  io::SensorYaml y;
  y.sensor_type = vicon ? "pose" : "position";
  y.comment = vicon ? "eurocalib synth: simulated Vicon pose of the marker frame (T_BS is a placeholder)"
                    : "eurocalib synth: simulated Leica prism position (T_BS is a placeholder)";
  y.rate_hz = t.rate_hz;
  io::WriteSensorYaml((dirs.mav0 / t.name / "sensor.yaml").string(), y);
  y.comment = vicon ? "eurocalib synth: true marker frame in the body frame, tracker time offset"
                    : "eurocalib synth: true prism position in the body frame, tracker time offset";
  y.set_body_from_sensor(t.body_from_sensor);
  y.time_offset_s = t.offset_mid_s;
  io::WriteSensorYaml((dirs.truth / t.name / "sensor.yaml").string(), y);
  stamps->num_tracker = n;
  stamps->tracker_t0_ns = t0;
  stamps->tracker_mid_ns = mid;
}

CameraCoverage WriteCameraTruth(const OutputLayout& dirs, const SynthOptions& options, const Scene& scene,
                                const std::vector<TimestampNs>& cam_t) {
  CameraCoverage cover;
  const std::vector<Eigen::Vector3d> points =
      scene.spec->has_target ? scene.target.Points() : std::vector<Eigen::Vector3d>{};
  const int n_frames = static_cast<int>(cam_t.size());
  for (size_t c = 0; c < scene.cameras.size(); ++c) {
    const CameraSetup& cs = scene.cameras[c];
    const fs::path dir = dirs.truth / ("cam" + std::to_string(c));
    io::WriteSensorYaml(
        (dir / "sensor.yaml").string(),
        CameraYaml(cs, options.camera_rate_hz, true, scene.camera_offset_s, static_cast<int>(c)));
    Eigen::MatrixXd poses(n_frames, 7);
    io::Detections det;
    std::vector<Eigen::Vector2d> uvs;
    for (int j = 0; j < n_frames; ++j) {
      const Rigid3d t_from_c =
          scene.TargetFromCamera(static_cast<int>(c), SecondsSince(cam_t[j], kT0Ns) + scene.camera_offset_s);
      const Eigen::Quaterniond& q = t_from_c.rotation;
      poses.row(j) << t_from_c.translation.transpose(), q.w(), q.x(), q.y(), q.z();
      const auto vis = VisibleCorners(scene.target, points, cs.model, t_from_c.Inverse());
      for (const auto& [id, uv] : vis) {
        det.t_ns.push_back(cam_t[j]);
        det.corner_id.push_back(id);
        uvs.push_back(uv);
      }
      if (c == 0) {
        cover.cam0_corners += static_cast<long>(vis.size());
        cover.cam0_frames_seen += vis.empty() ? 0 : 1;
      }
    }
    det.uv.resize(static_cast<Eigen::Index>(uvs.size()), 2);
    for (size_t i = 0; i < uvs.size(); ++i) det.uv.row(static_cast<Eigen::Index>(i)) = uvs[i].transpose();
    io::WriteTimedTable((dir / "target_from_camera.csv").string(), io::CsvKind::kPose, cam_t, poses);
    io::WriteDetectionsCsv((dir / "corners.csv").string(), det);
  }
  return cover;
}

}  // namespace eurocalib::synthetic
