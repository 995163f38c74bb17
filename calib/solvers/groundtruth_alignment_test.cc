#include "calib/solvers/groundtruth_alignment.h"

#include <algorithm>
#include <initializer_list>
#include <random>
#include <string>

#include <gtest/gtest.h>

#include <ceres/ceres.h>

#include "calib/core/constants.h"
#include "calib/core/manifolds.h"
#include "calib/core/so3.h"
#include "calib/imu/imu_residuals.h"
#include "calib/solvers/groundtruth_residuals.h"
#include "calib/synthetic/imu_simulator.h"
#include "calib/synthetic/random.h"

namespace eurocalib::solvers {
namespace {

using Eigen::Quaterniond;
using Eigen::Vector3d;

constexpr TimestampNs kT0Ns = 1'400'000'000'000'000'000LL;  // the IMU's first stamp

// A smooth 6-DoF motion (sums of sinusoids), in the tracker frame R with gravity along -z; the
// IMU simulator reads it as an ImuMotion.
struct Motion : synthetic::ImuMotion {
  Vector3d Position(double t) const {
    return Vector3d(0.8 * std::sin(0.7 * t) + 0.1 * std::sin(2.3 * t), 0.6 * std::cos(0.5 * t) - 0.6,
                    1.0 + 0.3 * std::sin(1.1 * t + 0.4));
  }
  Quaterniond Rotation(double t) const {  // R_RB
    const Vector3d phi(0.5 * std::sin(0.9 * t), 0.4 * std::sin(1.3 * t + 1.0),
                       1.2 * std::sin(0.35 * t) + 0.3 * std::sin(2.1 * t));
    return so3::Exp<double>(phi);
  }
  Vector3d AngularRateBody(double t) const {
    const double e = 1e-5;
    return so3::Log<double>(Rotation(t - e).conjugate() * Rotation(t + e)) / (2 * e);
  }
  Vector3d Acceleration(double t) const {
    const double e = 1e-4;
    return (Position(t + e) - 2 * Position(t) + Position(t - e)) / (e * e);
  }
  synthetic::ImuKinematics Kinematics(double t) const override {
    return {Rotation(t), AngularRateBody(t), Acceleration(t)};
  }
};

struct Truth {
  Rigid3d body_from_sensor;
  double offset_s, drift;  // t_imu = t_s + offset + drift (t_s - t_mid)
  double t_mid;
};

// The marker extrinsics and clock offset of the pose-tracker tests (0.4 rad about (1, 2, 3), a
// 14 cm lever arm, 0.2 s), with the given drift about t = 10 s.
Truth MarkerTruth(double drift) {
  return Truth{Rigid3d(Quaterniond(Eigen::AngleAxisd(0.4, Vector3d(1, 2, 3).normalized())),
                       Vector3d(0.07, -0.03, -0.12)),
               /*offset_s=*/0.2, drift, /*t_mid=*/10.0};
}

// Errors are bounded in units of the std the solver states (its correlation-robust covariance):
// a scalar N(0, 1) draw exceeds 4 with probability 6e-5, so the bounds hold whatever the seed,
// and an error of 6 std still fails. Beside them, the stated std itself is bounded (the
// precision this scene supports, ~1.3x its value over seeds), so that the bound cannot be met by
// an inflated std.
constexpr double kMaxSigmas = 4.0;

double RotationStdDeg(const GroundTruthResult& r) {  // sqrt of the trace, the rms angle error expected
  return std::sqrt(r.body_from_sensor_covariance.topLeftCorner<3, 3>().trace()) * kDegPerRad;
}
double TranslationStdM(const GroundTruthResult& r) {
  return std::sqrt(r.body_from_sensor_covariance.bottomRightCorner<3, 3>().trace());
}

// T_BS against the truth, each axis within kMaxSigmas of its std: translation, and for a pose
// tracker the rotation error in the covariance's tangent (left, body frame).
void ExpectBodyFromSensorWithinSigmas(const GroundTruthResult& r, const Rigid3d& truth, bool rotation) {
  const Vector3d dt = r.body_from_sensor.translation - truth.translation;
  const Vector3d drot = so3::Log<double>(r.body_from_sensor.rotation * truth.rotation.conjugate());
  for (int c = 0; c < 3; ++c) {
    const double sigma_t = std::sqrt(r.body_from_sensor_covariance(3 + c, 3 + c));
    EXPECT_LT(std::abs(dt[c]), kMaxSigmas * sigma_t) << "translation axis " << c << " sigma " << sigma_t;
    if (!rotation) continue;
    const double sigma_r = std::sqrt(r.body_from_sensor_covariance(c, c));
    EXPECT_LT(std::abs(drot[c]), kMaxSigmas * sigma_r) << "rotation axis " << c << " sigma " << sigma_r;
  }
}

// The clock offset at tracker times ts [s since the IMU's first stamp], within kMaxSigmas of its
// std there; returns the largest std.
double ExpectOffsetWithinSigmas(const GroundTruthResult& r, const Truth& truth,
                                std::initializer_list<double> times) {
  double max_std = 0.0;
  for (double ts : times) {
    const TimestampNs t_ns = kT0Ns + static_cast<TimestampNs>(ts * 1e9);
    const double want = truth.offset_s + truth.drift * (ts - truth.t_mid);
    EXPECT_LT(std::abs(r.OffsetAt(t_ns) - want), kMaxSigmas * r.OffsetStdAt(t_ns))
        << "at " << ts << " s: " << r.OffsetAt(t_ns) << " s, want " << want << " s";
    max_std = std::max(max_std, r.OffsetStdAt(t_ns));
  }
  return max_std;
}

struct Simulated {
  ImuSamples imu;
  TrackerSamples tracker;
  io::ImuNoise noise;
};

// imu_mg, imu_ma: the IMU's scale-misalignment matrices, w_meas = M_g w + b_g, a_meas = M_a a + b_a.
Simulated Simulate(const Truth& truth, double duration, bool pose, int seed,
                   const Eigen::Matrix3d& imu_mg = Eigen::Matrix3d::Identity(),
                   const Eigen::Matrix3d& imu_ma = Eigen::Matrix3d::Identity()) {
  Simulated sim;
  TrackerSamples* tr = &sim.tracker;
  sim.noise = {/*gyroscope_noise_density=*/1.7e-4, /*gyroscope_random_walk=*/2e-5,
               /*accelerometer_noise_density=*/2e-3, /*accelerometer_random_walk=*/3e-3};
  Motion mo;
  // IMU at 200 Hz from t = 0 of the motion, the library's simulator (calib/synthetic/imu_simulator.h).
  synthetic::ImuSensorModel sensor = synthetic::ImuSensorModel::FromNoise(sim.noise);
  sensor.gyro_bias0 = Vector3d(0.01, -0.02, 0.015);
  sensor.accel_bias0 = Vector3d(0.1, -0.05, 0.08);
  sensor.gyro_matrix = imu_mg;
  sensor.accel_matrix = imu_ma;
  const synthetic::ImuSimulation imu = synthetic::SimulateImu(
      mo, kT0Ns, kT0Ns, /*period_ns=*/5'000'000, static_cast<int>(duration / 0.005),
      Vector3d(0, 0, -kDefaultGravityMagnitude), sensor, synthetic::StreamSeed(seed, 1));
  sim.imu.t_ns = imu.t_ns;
  sim.imu.gyro = imu.measurements.leftCols<3>();
  sim.imu.accel = imu.measurements.rightCols<3>();
  std::mt19937 rng(seed);
  std::normal_distribution<double> n01(0.0, 1.0);
  // Tracker at 100 Hz on its own clock with 0.3 ms stamp jitter, 1 mm / 0.2 deg noise,
  // a dropout of 0.3 s and one flipped frame.
  const double sp = 1e-3, sr = 0.2 * M_PI / 180;
  for (int j = 0;; ++j) {
    const double ts = 0.3 + j * 0.01 + 3e-4 * n01(rng);  // tracker clock, s since IMU t0
    const double tb = ts + truth.offset_s + truth.drift * (ts - truth.t_mid);
    if (tb > duration - 0.3) break;
    if (tb < 0.3) continue;
    if (ts > 7.0 && ts < 7.3) continue;  // dropout
    const Rigid3d r_rb(mo.Rotation(tb), mo.Position(tb));
    Rigid3d r_rs = r_rb * truth.body_from_sensor;
    Vector3d dn(n01(rng), n01(rng), n01(rng));
    Quaterniond q = r_rs.rotation * so3::Exp<double>(Vector3d(sr * dn));
    if (j == 500) q = q * Quaterniond(Eigen::AngleAxisd(M_PI, Vector3d::UnitX()));  // flip
    const Vector3d p = r_rs.translation + sp * Vector3d(n01(rng), n01(rng), n01(rng));
    tr->t_ns.push_back(kT0Ns + static_cast<TimestampNs>(std::llround(ts * 1e9)));
    tr->position.conservativeResize(tr->t_ns.size(), 3);
    tr->position.row(tr->t_ns.size() - 1) = p.transpose();
    if (pose) {
      tr->orientation_wxyz.conservativeResize(tr->t_ns.size(), 4);
      tr->orientation_wxyz.row(tr->t_ns.size() - 1) << q.w(), q.x(), q.y(), q.z();
    }
  }
  return sim;
}

TEST(GroundTruthAlignment, RecoversMarkerPoseOffsetAndDriftFromSimulatedVicon) {
  // A drift of 0.1 ms/s: 2 ms over the sequence.
  const Truth truth = MarkerTruth(/*drift=*/100e-6);
  const Simulated sim = Simulate(truth, 20.0, true, 7);
  GroundTruthOptions opt;
  opt.offset_model = OffsetModel::kLinear;
  const GroundTruthResult r = AlignGroundTruth(sim.imu, sim.noise, sim.tracker, opt);
  SCOPED_TRACE(r.BriefReport());
  EXPECT_TRUE(r.trust.usable()) << r.BriefReport();
  // The search lands within two steps of its coarse grid (its peak on the smoothed signals was
  // up to 4.9 ms off over seeds 1-20), well inside the batch solve's reach (tens of ms: the
  // Leica test below).
  EXPECT_NEAR(r.search.best_lag_s, 0.2, /*max_search_error_s=*/2.0 * opt.search_coarse_step_s);
  ExpectBodyFromSensorWithinSigmas(r, truth.body_from_sensor, /*rotation=*/true);
  EXPECT_LT(RotationStdDeg(r), /*max_rotation_std_deg=*/0.03);
  EXPECT_LT(TranslationStdM(r), /*max_translation_std_m=*/3e-3);
  // Offset along the sequence, and its drift.
  EXPECT_LT(ExpectOffsetWithinSigmas(r, truth, {2.0, 10.0, 18.0}), /*max_offset_std_s=*/0.4e-3);
  ASSERT_EQ(r.offset_params.size(), 2u);
  const double drift_std = std::sqrt(r.offset_cov(1, 1));
  EXPECT_LT(std::abs(r.offset_params[1] - truth.drift), kMaxSigmas * drift_std);
  EXPECT_GT(truth.drift, /*min_drift_sigmas=*/3.0 * drift_std);  // the drift is resolved
  // Gravity along -z of the tracker.
  const Vector3d g = r.gravity_in_tracker;
  EXPECT_LT(std::atan2(g.head<2>().norm(), -g.z()), kMaxSigmas * r.gravity_direction_std_rad);
  // Tracker noise estimated from the residuals near the simulated one.
  EXPECT_NEAR(r.tracker_position_sigma_m, 1e-3, 0.3e-3);
  EXPECT_GE(r.cleaning.num_jump_outliers + r.cleaning.num_residual_outliers, 1);  // the flip
  EXPECT_EQ(r.cleaning.num_dropouts, 1);
  // Ground truth: body pose at the state stamps vs the motion. p_RB = p_RS - R_RB t_BS, so its
  // error is T_BS's (rotated) plus the smoothed tracker noise (1 mm, 0.2 deg per sample).
  const double tbs_trans_err = (r.body_from_sensor.translation - truth.body_from_sensor.translation).norm();
  const double tbs_rot_err_deg = RotationDifferenceDeg(r.body_from_sensor, truth.body_from_sensor);
  Motion mo;
  double max_p = 0, max_r = 0;
  for (size_t k = 0; k < r.state_t_ns.size(); k += 10) {
    const double t = (r.state_t_ns[k] - sim.imu.t_ns[0]) * 1e-9;
    max_p = std::max(max_p, (r.p_RB.row(k).transpose() - mo.Position(t)).norm());
    const Quaterniond q(r.q_RB_wxyz(k, 0), r.q_RB_wxyz(k, 1), r.q_RB_wxyz(k, 2), r.q_RB_wxyz(k, 3));
    max_r = std::max(max_r, so3::Angle(q, mo.Rotation(t)) * kDegPerRad);
  }
  EXPECT_LT(max_p, tbs_trans_err + /*tracker_position_sigma_m=*/1e-3);
  EXPECT_LT(max_r, tbs_rot_err_deg + /*tracker_rotation_sigma_deg=*/0.2);
}

// IMU rows removed in [a, b) s since the first IMU stamp.
void CutImu(ImuSamples* imu, double a, double b) {
  ImuSamples out;
  std::vector<int> keep;
  for (int k = 0; k < static_cast<int>(imu->t_ns.size()); ++k) {
    const double t = (imu->t_ns[k] - imu->t_ns[0]) * 1e-9;
    if (t < a || t >= b) keep.push_back(k);
  }
  out.gyro.resize(keep.size(), 3);
  out.accel.resize(keep.size(), 3);
  for (size_t i = 0; i < keep.size(); ++i) {
    out.t_ns.push_back(imu->t_ns[keep[i]]);
    out.gyro.row(i) = imu->gyro.row(keep[i]);
    out.accel.row(i) = imu->accel.row(keep[i]);
  }
  *imu = std::move(out);
}

TEST(GroundTruthAlignment, SplitsAtImuGapsAndDropsSegmentsTooShortToUse) {
  const Truth truth = MarkerTruth(/*drift=*/0.0);
  Simulated sim = Simulate(truth, 20.0, true, 11);
  // A 2 s gap, then 1.2 s of IMU (shorter than min_segment_s), then a 0.3 s gap.
  CutImu(&sim.imu, 8.0, 10.0);
  CutImu(&sim.imu, 11.2, 11.5);
  GroundTruthOptions opt;
  const GroundTruthResult r = AlignGroundTruth(sim.imu, sim.noise, sim.tracker, opt);
  SCOPED_TRACE(r.BriefReport());
  EXPECT_TRUE(r.trust.usable()) << r.BriefReport();
  ASSERT_EQ(r.segments.size(), 3u);
  EXPECT_TRUE(r.segments[0].used);
  EXPECT_FALSE(r.segments[1].used);
  EXPECT_TRUE(r.segments[2].used);
  ExpectBodyFromSensorWithinSigmas(r, truth.body_from_sensor, /*rotation=*/true);
  // 16.8 s of IMU in two segments: a little less precise than the 20 s of one.
  EXPECT_LT(RotationStdDeg(r), /*max_rotation_std_deg=*/0.035);
  EXPECT_LT(TranslationStdM(r), /*max_translation_std_m=*/3.5e-3);
  // No state between the end of the first segment and the start of the third.
  for (TimestampNs t : r.state_t_ns) EXPECT_FALSE(t > r.segments[0].last_ns && t < r.segments[2].first_ns);
  EXPECT_LT(r.fit.tracker_position_whitened_rms, opt.max_tracker_whitened_rms);
}

TEST(GroundTruthAlignment, PiecewiseLinearOffsetFollowsALinearDrift) {
  const Truth truth{
      Rigid3d(Quaterniond(Eigen::AngleAxisd(2.0, Vector3d(0, 1, 0))), Vector3d(0.05, 0.02, -0.1)),
      /*offset_s=*/0.2, /*drift=*/100e-6, /*t_mid=*/10.0};
  const Simulated sim = Simulate(truth, 20.0, true, 5);
  GroundTruthOptions opt;
  opt.offset_model = OffsetModel::kPiecewiseLinear;
  opt.knot_spacing_s = 10.0;
  const GroundTruthResult r = AlignGroundTruth(sim.imu, sim.noise, sim.tracker, opt);
  SCOPED_TRACE(r.BriefReport());
  EXPECT_TRUE(r.trust.usable()) << r.BriefReport();
  EXPECT_EQ(r.offset_params.size(), 3u);  // knots at 0, 10, 20 s of the tracked span
  // Each knot rests on the ~1000 tracker samples around it: less precise than one global line.
  EXPECT_LT(ExpectOffsetWithinSigmas(r, truth, {2.0, 7.5, 10.0, 17.0}), /*max_offset_std_s=*/0.5e-3);
  ExpectBodyFromSensorWithinSigmas(r, truth.body_from_sensor, /*rotation=*/true);
  EXPECT_LT(RotationStdDeg(r), /*max_rotation_std_deg=*/0.03);
}

TEST(GroundTruthAlignment, RecoversPrismPositionAndOffsetFromSimulatedLeica) {
  const Truth truth{Rigid3d(Quaterniond::Identity(), Vector3d(0.08, 0.02, -0.1)), /*offset_s=*/-0.15,
                    /*drift=*/0.0, /*t_mid=*/10.0};
  const Simulated sim = Simulate(truth, 20.0, false, 11);
  GroundTruthOptions opt;
  opt.tracker = TrackerKind::kPosition;
  opt.offset_model = OffsetModel::kConstant;
  const GroundTruthResult r = AlignGroundTruth(sim.imu, sim.noise, sim.tracker, opt);
  SCOPED_TRACE(r.BriefReport());
  EXPECT_TRUE(r.trust.usable()) << r.BriefReport();
  // The accelerometer-based search is coarse on this smooth motion (tens of ms); the batch
  // solve has to pull the offset in from there.
  EXPECT_NEAR(r.search.best_lag_s, truth.offset_s, /*max_search_error_s=*/0.1);
  ExpectBodyFromSensorWithinSigmas(r, truth.body_from_sensor, /*rotation=*/false);
  EXPECT_LT(TranslationStdM(r), /*max_translation_std_m=*/3e-3);
  const double offset_std = std::sqrt(r.offset_cov(0, 0));
  EXPECT_LT(std::abs(r.offset_params[0] - truth.offset_s), kMaxSigmas * offset_std);
  EXPECT_LT(offset_std, /*max_offset_std_s=*/1e-3);
  // A prism has no orientation: no rotation residuals, said by an empty statistic, not zeros.
  EXPECT_EQ(r.tracker_rotation_rad.count, 0);
  EXPECT_EQ(r.tracker_position_m.count, r.cleaning.num_used);
}

// An IMU with scale and misalignment errors: auto with the white score test rejects the
// calibrated model, then the scale-misalignment fit recovers the matrices and T_BS. (The default,
// robust form does not reject here: chi^2 26 on 15 dof against 7282 white, its Newey-West
// variance estimated from the calibrated fit's smooth misfit, a loss of power the default pays for
// not reading correlated noise as a scale error.)
TEST(GroundTruthAlignment, AutoImuModelRecoversInjectedScaleAndMisalignment) {
  const Truth truth = MarkerTruth(/*drift=*/0.0);
  Eigen::Matrix3d mg, ma;
  // The gyroscope defines the body frame: M_g lower triangular, M_a full (its rotation part the
  // accelerometer's misalignment to the gyroscope, here about 0.4 deg).
  mg << 1.012, 0.0, 0.0, -0.003, 0.992, 0.0, 0.007, -0.002, 1.008;
  ma << 1.01, 0.005, -0.004, -0.002, 0.993, 0.006, 0.003, -0.007, 1.007;
  const Simulated sim = Simulate(truth, 20.0, true, 11, mg, ma);
  GroundTruthOptions opt;
  opt.imu_model = ImuModel::kAuto;
  opt.imu_model_check_robust = false;
  const GroundTruthResult r = AlignGroundTruth(sim.imu, sim.noise, sim.tracker, opt);
  SCOPED_TRACE(r.BriefReport() + "; " + r.imu_model_selection.reason);
  EXPECT_TRUE(r.trust.usable());
  const ImuModelSelection& sel = r.imu_model_selection;
  EXPECT_TRUE(sel.tested && !sel.skipped);
  EXPECT_EQ(sel.dof, 15);
  EXPECT_LT(sel.p_value, 1e-4);
  EXPECT_TRUE(sel.rejected);
  EXPECT_EQ(r.imu_model, ImuModel::kScaleMisalignment);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      if (j <= i) {
        EXPECT_LT(std::abs(r.gyro_matrix(i, j) - mg(i, j)), kMaxSigmas * r.gyro_matrix_std(i, j))
            << "M_g(" << i << "," << j << ")";
      }
      EXPECT_LT(std::abs(r.accel_matrix(i, j) - ma(i, j)), kMaxSigmas * r.accel_matrix_std(i, j))
          << "M_a(" << i << "," << j << ")";
    }
  }
  // Precise enough to resolve the injected scale errors (0.7-1.2 %) many times over.
  EXPECT_LT(r.gyro_matrix_std.maxCoeff(), /*max_gyro_matrix_std=*/1.2e-3);
  EXPECT_LT(r.accel_matrix_std.maxCoeff(), /*max_accel_matrix_std=*/2.5e-3);
  ExpectBodyFromSensorWithinSigmas(r, truth.body_from_sensor, /*rotation=*/true);
  EXPECT_LT(RotationStdDeg(r), /*max_rotation_std_deg=*/0.03);
  EXPECT_LT(TranslationStdM(r), /*max_translation_std_m=*/3.5e-3);
}

