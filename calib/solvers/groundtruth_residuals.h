// Ground-truth alignment: the tracker residuals and the clock-offset model (internal to
// groundtruth_alignment.cc; the model is stated in groundtruth_alignment.h).
//
// A tracker sample j, stamped t_j on the tracker clock, happened at t_body = t_j + offset(t_j)
// on the IMU clock. It is tied to the state k at the IMU stamp nearest that instant and compared
// with the body pose propagated from t_k by tau = t_j + offset(t_j) - t_k (a fraction of a sample):
//   pose tracker:      r_p = (p_RB(tau) + R_RB(tau) t_BS - p_RS) / sigma_p
//                      r_R = Log(R_RS^T R_RB(tau) R_BS) / sigma_R
//   position tracker:  r_p = (p_RB(tau) + R_RB(tau) t_BS - p_RS) / sigma_p
// The propagation over tau uses the raw bias-corrected rates even when the IMU matrices are
// estimated: over half a sample a 1 % scale error moves the pose by well under the tracker noise
// (3 rad/s * 2.5 ms * 1 % = 8e-5 rad against a 5e-3 rad prior), and leaving the matrices out
// keeps the 6-row tracker block at its 7 parameter blocks.
// offset(t) = w_a o_a + w_b o_b: at most two offset parameters enter a sample (OffsetBasis), the
// other slot is a constant zero block.
#pragma once

#include <algorithm>
#include <cmath>
#include <type_traits>
#include <vector>

#include <ceres/autodiff_cost_function.h>
#include <ceres/sized_cost_function.h>
#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/core/manifolds.h"
#include "calib/core/so3.h"
#include "calib/imu/imu_residuals.h"
#include "calib/solvers/groundtruth_alignment.h"

namespace eurocalib::solvers::groundtruth {

struct OffsetWeights {
  int a = -1, b = -1;  // indices into the offset parameter blocks; -1 = the fixed zero block
  double wa = 0.0, wb = 0.0;
};

// Offset model evaluation: weights of the parameters at tracker time t (s since the model's t0).
struct OffsetBasis {
  OffsetModel model = OffsetModel::kLinear;
  double t_ref = 0.0;  // s since t0
  double spacing = 0.0;
  int num_params = 0;

  OffsetWeights At(double t) const {
    OffsetWeights w;
    switch (model) {
      case OffsetModel::kConstant:
        w.a = 0;
        w.wa = 1.0;
        break;
      case OffsetModel::kLinear:
        w.a = 0;
        w.wa = 1.0;
        w.b = 1;
        w.wb = t - t_ref;
        break;
      case OffsetModel::kPiecewiseLinear: {
        const double u = (t - t_ref) / spacing;
        const int j = std::clamp(static_cast<int>(std::floor(u)), 0, num_params - 2);
        const double f = u - j;  // extrapolates linearly past the last knot
        w.a = j;
        w.wa = 1.0 - f;
        w.b = j + 1;
        w.wb = f;
        break;
      }
    }
    return w;
  }
  double Eval(const std::vector<double>& x, double t) const {
    const OffsetWeights w = At(t);
    return (w.a >= 0 ? w.wa * x[w.a] : 0.0) + (w.b >= 0 ? w.wb * x[w.b] : 0.0);
  }
};

// The IMU step (calib/imu/imu_residuals.h) with |g| = g0 + dg, dg one more scalar block. g_W
// enters the step linearly, acc_W = R_mid a + g_W, so with u = g_W / |g| (the block's direction)
//   r(g0 + dg) = r(g0) - dg u [0; dt^2/2; dt; 0; 0]   (rows r_R, r_p, r_v, r_bg, r_ba)
// exactly, before whitening.
//
// What the data determine of |g|. Calibrated model: f = R^T (a_W - g_W) + b_a with a_W the
// tracker's (metric) acceleration. A change |g| -> |g| (1 + e) is e |g| R^T u in the body frame;
// only the accelerometer bias b_a could absorb it, and b_a is a slow random walk in the body frame
// while R^T u turns with every tilt: |g| is determined as far as the attitude to gravity changes
// faster than the bias may (the information grows with the tilts' variance; at a constant
// attitude it is zero and the bias takes all of it). Scale-misalignment model:
// f = M_a R^T (a_W - g_W) + b_a, and an isotropic scale s of M_a with |g| (1 + e) gives
// s (1 + e) R^T (a_W / (1 + e) - g_W): s and |g| are told apart only through a_W, whose RMS is a
// tenth of |g| on a hand-held or flying rig, so |g| is held at the option there (M_a's scale
// then carries a local gravity's ratio, 0.3 % at most).
// The tracker residuals propagate the state by tau, under half an IMU period, with the held
// |g| alone: dg tau^2 / 2 < 0.03 m/s^2 * (2.5 ms)^2 / 2 = 1e-7 m, far below tracker noise.
template <typename T>
void AddGravityMagnitude(const T* q_wg, const T* dg, double dt, Eigen::Matrix<T, 15, 1>* r) {
  const so3::Vec3<T> dgw = GravityInWorld(q_wg, 1.0) * dg[0];
  r->template segment<3>(3) -= dgw * T(0.5 * dt * dt);
  r->template segment<3>(6) -= dgw * T(dt);
}

// Blocks: q_k (4), s_k (12), q_k1 (4), s_k1 (12), world_q_gravity (4), dg (1).
class ImuStepGravity {
 public:
  ImuStepGravity(const imu::ImuStepResidual& step, double dt) : step_(step), dt_(dt) {}

