// The cost functions of groundtruth_residuals.h, instantiated here once rather than in every file
// that includes the header (each instantiation costs seconds of compile time).
#include "calib/solvers/groundtruth_residuals.h"

namespace eurocalib::solvers::groundtruth {

ceres::CostFunction* ImuStepGravity::Create(const imu::ImuStepResidual& step, double dt) {
  return new ceres::AutoDiffCostFunction<ImuStepGravity, 15, 4, 12, 4, 12, 4, 1>(
      new ImuStepGravity(step, dt));
}

ceres::CostFunction* TrackerPoseResidual::Create(const TrackerSample& c) {
  return new TrackerResidualAnalytic<true>(c);
}

ceres::CostFunction* TrackerPositionResidual::Create(const TrackerSample& c) {
  return new TrackerResidualAnalytic<false>(c);
}

template <bool kPose>
bool TrackerResidualAnalytic<kPose>::Evaluate(double const* const* x, double* residuals,
                                              double** jacobians) const {
  using Eigen::Matrix3d;
  using Eigen::Vector3d;
  constexpr int kRows = kPose ? 6 : 3;
  constexpr int kT = kPose ? 4 : 3;  // the t_BS block; the two offsets follow it
  const double tau = c_.dt0 + c_.wa * x[kT + 1][0] + c_.wb * x[kT + 2][0];
  const Vector3d g_w = GravityInWorld(x[2], c_.g);
  Eigen::Quaterniond q_rb;
  Vector3d p_rb;
  imu::PropagatePose(x[0], x[1], g_w, c_.gyro, c_.accel, tau, &q_rb, &p_rb);
  const Eigen::Map<const Vector3d> t_bs(x[kT]);
  Eigen::Map<Eigen::Matrix<double, kRows, 1>> r(residuals);
  r.template head<3>() = (p_rb + q_rb * t_bs - c_.p) * c_.inv_sp;
  Vector3d e_r = Vector3d::Zero();
  if constexpr (kPose) {
    const Eigen::Map<const Eigen::Quaterniond> q_bs(x[3]);
    e_r = so3::Log<double>(c_.q.conjugate() * (q_rb * q_bs));
    r.template tail<3>() = e_r * c_.inv_sr;
  }
  if (jacobians == nullptr) return true;
  const Eigen::Map<const Eigen::Quaterniond> q_k(x[0]);
  const Eigen::Map<const Vector3d> v_k(x[1] + 3), bg(x[1] + 6), ba(x[1] + 9);
  const Vector3d w = c_.gyro - bg;
  const Matrix3d R_k = q_k.toRotationMatrix(), R = q_rb.toRotationMatrix();
  const Vector3d R_t = R * t_bs;
  const Vector3d a_w = R_k * (c_.accel - ba) + g_w;
  const Matrix3d jr_w = so3::RightJacobian(w * tau);
  const double h = 0.5 * tau * tau;
  Matrix3d K = Matrix3d::Zero();
  if constexpr (kPose) {
    const Eigen::Map<const Eigen::Quaterniond> q_bs(x[3]);
    K = so3::RightJacobian(e_r).inverse() * q_bs.toRotationMatrix().transpose() * c_.inv_sr;
  }
  // Whitened tangent Jacobians, rows e_p (and e_R).
  using Rows3 = Eigen::Matrix<double, kRows, 3>;
  Rows3 j_qk = Rows3::Zero(), j_g = Rows3::Zero();
  Eigen::Matrix<double, kRows, 12> j_s = Eigen::Matrix<double, kRows, 12>::Zero();
  Eigen::Matrix<double, kRows, 1> j_tau;
  j_qk.template topRows<3>() =
      (-h * so3::Hat<double>(R_k * (c_.accel - ba)) - so3::Hat<double>(R_t)) * c_.inv_sp;
  j_s.template block<3, 3>(0, 0) = Matrix3d::Identity() * c_.inv_sp;
  j_s.template block<3, 3>(0, 3) = Matrix3d::Identity() * (tau * c_.inv_sp);
  j_s.template block<3, 3>(0, 6) = R * so3::Hat<double>(Vector3d(t_bs)) * jr_w * (tau * c_.inv_sp);
  j_s.template block<3, 3>(0, 9) = -R_k * (h * c_.inv_sp);
  j_g.template topRows<3>() = Matrix3d::Identity() * (h * c_.inv_sp);
  j_tau.template head<3>() = (v_k + a_w * tau + R * w.cross(Vector3d(t_bs))) * c_.inv_sp;
  if constexpr (kPose) {
    j_qk.template bottomRows<3>() = K * R.transpose();
    j_s.template block<3, 3>(3, 6) = -K * jr_w * tau;
    j_tau.template tail<3>() = K * w;
  }
  auto put = [](double* out, const auto& m) {  // Ceres' row-major blocks
    constexpr int kCols = std::decay_t<decltype(m.eval())>::ColsAtCompileTime;
    using Block = Eigen::Matrix<double, kRows, kCols, kCols == 1 ? Eigen::ColMajor : Eigen::RowMajor>;
    Eigen::Map<Block> j(out);
    j = m;
  };
  if (jacobians[0] != nullptr) put(jacobians[0], j_qk * RotationTangentToAmbient(q_k));
  if (jacobians[1] != nullptr) put(jacobians[1], j_s);
  if (jacobians[2] != nullptr) {
    put(jacobians[2],
        j_g * GravityDirectionJacobian(Eigen::Quaterniond(x[2][3], x[2][0], x[2][1], x[2][2])) * c_.g);
  }
  if constexpr (kPose) {
    if (jacobians[3] != nullptr) {
      Rows3 j_bs = Rows3::Zero();
      j_bs.template bottomRows<3>() = K;
      put(jacobians[3],
          j_bs * RotationTangentToAmbient(Eigen::Quaterniond(x[3][3], x[3][0], x[3][1], x[3][2])));
    }
  }
  if (jacobians[kT] != nullptr) {
    Rows3 j_t = Rows3::Zero();
    j_t.template topRows<3>() = R * c_.inv_sp;
    put(jacobians[kT], j_t);
  }
  if (jacobians[kT + 1] != nullptr) put(jacobians[kT + 1], j_tau * c_.wa);
  if (jacobians[kT + 2] != nullptr) put(jacobians[kT + 2], j_tau * c_.wb);
  return true;
}

template class TrackerResidualAnalytic<true>;
template class TrackerResidualAnalytic<false>;

}  // namespace eurocalib::solvers::groundtruth
