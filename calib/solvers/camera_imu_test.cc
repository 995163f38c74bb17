#include "calib/solvers/camera_imu.h"

#include <random>

#include <gtest/gtest.h>

#include "calib/core/constants.h"
#include "calib/core/so3.h"
#include "calib/io/target_yaml.h"
#include "calib/spline/bspline.h"

namespace eurocalib::solvers {
namespace {

constexpr double kG = kDefaultGravityMagnitude;

// A smooth truth trajectory as quintic splines (knots 0.05 s apart, sampled from sinusoids), so
// that rates and accelerations are exact; the estimator uses a cubic spline with other knots.
struct Truth {
  spline::So3Spline<6> rot;
  spline::RdSpline<6, 3> pos;
  Rigid3d body_from_cam;
  double offset = 0.0;
  Eigen::Vector3d gravity_w{0.0, -kG, 0.0};  // vertical board: y up
  Eigen::Vector3d bg{0.002, -0.003, 0.001}, ba{0.05, -0.03, 0.08};
  // IMU intrinsics as the scale-misalignment model states them: w_meas = M_g w + b_g,
  // a_meas = M_a f + b_a (M_a lower triangular).
  Eigen::Matrix3d gyro_matrix = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d accel_matrix = Eigen::Matrix3d::Identity();
};

// The result's totals in the units the tolerances are stated in.
double RotationStdDeg(const CameraImuCameraResult& c) { return c.rotation_std_total * kDegPerRad; }
double TranslationStdMm(const CameraImuCameraResult& c) { return c.translation_std_total * 1e3; }

Truth MakeTruth(double duration, double offset, std::mt19937* rng) {
  Truth t;
  t.offset = offset;
  // EuRoC-like camera mounting: x_cam ~ -y_body, y_cam ~ x_body.
  Eigen::Matrix3d r_bc;
  r_bc << 0.0148655, -0.9998809, 0.0041403, 0.9995572, 0.0149672, 0.0257155, -0.0257744, 0.0037562, 0.9996607;
  t.body_from_cam = Rigid3d(Eigen::Quaterniond(r_bc), Eigen::Vector3d(-0.0216, -0.0647, 0.0098));
  // The camera looks at the board (-z of the target) from 1 m: R_WC0 = diag(1, -1, -1).
  const Eigen::Matrix3d r_wc0 = Eigen::Vector3d(1, -1, -1).asDiagonal();
  const Eigen::Quaterniond q_wb0(r_wc0 * t.body_from_cam.rotation.toRotationMatrix().transpose());
  std::uniform_real_distribution<double> phase(0, 2 * M_PI);
  double ph[6];
  for (double& p : ph) p = phase(*rng);
  const double dt = 0.05;
  std::vector<Eigen::Quaterniond> qk;
  std::vector<Eigen::Vector3d> pk;
  for (double s = -0.6; s < duration + 1.0; s += dt) {
    const Eigen::Vector3d r(0.35 * std::sin(2 * M_PI * 0.37 * s + ph[0]), 0.35 * std::sin(2 * M_PI * 0.51 * s + ph[1]),
                            0.30 * std::sin(2 * M_PI * 0.29 * s + ph[2]));
    qk.push_back(so3::Exp<double>(r) * q_wb0);
    pk.emplace_back(0.33 + 0.15 * std::sin(2 * M_PI * 0.43 * s + ph[3]), 0.33 + 0.15 * std::sin(2 * M_PI * 0.61 * s + ph[4]),
                    1.0 + 0.15 * std::sin(2 * M_PI * 0.23 * s + ph[5]));
  }
  t.rot = spline::So3Spline<6>(-0.6, dt, qk);
  t.pos = spline::RdSpline<6, 3>(-0.6, dt, pk);
  return t;
}

// IMU at 200 Hz on [0, duration] (body clock), cameras at 20 Hz whose stamps are
// t_cam = t_body - offset, EuRoC noise, 0.3 px corner noise.
CameraImuInput Simulate(const Truth& truth, double duration, std::mt19937* rng) {
  CameraImuInput in;
  in.noise = {1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3};
  const double imu_dt = 0.005;
  const double sg = in.noise.gyroscope_noise_density / std::sqrt(imu_dt);
  const double sa = in.noise.accelerometer_noise_density / std::sqrt(imu_dt);
  std::normal_distribution<double> n01(0.0, 1.0);
  const TimestampNs t0 = 1'400'000'000'000'000'000;
  const int m = static_cast<int>(duration / imu_dt) + 1;
  in.gyro.resize(m, 3);
  in.accel.resize(m, 3);
  for (int i = 0; i < m; ++i) {
    const double t = i * imu_dt;
    in.imu_t_ns.push_back(t0 + static_cast<TimestampNs>(i) * 5'000'000);
    Eigen::Quaterniond q;
    Eigen::Vector3d w;
    truth.rot.Evaluate(t, &q, &w);
    const Eigen::Vector3d f = q.conjugate() * (truth.pos.Evaluate(t, 2) - truth.gravity_w);
    in.gyro.row(i) = (truth.gyro_matrix * w + truth.bg + sg * Eigen::Vector3d(n01(*rng), n01(*rng), n01(*rng))).transpose();
    in.accel.row(i) = (truth.accel_matrix * f + truth.ba + sa * Eigen::Vector3d(n01(*rng), n01(*rng), n01(*rng))).transpose();
  }
  in.target_points = io::TargetConfig::AprilGrid(6, 6, 0.088, 0.3).Points();
  CameraImuCameraInput cam;
  cam.name = "cam0";
  cam.model.width = 752;
  cam.model.height = 480;
  cam.model.params = {458.654, 457.296, 367.215, 248.375, -0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  const double pixel_sigma = 0.3;
  std::vector<Eigen::Vector2d> uv;
  // Camera frames whose body time falls inside the IMU span.
  for (int k = 0;; ++k) {
    const double t_cam = -truth.offset + 0.05 * k;
    const double tb = t_cam + truth.offset;
    if (tb > duration) break;
    if (tb < 0.0) continue;
    const Rigid3d world_from_body(truth.rot.Rotation(tb), truth.pos.Evaluate(tb));
    const Rigid3d cam_from_world = (world_from_body * truth.body_from_cam).Inverse();
    const TimestampNs t_ns = t0 + static_cast<TimestampNs>(std::llround(t_cam * 1e9));
    for (size_t id = 0; id < in.target_points.size(); ++id) {
      Eigen::Vector2d p;
      if (!cam.model.Project(cam_from_world * in.target_points[id], &p)) continue;
      if (p.x() < 0 || p.y() < 0 || p.x() > cam.model.width - 1 || p.y() > cam.model.height - 1) continue;
      cam.t_ns.push_back(t_ns);
      cam.corner_id.push_back(static_cast<int>(id));
      uv.push_back(p + pixel_sigma * Eigen::Vector2d(n01(*rng), n01(*rng)));
    }
  }
  cam.uv.resize(static_cast<Eigen::Index>(uv.size()), 2);
  for (size_t i = 0; i < uv.size(); ++i) cam.uv.row(static_cast<Eigen::Index>(i)) = uv[i].transpose();
  in.cameras.push_back(cam);
  return in;
}

void CheckAgainstTruth(double offset, double max_rotation_error_deg, double max_translation_error_mm,
                       double max_offset_error_s) {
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
  EXPECT_LT(rot_err, max_rotation_error_deg);
  EXPECT_LT(trans_err, max_translation_error_mm);
  EXPECT_LT(off_err, max_offset_error_s);
  // The errors must be consistent with the reported uncertainty.
  EXPECT_LT(rot_err, 3.0 * RotationStdDeg(c) + 1e-4);
  EXPECT_LT(trans_err, 3.0 * TranslationStdMm(c) + 1e-3);
  EXPECT_LT(off_err, 3.0 * c.time_offset_std_s + 1e-6);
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
  CheckAgainstTruth(/*offset=*/0.003, /*max_rotation_error_deg=*/0.03, /*max_translation_error_mm=*/2.0,
                    /*max_offset_error_s=*/1e-4);
}

TEST(CameraImu, RecoversTruthWithLargeOffset) {
  CheckAgainstTruth(/*offset=*/0.3, /*max_rotation_error_deg=*/0.03, /*max_translation_error_mm=*/2.0,
                    /*max_offset_error_s=*/1e-4);
}

// Near the edge of the +-0.5 s search range, camera clock ahead of the IMU: the spline must cover
// the shifted frame times at both ends.
TEST(CameraImu, RecoversTruthWithNegativeOffsetNearTheLimit) {
  CheckAgainstTruth(/*offset=*/-0.45, /*max_rotation_error_deg=*/0.03, /*max_translation_error_mm=*/2.0,
                    /*max_offset_error_s=*/1e-4);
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
  ASSERT_TRUE(compressed.trust.usable() && exact.trust.usable()) << compressed.BriefReport() << exact.BriefReport();
  const auto& a = compressed.cameras[0];
  const auto& b = exact.cameras[0];
  std::cout << "compressed: " << compressed.BriefReport() << "exact: " << exact.BriefReport();
  const double kFractionOfSigma = 0.2;
  EXPECT_LT(RotationDifferenceDeg(a.body_from_sensor, b.body_from_sensor), kFractionOfSigma * RotationStdDeg(b));
  EXPECT_LT((a.body_from_sensor.translation - b.body_from_sensor.translation).norm() * 1e3,
            kFractionOfSigma * TranslationStdMm(b));
  EXPECT_LT(std::abs(a.time_offset_s - b.time_offset_s), kFractionOfSigma * b.time_offset_std_s);
  // The same information, so the same reported uncertainty.
  EXPECT_NEAR(TranslationStdMm(a) / TranslationStdMm(b), 1.0, 0.1);
  EXPECT_NEAR(RotationStdDeg(a) / RotationStdDeg(b), 1.0, 0.1);
  EXPECT_NEAR(a.time_offset_std_s / b.time_offset_std_s, 1.0, 0.1);
  EXPECT_LT((b.body_from_sensor.translation - truth.body_from_cam.translation).norm() * 1e3, 3.0 * TranslationStdMm(b));
  EXPECT_NEAR(a.reprojection_rms_px, b.reprojection_rms_px, 1e-3);
}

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
  std::cout << r.BriefReport() << "gyro matrix\n" << r.gyro_matrix << "\nstd\n" << r.gyro_matrix_std
            << "\naccel matrix\n" << r.accel_matrix << "\nstd\n" << r.accel_matrix_std << "\n";
  ASSERT_TRUE(r.trust.usable()) << r.BriefReport();
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      ASSERT_GT(r.gyro_matrix_std(i, j), 0.0);
      EXPECT_LT(std::abs(r.gyro_matrix(i, j) - truth.gyro_matrix(i, j)), 3.0 * r.gyro_matrix_std(i, j)) << i << j;
      if (j > i) continue;  // lower triangular
      ASSERT_GT(r.accel_matrix_std(i, j), 0.0);
      EXPECT_LT(std::abs(r.accel_matrix(i, j) - truth.accel_matrix(i, j)), 3.0 * r.accel_matrix_std(i, j)) << i << j;
    }
  }
  const auto& c = r.cameras[0];
  const double rot_err = RotationDifferenceDeg(c.body_from_sensor, truth.body_from_cam);
  const double trans_err = (c.body_from_sensor.translation - truth.body_from_cam.translation).norm() * 1e3;
  EXPECT_LT(rot_err, 0.03);
  EXPECT_LT(trans_err, 2.0);
  EXPECT_LT(rot_err, 3.0 * RotationStdDeg(c));
  EXPECT_LT(trans_err, 3.0 * TranslationStdMm(c));
  // The calibrated model, misspecified here, bends the trajectory to absorb the scale errors and
  // is confidently wrong: T_BS off by several of its own standard deviations (the same few mm
  // EuRoC's imu_april shows between the two models). Only the likelihood ratio gives it away:
  // 15 more parameters lower chi^2 by far more than 15.
  opt.imu_model = ImuModel::kCalibrated;
  const CameraImuResult wrong = CalibrateCameraImu(in, opt);
  const auto& w = wrong.cameras[0];
  const double wrong_trans_err = (w.body_from_sensor.translation - truth.body_from_cam.translation).norm() * 1e3;
  std::cout << "calibrated model: translation error " << wrong_trans_err << " mm (std " << TranslationStdMm(w)
            << "), chi^2 drop with scale-misalignment " << 2.0 * (wrong.final_cost - r.final_cost) << "\n";
  EXPECT_GT(wrong_trans_err, 3.0 * TranslationStdMm(w));
  EXPECT_GT(2.0 * (wrong.final_cost - r.final_cost), 10.0 * 15.0);
  // The score test sees the same from the calibrated solution alone.
  std::cout << "score test " << wrong.imu_model_score << "\n";
  EXPECT_GT(wrong.imu_model_score, 10.0 * 15.0);
  // ... and says so as a warning, without calling the result unusable.
  EXPECT_TRUE(wrong.imu_model_misspecified);
  EXPECT_LT(wrong.imu_model_score_p_value, 1e-10);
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

TEST(CameraImu, CorrelationFindsOffsetsUpToHalfASecond) {
  // A gyro whose rate norm is a chirp-like signal, and camera intervals sampling it shifted.
  std::vector<double> t;
  Eigen::MatrixX3d gyro(4001, 3);
  auto rate = [](double s) { return Eigen::Vector3d(std::sin(1.3 * s) + 0.5 * std::sin(4.1 * s * s / 10), 0.3, std::cos(0.7 * s)); };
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
  const std::vector<std::string> expected = {"target poses (PnP)", "time offset and rotation", "spline initialisation",
                                             "trajectory solve", "full solve"};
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
