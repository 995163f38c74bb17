// IMU residuals between body states at consecutive IMU samples, for Ceres (autodiff).
//
// State at IMU stamp t_k (parameter blocks):
//   q_k = world_from_body rotation, Eigen quaternion storage x y z w;
//   s_k = [p_k (3), v_k (3), bg_k (3), ba_k (3)]: body position and velocity in the world frame W,
//         gyro and accelerometer biases in the body frame B.
// Measurement model: gyro = w_WB_B + bg + n_g, accel = R_WB^T (a_W - g_W) + ba + n_a.
// Gravity: parameter block q_WG (4, x y z w), the rotation world_from_gravity frame, with
//   g_W = q_WG * (0, 0, -|g|)  (|g| fixed; GravityInWorld and NewGravityManifold of
//   calib/core/manifolds.h, which lets only its direction move).
//
// One step k -> k+1 of length dt uses the midpoint rule with both samples, which is second-order
// accurate and, unlike Euler with sample k alone, does not shift the trajectory by dt/2 in time:
//   w = (gyro_k + gyro_k1)/2 - bg_k,  a = (accel_k + accel_k1)/2 - ba_k
//   dR = Exp(w dt),  R_mid = R_k Exp(w dt/2),  acc_W = R_mid a + g_W
//   r_R  = Log(dR^T R_k^T R_k1)
//   r_p  = p_k1 - p_k - v_k dt - acc_W dt^2 / 2
//   r_v  = v_k1 - v_k - acc_W dt
//   r_bg = bg_k1 - bg_k,  r_ba = ba_k1 - ba_k
// Noise: the densities of sensor.yaml act as continuous white noise over the step, so
//   cov(r_R) = sg^2 dt I, cov([r_p; r_v]) = sa^2 [[dt^3/3, dt^2/2], [dt^2/2, dt]] (x) I per axis,
//   cov(r_bg) = sbg^2 dt I, cov(r_ba) = sba^2 dt I.
// The residual is whitened by the square root of the inverse of this covariance.
// With IMU intrinsics (calib/imu/imu_intrinsics.h) the bias-corrected averages are mapped to the
// true rate and specific force first, w = M_g^-1 (gyro - bg), a = M_a^-1 (accel - ba); the
// matrices are two more parameter blocks (ImuStepResidualWithMatrices).
#pragma once

#include <ceres/autodiff_cost_function.h>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/core/manifolds.h"
#include "calib/core/so3.h"
#include "calib/imu/imu_intrinsics.h"
#include "calib/io/sensor_yaml.h"

namespace eurocalib::imu {

// Body pose at t_k + tau from the state at t_k and the IMU sample at t_k (first order in tau,
// for |tau| within a fraction of a sample period):
//   R(tau) = R_k Exp((gyro - bg) tau),  p(tau) = p_k + v_k tau + (R_k (accel - ba) + g) tau^2 / 2.
template <typename T>
void PropagatePose(const T* q_k, const T* s_k, const so3::Vec3<T>& g, const Eigen::Vector3d& gyro,
                   const Eigen::Vector3d& accel, const T& tau, Eigen::Quaternion<T>* world_from_body,
                   so3::Vec3<T>* p_w) {
  const Eigen::Map<const Eigen::Quaternion<T>> r_k(q_k);
  const Eigen::Map<const so3::Vec3<T>> p_k(s_k), v_k(s_k + 3), bg(s_k + 6), ba(s_k + 9);
  const so3::Vec3<T> w = gyro.cast<T>() - bg;
  const so3::Vec3<T> a_w = r_k * (accel.cast<T>() - ba) + g;
  *world_from_body = r_k * so3::Exp<T>(w * tau);
  *p_w = p_k + v_k * tau + a_w * (T(0.5) * tau * tau);
}

// 15 x 15 square-root information of one step (residual order r_R, r_p, r_v, r_bg, r_ba).
Eigen::Matrix<double, 15, 15> ImuStepSqrtInformation(const io::ImuNoise& noise, double dt);

class ImuStepResidual {
 public:
  static constexpr int kNumResiduals = 15;

  ImuStepResidual(const Eigen::Vector3d& gyro_k, const Eigen::Vector3d& gyro_k1,
                  const Eigen::Vector3d& accel_k, const Eigen::Vector3d& accel_k1, double dt,
                  double gravity_magnitude, const Eigen::Matrix<double, 15, 15>& sqrt_information)
      : gyro_((gyro_k + gyro_k1) / 2),
        accel_((accel_k + accel_k1) / 2),
        dt_(dt),
        gravity_magnitude_(gravity_magnitude),
        sqrt_information_(sqrt_information) {}

  // Blocks: q_k (4), s_k (12), q_k1 (4), s_k1 (12), q_wg (4).
  static ceres::CostFunction* Create(const Eigen::Vector3d& gyro_k, const Eigen::Vector3d& gyro_k1,
                                     const Eigen::Vector3d& accel_k, const Eigen::Vector3d& accel_k1,
                                     double dt, double gravity_magnitude,
                                     const Eigen::Matrix<double, 15, 15>& sqrt_information);