// An implausible refit is not believed: with the plausibility limit below the injected errors,
// auto still sees the misfit (the score test rejects) but keeps the calibrated fit, with a warning
// that names the worst entry; an explicit scale-misalignment fit beyond the limit is untrusted.
TEST(GroundTruthAlignment, AutoImuModelKeepsTheCalibratedFitWhenTheRefitIsImplausible) {
  const Truth truth = MarkerTruth(/*drift=*/0.0);
  Eigen::Matrix3d mg = Eigen::Matrix3d::Identity(), ma = Eigen::Matrix3d::Identity();
  mg.diagonal() << 1.02, 0.985, 1.01;
  const Simulated sim = Simulate(truth, 12.0, true, 12, mg, ma);
  GroundTruthOptions opt;
  opt.imu_model = ImuModel::kAuto;
  opt.imu_model_check_robust = false;  // the white form: the path after a rejection is tested here
  opt.max_imu_matrix_deviation = 0.005;
  const GroundTruthResult r = AlignGroundTruth(sim.imu, sim.noise, sim.tracker, opt);
  SCOPED_TRACE(r.BriefReport() + "; " + r.imu_model_selection.reason);
  EXPECT_TRUE(r.imu_model_selection.rejected);
  EXPECT_EQ(r.imu_model, ImuModel::kCalibrated);
  EXPECT_TRUE(r.gyro_matrix.isIdentity(0.0) && r.accel_matrix.isIdentity(0.0));
  ASSERT_FALSE(r.trust.warnings.empty());
  // The warning names the worst entry with the refit's value (4 significant digits).
  double named_value = 0.0;
  const std::string key = "M_g(0,0) = ";
  for (const std::string& w : r.trust.warnings) {
    if (w.find(key) != std::string::npos) named_value = std::stod(w.substr(w.find(key) + key.size()));
  }
  EXPECT_TRUE(r.trust.usable());  // the calibrated fit, as without auto

  opt.imu_model = ImuModel::kScaleMisalignment;
  const GroundTruthResult e = AlignGroundTruth(sim.imu, sim.noise, sim.tracker, opt);
  EXPECT_FALSE(e.trust.usable());
  EXPECT_LT(std::abs(e.gyro_matrix(0, 0) - 1.02), kMaxSigmas * e.gyro_matrix_std(0, 0));
  EXPECT_LT(std::abs(named_value - 1.02), kMaxSigmas * e.gyro_matrix_std(0, 0) + /*printed digits=*/5e-4)
      << "no warning names M_g(0,0) with its value";
}