  template <typename T>
  bool operator()(const T* q_k, const T* s_k, const T* q_k1, const T* s_k1, const T* q_wg, const T* dg,
                  T* residual) const {
    Eigen::Matrix<T, 15, 1> r;
    step_.Raw(q_k, s_k, q_k1, s_k1, q_wg, &r);
    AddGravityMagnitude(q_wg, dg, dt_, &r);
    step_.Whiten(r, residual);
    return true;
  }

  static ceres::CostFunction* Create(const imu::ImuStepResidual& step, double dt);

 private:
  imu::ImuStepResidual step_;
  double dt_;
};

// ImuStepGravity with analytic Jacobians (the autodiff one is its test): the solver's hot loop.
// With w = gyro - bg_k, a = accel - ba_k, R_mid = R_k Exp(w dt/2), acc = R_mid a + g,
// E = Exp(w dt)^T R_k^T R_k1, r_R = Log(E), and the left perturbations R <- Exp(d) R:
//   dr_R/dd_k1 = Jr^-1(r_R) R_k1^T,  dr_R/dd_k = -Jr^-1(r_R) R_k1^T,
//   dr_R/dbg_k = Jr^-1(r_R) (R_k^T R_k1)^T Jr(-w dt) dt   (Exp(x + y) = Exp(x) Exp(Jr(x) y)),
//   dacc/dd_k = -[R_mid a]x,  dacc/dbg_k = R_mid [a]x Jr(w dt/2) dt/2,  dacc/dba_k = -R_mid,
//   dacc/dg = I,  g = (g0 + dg) q_wg (0, 0, -1),
// r_p = p_k1 - p_k - v_k dt - acc dt^2/2, r_v = v_k1 - v_k - acc dt, and the bias rows are
// differences. A rotation block's Jacobian goes to Ceres through RotationTangentToAmbient
// (calib/core/manifolds.h), the gravity block's through GravityDirectionJacobian.
class ImuStepGravityAnalytic : public ceres::SizedCostFunction<15, 4, 12, 4, 12, 4, 1> {
 public:
  ImuStepGravityAnalytic(const imu::ImuStepResidual& step, const Eigen::Vector3d& gyro_mean,
                         const Eigen::Vector3d& accel_mean, double dt, double g0)
      : step_(step), gyro_(gyro_mean), accel_(accel_mean), dt_(dt), g0_(g0) {}

