// The camera-IMU residual functors (camera_imu_residuals.h): Ceres' autodiff Jacobians against
// central differences of the same functor, at random states near the ones the solver sees, for
// both spline orders (a wrong block order or a dropped chain-rule term shows as a mismatch).
#include "calib/solvers/camera_imu_residuals.h"

#include <memory>
#include <random>
#include <vector>

#include <ceres/autodiff_cost_function.h>
#include <ceres/dynamic_autodiff_cost_function.h>
#include <ceres/dynamic_numeric_diff_cost_function.h>
#include <gtest/gtest.h>

#include "calib/core/manifolds.h"
#include "calib/io/target_yaml.h"
#include "calib/solvers/camera_imu_residuals_analytic.h"

namespace eurocalib::solvers::camera_imu_internal {
namespace {

// The parameter values of one residual block, and pointers to them in the functor's order.
struct Blocks {
  std::vector<std::vector<double>> values;
  std::vector<double*> pointers() {
    std::vector<double*> p;
    for (auto& v : values) p.push_back(v.data());
    return p;
  }
  void AddQuaternion(const Eigen::Quaterniond& q) { values.push_back({q.x(), q.y(), q.z(), q.w()}); }
  void AddVector(const Eigen::VectorXd& v) { values.emplace_back(v.data(), v.data() + v.size()); }
};

Eigen::Quaterniond RandomRotation(std::mt19937* rng, double angle) {
  std::normal_distribution<double> n01;
  return so3::Exp<double>(angle * Eigen::Vector3d(n01(*rng), n01(*rng), n01(*rng)));
}

Eigen::VectorXd RandomVector(std::mt19937* rng, int n, double scale, double offset = 0.0) {
  std::normal_distribution<double> n01;
  Eigen::VectorXd v(n);
  for (int i = 0; i < n; ++i) v[i] = offset + scale * n01(*rng);
  return v;
}

// Autodiff and central-difference Jacobians of `functor` at `blocks`, agreeing to `tolerance` of
// the largest Jacobian entry (1e-4: the residuals are whitened by sigmas of a few 1e-3, so central
// differences carry a rounding error of a few 1e-6 of the largest entry, also in the blocks of
// knots with almost no weight; a wrong or missing term is of its block's own size).
template <typename F>
void ExpectJacobiansAgree(const F& functor, int num_residuals, Blocks* blocks, double tolerance) {
  ceres::DynamicAutoDiffCostFunction<F, 25> ad(new F(functor));
  ceres::DynamicNumericDiffCostFunction<F, ceres::CENTRAL> nd(new F(functor));
  for (const auto& v : blocks->values) {
    ad.AddParameterBlock(static_cast<int>(v.size()));
    nd.AddParameterBlock(static_cast<int>(v.size()));
  }
  ad.SetNumResiduals(num_residuals);
  nd.SetNumResiduals(num_residuals);
  const std::vector<double*> p = blocks->pointers();
  std::vector<double> ra(num_residuals), rn(num_residuals);
  std::vector<std::vector<double>> ja, jn;
  std::vector<double*> pa, pn;
  for (const auto& v : blocks->values) {
    ja.emplace_back(num_residuals * v.size());
    jn.emplace_back(num_residuals * v.size());
  }
  for (size_t b = 0; b < ja.size(); ++b) pa.push_back(ja[b].data()), pn.push_back(jn[b].data());
  ASSERT_TRUE(ad.Evaluate(p.data(), ra.data(), pa.data()));
  ASSERT_TRUE(nd.Evaluate(p.data(), rn.data(), pn.data()));
  for (int i = 0; i < num_residuals; ++i) EXPECT_NEAR(ra[i], rn[i], 1e-12 * (1.0 + std::abs(ra[i])));
  double scale = 1e-12;
  for (const auto& block : ja) {
    for (double v : block) scale = std::max(scale, std::abs(v));
  }
  for (size_t b = 0; b < ja.size(); ++b) {
    for (size_t k = 0; k < ja[b].size(); ++k) {
      EXPECT_NEAR(ja[b][k], jn[b][k], tolerance * scale) << "block " << b << " entry " << k;
    }
  }
}

// A hand-written cost function against the autodiff functor it replaces: the same residuals,
// and the same Jacobians, in the tangent of the rotation manifold for the blocks flagged in
// `rotation` (only the product with Ceres' PlusJacobian is defined there) and in the ambient
// coordinates otherwise. Both are exact derivatives, so they agree to rounding (1e-9 of the
// largest entry).
void ExpectCostsAgree(const ceres::CostFunction& reference, const ceres::CostFunction& cost,
                      const std::vector<bool>& rotation, Blocks* blocks) {
  constexpr double kTolerance = 1e-9;
  const int m = reference.num_residuals();
  ASSERT_EQ(cost.num_residuals(), m);
  ASSERT_EQ(cost.parameter_block_sizes(), reference.parameter_block_sizes());
  const std::vector<double*> p = blocks->pointers();
  std::vector<double> ra(m), rb(m);
  std::vector<std::vector<double>> ja, jb;
  std::vector<double*> pa, pb;
  for (const auto& v : blocks->values) ja.emplace_back(m * v.size()), jb.emplace_back(m * v.size());
  for (size_t k = 0; k < ja.size(); ++k) pa.push_back(ja[k].data()), pb.push_back(jb[k].data());
  ASSERT_TRUE(reference.Evaluate(p.data(), ra.data(), pa.data()));
  ASSERT_TRUE(cost.Evaluate(p.data(), rb.data(), pb.data()));
  for (int i = 0; i < m; ++i) EXPECT_NEAR(ra[i], rb[i], 1e-12 * (1.0 + std::abs(ra[i])));
  std::vector<double> r_only(m);  // the residual-only path (no Jacobians asked)
  ASSERT_TRUE(cost.Evaluate(p.data(), r_only.data(), nullptr));
  for (int i = 0; i < m; ++i) EXPECT_NEAR(ra[i], r_only[i], 1e-12 * (1.0 + std::abs(ra[i])));
  const std::unique_ptr<ceres::Manifold> manifold(NewRotationManifold());
  using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  std::vector<RowMajor> ta, tb;
  double scale = 1e-12;
  for (size_t k = 0; k < ja.size(); ++k) {
    const int n = static_cast<int>(blocks->values[k].size());
    RowMajor a = Eigen::Map<RowMajor>(ja[k].data(), m, n), b = Eigen::Map<RowMajor>(jb[k].data(), m, n);
    if (rotation[k]) {
      RowMajor plus(4, 3);
      ASSERT_TRUE(manifold->PlusJacobian(p[k], plus.data()));
      a = (a * plus).eval(), b = (b * plus).eval();
    }
    scale = std::max(scale, a.cwiseAbs().maxCoeff());
    ta.push_back(a), tb.push_back(b);
  }
  for (size_t k = 0; k < ta.size(); ++k) {
    for (Eigen::Index i = 0; i < ta[k].size(); ++i) {
      EXPECT_NEAR(ta[k].data()[i], tb[k].data()[i], kTolerance * scale) << "block " << k << " entry " << i;
    }
  }
}

// Pose knots around a trajectory near the target: rotations within 0.3 rad of each other,
// positions near (0.3, 0.3, -1) m.
template <int N>
void AddPoseKnots(int n, std::mt19937* rng, Blocks* blocks) {
  const Eigen::Quaterniond base = RandomRotation(rng, 1.0);
  for (int j = 0; j < n; ++j) blocks->AddQuaternion(RandomRotation(rng, 0.1) * base);
  for (int j = 0; j < n; ++j) {
    Eigen::VectorXd p = RandomVector(rng, 3, 0.01);
    p += Eigen::Vector3d(0.3, 0.3, -1.0);
    blocks->AddVector(p);
  }
}

// ImuRowsCost's gyro and accel halves: exactly ImuCost's rows 0-2 and 3-5 in the blocks each
// holds, and the blocks it leaves out have zero Jacobians in those rows.
template <int N>
void ExpectRowsAgree(const ImuFunctor<N>& f, Blocks* blocks) {
  const ImuCost<N> full(f);
  const std::vector<double*> p = blocks->pointers();
  const int nb = static_cast<int>(p.size());
  std::vector<std::vector<double>> jf(nb);
  std::vector<double*> pf;
  for (int b = 0; b < nb; ++b) jf[b].resize(6 * blocks->values[b].size()), pf.push_back(jf[b].data());
  double rf[6];
  ASSERT_TRUE(full.Evaluate(p.data(), rf, pf.data()));
  for (const bool accel : {false, true}) {
    const ImuRowsCost<N> half(f, accel);
    const int row0 = accel ? 3 : 0;
    std::vector<const double*> ph;
    std::vector<std::vector<double>> jh;
    std::vector<double*> pj;
    std::vector<int> which;
    for (int b = 0; b < nb; ++b) {
      const int n = static_cast<int>(blocks->values[b].size());
      if (!ImuRowsCost<N>::Holds(b, accel)) {
        for (int i = 0; i < 3 * n; ++i) EXPECT_EQ(jf[b][row0 * n + i], 0.0) << "block " << b << " left out";
        continue;
      }
      ph.push_back(p[b]), which.push_back(b), jh.emplace_back(3 * n);
    }
    for (auto& j : jh) pj.push_back(j.data());
    ASSERT_EQ(half.parameter_block_sizes().size(), ph.size());
    double rh[3];
    ASSERT_TRUE(half.Evaluate(ph.data(), rh, pj.data()));
    for (int i = 0; i < 3; ++i) EXPECT_EQ(rh[i], rf[row0 + i]);
    for (size_t k = 0; k < which.size(); ++k) {
      const int n = static_cast<int>(blocks->values[which[k]].size());
      for (int i = 0; i < 3 * n; ++i) EXPECT_EQ(jh[k][i], jf[which[k]][row0 * n + i]) << "block " << which[k];
    }
  }
}

template <int N>
void CheckImuFunctor(bool with_intrinsics, unsigned seed) {
  std::mt19937 rng(seed);
  ImuFunctor<N> f;
  f.u = 0.37;
  f.inv_dt = 1.0 / 0.02;
  f.ub = 0.61;
  f.inv_dtb = 1.0;
  f.gyro = RandomVector(&rng, 3, 0.5);
  f.accel = RandomVector(&rng, 3, 1.0) + Eigen::Vector3d(0, 0, 9.8);
  f.inv_sigma_g = 1.0 / 0.0024;
  f.inv_sigma_a = 1.0 / 0.028;
  f.with_intrinsics = with_intrinsics;
  Blocks b;
  AddPoseKnots<N>(N, &rng, &b);
  for (int j = 0; j < 2 * kBiasOrder; ++j) b.AddVector(RandomVector(&rng, 3, 0.01));
  b.AddQuaternion(RandomRotation(&rng, 0.2));
  b.AddVector(Eigen::VectorXd::Constant(1, 9.81));
  if (with_intrinsics) {
    b.AddVector(RandomVector(&rng, imu::NumMatrixParams(kShapes.gyro), 0.003) +
                Eigen::Map<const Eigen::VectorXd>(imu::IdentityParams(kShapes.gyro).data(),
                                                  imu::NumMatrixParams(kShapes.gyro)));
    b.AddVector(RandomVector(&rng, imu::NumMatrixParams(kShapes.accel), 0.003) +
                Eigen::Map<const Eigen::VectorXd>(imu::IdentityParams(kShapes.accel).data(),
                                                  imu::NumMatrixParams(kShapes.accel)));
    b.AddVector(Eigen::VectorXd::Constant(1, 1.01));
  }
  ExpectJacobiansAgree(f, 6, &b, /*tolerance=*/1e-4);
  ceres::DynamicAutoDiffCostFunction<ImuFunctor<N>, 25> ad(new ImuFunctor<N>(f));
  for (const auto& v : b.values) ad.AddParameterBlock(static_cast<int>(v.size()));
  ad.SetNumResiduals(6);
  std::vector<bool> rotation(b.values.size(), false);
  for (int j = 0; j < N; ++j) rotation[j] = true;
  ExpectCostsAgree(ad, ImuCost<N>(f), rotation, &b);
  ExpectRowsAgree<N>(f, &b);
}

TEST(CameraImuResiduals, ImuFunctorJacobians) {
  CheckImuFunctor<4>(false, 1);
  CheckImuFunctor<4>(true, 2);
  CheckImuFunctor<6>(false, 3);
  CheckImuFunctor<6>(true, 4);
}

// The geometry of a frame at camera time 0.213 s on a 20 ms grid, shifted by a 3 ms offset.
template <int N>
FrameGeometry<N> MakeGeometry(std::mt19937* rng, Blocks* b) {
  FrameGeometry<N> g;
  g.grid.t0 = 0.0;
  g.grid.dt = 0.02;
  g.grid.num_knots = 40;
  g.t_cam = 0.213;
  const double offset = 0.003;
  int seg;
  double u;
  EXPECT_TRUE(g.grid.Locate(g.t_cam + offset, N, &seg, &u));
  g.first_knot = seg - kSegmentMargin;
  g.ref_from_cam = Rigid3d(RandomRotation(rng, 0.05), Eigen::Vector3d(0.11, 0.0, 0.002));
  AddPoseKnots<N>(FrameGeometry<N>::kKnots, rng, b);
  b->AddQuaternion(RandomRotation(rng, 1.0));
  b->AddVector(Eigen::Vector3d(-0.02, -0.06, 0.01));
  b->AddVector(Eigen::VectorXd::Constant(1, offset));
  return g;
}

template <int N>
void CheckFrameFunctors(unsigned seed) {
  std::mt19937 rng(seed);
  {
    Blocks b;
    FramePoseFunctor<N> f;
    static_cast<FrameGeometry<N>&>(f) = MakeGeometry<N>(&rng, &b);
    f.q_hat = RandomRotation(&rng, 1.0);
    f.t_hat = Eigen::Vector3d(0.1, -0.2, 1.0);
    const Eigen::Matrix<double, 6, 6> A = Eigen::Matrix<double, 6, 6>::Random();
    f.Lt = A + 3.0 * Eigen::Matrix<double, 6, 6>::Identity();
    ExpectJacobiansAgree(f, 6, &b, /*tolerance=*/1e-4);
    ceres::DynamicAutoDiffCostFunction<FramePoseFunctor<N>, 25> ad(new FramePoseFunctor<N>(f));
    for (const auto& v : b.values) ad.AddParameterBlock(static_cast<int>(v.size()));
    ad.SetNumResiduals(6);
    std::vector<bool> rotation(b.values.size(), false);
    for (int j = 0; j < FrameGeometry<N>::kKnots; ++j) rotation[j] = true;
    rotation[2 * FrameGeometry<N>::kKnots] = true;  // ref_R_body
    ExpectCostsAgree(ad, FramePoseCost<N>(f), rotation, &b);
  }
  {
    Blocks b;
    FrameCornersFunctor<N> f;
    static_cast<FrameGeometry<N>&>(f) = MakeGeometry<N>(&rng, &b);
    f.model.width = 752;
    f.model.height = 480;
    f.model.params = {458.654,     457.296,    367.215,    248.375,
                      -0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
    // Target points in front of the camera: the camera looks along +z at points 1 m away, so
    // the points are placed through the geometry's own pose at the blocks' values.
    Quat<double> q;
    Vec3<double> t;
    const std::vector<double*> p = b.pointers();
    ASSERT_TRUE(f.CamFromWorld(p.data(), &q, &t));
    std::vector<Eigen::Vector3d> points;
    std::vector<Eigen::Vector2d> uv;
    for (int k = 0; k < 4; ++k) {
      const Eigen::Vector3d x_cam(0.1 * k - 0.15, 0.05 * k - 0.1, 1.0);
      points.push_back(q.conjugate() * (x_cam - t));
      uv.emplace_back(360.0 + k, 250.0 - k);
    }
    f.points = &points;
    f.uv = &uv;
    f.inv_sigma = 1.0 / 0.3;
    ExpectJacobiansAgree(f, 8, &b, /*tolerance=*/1e-4);
  }
}

TEST(CameraImuResiduals, FrameFunctorJacobians) {
  CheckFrameFunctors<4>(5);
  CheckFrameFunctors<6>(6);
}

TEST(CameraImuResiduals, BiasWalkFunctorJacobians) {
  ceres::AutoDiffCostFunction<BiasWalkFunctor, 3, 3, 3> ad(new BiasWalkFunctor{2.0});
  const double a[3] = {0.1, -0.2, 0.3}, b[3] = {0.15, -0.1, 0.2};
  const double* p[2] = {a, b};
  double r[3], ja[9], jb[9];
  double* j[2] = {ja, jb};
  ASSERT_TRUE(ad.Evaluate(p, r, j));
  for (int i = 0; i < 3; ++i) {
    EXPECT_DOUBLE_EQ(r[i], 2.0 * (b[i] - a[i]));
    for (int k = 0; k < 3; ++k) {
      EXPECT_DOUBLE_EQ(ja[3 * i + k], i == k ? -2.0 : 0.0);
      EXPECT_DOUBLE_EQ(jb[3 * i + k], i == k ? 2.0 : 0.0);
    }
  }
}

}  // namespace
}  // namespace eurocalib::solvers::camera_imu_internal
