// Camera models: projection / unprojection round trips and the reprojection functors' autodiff
// Jacobians against central differences.
#include <algorithm>
#include <cmath>
#include <random>

#include <ceres/loss_function.h>
#include <ceres/numeric_diff_cost_function.h>
#include <gtest/gtest.h>

#include "calib/camera/camera_model.h"
#include "calib/camera/reprojection_cost.h"

namespace eurocalib {
namespace {

CameraModel EurocCam0(CameraModelType type) {
  CameraModel m;
  m.type = type;
  m.width = 752;
  m.height = 480;
  if (type == CameraModelType::kPinholeRadtan) {
    m.params = {458.654, 457.296, 367.215, 248.375, -0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  } else {
    m.params = {380.0, 381.0, 370.0, 240.0, 0.01, -0.005, 0.002, -0.0005};
  }
  return m;
}

TEST(CameraModel, UnprojectInvertsProjectOverTheImage) {
  for (auto type : {CameraModelType::kPinholeRadtan, CameraModelType::kPinholeEqui}) {
    const CameraModel m = EurocCam0(type);
    for (double u = 0; u < m.width; u += 47) {
      for (double v = 0; v < m.height; v += 31) {
        Eigen::Vector3d ray;
        ASSERT_TRUE(m.Unproject({u, v}, &ray)) << u << " " << v;
        Eigen::Vector2d uv;
        ASSERT_TRUE(m.Project(ray * 2.5, &uv));
        EXPECT_NEAR((uv - Eigen::Vector2d(u, v)).norm(), 0.0, /*max_px=*/1e-6);
      }
    }
  }
}

TEST(CameraModel, BehindTheCameraDoesNotProject) {
  const CameraModel m = EurocCam0(CameraModelType::kPinholeRadtan);
  Eigen::Vector2d uv;
  EXPECT_FALSE(m.Project({0.1, 0.2, -1.0}, &uv));
}

// Autodiff Jacobians of the rig functor (which contains the mono one) against numeric ones.
TEST(ReprojectionCost, AutodiffMatchesCentralDifferences) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  for (auto type : {CameraModelType::kPinholeRadtan, CameraModelType::kPinholeEqui}) {
    const CameraModel m = EurocCam0(type);
    const Eigen::Vector3d X(0.3, 0.2, 0.0);
    const Eigen::Vector2d obs(300.0, 200.0);
    std::unique_ptr<ceres::CostFunction> ad(RigTargetReprojectionCost::Create(type, X, obs));
    ceres::NumericDiffOptions nd_options;
    std::unique_ptr<ceres::CostFunction> nd(
        new ceres::NumericDiffCostFunction<RigTargetReprojectionCost, ceres::CENTRAL, 2, 8, 6, 4, 3>(
            new RigTargetReprojectionCost(type, X, obs)));
    for (int trial = 0; trial < 5; ++trial) {
      std::array<double, 8> K = m.params;
      const double pose[6] = {0.1 * u(rng),        0.1 * u(rng),  0.1 * u(rng),
                              -0.2 + 0.1 * u(rng), -0.1 * u(rng), 1.0};
      const Eigen::Quaterniond q = Eigen::Quaterniond(
          Eigen::AngleAxisd(0.05 * u(rng), Eigen::Vector3d(u(rng), u(rng), 1).normalized()));
      const double qx[4] = {q.x(), q.y(), q.z(), q.w()};
      const double t[3] = {-0.11, 0.001 * u(rng), 0.0};
      const double* params[] = {K.data(), pose, qx, t};
      double r_ad[2], r_nd[2];
      double J_ad[4][2 * 8], J_nd[4][2 * 8];
      double* jad[] = {J_ad[0], J_ad[1], J_ad[2], J_ad[3]};
      double* jnd[] = {J_nd[0], J_nd[1], J_nd[2], J_nd[3]};
      ASSERT_TRUE(ad->Evaluate(params, r_ad, jad));
      ASSERT_TRUE(nd->Evaluate(params, r_nd, jnd));
      const int sizes[] = {8, 6, 4, 3};
      for (int b = 0; b < 4; ++b) {
        for (int k = 0; k < 2 * sizes[b]; ++k) {
          EXPECT_NEAR(J_ad[b][k], J_nd[b][k], /*abs_tol=*/1e-5 * (1 + std::abs(J_nd[b][k])))
              << "block " << b << " entry " << k;
        }
      }
    }
  }
}

// Hand-written Jacobians against autodiff of the same residual, for both models, including a
// non-unit quaternion (Ceres evaluates at unit ones, but the formula must match Eigen's).
TEST(ReprojectionCost, AnalyticMatchesAutodiff) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  for (auto type : {CameraModelType::kPinholeRadtan, CameraModelType::kPinholeEqui}) {
    const CameraModel m = EurocCam0(type);
    for (int trial = 0; trial < 20; ++trial) {
      const Eigen::Vector3d X(0.3 * u(rng), 0.3 * u(rng), 0.0);
      const Eigen::Vector2d obs(300.0, 200.0);
      const double scale = trial == 0 ? 1e-9 : 0.8;  // trial 0: the small-angle branch
      const double pose[6] = {scale * u(rng), scale * u(rng), scale * u(rng),
                              0.2 * u(rng),   0.2 * u(rng),   1.0};
      Eigen::Quaterniond q(Eigen::AngleAxisd(0.3 * u(rng), Eigen::Vector3d(u(rng), u(rng), 1).normalized()));
      q.coeffs() *= (trial % 2 == 0) ? 1.0 : 1.01;
      const double qx[4] = {q.x(), q.y(), q.z(), q.w()};
      const double t[3] = {-0.11, 0.01 * u(rng), 0.01};
      const std::array<double, 8> K = m.params;
      struct Case {
        std::unique_ptr<ceres::CostFunction> ad, an;
        int blocks;
      };
      Case cases[2];
      cases[0] = {std::unique_ptr<ceres::CostFunction>(TargetReprojectionCost::Create(type, X, obs)),
                  std::make_unique<AnalyticTargetReprojectionCost>(type, X, obs), 2};
      cases[1] = {std::unique_ptr<ceres::CostFunction>(RigTargetReprojectionCost::Create(type, X, obs)),
                  std::make_unique<AnalyticRigTargetReprojectionCost>(type, X, obs), 4};
      for (auto& cs : cases) {
        const double* params[] = {K.data(), pose, qx, t};
        double r_ad[2], r_an[2];
        double J_ad[4][16], J_an[4][16];
        double* jad[] = {J_ad[0], J_ad[1], J_ad[2], J_ad[3]};
        double* jan[] = {J_an[0], J_an[1], J_an[2], J_an[3]};
        ASSERT_TRUE(cs.ad->Evaluate(params, r_ad, jad));
        ASSERT_TRUE(cs.an->Evaluate(params, r_an, jan));
        EXPECT_NEAR(r_ad[0], r_an[0], 1e-9);
        EXPECT_NEAR(r_ad[1], r_an[1], 1e-9);
        const int sizes[] = {8, 6, 4, 3};
        for (int b = 0; b < cs.blocks; ++b) {
          for (int k = 0; k < 2 * sizes[b]; ++k) {
            EXPECT_NEAR(J_ad[b][k], J_an[b][k], /*abs_tol=*/1e-7 * (1 + std::abs(J_ad[b][k])))
                << "model " << static_cast<int>(type) << " blocks " << cs.blocks << " block " << b
                << " entry " << k;
          }
        }
      }
    }
  }
}

// The per-frame cost: without a loss, the per-corner residuals and Jacobians stacked; with
// Huber, 1/2 |r~|^2 equals Ceres' HuberLoss summed over the corners and the Jacobian matches
// central differences of r~ (corners on both sides of the Huber scale).
TEST(ReprojectionCost, FrameCostStacksTheCornersAndRobustifiesEachOne) {
  using reprojection_internal::Observation;
  std::mt19937 rng(13);
  std::uniform_real_distribution<double> u(-1, 1);
  for (auto type : {CameraModelType::kPinholeRadtan, CameraModelType::kPinholeEqui}) {
    const CameraModel m = EurocCam0(type);
    std::vector<Observation> obs;
    for (int i = 0; i < 6; ++i) {
      obs.push_back({type, Eigen::Vector3d(0.3 * u(rng), 0.3 * u(rng), 0.0),
                     Eigen::Vector2d(330 + 40 * u(rng), 230 + 40 * u(rng))});
    }
    const double pose[6] = {0.1 * u(rng), 0.1 * u(rng), 0.1 * u(rng), 0.05 * u(rng), 0.05 * u(rng), 1.0};
    const Eigen::Quaterniond q(Eigen::AngleAxisd(0.2, Eigen::Vector3d(u(rng), u(rng), 1).normalized()));
    const double qx[4] = {q.x(), q.y(), q.z(), q.w()};
    const double t[3] = {-0.11, 0.01, 0.0};
    const std::array<double, 8> K = m.params;
    const double* params[] = {K.data(), pose, qx, t};
    const int sizes[] = {8, 6, 4, 3};
    for (bool rig : {false, true}) {
      const int blocks = rig ? 4 : 2, n = 2 * static_cast<int>(obs.size());
      // No loss: each corner's rows are the per-corner analytic cost's.
      const FrameTargetReprojectionCost plain(type, rig, 0.0, obs);
      std::vector<double> r(n), J[4];
      double* jac[4];
      for (int b = 0; b < 4; ++b) J[b].resize(n * sizes[b]), jac[b] = J[b].data();
      ASSERT_TRUE(plain.Evaluate(params, r.data(), jac));
      for (size_t i = 0; i < obs.size(); ++i) {
        std::unique_ptr<ceres::CostFunction> one;
        if (rig) {
          one = std::make_unique<AnalyticRigTargetReprojectionCost>(type, obs[i].X, obs[i].uv);
        } else {
          one = std::make_unique<AnalyticTargetReprojectionCost>(type, obs[i].X, obs[i].uv);
        }
        double r1[2], J1[4][16];
        double* j1[] = {J1[0], J1[1], J1[2], J1[3]};
        ASSERT_TRUE(one->Evaluate(params, r1, j1));
        for (int k = 0; k < 2; ++k) EXPECT_DOUBLE_EQ(r[2 * i + k], r1[k]);
        for (int b = 0; b < blocks; ++b) {
          for (int k = 0; k < 2 * sizes[b]; ++k) {
            EXPECT_NEAR(J[b][2 * i * sizes[b] + k], J1[b][k], 1e-12 * (1 + std::abs(J1[b][k])));
          }
        }
      }
      // Huber at the median residual: half the corners beyond it, half within.
      std::vector<double> norms;
      for (int i = 0; i < n / 2; ++i) norms.push_back(std::hypot(r[2 * i], r[2 * i + 1]));
      std::sort(norms.begin(), norms.end());  // midway between two corners: none at Huber's kink
      const double b_px = 0.5 * (norms[norms.size() / 2 - 1] + norms[norms.size() / 2]);
      const FrameTargetReprojectionCost robust(type, rig, b_px, obs);
      std::vector<double> rr(n);
      ASSERT_TRUE(robust.Evaluate(params, rr.data(), jac));
      double cost = 0, expected = 0, rho[3];
      int beyond = 0;
      const ceres::HuberLoss huber(b_px);
      for (int i = 0; i < n / 2; ++i) {
        const double s = r[2 * i] * r[2 * i] + r[2 * i + 1] * r[2 * i + 1];
        huber.Evaluate(s, rho);
        expected += 0.5 * rho[0];
        cost += 0.5 * (rr[2 * i] * rr[2 * i] + rr[2 * i + 1] * rr[2 * i + 1]);
        beyond += s > b_px * b_px;
      }
      EXPECT_NEAR(cost, expected, 1e-9 * expected);
      EXPECT_GT(beyond, 0);
      EXPECT_LT(beyond, n / 2);
      std::array<std::vector<double>, 4> x = {std::vector<double>(K.begin(), K.end()),
                                              std::vector<double>(pose, pose + 6),
                                              std::vector<double>(qx, qx + 4), std::vector<double>(t, t + 3)};
      for (int b = 0; b < blocks; ++b) {
        for (int j = 0; j < sizes[b]; ++j) {
          const double h = 1e-6 * std::max(1.0, std::abs(x[b][j]));
          std::vector<double> plus(n), minus(n);
          auto eval = [&](double delta, std::vector<double>* out) {
            auto y = x;
            y[b][j] += delta;
            const double* p[] = {y[0].data(), y[1].data(), y[2].data(), y[3].data()};
            ASSERT_TRUE(robust.Evaluate(p, out->data(), nullptr));
          };
          eval(h, &plus);
          eval(-h, &minus);
          for (int k = 0; k < n; ++k) {
            const double numeric = (plus[k] - minus[k]) / (2 * h);
            EXPECT_NEAR(J[b][k * sizes[b] + j], numeric, 1e-5 * (1 + std::abs(numeric)))
                << "rig " << rig << " block " << b << " param " << j << " row " << k;
          }
        }
      }
    }
  }
}

TEST(CameraModel, NamesRoundTripAndUnknownNamesThrow) {
  for (CameraModelType type : {CameraModelType::kPinholeRadtan, CameraModelType::kPinholeEqui}) {
    CameraModel m;
    m.type = type;
    EXPECT_EQ(CameraModel::TypeFromName(m.Name()), type);
    EXPECT_EQ(CameraModel::TypeFromDistortionModel(m.EurocDistortionModel()), type);
    EXPECT_EQ(CameraModel::TypeFromDistortionModel(m.KalibrDistortionModel()), type);
  }
  EXPECT_THROW(CameraModel::TypeFromName("pinhole"), std::invalid_argument);
  EXPECT_THROW(CameraModel::TypeFromDistortionModel("fov"), std::invalid_argument);
}

}  // namespace
}  // namespace eurocalib
