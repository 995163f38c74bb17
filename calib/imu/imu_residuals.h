// IMU residuals between body states at consecutive IMU samples, for Ceres (autodiff).
//
// State at IMU stamp t_k (parameter blocks):
//   q_k = world_from_body rotation, Eigen quaternion storage x y z w (EigenQuaternionManifold);
//   s_k = [p_k (3), v_k (3), bg_k (3), ba_k (3)]: body position and velocity in the world frame W,
//         gyro and accelerometer biases in the body frame B.
// Measurement model: gyro = w_WB_B + bg + n_g, accel = R_WB^T (a_W - g_W) + ba + n_a.
// Gravity: parameter block q_WG (4, x y z w), the rotation world_from_gravity frame, with
//   g_W = q_WG * (0, 0, -|g|)  (|g| fixed); GravityManifold lets only its direction move.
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
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <ceres/autodiff_manifold.h>
#include <ceres/rotation.h>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/io/sensor_yaml.h"

namespace eurocalib::imu {

template <typename T>
using Vec3 = Eigen::Matrix<T, 3, 1>;

// Exp: so(3) vector (axis * angle) -> unit quaternion. Jet-safe at zero (Ceres' branch).
template <typename T>
Eigen::Quaternion<T> ExpSo3(const Vec3<T>& w) {
  T q[4];
  ceres::AngleAxisToQuaternion(w.data(), q);
  return Eigen::Quaternion<T>(q[0], q[1], q[2], q[3]);
}

// Log: unit quaternion -> so(3) vector with angle in [0, pi] (either sign of q).
template <typename T>
Vec3<T> LogSo3(const Eigen::Quaternion<T>& q) {
  const T wxyz[4] = {q.w(), q.x(), q.y(), q.z()};
  Vec3<T> w;
  ceres::QuaternionToAngleAxis(wxyz, w.data());
  return w;
}

template <typename T>
Vec3<T> GravityInWorld(const T* q_wg, double magnitude) {
  const Eigen::Map<const Eigen::Quaternion<T>> q(q_wg);
  return q * Vec3<T>(T(0), T(0), T(-magnitude));
}

// Manifolds with a stated tangent: LeftQuaternionPlus: q [+] d = Exp(d) * q (d in the frame the
// rotation maps into, |d| = angle). GravityPlus: q [+] (dx, dy) = q * Exp(dx, dy, 0): tilts the
// gravity axis by |d| radians, never spins it about itself (2 degrees of freedom).
struct LeftQuaternionPlus {
  template <typename T>
  bool Plus(const T* x, const T* delta, T* x_plus_delta) const {
    const Eigen::Map<const Eigen::Quaternion<T>> q(x);
    Eigen::Map<Eigen::Quaternion<T>> out(x_plus_delta);
    out = ExpSo3<T>(Vec3<T>(delta[0], delta[1], delta[2])) * q;
    return true;
  }
  template <typename T>
  bool Minus(const T* y, const T* x, T* y_minus_x) const {
    const Eigen::Map<const Eigen::Quaternion<T>> qy(y), qx(x);
    Eigen::Map<Vec3<T>> out(y_minus_x);
    out = LogSo3<T>(qy * qx.conjugate());
    return true;
  }
};
struct GravityPlus {
  template <typename T>
  bool Plus(const T* x, const T* delta, T* x_plus_delta) const {
    const Eigen::Map<const Eigen::Quaternion<T>> q(x);
    Eigen::Map<Eigen::Quaternion<T>> out(x_plus_delta);
    out = q * ExpSo3<T>(Vec3<T>(delta[0], delta[1], T(0)));
    return true;
  }
  template <typename T>
  bool Minus(const T* y, const T* x, T* y_minus_x) const {
    const Eigen::Map<const Eigen::Quaternion<T>> qy(y), qx(x);
    const Vec3<T> d = LogSo3<T>(qx.conjugate() * qy);
    y_minus_x[0] = d[0];
    y_minus_x[1] = d[1];
    return true;
  }
};
ceres::Manifold* NewLeftQuaternionManifold();  // caller owns (or hands to a Problem)
ceres::Manifold* NewGravityManifold();

// Body pose at t_k + tau from the state at t_k and the IMU sample at t_k (first order in tau,
// for |tau| within a fraction of a sample period):
//   R(tau) = R_k Exp((gyro - bg) tau),  p(tau) = p_k + v_k tau + (R_k (accel - ba) + g) tau^2 / 2.
template <typename T>
void PropagatePose(const T* q_k, const T* s_k, const Vec3<T>& g, const Eigen::Vector3d& gyro,
                   const Eigen::Vector3d& accel, const T& tau, Eigen::Quaternion<T>* world_from_body,
                   Vec3<T>* p_w) {
  const Eigen::Map<const Eigen::Quaternion<T>> r_k(q_k);
  const Eigen::Map<const Vec3<T>> p_k(s_k), v_k(s_k + 3), bg(s_k + 6), ba(s_k + 9);
  const Vec3<T> w = gyro.cast<T>() - bg;
  const Vec3<T> a_w = r_k * (accel.cast<T>() - ba) + g;
  *world_from_body = r_k * ExpSo3<T>(w * tau);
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
                                     const Eigen::Vector3d& accel_k,
                                     const Eigen::Vector3d& accel_k1, double dt,
                                     double gravity_magnitude,
                                     const Eigen::Matrix<double, 15, 15>& sqrt_information) {
    return new ceres::AutoDiffCostFunction<ImuStepResidual, 15, 4, 12, 4, 12, 4>(
        new ImuStepResidual(gyro_k, gyro_k1, accel_k, accel_k1, dt, gravity_magnitude,
                            sqrt_information));
  }

  // Unwhitened residual (for reports); operator() whitens it.
  template <typename T>
  void Raw(const T* q_k, const T* s_k, const T* q_k1, const T* s_k1, const T* q_wg,
           Eigen::Matrix<T, 15, 1>* r) const {
    const Eigen::Map<const Eigen::Quaternion<T>> r_k(q_k), r_k1(q_k1);
    const Eigen::Map<const Vec3<T>> p_k(s_k), v_k(s_k + 3), bg_k(s_k + 6), ba_k(s_k + 9);
    const Eigen::Map<const Vec3<T>> p_k1(s_k1), v_k1(s_k1 + 3), bg_k1(s_k1 + 6), ba_k1(s_k1 + 9);
    const Vec3<T> g = GravityInWorld(q_wg, gravity_magnitude_);
    const T dt(dt_);
    const Vec3<T> w = gyro_.cast<T>() - bg_k;
    const Vec3<T> a = accel_.cast<T>() - ba_k;
    const Eigen::Quaternion<T> d_r = ExpSo3<T>(w * dt);
    const Eigen::Quaternion<T> r_mid = r_k * ExpSo3<T>(w * (dt * T(0.5)));
    const Vec3<T> acc_w = r_mid * a + g;
    r->template segment<3>(0) = LogSo3<T>(d_r.conjugate() * (r_k.conjugate() * r_k1));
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
    Eigen::Map<Eigen::Matrix<T, 15, 1>> out(residual);
    out = sqrt_information_.cast<T>() * r;
    return true;
  }

  const Eigen::Matrix<double, 15, 15>& sqrt_information() const { return sqrt_information_; }

 private:
  Eigen::Vector3d gyro_, accel_;
  double dt_;
  double gravity_magnitude_;
  Eigen::Matrix<double, 15, 15> sqrt_information_;
};

}  // namespace eurocalib::imu
