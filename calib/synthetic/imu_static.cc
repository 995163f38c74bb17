#include "calib/synthetic/imu_static.h"

#include <fcntl.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <sstream>
#include <stdexcept>

#include <Eigen/Geometry>

#include "calib/core/constants.h"
#include "calib/core/so3.h"
#include "calib/io/csv.h"
#include "calib/io/dataset.h"
#include "calib/io/sensor_yaml.h"
#include "calib/io/yaml_util.h"
#include "calib/synthetic/imu_simulator.h"
#include "calib/synthetic/random.h"

namespace eurocalib::synthetic {

namespace fs = std::filesystem;

namespace {

// The same epoch as the other scenarios (an EuRoC-like July 2014), ns.
constexpr TimestampNs kT0Ns = 1404730000000000000LL;
// Streams of StreamSeed(seed, id): parameters apart from samples, so a longer run of a seed has
// the same parameters and begins with the same samples.
enum Stream : std::uint64_t { kStreamParams = 11, kStreamNoise = 12, kStreamInstability = 13 };

const char* const kAxes[6] = {"gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"};

struct StaticImu {
  Vector6d noise_density, random_walk, bias0, true_signal;
  BiasInstability instability;
  Eigen::Quaterniond world_from_body;
  double tilt_deg = 0.0;
};

double LogUniform(Rng& rng, double lo, double hi) {
  return std::exp(rng.Uniform(std::log(lo), std::log(hi)));
}

// ADIS16448-like magnitudes (its datasheet and imu_utils' Allan curves of one), drawn per axis.
StaticImu DrawImu(std::uint64_t seed, bool with_instability) {
  Rng rng(StreamSeed(seed, kStreamParams));
  StaticImu s;
  for (int i = 0; i < 6; ++i) {
    const bool gyro = i < 3;
    s.noise_density[i] = gyro ? LogUniform(rng, 1.2e-4, 2.6e-4) : LogUniform(rng, 1.2e-3, 2.5e-3);
    s.random_walk[i] = gyro ? LogUniform(rng, 0.6e-5, 2.5e-5) : LogUniform(rng, 0.8e-4, 4.0e-4);
    const double sigma = gyro ? LogUniform(rng, 5e-5, 1.5e-4) : LogUniform(rng, 4e-4, 1.2e-3);
    const double tc = gyro ? LogUniform(rng, 20.0, 300.0) : LogUniform(rng, 10.0, 200.0);
    s.instability.sigma[i] = with_instability ? sigma : 0.0;
    s.instability.correlation_time_s[i] = tc;
    s.bias0[i] = (gyro ? 0.01 : 0.05) * rng.Normal();
  }
  const Eigen::Vector3d axis(rng.Normal(), rng.Normal(), 0.0);
  const double tilt = rng.Uniform(0.0, 5.0 * kRadPerDeg);
  const double yaw = rng.Uniform(-M_PI, M_PI);
  s.world_from_body = Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ())) *
                      so3::Exp<double>(axis.normalized() * tilt);
  s.tilt_deg = tilt * kDegPerRad;
  const Eigen::Vector3d specific_force =
      s.world_from_body.conjugate() * Eigen::Vector3d(0, 0, kDefaultGravityMagnitude);
  s.true_signal << 0.0, 0.0, 0.0, specific_force;
  return s;
}

// A file written in pieces to a temp name in its folder and renamed when complete; removed if
// never committed.
class StreamingAtomicFile {
 public:
  explicit StreamingAtomicFile(const fs::path& path) : path_(path) {
    fs::create_directories(path.parent_path());
    tmp_ = path.parent_path() / ("." + path.filename().string() + ".tmp");
    fd_ = ::open(tmp_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd_ < 0) throw std::runtime_error(tmp_.string() + ": cannot create: " + std::strerror(errno));
  }
  ~StreamingAtomicFile() {
    if (fd_ >= 0) {
      ::close(fd_);
      ::unlink(tmp_.c_str());
    }
  }
  void Write(const std::string& s) {
    size_t done = 0;
    while (done < s.size()) {
      const ssize_t n = ::write(fd_, s.data() + done, s.size() - done);
      if (n < 0) {
        if (errno == EINTR) continue;
        throw std::runtime_error(tmp_.string() + ": write failed: " + std::strerror(errno));
      }
      done += static_cast<size_t>(n);
    }
  }
  void Commit() {
    ::fsync(fd_);
    ::close(fd_);
    fd_ = -1;
    if (::rename(tmp_.c_str(), path_.c_str()) != 0) {
      const std::string err = std::strerror(errno);
      ::unlink(tmp_.c_str());
      throw std::runtime_error(path_.string() + ": rename failed: " + err);
    }
  }

