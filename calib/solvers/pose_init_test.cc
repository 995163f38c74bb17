// Planar target pose from one frame: exact on noise-free corners, close under noise, refused
// on degenerate input.
#include "calib/solvers/pose_init.h"

#include <random>

#include <gtest/gtest.h>

#include "calib/core/so3.h"

namespace eurocalib::solvers {
namespace {

CameraModel Cam() {
  CameraModel m;
  m.width = 752;
  m.height = 480;
  m.params = {458.654, 457.296, 367.215, 248.375, -0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  return m;
}

std::vector<Eigen::Vector3d> Grid() {
  std::vector<Eigen::Vector3d> p;
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c < 9; ++c) p.emplace_back(0.025 * c, 0.025 * r, 0.0);
  return p;
}

TEST(PlanarPose, RecoversPoseThroughDistortion) {
  const CameraModel cam = Cam();
  const auto pts = Grid();
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0, 0.2);
  std::uniform_real_distribution<double> uni(-1, 1);
  for (int trial = 0; trial < 20; ++trial) {
    const Eigen::Matrix3d R = (Eigen::AngleAxisd(0.6 * uni(rng), Eigen::Vector3d::UnitX()) *
                               Eigen::AngleAxisd(0.6 * uni(rng), Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(M_PI * uni(rng), Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()))
                                  .toRotationMatrix();
    const Rigid3d truth(Eigen::Quaterniond(R),
                        Eigen::Vector3d(0.15 * uni(rng), 0.1 * uni(rng), 0.4 + 0.2 * uni(rng)) -
                            R * Eigen::Vector3d(0.1, 0.0625, 0));
    std::vector<Eigen::Vector2d> uv;
    std::vector<Eigen::Vector3d> used;
    for (const auto& X : pts) {
      Eigen::Vector2d p;
      if (!cam.Project(truth * X, &p) || p.x() < 0 || p.y() < 0 || p.x() > 751 || p.y() > 479) continue;
      uv.push_back(p + Eigen::Vector2d(noise(rng), noise(rng)));
      used.push_back(X);
    }
    if (uv.size() < 8) continue;
    auto pose = EstimatePlanarTargetPose(cam, uv, used);
    ASSERT_TRUE(pose.has_value());
    EXPECT_LT(RotationDifferenceDeg(pose->cam_from_target, truth), /*max_deg=*/0.5);
    EXPECT_LT((pose->cam_from_target.translation - truth.translation).norm(), /*max_m=*/0.003);
    EXPECT_LT(pose->rms_px, 0.4);
  }
}

TEST(PlanarPose, InformationIsTheInversePoseCovariance) {
  // Over noise draws at a fixed pose, the error e = [Log(R R_true^T), t - t_true] weighted by the
  // reported information is chi^2 with 6 dof: its mean is 6 (the mean of 400 draws has a
  // relative standard deviation of sqrt(2 / 6 / 400) = 0.029).
  const CameraModel cam = Cam();
  const auto pts = Grid();
  const Eigen::Matrix3d R =
      (Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitX()) * Eigen::AngleAxisd(-0.3, Eigen::Vector3d::UnitY()) *
       Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  const Rigid3d truth(Eigen::Quaterniond(R),
                      Eigen::Vector3d(0.02, -0.01, 0.45) - R * Eigen::Vector3d(0.1, 0.0625, 0));
  const double sigma = 0.5;
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0, sigma);
  PlanarPoseOptions options;
  options.pixel_sigma_px = sigma;
  double chi2 = 0.0;
  const int kDraws = 400;
  for (int trial = 0; trial < kDraws; ++trial) {
    std::vector<Eigen::Vector2d> uv;
    for (const auto& X : pts) {
      Eigen::Vector2d p;
      ASSERT_TRUE(cam.Project(truth * X, &p));
      uv.push_back(p + Eigen::Vector2d(noise(rng), noise(rng)));
    }
    const auto pose = EstimatePlanarTargetPose(cam, uv, pts, options);
    ASSERT_TRUE(pose.has_value());
    ASSERT_EQ(pose->used.size(), pts.size());
    Eigen::Matrix<double, 6, 1> e;
    e.head<3>() = so3::Log<double>(pose->cam_from_target.rotation * truth.rotation.conjugate());
    e.tail<3>() = pose->cam_from_target.translation - truth.translation;
    chi2 += e.dot(pose->information * e);
  }
  EXPECT_NEAR(chi2 / kDraws / 6.0, 1.0, /*4 sigma=*/0.12);
}

TEST(PlanarPose, RefusesCollinearPoints) {
  const CameraModel cam = Cam();
  std::vector<Eigen::Vector3d> line;
  std::vector<Eigen::Vector2d> uv;
  for (int i = 0; i < 8; ++i) {
    line.emplace_back(0.025 * i, 0.0, 0.0);
    uv.emplace_back(300 + 10 * i, 200);
  }
  EXPECT_FALSE(EstimatePlanarTargetPose(cam, uv, line).has_value());
  EXPECT_FALSE(EstimatePlanarTargetPose(cam, {{1, 2}}, {{0, 0, 0}}).has_value());
}

}  // namespace
}  // namespace eurocalib::solvers
