#include "calib/solvers/camera_imu.h"

#include <random>

#include <gtest/gtest.h>

#include "calib/solvers/camera_imu_test_sim.h"

namespace eurocalib::solvers {
namespace {

using namespace camera_imu_test;

// max_*_std: the precision 20 s of this motion supports (the stated std over seeds 1-12: rotation
// 0.0084-0.0088 deg, translation 0.85-0.87 mm, offset 0.030-0.032 ms).
void CheckAgainstTruth(double offset, double max_rotation_std_deg, double max_translation_std_mm,
                       double max_offset_std_s) {
  std::mt19937 rng(7);
  const double duration = 20.0;
  const Truth truth = MakeTruth(duration, offset, &rng);
  const CameraImuInput in = Simulate(truth, duration, &rng);
  CameraImuOptions opt;
  opt.num_threads = 1;
  const CameraImuResult r = CalibrateCameraImu(in, opt);
  ASSERT_EQ(r.cameras.size(), 1u);
  const auto& c = r.cameras[0];
  const double rot_err = RotationDifferenceDeg(c.body_from_sensor, truth.body_from_cam);
  const double trans_err = (c.body_from_sensor.translation - truth.body_from_cam.translation).norm() * 1e3;
  const double off_err = std::abs(c.time_offset_s - offset);
  std::cout << r.BriefReport() << "errors: rotation " << rot_err << " deg, translation " << trans_err
            << " mm, offset " << off_err * 1e3 << " ms; initial offset " << c.time_offset_initial_s << " s\n";
  EXPECT_TRUE(r.trust.usable()) << r.BriefReport();
  EXPECT_LT(RotationStdDeg(c), max_rotation_std_deg);
  EXPECT_LT(TranslationStdMm(c), max_translation_std_mm);
  EXPECT_LT(c.time_offset_std_s, max_offset_std_s);
  // The errors must be consistent with the reported uncertainty.
  EXPECT_LT(rot_err, kMaxSigmas * RotationStdDeg(c));
  EXPECT_LT(trans_err, kMaxSigmas * TranslationStdMm(c));
  EXPECT_LT(off_err, kMaxSigmas * c.time_offset_std_s);
  // The initial offset from the rate correlation is good to a few ms.
  EXPECT_LT(std::abs(c.time_offset_initial_s - offset), 0.005);
  // Residuals at the noise level they were simulated with, less what the spline absorbs: 6
  // parameters per 0.02 s knot against 6 numbers per 0.005 s sample, rms ~ sqrt(1 - 1/4) = 0.87.
  EXPECT_NEAR(r.gyro_rms_sigma, std::sqrt(0.75), 0.05);
  EXPECT_NEAR(r.accel_rms_sigma, std::sqrt(0.75), 0.05);
  EXPECT_NEAR(c.reprojection_rms_px, 0.3 * std::sqrt(2.0), 0.05);
  EXPECT_LT((r.gravity_in_target - truth.gravity_w).norm(), 0.02);
  EXPECT_LT((r.gyro_bias_mean - truth.bg).norm(), 2e-4);
  EXPECT_LT((r.accel_bias_mean - truth.ba).norm(), 0.02);
  // A calibrated IMU: the score test for scale-misalignment terms is chi^2 with 15 dof
  // (99.99 % quantile 44.3).
  EXPECT_EQ(r.imu_model_score_dof, 15);
  EXPECT_LT(r.imu_model_score, 44.3);
  EXPECT_GT(r.imu_model_score_p_value, 1e-4);
  EXPECT_FALSE(r.imu_model_misspecified);
  EXPECT_TRUE(r.trust.warnings.empty()) << r.BriefReport();
  std::cout << "IMU model score " << r.imu_model_score << " (chi^2, 15 dof)\n";
}

TEST(CameraImu, RecoversTruthWithSmallOffset) {
  CheckAgainstTruth(/*offset=*/0.003, /*max_rotation_std_deg=*/0.012, /*max_translation_std_mm=*/1.2,
                    /*max_offset_std_s=*/4.5e-5);
}

TEST(CameraImu, RecoversTruthWithLargeOffset) {
  CheckAgainstTruth(/*offset=*/0.3, /*max_rotation_std_deg=*/0.012, /*max_translation_std_mm=*/1.2,
                    /*max_offset_std_s=*/4.5e-5);
}

// Near the edge of the +-0.5 s search range, camera clock ahead of the IMU: the spline must cover
// the shifted frame times at both ends.
TEST(CameraImu, RecoversTruthWithNegativeOffsetNearTheLimit) {
  CheckAgainstTruth(/*offset=*/-0.45, /*max_rotation_std_deg=*/0.012, /*max_translation_std_mm=*/1.2,
                    /*max_offset_std_s=*/4.5e-5);
}

// The same problem solved with the compressed frame residuals (default) and with every corner:
// the compression is exact to second order, so both land within a small fraction of a standard
// deviation of each other (and both on the truth).
TEST(CameraImu, CompressedFramesAgreeWithExactReprojection) {
  std::mt19937 rng(11);
  const double duration = 8.0;
  const Truth truth = MakeTruth(duration, 0.004, &rng);
  const CameraImuInput in = Simulate(truth, duration, &rng);
  CameraImuOptions opt;
  opt.num_threads = 1;
  const CameraImuResult compressed = CalibrateCameraImu(in, opt);
  opt.exact_reprojection = true;
  const CameraImuResult exact = CalibrateCameraImu(in, opt);
  ASSERT_TRUE(compressed.trust.usable() && exact.trust.usable())
      << compressed.BriefReport() << exact.BriefReport();
  const auto& a = compressed.cameras[0];
  const auto& b = exact.cameras[0];
  std::cout << "compressed: " << compressed.BriefReport() << "exact: " << exact.BriefReport();
  const double kFractionOfSigma = 0.2;
  EXPECT_LT(RotationDifferenceDeg(a.body_from_sensor, b.body_from_sensor),
            kFractionOfSigma * RotationStdDeg(b));
  EXPECT_LT((a.body_from_sensor.translation - b.body_from_sensor.translation).norm() * 1e3,
            kFractionOfSigma * TranslationStdMm(b));
  EXPECT_LT(std::abs(a.time_offset_s - b.time_offset_s), kFractionOfSigma * b.time_offset_std_s);
  // The same information, so the same reported uncertainty.
  EXPECT_NEAR(TranslationStdMm(a) / TranslationStdMm(b), 1.0, 0.1);
  EXPECT_NEAR(RotationStdDeg(a) / RotationStdDeg(b), 1.0, 0.1);
  EXPECT_NEAR(a.time_offset_std_s / b.time_offset_std_s, 1.0, 0.1);
  EXPECT_LT((b.body_from_sensor.translation - truth.body_from_cam.translation).norm() * 1e3,
            kMaxSigmas * TranslationStdMm(b));
  EXPECT_NEAR(a.reprojection_rms_px, b.reprojection_rms_px, 1e-3);
}

TEST(CameraImu, CorrelationFindsOffsetsUpToHalfASecond) {
  // A gyro whose rate norm is a chirp-like signal, and camera intervals sampling it shifted.
  std::vector<double> t;
  Eigen::MatrixX3d gyro(4001, 3);
  auto rate = [](double s) {
    return Eigen::Vector3d(std::sin(1.3 * s) + 0.5 * std::sin(4.1 * s * s / 10), 0.3, std::cos(0.7 * s));
  };
  for (int i = 0; i <= 4000; ++i) {
    t.push_back(i * 0.005);
    gyro.row(i) = rate(t.back()).transpose();
  }
  for (double offset : {-0.5, -0.123, 0.0, 0.2, 0.45}) {
    std::vector<double> mid, dt, norm;
    for (double s = 1.0; s < 19.0; s += 0.05) {
      // Camera interval [s, s+0.05] on its clock is [s + offset, ...] on the IMU clock.
      mid.push_back(s + 0.025);
      dt.push_back(0.05);
      Eigen::Vector3d mean = Eigen::Vector3d::Zero();
      for (int k = 0; k < 50; ++k) mean += rate(s + offset + (k + 0.5) * 0.001);
      norm.push_back((mean / 50).norm());
    }
    double peak = 0.0;
    const double est = EstimateTimeOffsetByCorrelation(t, gyro, mid, dt, norm, 0.5, &peak);
    EXPECT_NEAR(est, offset, 1e-3) << "offset " << offset;
    EXPECT_GT(peak, 0.99);
  }
}

// The stages are announced in order with their Ceres iterations, and an interrupt stops the run
// with the one exception (here as soon as the full solve starts).
TEST(CameraImu, HooksSeeTheStagesAndInterruptStopsTheRun) {
  std::mt19937 rng(13);
  const Truth truth = MakeTruth(6.0, 0.004, &rng);
  const CameraImuInput in = Simulate(truth, 6.0, &rng);
  CameraImuOptions opt;
  opt.num_threads = 1;
  std::vector<Progress> seen;
  bool stop = false;
  RunHooks hooks;
  hooks.progress = [&](const Progress& p) {
    seen.push_back(p);
    stop = stop || p.stage == "full solve";
  };
  hooks.interrupted = [&stop] { return stop; };
  EXPECT_THROW(CalibrateCameraImu(in, opt, hooks), Interrupted);
  std::vector<std::string> starts;
  int trajectory_iterations = 0;
  for (const Progress& p : seen) {
    EXPECT_EQ(p.num_stages, 6);
    if (p.iteration < 0) starts.push_back(p.stage);
    if (p.iteration >= 0 && p.stage == "trajectory solve") ++trajectory_iterations;
  }
  const std::vector<std::string> expected = {"target poses (PnP)", "time offset and rotation",
                                             "spline initialisation", "trajectory solve", "full solve"};
  EXPECT_EQ(starts, expected);
  EXPECT_GT(trajectory_iterations, 0);
}

TEST(CameraImu, RejectsMalformedInput) {
  CameraImuInput in;
  CameraImuOptions opt;
  EXPECT_THROW(CalibrateCameraImu(in, opt), std::invalid_argument);
  opt.spline_order = 3;
  EXPECT_THROW(opt.Check(), std::invalid_argument);
}

TEST(CameraImu, FlagsMissingRotationExcitation) {
  // Rotation about one body axis only: the other two are reported as not excited.
  std::mt19937 rng(3);
  Truth truth = MakeTruth(6.0, 0.0, &rng);
  std::vector<Eigen::Quaterniond> qk;
  const Eigen::Quaterniond q0 = truth.rot.knots().front();
  const Eigen::Vector3d axis_w = q0 * Eigen::Vector3d::UnitZ();  // body z seen in the world
  for (size_t k = 0; k < truth.rot.knots().size(); ++k) {
    qk.push_back(so3::Exp<double>(Eigen::Vector3d(0.3 * std::sin(0.2 * k) * axis_w)) * q0);
  }
  truth.rot = spline::So3Spline<6>(truth.rot.grid().t0, truth.rot.grid().dt, qk);
  const CameraImuInput in = Simulate(truth, 6.0, &rng);
  CameraImuOptions opt;
  opt.num_threads = 1;
  opt.imu_model = ImuModel::kAuto;
  const CameraImuResult r = CalibrateCameraImu(in, opt);
  EXPECT_FALSE(r.trust.usable());
  // The IMU has no scale errors: motion about one axis leaves the other axes' terms free, and
  // the score test says it cannot tell instead of blaming the IMU.
  std::cout << r.imu_model_check << "\n";
  EXPECT_TRUE(r.imu_model_check_skipped);
  EXPECT_GT(r.imu_model_check_max_std, opt.imu_model_check_max_std);
  EXPECT_FALSE(r.imu_model_misspecified);
  EXPECT_EQ(r.imu_model, ImuModel::kCalibrated);
  EXPECT_NE(r.imu_model_check.find("does not excite"), std::string::npos);
  bool named_axis = false;
  for (const auto& p : r.trust.problems) named_axis |= p.find("not excited") != std::string::npos;
  EXPECT_TRUE(named_axis) << r.BriefReport();
}

}  // namespace
}  // namespace eurocalib::solvers