 private:
  fs::path path_, tmp_;
  int fd_ = -1;
};

void AppendFixed(std::string* out, double v) {
  char buf[48];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v, std::chars_format::fixed, 9);
  out->append(buf, r.ptr);
}

std::string Vec6(const Vector6d& v) {
  return io::internal::FormatDoubleList(std::vector<double>(v.data(), v.data() + 6));
}

io::ImuNoise LargestOverAxes(const StaticImu& s) {
  io::ImuNoise n;
  n.gyroscope_noise_density = s.noise_density.head<3>().maxCoeff();
  n.gyroscope_random_walk = s.random_walk.head<3>().maxCoeff();
  n.accelerometer_noise_density = s.noise_density.tail<3>().maxCoeff();
  n.accelerometer_random_walk = s.random_walk.tail<3>().maxCoeff();
  return n;
}

void WriteTruth(const fs::path& path, const ImuStaticOptions& o, const StaticImu& s, std::int64_t n,
                TimestampNs period_ns) {
  using io::internal::FormatDouble;
  std::ostringstream y;
  y << "# eurocalib synth: what produced this dataset (data_specs/imu_noise_report.md, imu_static).\n";
  y << "# Continuous-time densities: noise_density [unit sqrt(s)], random_walk [unit / sqrt(s)],\n";
  y << "# unit = rad/s (gyro) or m/s^2 (accel). Bias instability: first-order Gauss-Markov with\n";
  y << "# stationary std bias_instability_sigma [unit] and correlation time [s] (imu_simulator.h).\n";
  y << "format_version: 1\n";
  y << "generator: eurocalib synth\n";
  y << "scenario: imu_static\n";
  y << "seed: " << o.seed << "\n";
  y << "duration_s: " << FormatDouble(o.duration_s) << "\n";
  y << "ideal: false\n";
  y << "images: false\n";
  y << "gravity_world: [0.0, 0.0, " << FormatDouble(-kDefaultGravityMagnitude) << "]  # m/s^2\n";
  y << "t0_ns: " << kT0Ns << "\n";
  const Eigen::Quaterniond& q = s.world_from_body;
  y << "q_WB_wxyz: " << io::internal::FormatDoubleList({q.w(), q.x(), q.y(), q.z()})
    << "  # world_from_body, at rest\n";
  y << "tilt_deg: " << FormatDouble(s.tilt_deg) << "  # angle between body z and world z\n";
  y << "imu0:\n";
  y << "  sensor_yaml: mav0/imu0/sensor.yaml\n";
  y << "  rate_hz: " << FormatDouble(o.rate_hz) << "\n";
  y << "  period_ns: " << period_ns << "\n";
  y << "  samples: " << n << "\n";
  y << "  first_timestamp_ns: " << kT0Ns << "\n";
  y << "  bias_instability: " << (o.bias_instability ? "true" : "false") << "\n";
  y << "  true_signal: " << Vec6(s.true_signal)
    << "  # gyro rad/s (at rest), accel m/s^2 (gravity reaction)\n";
  y << "  per_axis:\n";
  for (int i = 0; i < 6; ++i) {
    y << "    - {axis: " << kAxes[i] << ", noise_density: " << FormatDouble(s.noise_density[i])
      << ", random_walk: " << FormatDouble(s.random_walk[i])
      << ", bias_instability_sigma: " << FormatDouble(s.instability.sigma[i])
      << ", bias_correlation_time_s: " << FormatDouble(s.instability.correlation_time_s[i])
      << ", turn_on_bias: " << FormatDouble(s.bias0[i]) << "}\n";
  }
  io::WriteFileAtomic(path.string(), y.str());
}

}  // namespace