  bool Evaluate(double const* const* x, double* residuals, double** jacobians) const override {
    using Eigen::Matrix3d;
    using Eigen::Vector3d;
    Eigen::Matrix<double, 15, 1> r;
    step_.Raw(x[0], x[1], x[2], x[3], x[4], &r);
    AddGravityMagnitude(x[4], x[5], dt_, &r);
    step_.Whiten(r, residuals);
    if (jacobians == nullptr) return true;
    const Eigen::Map<const Eigen::Quaterniond> q0(x[0]), q1(x[2]), qg(x[4]);
    const Matrix3d R0 = q0.toRotationMatrix(), R1 = q1.toRotationMatrix();
    const Vector3d w = gyro_ - Eigen::Map<const Vector3d>(x[1] + 6);
    const Vector3d a = accel_ - Eigen::Map<const Vector3d>(x[1] + 9);
    const double dt = dt_;
    const Matrix3d R_mid = R0 * so3::Exp<double>(0.5 * dt * w).toRotationMatrix();
    const Matrix3d jr_inv = so3::RightJacobian(r.head<3>()).inverse();
    const Matrix3d dacc_dd0 = -so3::Hat<double>(R_mid * a);
    const Matrix3d dacc_dbg = R_mid * so3::Hat<double>(a) * so3::RightJacobian(0.5 * dt * w) * (0.5 * dt);
    const double h = 0.5 * dt * dt;
    // Unwhitened tangent Jacobians j (rotation blocks 15 x 3, states 15 x 12, gravity 15 x 3
    // (d r / d g), |g| 15 x 1) enter whitened, W j. Rows 9-14 (the biases) and most of the
    // position-velocity rows are identities, so W j is mostly columns of W: only the rows of j
    // that are not are multiplied out (coefficient-based: at these sizes Eigen's blocked GEMM
    // spends more on packing than on the products).
    const Eigen::Matrix<double, 15, 15>& W = step_.sqrt_information();
    const auto w_p = W.middleCols<3>(3), w_v = W.middleCols<3>(6);  // rows 3-5, 6-8
    const Matrix3d I = Matrix3d::Identity();
    Eigen::Matrix<double, 9, 3> j_q0;  // rows 0-8 of d r / d d_k (the rest zero)
    const Matrix3d r_q1 = jr_inv * R1.transpose();
    j_q0 << -r_q1, -h * dacc_dd0, -dt * dacc_dd0;
    Eigen::Matrix<double, 9, 12> j_s0 =
        Eigen::Matrix<double, 9, 12>::Zero();  // rows 0-8; rows 9-14: -I on the biases
    j_s0.block<3, 3>(3, 0) = -I;
    j_s0.block<3, 3>(3, 3) = -dt * I;
    j_s0.block<3, 3>(6, 3) = -I;
    j_s0.block<3, 3>(0, 6) = jr_inv * (R0.transpose() * R1).transpose() * so3::RightJacobian(-dt * w) * dt;
    j_s0.block<3, 3>(3, 6) = -h * dacc_dbg;
    j_s0.block<3, 3>(6, 6) = -dt * dacc_dbg;
    j_s0.block<3, 3>(3, 9) = h * R_mid;
    j_s0.block<3, 3>(6, 9) = dt * R_mid;
    auto put = [](double* out, const auto& m) {
      using M = std::decay_t<decltype(m.eval())>;
      Eigen::Map<Eigen::Matrix<double, 15, M::ColsAtCompileTime, Eigen::RowMajor>> j(out);
      j = m;
    };
    auto rotation = [&](const Eigen::Matrix<double, 15, 3>& wj, const Eigen::Quaterniond& q, double* out) {
      put(out, wj.lazyProduct(RotationTangentToAmbient(q)));
    };
    if (jacobians[0] != nullptr) rotation(W.leftCols<9>().lazyProduct(j_q0), q0, jacobians[0]);
    if (jacobians[1] != nullptr) {
      Eigen::Matrix<double, 15, 12> ws0 = W.leftCols<9>().lazyProduct(j_s0);
      ws0.rightCols<6>() -= W.rightCols<6>();
      put(jacobians[1], ws0);
    }
    if (jacobians[2] != nullptr) rotation(W.leftCols<3>().lazyProduct(r_q1), q1, jacobians[2]);
    if (jacobians[3] != nullptr) {  // j: I at (p, p), (v, v) and the biases
      Eigen::Matrix<double, 15, 12> ws1;
      ws1 << w_p, w_v, W.rightCols<6>();
      put(jacobians[3], ws1);
    }
    const Eigen::Matrix<double, 15, 3> wg = -h * w_p - dt * w_v;
    if (jacobians[4] != nullptr)
      put(jacobians[4], wg.lazyProduct(GravityDirectionJacobian(qg)) * (g0_ + x[5][0]));
    if (jacobians[5] != nullptr) {
      const Eigen::Matrix<double, 15, 1> jd = wg * (qg * Vector3d(0.0, 0.0, -1.0));
      std::copy(jd.data(), jd.data() + 15, jacobians[5]);
    }
    return true;
  }