  // Unwhitened residual (for reports); operator() whitens it. shapes, mg, ma: the IMU matrices'
  // shapes and parameters, or null for the calibrated model.
  template <typename T>
  void Raw(const T* q_k, const T* s_k, const T* q_k1, const T* s_k1, const T* q_wg,
           Eigen::Matrix<T, 15, 1>* r, const ImuMatrixShapes* shapes = nullptr, const T* mg = nullptr,
           const T* ma = nullptr) const {
    const Eigen::Map<const Eigen::Quaternion<T>> r_k(q_k), r_k1(q_k1);
    const Eigen::Map<const so3::Vec3<T>> p_k(s_k), v_k(s_k + 3), bg_k(s_k + 6), ba_k(s_k + 9);
    const Eigen::Map<const so3::Vec3<T>> p_k1(s_k1), v_k1(s_k1 + 3), bg_k1(s_k1 + 6), ba_k1(s_k1 + 9);
    const so3::Vec3<T> g = GravityInWorld(q_wg, gravity_magnitude_);
    const T dt(dt_);
    so3::Vec3<T> w = gyro_.cast<T>() - bg_k;
    so3::Vec3<T> a = accel_.cast<T>() - ba_k;
    if (shapes != nullptr) {
      w = Uncorrect(shapes->gyro, mg, w);
      a = Uncorrect(shapes->accel, ma, a);
    }
    const Eigen::Quaternion<T> d_r = so3::Exp<T>(w * dt);
    const Eigen::Quaternion<T> r_mid = r_k * so3::Exp<T>(w * (dt * T(0.5)));
    const so3::Vec3<T> acc_w = r_mid * a + g;
    r->template segment<3>(0) = so3::Log<T>(d_r.conjugate() * (r_k.conjugate() * r_k1));
    r->template segment<3>(3) = p_k1 - p_k - v_k * dt - acc_w * (T(0.5) * dt * dt);
    r->template segment<3>(6) = v_k1 - v_k - acc_w * dt;
    r->template segment<3>(9) = bg_k1 - bg_k;
    r->template segment<3>(12) = ba_k1 - ba_k;
  }

  template <typename T>
  bool operator()(const T* q_k, const T* s_k, const T* q_k1, const T* s_k1, const T* q_wg,
                  T* residual) const {
    Eigen::Matrix<T, 15, 1> r;
    Raw(q_k, s_k, q_k1, s_k1, q_wg, &r);
    Whiten(r, residual);
    return true;
  }

  // W r over the nonzero entries of W only: W is lower triangular with 18 of its 225 entries
  // nonzero (the diagonal and each axis' p-v coupling), and the dense product of Jets was a tenth
  // of a ground-truth solve. Skipping exact zeros leaves every sum unchanged.
  template <typename T>
  void Whiten(const Eigen::Matrix<T, 15, 1>& r, T* residual) const {
    for (int i = 0; i < 15; ++i) {
      T acc(0.0);
      for (int j = 0; j < 15; ++j) {
        const double w = sqrt_information_(i, j);
        if (w != 0.0) acc += w * r[j];
      }
      residual[i] = acc;
    }
  }

  const Eigen::Matrix<double, 15, 15>& sqrt_information() const { return sqrt_information_; }

 private:
  Eigen::Vector3d gyro_, accel_;
  double dt_;
  double gravity_magnitude_;
  Eigen::Matrix<double, 15, 15> sqrt_information_;
};

// The step residual with the IMU matrices (shapes G, A) as parameter blocks.
// Blocks: q_k (4), s_k (12), q_k1 (4), s_k1 (12), q_wg (4), M_g, M_a (NumMatrixParams each).
template <MatrixShape G, MatrixShape A>
class ImuStepResidualWithMatrices {
 public:
  explicit ImuStepResidualWithMatrices(const ImuStepResidual& step) : step_(step) {}

  static ceres::CostFunction* Create(const ImuStepResidual& step) {
    return new ceres::AutoDiffCostFunction<ImuStepResidualWithMatrices, 15, 4, 12, 4, 12, 4,
                                           NumMatrixParams(G), NumMatrixParams(A)>(
        new ImuStepResidualWithMatrices(step));
  }

  template <typename T>
  bool operator()(const T* q_k, const T* s_k, const T* q_k1, const T* s_k1, const T* q_wg, const T* mg,
                  const T* ma, T* residual) const {
    static constexpr ImuMatrixShapes kShapes{G, A};
    Eigen::Matrix<T, 15, 1> r;
    step_.Raw(q_k, s_k, q_k1, s_k1, q_wg, &r, &kShapes, mg, ma);
    step_.Whiten(r, residual);
    return true;
  }

 private:
  ImuStepResidual step_;
};

}  // namespace eurocalib::imu