// A calibrated IMU: the score test does not reject, and auto keeps the calibrated model.
TEST(GroundTruthAlignment, AutoImuModelKeepsACalibratedImu) {
  const Truth truth = MarkerTruth(/*drift=*/0.0);
  const Simulated sim = Simulate(truth, 12.0, true, 11);
  GroundTruthOptions opt;
  opt.imu_model = ImuModel::kAuto;
  const GroundTruthResult r = AlignGroundTruth(sim.imu, sim.noise, sim.tracker, opt);
  SCOPED_TRACE(r.BriefReport() + "; " + r.imu_model_selection.reason);
  EXPECT_TRUE(r.trust.usable());
  EXPECT_TRUE(r.imu_model_selection.tested);
  EXPECT_FALSE(r.imu_model_selection.rejected);
  EXPECT_GT(r.imu_model_selection.p_value, 1e-4);
  EXPECT_EQ(r.imu_model, ImuModel::kCalibrated);
  EXPECT_TRUE(r.gyro_matrix.isIdentity(0.0) && r.accel_matrix.isIdentity(0.0));
}

// The hooks: every stage of the plan starts once, in order, with the solver iterations in
// between; an interrupt stops the run with Interrupted.
TEST(GroundTruthAlignment, ReportsProgressPerStageAndStopsWhenInterrupted) {
  const Truth truth{
      Rigid3d(Quaterniond(Eigen::AngleAxisd(0.7, Vector3d(0, 0, 1))), Vector3d(0.05, 0.0, -0.1)),
      /*offset_s=*/0.1, /*drift=*/0.0, /*t_mid=*/5.0};
  const Simulated sim = Simulate(truth, 10.0, true, 3);
  std::vector<Progress> seen;
  RunHooks hooks;
  hooks.progress = [&](const Progress& p) { seen.push_back(p); };
  const GroundTruthResult r = AlignGroundTruth(sim.imu, sim.noise, sim.tracker, GroundTruthOptions(), hooks);
  std::vector<std::string> starts;
  int iterations = 0;
  for (const Progress& p : seen) {
    EXPECT_EQ(p.num_stages, 10);
    if (p.iteration < 0) {
      EXPECT_EQ(p.stage_index, static_cast<int>(starts.size()));
      starts.push_back(p.stage);
    } else {
      ++iterations;
      EXPECT_GT(p.max_iterations, 0);
    }
  }
  ASSERT_EQ(starts.size(), 10u);
  EXPECT_EQ(starts.front(), "validate input");
  EXPECT_EQ(starts[4], "robust solve");
  EXPECT_EQ(starts.back(), "trust");
  EXPECT_GE(iterations, r.num_iterations);  // Ceres reports iteration 0 too
  ASSERT_EQ(r.stage_seconds.size(), 10u);
  for (size_t i = 0; i < starts.size(); ++i) EXPECT_EQ(r.stage_seconds[i].first, starts[i]);

  int calls = 0;
  RunHooks stop;
  stop.interrupted = [&] { return ++calls > 5; };
  EXPECT_THROW(AlignGroundTruth(sim.imu, sim.noise, sim.tracker, GroundTruthOptions(), stop), Interrupted);
}