 private:
  imu::ImuStepResidual step_;
  Eigen::Vector3d gyro_, accel_;  // the step's averages of the two samples
  double dt_, g0_;
};

// The same with the IMU matrices (shapes G, A). Blocks: as ImuStepGravity, then M_g, M_a.
template <imu::MatrixShape G, imu::MatrixShape A>
class ImuStepGravityWithMatrices {
 public:
  ImuStepGravityWithMatrices(const imu::ImuStepResidual& step, double dt) : step_(step), dt_(dt) {}

  template <typename T>
  bool operator()(const T* q_k, const T* s_k, const T* q_k1, const T* s_k1, const T* q_wg, const T* dg,
                  const T* mg, const T* ma, T* residual) const {
    static constexpr imu::ImuMatrixShapes kShapes{G, A};
    Eigen::Matrix<T, 15, 1> r;
    step_.Raw(q_k, s_k, q_k1, s_k1, q_wg, &r, &kShapes, mg, ma);
    AddGravityMagnitude(q_wg, dg, dt_, &r);
    step_.Whiten(r, residual);
    return true;
  }

  static ceres::CostFunction* Create(const imu::ImuStepResidual& step, double dt) {
    return new ceres::AutoDiffCostFunction<ImuStepGravityWithMatrices, 15, 4, 12, 4, 12, 4, 1,
                                           imu::NumMatrixParams(G), imu::NumMatrixParams(A)>(
        new ImuStepGravityWithMatrices(step, dt));
  }

 private:
  imu::ImuStepResidual step_;
  double dt_;
};

// One tracker sample's constants: its state's propagation by tau = dt0 + wa o_a + wb o_b with the
// state's IMU sample (gyro, accel) under |g| = g, the measurement (p; q for a pose tracker) and
// its whitening (inv_sp; inv_sr for a pose tracker).
struct TrackerSample {
  double dt0 = 0.0, wa = 0.0, wb = 0.0;
  Eigen::Vector3d gyro = Eigen::Vector3d::Zero(), accel = Eigen::Vector3d::Zero(),
                  p = Eigen::Vector3d::Zero();
  Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
  double g = 0.0, inv_sp = 0.0, inv_sr = 0.0;
};

// Blocks: q_k (4, world_from_body), s_k (12), world_q_gravity (4), q_bs (4, body_from_sensor),
// t_bs (3), offset a (1), offset b (1).
class TrackerPoseResidual {
 public:
  explicit TrackerPoseResidual(const TrackerSample& c) : c_(c) {}

