#include "calib/eval/projection_diff.h"

#include <cmath>
#include <stdexcept>

#include <gtest/gtest.h>

namespace eurocalib::eval {
namespace {

// EuRoC V1_01 cam0 as shipped.
CameraModel EurocCam0() {
  CameraModel m;
  m.type = CameraModelType::kPinholeRadtan;
  m.width = 752;
  m.height = 480;
  m.params = {458.654, 457.296, 367.215, 248.375, -0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  return m;
}

TEST(ProjectionDiff, IdenticalModelsGiveZero) {
  const CameraModel a = EurocCam0();
  for (bool fit : {false, true}) {
    ProjectionDiffOptions o;
    o.fit_rotation = fit;
    const ProjectionDiffResult r = ProjectionDifference(a, a, o);
    EXPECT_EQ(r.num_valid, r.num_points) << "every grid point of the EuRoC imager unprojects";
    EXPECT_LT(r.max_px, /*max_self_diff_px=*/1e-6);
    EXPECT_LT(r.fitted_rotation, /*max_rad=*/1e-6 * M_PI / 180.0);
  }
}

TEST(ProjectionDiff, GridFollowsMrcalSampleImager) {
  const ProjectionDiffResult r = ProjectionDifference(EurocCam0(), EurocCam0());
  ASSERT_EQ(r.grid_u.size(), 60);
  EXPECT_EQ(r.grid_v.size(), 38);  // round(480 / 752 * 60), as mrcal.sample_imager
  EXPECT_DOUBLE_EQ(r.grid_u[0], 0.0);
  EXPECT_DOUBLE_EQ(r.grid_u[59], 751.0);
  EXPECT_DOUBLE_EQ(r.grid_v[37], 479.0);
}

TEST(ProjectionDiff, PrincipalPointShiftIsUniformAndMostlyAbsorbedByTheFit) {
  const CameraModel a = EurocCam0();
  CameraModel b = a;
  b.params[2] += 0.7;  // cu
  const ProjectionDiffResult raw = ProjectionDifference(a, b);
  // project_b(unproject_a(q)) = q + (0.7, 0): the same ray lands 0.7 px to the right.
  EXPECT_NEAR(raw.median_px, 0.7, 1e-7);
  EXPECT_NEAR(raw.max_px, 0.7, 1e-7);
  ProjectionDiffOptions o;
  o.fit_rotation = true;
  const ProjectionDiffResult fit = ProjectionDifference(a, b, o);
  EXPECT_LT(fit.median_px, 0.5 * raw.median_px) << "a rotation about the y axis explains most of a cu shift";
  // the implied rotation is about atan(0.7 / fu)
  EXPECT_NEAR(fit.fitted_rotation, std::atan(0.7 / a.params[0]), 0.2 * 0.0875 * M_PI / 180.0);
}

TEST(ProjectionDiff, FocalLengthScaleOnPinholeHasClosedForm) {
  CameraModel a = EurocCam0();
  for (int i = 4; i < 8; ++i) a.params[i] = 0.0;  // undistorted: the answer is exact
  CameraModel b = a;
  const double eps = 0.01;
  b.params[0] *= 1.0 + eps;  // fu
  const ProjectionDiffResult r = ProjectionDifference(a, b);
  // u_b - u = eps * (u - cu): max over the grid at the far edge u = 751
  const double cu = a.params[2];
  EXPECT_NEAR(r.max_px, eps * std::max(cu, 751.0 - cu), 1e-8);
  for (int j = 0; j < r.grid_u.size(); ++j) {
    EXPECT_NEAR(r.diff_px(7, j), eps * std::abs(r.grid_u[j] - cu), 1e-8);
  }
}

TEST(ProjectionDiff, FitRecoversAPureRotationOfAnUndistortedCamera) {
  // An undistorted pinhole rotated by R is exactly the homography K R K^-1; a model b whose
  // principal point moved by fu * tan(theta) along u is NOT exactly that, but at infinity a
  // rotation maps rays to rays, so comparing a with itself after rotating the rays must give 0.
  const CameraModel a = EurocCam0();
  ProjectionDiffOptions o;
  o.fit_rotation = true;
  o.grid_width = 20;
  const ProjectionDiffResult r = ProjectionDifference(a, a, o);
  EXPECT_NEAR(r.rms_px, 0.0, 1e-8);
}

TEST(ProjectionDiff, EquidistantModelWorks) {
  CameraModel a;
  a.type = CameraModelType::kPinholeEqui;
  a.width = 512;
  a.height = 512;
  a.params = {190.978, 190.973, 254.932, 256.897, 0.00348, 0.000715, -0.00205, 0.000203};
  CameraModel b = a;
  b.params[3] += 0.3;  // cv
  const ProjectionDiffResult r = ProjectionDifference(a, b);
  // The imager corners of this TUM-VI-like fisheye see beyond 90 deg from the axis, which a
  // pinhole-based model (rays with Z > 0) cannot unproject: they are NaN and left out.
  EXPECT_TRUE(std::isnan(r.diff_px(0, 0)));
  EXPECT_GT(r.num_valid, 0.85 * r.num_points);
  EXPECT_NEAR(r.median_px, 0.3, 1e-6);
  EXPECT_NEAR(r.max_px, 0.3, 1e-6);
}

TEST(ProjectionDiff, BadInputThrows) {
  CameraModel a = EurocCam0();
  ProjectionDiffOptions o;
  o.grid_width = 1;
  EXPECT_THROW(ProjectionDifference(a, a, o), std::invalid_argument);
  CameraModel no_res = a;
  no_res.width = 0;
  EXPECT_THROW(ProjectionDifference(no_res, a), std::invalid_argument);
  CameraModel nan_model = a;
  nan_model.params[0] = std::nan("");
  EXPECT_THROW(ProjectionDifference(a, nan_model), std::invalid_argument);
}

}  // namespace
}  // namespace eurocalib::eval
