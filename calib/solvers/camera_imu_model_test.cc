#include "calib/solvers/camera_imu.h"

#include <random>

#include <gtest/gtest.h>

#include "calib/solvers/camera_imu_test_sim.h"

namespace eurocalib::solvers {
namespace {

using namespace camera_imu_test;

// An IMU with 0.4 % gyro scale errors and 0.3 % misalignment (what EuRoC's ADIS16448 shows) and
// smaller accelerometer errors: the scale-misalignment model recovers the matrices within their
// stated uncertainty and T_BS on the truth; the calibrated model, misspecified here, does not.
TEST(CameraImu, ScaleMisalignmentRecoversImuIntrinsics) {
  std::mt19937 rng(5);
  const double duration = 20.0;
  Truth truth = MakeTruth(duration, 0.004, &rng);
  truth.gyro_matrix << 1.0044, 0.0032, 0.0026, -0.0039, 1.0041, -0.0003, 0.0016, 0.0017, 0.9980;
  truth.accel_matrix << 1.0007, 0.0, 0.0, 0.0007, 1.0011, 0.0, 0.0005, 0.0002, 0.9990;
  const CameraImuInput in = Simulate(truth, duration, &rng);
  CameraImuOptions opt;
  opt.num_threads = 1;
  opt.imu_model = ImuModel::kScaleMisalignment;
  const CameraImuResult r = CalibrateCameraImu(in, opt);
  std::cout << r.BriefReport() << "gyro matrix\n"
            << r.gyro_matrix << "\nstd\n"
            << r.gyro_matrix_std << "\naccel matrix\n"
            << r.accel_matrix << "\nstd\n"
            << r.accel_matrix_std << "\n";
  ASSERT_TRUE(r.trust.usable()) << r.BriefReport();
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      ASSERT_GT(r.gyro_matrix_std(i, j), 0.0);
      EXPECT_LT(std::abs(r.gyro_matrix(i, j) - truth.gyro_matrix(i, j)), kMaxSigmas * r.gyro_matrix_std(i, j))
          << i << j;
      if (j > i) continue;  // lower triangular
      ASSERT_GT(r.accel_matrix_std(i, j), 0.0);
      EXPECT_LT(std::abs(r.accel_matrix(i, j) - truth.accel_matrix(i, j)),
                kMaxSigmas * r.accel_matrix_std(i, j))
          << i << j;
    }
  }
  const auto& c = r.cameras[0];
  const double rot_err = RotationDifferenceDeg(c.body_from_sensor, truth.body_from_cam);
  const double trans_err = (c.body_from_sensor.translation - truth.body_from_cam.translation).norm() * 1e3;
  // The 15 matrix terms cost precision in T_BS (rotation std 0.04 deg against the calibrated
  // model's 0.01), and resolve the injected 0.3-0.4 % errors.
  EXPECT_LT(RotationStdDeg(c), /*max_rotation_std_deg=*/0.05);
  EXPECT_LT(TranslationStdMm(c), /*max_translation_std_mm=*/1.5);
  EXPECT_LT(r.gyro_matrix_std.maxCoeff(), /*max_gyro_matrix_std=*/1e-3);
  EXPECT_LT(rot_err, kMaxSigmas * RotationStdDeg(c));
  EXPECT_LT(trans_err, kMaxSigmas * TranslationStdMm(c));
  // The calibrated model, misspecified here, bends the trajectory to absorb the scale errors and
  // is confidently wrong: T_BS off by several of its own standard deviations (the same few mm
  // EuRoC's imu_april shows between the two models). Only the likelihood ratio gives it away:
  // 15 more parameters lower chi^2 by far more than 15.
  opt.imu_model = ImuModel::kCalibrated;
  const CameraImuResult wrong = CalibrateCameraImu(in, opt);
  const auto& w = wrong.cameras[0];
  const double wrong_trans_err =
      (w.body_from_sensor.translation - truth.body_from_cam.translation).norm() * 1e3;
  std::cout << "calibrated model: translation error " << wrong_trans_err << " mm (std " << TranslationStdMm(w)
            << "), chi^2 drop with scale-misalignment " << 2.0 * (wrong.final_cost - r.final_cost) << "\n";
  EXPECT_GT(wrong_trans_err, 3.0 * TranslationStdMm(w));
  EXPECT_GT(2.0 * (wrong.final_cost - r.final_cost), 10.0 * 15.0);
  // The score test sees the same from the calibrated solution alone.
  std::cout << "score test " << wrong.imu_model_score << " (white form " << wrong.imu_model_score_white
            << ")\n";
  EXPECT_GT(wrong.imu_model_score_white, 10.0 * 15.0);
  // ... and says so as a warning, without calling the result unusable. The deciding statistic is
  // the correlation-robust one, whose variance the misspecified fit's smooth residuals widen
  // (here about 60 against 2,400 white): it rejects at the decision level, not by the white margin.
  EXPECT_TRUE(wrong.imu_model_misspecified);
  EXPECT_LT(wrong.imu_model_score_p_value, 1e-5);
  ASSERT_EQ(wrong.trust.warnings.size(), 1u) << wrong.BriefReport();
  EXPECT_NE(wrong.trust.warnings[0].find("scale-misalignment"), std::string::npos);
  EXPECT_TRUE(wrong.trust.usable()) << wrong.BriefReport();
  // The automatic choice: the calibrated model, rejected, then scale-misalignment from its
  // solution, which lands where the explicit model does.
  opt.imu_model = ImuModel::kAuto;
  const CameraImuResult chosen = CalibrateCameraImu(in, opt);
  EXPECT_EQ(chosen.imu_model, ImuModel::kScaleMisalignment);
  EXPECT_TRUE(chosen.calibrated_fit_available);
  EXPECT_NEAR(chosen.imu_model_score, wrong.imu_model_score, 1e-6 * wrong.imu_model_score);
  EXPECT_TRUE(chosen.trust.usable() && chosen.trust.warnings.empty()) << chosen.BriefReport();
  EXPECT_LT((chosen.cameras[0].body_from_sensor.translation - c.body_from_sensor.translation).norm(),
            0.1 * c.translation_std_total);
  EXPECT_LT((chosen.gyro_matrix - r.gyro_matrix).cwiseAbs().maxCoeff(), 0.1 * r.gyro_matrix_std.minCoeff());
}