  template <typename T>
  bool operator()(const T* q_k, const T* s_k, const T* q_wg, const T* q_bs, const T* t_bs, const T* oa,
                  const T* ob, T* r) const {
    const T tau = T(c_.dt0) + T(c_.wa) * oa[0] + T(c_.wb) * ob[0];
    Eigen::Quaternion<T> r_rb;
    so3::Vec3<T> p_rb;
    imu::PropagatePose(q_k, s_k, GravityInWorld(q_wg, c_.g), c_.gyro, c_.accel, tau, &r_rb, &p_rb);
    const Eigen::Map<const Eigen::Quaternion<T>> r_bs(q_bs);
    const Eigen::Map<const so3::Vec3<T>> t(t_bs);
    Eigen::Map<so3::Vec3<T>> rp(r), rr(r + 3);
    rp = (p_rb + r_rb * t - c_.p.cast<T>()) * T(c_.inv_sp);
    rr = so3::Log<T>(c_.q.cast<T>().conjugate() * (r_rb * r_bs)) * T(c_.inv_sr);
    return true;
  }

  // The hand-written one below (the solver's).
  static ceres::CostFunction* Create(const TrackerSample& c);

 private:
  TrackerSample c_;
};

// Blocks: q_k (4), s_k (12), world_q_gravity (4), t_bs (3), offset a (1), offset b (1).
class TrackerPositionResidual {
 public:
  explicit TrackerPositionResidual(const TrackerSample& c) : c_(c) {}

  template <typename T>
  bool operator()(const T* q_k, const T* s_k, const T* q_wg, const T* t_bs, const T* oa, const T* ob,
                  T* r) const {
    const T tau = T(c_.dt0) + T(c_.wa) * oa[0] + T(c_.wb) * ob[0];
    Eigen::Quaternion<T> r_rb;
    so3::Vec3<T> p_rb;
    imu::PropagatePose(q_k, s_k, GravityInWorld(q_wg, c_.g), c_.gyro, c_.accel, tau, &r_rb, &p_rb);
    const Eigen::Map<const so3::Vec3<T>> t(t_bs);
    Eigen::Map<so3::Vec3<T>> rp(r);
    rp = (p_rb + r_rb * t - c_.p.cast<T>()) * T(c_.inv_sp);
    return true;
  }

  static ceres::CostFunction* Create(const TrackerSample& c);  // as TrackerPoseResidual's

 private:
  TrackerSample c_;
};

// The two tracker residuals above with hand-written Jacobians (those functors, differentiated
// automatically, are their test). With w = gyro - b_g, f = accel - b_a, E = Exp(w tau),
// R = R_k E, a_W = R_k f + g_W, p = p_k + v_k tau + a_W tau^2/2, e_p = p + R t_BS - p_RS and
// e_R = Log(X), X = R_RS^T R R_BS, in the left tangents of R_k and R_BS (Exp(d) R):
//   d e_p / d R_k = -[R_k f]x tau^2/2 - [R t_BS]x,  d e_p / d p_k = I,  d e_p / d v_k = tau I,
//   d e_p / d b_g = R [t_BS]x J_r(w tau) tau  (Exp((w - d) tau) = E Exp(-J_r(w tau) tau d)),
//   d e_p / d b_a = -R_k tau^2/2,  d e_p / d g_W = tau^2/2 I,  d e_p / d t_BS = R,
//   d e_p / d tau = v_k + a_W tau + R (w x t_BS);
// and with K = J_r(e_R)^-1 R_BS^T (a right perturbation Exp(u) of X moves e_R by J_r(e_R)^-1 u):
//   d e_R / d R_k = K R^T  (Exp(d) R = R Exp(R^T d)),  d e_R / d b_g = -K J_r(w tau) tau,
//   d e_R / d R_BS = K,  d e_R / d tau = K w.
// The offsets enter through tau = dt0 + w_a o_a + w_b o_b.
template <bool kPose>
class TrackerResidualAnalytic
    : public std::conditional_t<kPose, ceres::SizedCostFunction<6, 4, 12, 4, 4, 3, 1, 1>,
                                ceres::SizedCostFunction<3, 4, 12, 4, 3, 1, 1>> {
 public:
  explicit TrackerResidualAnalytic(const TrackerSample& c) : c_(c) {}

  bool Evaluate(double const* const* x, double* residuals, double** jacobians) const override;

 private:
  TrackerSample c_;
};

}  // namespace eurocalib::solvers::groundtruth