TEST(GroundTruthAlignment, GaussianSmoothKeepsConstantsAndLinearRamps) {
  Eigen::VectorXd x(200);
  for (int i = 0; i < 200; ++i) x[i] = 3.0 + 0.5 * i;
  const Eigen::VectorXd y = GaussianSmooth(x, 4.0);
  for (int i = 20; i < 180; ++i) EXPECT_NEAR(y[i], x[i], 1e-9);  // symmetric kernel: no delay
}

TEST(GroundTruthAlignment, RejectsBadOptionsAndInputs) {
  GroundTruthOptions opt;
  opt.search_range_s = 0.5;
  EXPECT_THROW(opt.Check(), std::invalid_argument);
  // Too short an IMU stream: a clear error, also from the public angular-rate check.
  const Truth truth{Rigid3d(), /*offset_s=*/0.0, /*drift=*/0.0, /*t_mid=*/0.5};
  Simulated sim = Simulate(truth, 1.0, true, 1);
  sim.imu.t_ns.resize(50);
  sim.imu.gyro.conservativeResize(50, 3);
  sim.imu.accel.conservativeResize(50, 3);
  EXPECT_THROW(AlignGroundTruth(sim.imu, sim.noise, sim.tracker, GroundTruthOptions()),
               std::invalid_argument);
  EXPECT_THROW(AngularRateRms(sim.imu, sim.tracker, 0.0, Quaterniond::Identity(), 0.02),
               std::invalid_argument);
}

}  // namespace
}  // namespace eurocalib::solvers