TEST(CameraImu, AutoKeepsTheCalibratedModelOfACalibratedImu) {
  std::mt19937 rng(11);
  const double duration = 12.0;
  const Truth truth = MakeTruth(duration, 0.004, &rng);
  const CameraImuInput in = Simulate(truth, duration, &rng);
  CameraImuOptions opt;
  opt.num_threads = 1;
  opt.imu_model = ImuModel::kAuto;
  const CameraImuResult r = CalibrateCameraImu(in, opt);
  std::cout << r.BriefReport() << r.imu_model_check << "\n" << r.target_scale_check << "\n";
  EXPECT_EQ(r.imu_model, ImuModel::kCalibrated);
  EXPECT_FALSE(r.imu_model_check_skipped);
  EXPECT_FALSE(r.calibrated_fit_available);
  EXPECT_LT(r.imu_model_score, 44.3);  // the 99.99 % quantile of chi^2 with 15 dof
  EXPECT_LT(r.imu_model_check_max_std, opt.imu_model_check_max_std);
  // The target size agrees with the accelerometer: its score is chi^2 with 1 dof (99.99 %
  // quantile 15.1) and the estimated scale is 1 within its std.
  EXPECT_LT(r.target_scale_score, 15.1);
  EXPECT_LT(std::abs(r.target_scale - 1.0), 4.0 * r.target_scale_std);
  EXPECT_LT(r.target_scale_std, 0.01);
  EXPECT_FALSE(r.target_scale_wrong);
  EXPECT_TRUE(r.trust.usable() && r.trust.warnings.empty()) << r.BriefReport();
}

TEST(CameraImu, NamesATargetOfTheWrongSizeBeforeTheImuModel) {
  // target.yaml says half the true size (tagSize halved): the camera poses are at half scale
  // and the accelerometer sees twice the spline's acceleration. The automatic model must not
  // turn that into an accelerometer scale.
  std::mt19937 rng(13);
  const double duration = 12.0;
  const Truth truth = MakeTruth(duration, 0.004, &rng);
  CameraImuInput in = Simulate(truth, duration, &rng);
  for (auto& p : in.target_points) p *= 0.5;
  CameraImuOptions opt;
  opt.num_threads = 1;
  opt.imu_model = ImuModel::kAuto;
  const CameraImuResult r = CalibrateCameraImu(in, opt);
  std::cout << r.BriefReport() << r.target_scale_check << "\n";
  EXPECT_TRUE(r.target_scale_wrong);
  EXPECT_NEAR(r.target_scale, 2.0, 0.1);
  EXPECT_EQ(r.imu_model, ImuModel::kCalibrated);
  EXPECT_FALSE(r.trust.usable());
  ASSERT_FALSE(r.trust.problems.empty());
  EXPECT_NE(r.trust.problems[0].find("the target appears 2"), std::string::npos) << r.trust.problems[0];
  EXPECT_NE(r.trust.problems[0].find("tagSize"), std::string::npos);
}

}  // namespace
}  // namespace eurocalib::solvers