void ImuStaticOptions::Check() const {
  if (output.empty()) throw std::invalid_argument("no output folder");
  if (!(rate_hz >= 1.0 && rate_hz <= 10000.0))
    throw std::invalid_argument("IMU rate must be within 1-10000 Hz");
  if (!(duration_s > 0) || duration_s * rate_hz < 100) {
    throw std::invalid_argument("imu_static needs at least 100 samples (duration x rate)");
  }
  if (duration_s * rate_hz > 2.0e9) throw std::invalid_argument("imu_static: more than 2e9 samples");
}

SynthSummary GenerateImuStatic(const ImuStaticOptions& o,
                               const std::function<bool(std::int64_t, std::int64_t)>& progress) {
  const auto wall0 = std::chrono::steady_clock::now();
  o.Check();
  const fs::path out(o.output);
  const fs::path mav0 = out / "mav0";
  PrepareOutputFolder(o.output);
  const StaticImu imu = DrawImu(o.seed, o.bias_instability);
  const auto period_ns = static_cast<TimestampNs>(std::llround(1e9 / o.rate_hz));
  const double dt = period_ns * 1e-9;
  const auto n = static_cast<std::int64_t>(std::floor(o.duration_s * 1e9 / period_ns)) + 1;

  ImuSensorModel model;
  model.noise_density = imu.noise_density;
  model.random_walk = imu.random_walk;
  model.instability = imu.instability;
  model.gyro_bias0 = imu.bias0.head<3>();
  model.accel_bias0 = imu.bias0.tail<3>();
  ImuSensor sensor(model, dt, StreamSeed(o.seed, kStreamNoise), StreamSeed(o.seed, kStreamInstability));

  StreamingAtomicFile csv(mav0 / "imu0" / "data.csv");
  std::string buf = io::Layout(io::CsvKind::kImu).Header() + "\n";
  constexpr size_t kFlush = 1 << 20;
  buf.reserve(kFlush + 256);
  for (std::int64_t k = 0; k < n; ++k) {
    char tbuf[24];
    const auto r = std::to_chars(tbuf, tbuf + sizeof(tbuf), kT0Ns + k * period_ns);
    buf.append(tbuf, r.ptr);
    const Vector6d v = sensor.Measure(imu.true_signal);
    for (int i = 0; i < 6; ++i) {
      buf.push_back(',');
      AppendFixed(&buf, v[i]);
    }
    buf.push_back('\n');
    if (buf.size() >= kFlush) {
      csv.Write(buf);
      buf.clear();
    }
    if (progress && (k & 0xffff) == 0 && !progress(k, n)) throw std::runtime_error("interrupted");
  }
  csv.Write(buf);
  csv.Commit();

  io::SensorYaml y;
  y.sensor_type = "imu";
  y.comment =
      "eurocalib synth imu_static: simulated ADIS16448-like IMU at rest (noise densities: EuRoC's nominal, "
      "not the truth)";
  y.rate_hz = o.rate_hz;
  io::ImuNoise nominal;
  nominal.gyroscope_noise_density = 1.6968e-04;
  nominal.gyroscope_random_walk = 1.9393e-05;
  nominal.accelerometer_noise_density = 2.0000e-3;
  nominal.accelerometer_random_walk = 3.0000e-3;
  y.imu_noise = nominal;
  io::WriteSensorYaml((mav0 / "imu0" / "sensor.yaml").string(), y);
  y.comment =
      "eurocalib synth imu_static: true densities, the largest of the three axes per sensor (truth.yaml has "
      "each axis)";
  y.imu_noise = LargestOverAxes(imu);
  io::WriteSensorYaml((out / "truth" / "mav0" / "imu0" / "sensor.yaml").string(), y);
  WriteTruth(out / "truth" / "truth.yaml", o, imu, n, period_ns);
  if (progress) progress(n, n);

  SynthSummary summary;
  summary.scenario = "imu_static";
  summary.duration_s = (n - 1) * dt;
  summary.imu_samples = static_cast<int>(n);
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  return summary;
}

}  // namespace eurocalib::synthetic
