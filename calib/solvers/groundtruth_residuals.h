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
#include <vector>

#include <ceres/autodiff_cost_function.h>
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

// Blocks: q_k (4, world_from_body), s_k (12), world_q_gravity (4), q_bs (4, body_from_sensor),
// t_bs (3), offset a (1), offset b (1).
class TrackerPoseResidual {
 public:
  TrackerPoseResidual(double dt0, const OffsetWeights& w, const Eigen::Vector3d& gyro,
                      const Eigen::Vector3d& accel, const Eigen::Vector3d& p, const Eigen::Quaterniond& q,
                      double g, double inv_sp, double inv_sr)
      : dt0_(dt0),
        wa_(w.wa),
        wb_(w.wb),
        gyro_(gyro),
        accel_(accel),
        p_(p),
        q_(q),
        g_(g),
        inv_sp_(inv_sp),
        inv_sr_(inv_sr) {}

  template <typename T>
  bool operator()(const T* q_k, const T* s_k, const T* q_wg, const T* q_bs, const T* t_bs, const T* oa,
                  const T* ob, T* r) const {
    const T tau = T(dt0_) + T(wa_) * oa[0] + T(wb_) * ob[0];
    Eigen::Quaternion<T> r_rb;
    so3::Vec3<T> p_rb;
    imu::PropagatePose(q_k, s_k, GravityInWorld(q_wg, g_), gyro_, accel_, tau, &r_rb, &p_rb);
    const Eigen::Map<const Eigen::Quaternion<T>> r_bs(q_bs);
    const Eigen::Map<const so3::Vec3<T>> t(t_bs);
    Eigen::Map<so3::Vec3<T>> rp(r), rr(r + 3);
    rp = (p_rb + r_rb * t - p_.cast<T>()) * T(inv_sp_);
    rr = so3::Log<T>(q_.cast<T>().conjugate() * (r_rb * r_bs)) * T(inv_sr_);
    return true;
  }

  static ceres::CostFunction* Create(double dt0, const OffsetWeights& w, const Eigen::Vector3d& gyro,
                                     const Eigen::Vector3d& accel, const Eigen::Vector3d& p,
                                     const Eigen::Quaterniond& q, double g, double inv_sp, double inv_sr) {
    return new ceres::AutoDiffCostFunction<TrackerPoseResidual, 6, 4, 12, 4, 4, 3, 1, 1>(
        new TrackerPoseResidual(dt0, w, gyro, accel, p, q, g, inv_sp, inv_sr));
  }

 private:
  double dt0_, wa_, wb_;
  Eigen::Vector3d gyro_, accel_, p_;
  Eigen::Quaterniond q_;
  double g_, inv_sp_, inv_sr_;
};

// Blocks: q_k (4), s_k (12), world_q_gravity (4), t_bs (3), offset a (1), offset b (1).
class TrackerPositionResidual {
 public:
  TrackerPositionResidual(double dt0, const OffsetWeights& w, const Eigen::Vector3d& gyro,
                          const Eigen::Vector3d& accel, const Eigen::Vector3d& p, double g, double inv_sp)
      : dt0_(dt0), wa_(w.wa), wb_(w.wb), gyro_(gyro), accel_(accel), p_(p), g_(g), inv_sp_(inv_sp) {}

  template <typename T>
  bool operator()(const T* q_k, const T* s_k, const T* q_wg, const T* t_bs, const T* oa, const T* ob,
                  T* r) const {
    const T tau = T(dt0_) + T(wa_) * oa[0] + T(wb_) * ob[0];
    Eigen::Quaternion<T> r_rb;
    so3::Vec3<T> p_rb;
    imu::PropagatePose(q_k, s_k, GravityInWorld(q_wg, g_), gyro_, accel_, tau, &r_rb, &p_rb);
    const Eigen::Map<const so3::Vec3<T>> t(t_bs);
    Eigen::Map<so3::Vec3<T>> rp(r);
    rp = (p_rb + r_rb * t - p_.cast<T>()) * T(inv_sp_);
    return true;
  }

  static ceres::CostFunction* Create(double dt0, const OffsetWeights& w, const Eigen::Vector3d& gyro,
                                     const Eigen::Vector3d& accel, const Eigen::Vector3d& p, double g,
                                     double inv_sp) {
    return new ceres::AutoDiffCostFunction<TrackerPositionResidual, 3, 4, 12, 4, 3, 1, 1>(
        new TrackerPositionResidual(dt0, w, gyro, accel, p, g, inv_sp));
  }

 private:
  double dt0_, wa_, wb_;
  Eigen::Vector3d gyro_, accel_, p_;
  double g_, inv_sp_;
};

}  // namespace eurocalib::solvers::groundtruth
