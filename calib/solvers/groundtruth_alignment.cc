#include "calib/solvers/groundtruth_alignment.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include <ceres/ceres.h>
#include <Eigen/SVD>

#include "calib/core/manifolds.h"
#include "calib/core/so3.h"
#include "calib/imu/imu_noise.h"
#include "calib/imu/imu_residuals.h"

namespace eurocalib::solvers {
namespace {

using Eigen::Quaterniond;
using Eigen::Vector3d;

constexpr double kRadToDeg = 180.0 / M_PI;

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const size_t n = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + n, v.end());
  return v[n];
}

ResidualStats Stats(const std::vector<double>& abs_values) {
  ResidualStats s;
  if (abs_values.empty()) return s;
  std::vector<double> v = abs_values;
  std::sort(v.begin(), v.end());
  double ss = 0.0;
  for (double x : v) ss += x * x;
  s.rms = std::sqrt(ss / v.size());
  s.p50 = v[v.size() / 2];
  s.p95 = v[std::min(v.size() - 1, static_cast<size_t>(0.95 * v.size()))];
  s.max = v.back();
  return s;
}

// Linear interpolation of a uniformly sampled signal x(t0 + i h) at t; false outside.
bool SampleUniform(const Eigen::VectorXd& x, double t0, double h, double t, double* out) {
  const double u = (t - t0) / h;
  if (u < 0.0 || u > static_cast<double>(x.size() - 1)) return false;
  const int i = std::min(static_cast<int>(u), static_cast<int>(x.size()) - 2);
  const double f = u - i;
  *out = (1.0 - f) * x[i] + f * x[i + 1];
  return true;
}

// ---------------------------------------------------------------------------------------------
// Tracker cleaning.

struct CleanTracker {
  std::vector<double> t;        // s since t0, tracker clock
  std::vector<TimestampNs> t_ns;
  std::vector<Vector3d> p;
  std::vector<Quaterniond> q;   // sign-continuous
  std::vector<bool> gap_after;  // a dropout follows sample i
};

CleanTracker Clean(const TrackerSamples& in, TimestampNs t0, const GroundTruthOptions& opt,
                   TrackerCleaning* stats) {
  const bool pose = opt.tracker == TrackerKind::kPose;
  const int n = static_cast<int>(in.t_ns.size());
  stats->num_input = n;
  // 1. Strictly increasing stamps.
  std::vector<int> idx;
  idx.reserve(n);
  for (int i = 0; i < n; ++i) {
    if (!idx.empty() && in.t_ns[i] <= in.t_ns[idx.back()]) {
      ++stats->num_non_increasing;
      continue;
    }
    idx.push_back(i);
  }
  if (idx.size() < 10) throw std::invalid_argument("tracker: fewer than 10 samples with increasing stamps");
  std::vector<double> gaps;
  for (size_t j = 1; j < idx.size(); ++j) gaps.push_back((in.t_ns[idx[j]] - in.t_ns[idx[j - 1]]) * 1e-9);
  const double nominal = Median(gaps);
  stats->nominal_period_s = nominal;

  auto quat = [&](int i) {
    const auto& r = in.orientation_wxyz.row(i);
    return Quaterniond(r[0], r[1], r[2], r[3]).normalized();
  };
  // 2. Implausible jumps relative to the last accepted sample. A run of rejections longer than
  // reset_after means the last accepted sample was itself the outlier: restart from the run.
  const int reset_after = std::max(5, static_cast<int>(std::lround(0.2 / nominal)));
  std::vector<int> keep;
  keep.reserve(idx.size());
  size_t j = 0;
  while (j < idx.size()) {
    if (keep.empty()) {
      keep.push_back(idx[j++]);
      continue;
    }
    const int g = keep.back(), i = idx[j];
    const double dt = (in.t_ns[i] - in.t_ns[g]) * 1e-9;
    bool ok = (in.position.row(i) - in.position.row(g)).norm() <=
              opt.max_tracker_speed_m_s * dt + 0.02;
    if (pose) ok = ok && quat(i).angularDistance(quat(g)) <= opt.max_tracker_rate_rad_s * dt + 0.05;
    if (ok) {
      keep.push_back(i);
      ++j;
      continue;
    }
    // Count the run of rejections starting at j.
    size_t k = j;
    while (k < idx.size() && k - j < static_cast<size_t>(reset_after)) {
      const int ii = idx[k];
      const double dtt = (in.t_ns[ii] - in.t_ns[g]) * 1e-9;
      bool okk = (in.position.row(ii) - in.position.row(g)).norm() <=
                 opt.max_tracker_speed_m_s * dtt + 0.02;
      if (pose) okk = okk && quat(ii).angularDistance(quat(g)) <= opt.max_tracker_rate_rad_s * dtt + 0.05;
      if (okk) break;
      ++k;
    }
    if (k - j >= static_cast<size_t>(reset_after)) {
      // The accepted sample g was the odd one out: drop it and restart from sample j.
      keep.pop_back();
      ++stats->num_jump_outliers;
      keep.push_back(idx[j++]);
    } else {
      stats->num_jump_outliers += static_cast<int>(k - j);
      j = k;
    }
  }

  CleanTracker out;
  for (int i : keep) {
    out.t_ns.push_back(in.t_ns[i]);
    out.t.push_back(SecondsSince(in.t_ns[i], t0));
    out.p.push_back(in.position.row(i).transpose());
    Quaterniond q = pose ? quat(i) : Quaterniond::Identity();
    if (!out.q.empty() && out.q.back().dot(q) < 0.0) q.coeffs() *= -1.0;
    out.q.push_back(q);
  }
  // 3. Dropouts and irregular stamps, counted on the stream as recorded (increasing stamps);
  // gap_after marks gaps of the cleaned stream that the rate signals must not bridge.
  out.gap_after.assign(out.t.size(), false);
  for (size_t i = 1; i < out.t.size(); ++i) {
    if (out.t[i] - out.t[i - 1] > opt.dropout_factor * nominal) out.gap_after[i - 1] = true;
  }
  std::vector<double> jitter;
  for (double gap : gaps) {
    if (gap > opt.dropout_factor * nominal) {
      ++stats->num_dropouts;
      stats->dropout_total_s += gap - nominal;
      stats->longest_dropout_s = std::max(stats->longest_dropout_s, gap);
    } else {
      if (std::abs(gap - nominal) > opt.irregular_fraction * nominal) ++stats->num_irregular;
      jitter.push_back(std::abs(gap - nominal));
    }
  }
  stats->stamp_jitter_s = 1.4826 * Median(jitter);
  return out;
}

// Orientation and position of the tracker at time t (tracker clock, s since t0) by slerp / lerp.
struct TrackerInterp {
  const CleanTracker& tr;
  int Find(double t) const {  // index i with t[i] <= t < t[i+1], clamped
    auto it = std::upper_bound(tr.t.begin(), tr.t.end(), t);
    int i = static_cast<int>(it - tr.t.begin()) - 1;
    return std::clamp(i, 0, static_cast<int>(tr.t.size()) - 2);
  }
  void At(double t, Quaterniond* q, Vector3d* p) const {
    const int i = Find(t);
    const double f = std::clamp((t - tr.t[i]) / (tr.t[i + 1] - tr.t[i]), 0.0, 1.0);
    *q = tr.q[i].slerp(f, tr.q[i + 1]);
    *p = (1.0 - f) * tr.p[i] + f * tr.p[i + 1];
  }
};

// ---------------------------------------------------------------------------------------------
// Smoothed signals for the offset search, on uniform grids of step h.

struct Signals {
  double h = 0.005;
  // IMU grid (IMU clock).
  double imu_t0 = 0.0;
  Eigen::MatrixX3d gyro, accel;  // smoothed
  Eigen::VectorXd imu_norm;      // |gyro| (pose) or |accel|^2 (position)
  // Tracker grid (tracker clock).
  double trk_t0 = 0.0;
  Eigen::MatrixX3d trk_vec;      // smoothed w_S (pose) or a_R (position)
  Eigen::VectorXd trk_norm;      // |w_S| (pose)
  std::vector<bool> trk_valid;
};

Eigen::MatrixX3d ResampleImu(const ImuSamples& imu, TimestampNs t0, const Eigen::MatrixX3d& x,
                             double grid_t0, double h, int n) {
  Eigen::MatrixX3d out(n, 3);
  int k = 0;
  const int m = static_cast<int>(imu.t_ns.size());
  for (int i = 0; i < n; ++i) {
    const double t = grid_t0 + i * h;
    while (k + 2 < m && SecondsSince(imu.t_ns[k + 1], t0) <= t) ++k;
    const double ta = SecondsSince(imu.t_ns[k], t0), tb = SecondsSince(imu.t_ns[k + 1], t0);
    const double f = std::clamp((t - ta) / (tb - ta), 0.0, 1.0);
    out.row(i) = (1.0 - f) * x.row(k) + f * x.row(k + 1);
  }
  return out;
}

Eigen::MatrixX3d SmoothColumns(const Eigen::MatrixX3d& x, double sigma_samples) {
  Eigen::MatrixX3d out(x.rows(), 3);
  for (int c = 0; c < 3; ++c) out.col(c) = GaussianSmooth(x.col(c), sigma_samples);
  return out;
}

Signals MakeSignals(const ImuSamples& imu, TimestampNs t0, const CleanTracker& tr, bool pose,
                    double smoothing_s) {
  Signals s;
  std::vector<double> dts;
  for (size_t i = 1; i < imu.t_ns.size(); ++i) dts.push_back((imu.t_ns[i] - imu.t_ns[i - 1]) * 1e-9);
  s.h = Median(dts);
  const double sigma = smoothing_s / s.h;
  s.imu_t0 = 0.0;
  const double imu_t1 = SecondsSince(imu.t_ns.back(), t0);
  const int n_imu = static_cast<int>(std::floor(imu_t1 / s.h)) + 1;
  s.gyro = SmoothColumns(ResampleImu(imu, t0, imu.gyro, 0.0, s.h, n_imu), sigma);
  s.accel = SmoothColumns(ResampleImu(imu, t0, imu.accel, 0.0, s.h, n_imu), sigma);
  s.imu_norm.resize(n_imu);
  for (int i = 0; i < n_imu; ++i) {
    s.imu_norm[i] = pose ? s.gyro.row(i).norm() : s.accel.row(i).squaredNorm();
  }

  s.trk_t0 = tr.t.front();
  const int n_trk = static_cast<int>(std::floor((tr.t.back() - tr.t.front()) / s.h)) + 1;
  Eigen::MatrixX3d raw(n_trk, 3);
  s.trk_valid.assign(n_trk, true);
  if (pose) {
    // Angular rate in S at interval midpoints, w_S = Log(q_i^-1 q_i+1) / dt, then resampled.
    std::vector<double> tm;
    std::vector<Vector3d> wm;
    std::vector<bool> gap;
    for (size_t i = 0; i + 1 < tr.t.size(); ++i) {
      const double dt = tr.t[i + 1] - tr.t[i];
      tm.push_back(0.5 * (tr.t[i] + tr.t[i + 1]));
      wm.push_back(so3::Log<double>(tr.q[i].conjugate() * tr.q[i + 1]) / dt);
      gap.push_back(tr.gap_after[i]);
    }
    size_t k = 0;
    for (int i = 0; i < n_trk; ++i) {
      const double t = s.trk_t0 + i * s.h;
      while (k + 2 < tm.size() && tm[k + 1] <= t) ++k;
      const double f = std::clamp((t - tm[k]) / (tm[k + 1] - tm[k]), 0.0, 1.0);
      raw.row(i) = ((1.0 - f) * wm[k] + f * wm[k + 1]).transpose();
      if (gap[k] || gap[k + 1]) s.trk_valid[i] = false;
    }
    s.trk_vec = SmoothColumns(raw, sigma);
  } else {
    // Position resampled, smoothed, then differentiated twice (central differences).
    TrackerInterp interp{tr};
    for (int i = 0; i < n_trk; ++i) {
      const double t = s.trk_t0 + i * s.h;
      Quaterniond q;
      Vector3d p;
      interp.At(t, &q, &p);
      raw.row(i) = p.transpose();
      const int j = interp.Find(t);
      if (tr.gap_after[j]) s.trk_valid[i] = false;
    }
    const Eigen::MatrixX3d ps = SmoothColumns(raw, sigma);
    s.trk_vec = Eigen::MatrixX3d::Zero(n_trk, 3);
    for (int i = 1; i + 1 < n_trk; ++i) {
      s.trk_vec.row(i) = (ps.row(i + 1) - 2.0 * ps.row(i) + ps.row(i - 1)) / (s.h * s.h);
    }
    if (n_trk > 0) s.trk_valid[0] = s.trk_valid[n_trk - 1] = false;
  }
  // Samples within 3 sigma of a gap see the gap through the smoothing kernel.
  std::vector<bool> valid = s.trk_valid;
  const int reach = static_cast<int>(std::ceil(3 * sigma)) + 1;
  for (int i = 0; i < n_trk; ++i) {
    if (!s.trk_valid[i]) {
      for (int d = -reach; d <= reach; ++d) {
        if (i + d >= 0 && i + d < n_trk) valid[i + d] = false;
      }
    }
  }
  for (int d = 0; d < std::min(reach, n_trk); ++d) valid[d] = valid[n_trk - 1 - d] = false;
  s.trk_valid = valid;
  s.trk_norm.resize(n_trk);
  for (int i = 0; i < n_trk; ++i) s.trk_norm[i] = s.trk_vec.row(i).norm();
  return s;
}

// Score of one lag (t_imu = t_tracker + lag). Pose: Pearson correlation of |w_B| and |w_S|.
// Position: fit of |f_B|^2 - |a_R|^2 = |g|^2 - 2 g.a_R for an unknown gravity g (f_B: specific
// force measured by the accelerometer, a_R: tracker acceleration).
double Score(const Signals& s, bool pose, double lag) {
  const int n = static_cast<int>(s.trk_norm.size());
  if (pose) {
    double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
    int m = 0;
    for (int i = 0; i < n; i += 1) {
      if (!s.trk_valid[i]) continue;
      double y;
      if (!SampleUniform(s.imu_norm, s.imu_t0, s.h, s.trk_t0 + i * s.h + lag, &y)) continue;
      const double x = s.trk_norm[i];
      sx += x; sy += y; sxx += x * x; syy += y * y; sxy += x * y;
      ++m;
    }
    if (m < 50) return -1.0;
    const double cxx = sxx - sx * sx / m, cyy = syy - sy * sy / m, cxy = sxy - sx * sy / m;
    if (cxx <= 0 || cyy <= 0) return -1.0;
    return cxy / std::sqrt(cxx * cyy);
  }
  // y = |f_B|^2 - |a_R|^2 = |g|^2 - 2 g.a_R: regress y on [1, a_R]; score = 1 - SSR / SST(|f_B|^2),
  // normalised by a quantity that does not depend on the lag.
  Eigen::Matrix4d ata = Eigen::Matrix4d::Zero();
  Eigen::Vector4d atb = Eigen::Vector4d::Zero();
  double yy = 0, sf = 0, sff = 0;
  int m = 0;
  for (int i = 0; i < n; ++i) {
    if (!s.trk_valid[i]) continue;
    double f2;
    if (!SampleUniform(s.imu_norm, s.imu_t0, s.h, s.trk_t0 + i * s.h + lag, &f2)) continue;
    const double y = f2 - s.trk_vec.row(i).squaredNorm();
    const Eigen::Vector4d a(1.0, s.trk_vec(i, 0), s.trk_vec(i, 1), s.trk_vec(i, 2));
    ata += a * a.transpose();
    atb += a * y;
    yy += y * y;
    sf += f2; sff += f2 * f2;
    ++m;
  }
  if (m < 50) return -1.0;
  const Eigen::Vector4d x = ata.ldlt().solve(atb);
  const double sst = sff - sf * sf / m;
  const double ssr = yy - 2.0 * x.dot(atb) + x.dot(ata * x);
  return sst > 0 ? 1.0 - ssr / sst : -1.0;
}

OffsetSearch SearchOffset(const Signals& s, bool pose, const GroundTruthOptions& opt) {
  OffsetSearch r;
  const double step = opt.search_coarse_step_s;
  const int n = static_cast<int>(std::ceil(opt.search_range_s / step));
  int best = -1;
  for (int i = -n; i <= n; ++i) {
    r.coarse_lag_s.push_back(i * step);
    r.coarse_score.push_back(Score(s, pose, i * step));
    if (best < 0 || r.coarse_score.back() > r.coarse_score[best]) best = static_cast<int>(r.coarse_score.size()) - 1;
  }
  const double coarse_best = r.coarse_lag_s[best];
  // Ambiguity: the best other local maximum of the coarse curve (a periodic motion has several).
  r.second_peak_score = -1.0;
  for (size_t i = 1; i + 1 < r.coarse_lag_s.size(); ++i) {
    if (static_cast<int>(i) != best && r.coarse_score[i] >= r.coarse_score[i - 1] &&
        r.coarse_score[i] >= r.coarse_score[i + 1] && std::abs(r.coarse_lag_s[i] - coarse_best) > 2 * step) {
      r.second_peak_score = std::max(r.second_peak_score, r.coarse_score[i]);
    }
  }
  // Fine: steps of step/20 over +-2 coarse steps, then a parabola through the best three.
  const double fine = step / 20.0;
  int fbest = 0;
  for (int i = -40; i <= 40; ++i) {
    r.fine_lag_s.push_back(coarse_best + i * fine);
    r.fine_score.push_back(Score(s, pose, r.fine_lag_s.back()));
    if (r.fine_score.back() > r.fine_score[fbest]) fbest = static_cast<int>(r.fine_score.size()) - 1;
  }
  r.best_lag_s = r.fine_lag_s[fbest];
  r.best_score = r.fine_score[fbest];
  if (fbest > 0 && fbest + 1 < static_cast<int>(r.fine_score.size())) {
    const double a = r.fine_score[fbest - 1], b = r.fine_score[fbest], c = r.fine_score[fbest + 1];
    const double den = a - 2 * b + c;
    if (den < 0) r.best_lag_s += 0.5 * fine * (a - c) / den;
  }
  return r;
}

// Matched angular rates at a lag: rows of w_B (smoothed gyro) and w_S (smoothed tracker rate).
void MatchedRates(const Signals& s, double lag, std::vector<Vector3d>* wb, std::vector<Vector3d>* ws) {
  for (int i = 0; i < static_cast<int>(s.trk_norm.size()); ++i) {
    if (!s.trk_valid[i]) continue;
    const double t = s.trk_t0 + i * s.h + lag;
    Vector3d g;
    bool ok = true;
    for (int c = 0; c < 3 && ok; ++c) ok = SampleUniform(s.gyro.col(c), s.imu_t0, s.h, t, &g[c]);
    if (!ok) continue;
    wb->push_back(g);
    ws->push_back(s.trk_vec.row(i).transpose());
  }
}

// Kabsch with an additive bias: minimise sum |b_i - (R a_i + c)|^2 over R, c.
Quaterniond KabschWithBias(const std::vector<Vector3d>& b, const std::vector<Vector3d>& a, Vector3d* c) {
  Vector3d mb = Vector3d::Zero(), ma = Vector3d::Zero();
  for (size_t i = 0; i < a.size(); ++i) { mb += b[i]; ma += a[i]; }
  mb /= a.size(); ma /= a.size();
  Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
  for (size_t i = 0; i < a.size(); ++i) h += (b[i] - mb) * (a[i] - ma).transpose();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(h, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1.0 : 1.0;
  const Eigen::Matrix3d r = svd.matrixU() * d * svd.matrixV().transpose();
  *c = mb - r * ma;
  return Quaterniond(r);
}

double RateRms(const std::vector<Vector3d>& wb, const std::vector<Vector3d>& ws, const Quaterniond& r,
               const Vector3d& bias) {
  double ss = 0.0;
  for (size_t i = 0; i < wb.size(); ++i) ss += (wb[i] - bias - r * ws[i]).squaredNorm();
  return wb.empty() ? 0.0 : std::sqrt(ss / wb.size());
}

// ---------------------------------------------------------------------------------------------
// Tracker residuals (see the header comment for the model).

struct OffsetWeights {
  int a = -1, b = -1;  // indices into the offset parameter blocks; -1 = the fixed zero block
  double wa = 0.0, wb = 0.0;
};

class TrackerPoseResidual {
 public:
  TrackerPoseResidual(double dt0, const OffsetWeights& w, const Vector3d& gyro, const Vector3d& accel,
                      const Vector3d& p, const Quaterniond& q, double g, double inv_sp, double inv_sr)
      : dt0_(dt0), wa_(w.wa), wb_(w.wb), gyro_(gyro), accel_(accel), p_(p), q_(q), g_(g),
        inv_sp_(inv_sp), inv_sr_(inv_sr) {}
  // Blocks: q_k, s_k, q_wg, q_bs, t_bs, offset a, offset b.
  template <typename T>
  bool operator()(const T* q_k, const T* s_k, const T* q_wg, const T* q_bs, const T* t_bs,
                  const T* oa, const T* ob, T* r) const {
    const T tau = T(dt0_) + T(wa_) * oa[0] + T(wb_) * ob[0];
    Eigen::Quaternion<T> r_rb;
    so3::Vec3<T> p_rb;
    imu::PropagatePose(q_k, s_k, GravityInWorld(q_wg, g_), gyro_, accel_, tau, &r_rb, &p_rb);
    const Eigen::Map<const Eigen::Quaternion<T>> r_bs(q_bs);
    const Eigen::Map<const so3::Vec3<T>> t(t_bs);
    const so3::Vec3<T> p = p_rb + r_rb * t;
    const Eigen::Quaternion<T> r_rs = r_rb * r_bs;
    Eigen::Map<so3::Vec3<T>> rp(r), rr(r + 3);
    rp = (p - p_.cast<T>()) * T(inv_sp_);
    rr = so3::Log<T>(q_.cast<T>().conjugate() * r_rs) * T(inv_sr_);
    return true;
  }

 private:
  double dt0_, wa_, wb_;
  Vector3d gyro_, accel_, p_;
  Quaterniond q_;
  double g_, inv_sp_, inv_sr_;
};

class TrackerPositionResidual {
 public:
  TrackerPositionResidual(double dt0, const OffsetWeights& w, const Vector3d& gyro,
                          const Vector3d& accel, const Vector3d& p, double g, double inv_sp)
      : dt0_(dt0), wa_(w.wa), wb_(w.wb), gyro_(gyro), accel_(accel), p_(p), g_(g), inv_sp_(inv_sp) {}
  // Blocks: q_k, s_k, q_wg, t_bs, offset a, offset b.
  template <typename T>
  bool operator()(const T* q_k, const T* s_k, const T* q_wg, const T* t_bs, const T* oa,
                  const T* ob, T* r) const {
    const T tau = T(dt0_) + T(wa_) * oa[0] + T(wb_) * ob[0];
    Eigen::Quaternion<T> r_rb;
    so3::Vec3<T> p_rb;
    imu::PropagatePose(q_k, s_k, GravityInWorld(q_wg, g_), gyro_, accel_, tau, &r_rb, &p_rb);
    const Eigen::Map<const so3::Vec3<T>> t(t_bs);
    Eigen::Map<so3::Vec3<T>> rp(r);
    rp = (p_rb + r_rb * t - p_.cast<T>()) * T(inv_sp_);
    return true;
  }

 private:
  double dt0_, wa_, wb_;
  Vector3d gyro_, accel_, p_;
  double g_, inv_sp_;
};

// Offset model evaluation: weights of the parameters at tracker time t (s since t0).
struct OffsetBasis {
  OffsetModel model;
  double t_ref;     // s since t0
  double spacing;
  int num_params;
  OffsetWeights At(double t) const {
    OffsetWeights w;
    switch (model) {
      case OffsetModel::kConstant: w.a = 0; w.wa = 1.0; break;
      case OffsetModel::kLinear: w.a = 0; w.wa = 1.0; w.b = 1; w.wb = t - t_ref; break;
      case OffsetModel::kPiecewiseLinear: {
        const double u = (t - t_ref) / spacing;
        const int j = std::clamp(static_cast<int>(std::floor(u)), 0, num_params - 2);
        const double f = u - j;  // extrapolates linearly past the last knot
        w.a = j; w.wa = 1.0 - f; w.b = j + 1; w.wb = f;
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

}  // namespace

// ---------------------------------------------------------------------------------------------

void GroundTruthOptions::Check() const {
  auto fail = [](const std::string& m) { throw std::invalid_argument("GroundTruthOptions: " + m); };
  if (!(knot_spacing_s > 0)) fail("knot_spacing_s must be > 0");
  if (!(search_range_s >= 1.0)) fail("search_range_s must be >= 1 s");
  if (!(search_coarse_step_s > 0 && search_coarse_step_s <= 0.05)) fail("search_coarse_step_s must be in (0, 0.05] s");
  if (!(search_smoothing_s > 0 && search_smoothing_s < 0.5)) fail("search_smoothing_s must be in (0, 0.5) s");
  if (!(gravity_magnitude > 9 && gravity_magnitude < 10.5)) fail("gravity_magnitude must be in (9, 10.5) m/s^2");
  if (!(max_tracker_rate_rad_s > 0) || !(max_tracker_speed_m_s > 0)) fail("jump limits must be > 0");
  if (!(outlier_threshold > 2)) fail("outlier_threshold must be > 2 sigma");
  if (!(dropout_factor > 1)) fail("dropout_factor must be > 1");
  if (!(irregular_fraction > 0 && irregular_fraction < dropout_factor - 1)) fail("irregular_fraction must be in (0, dropout_factor - 1)");
  if (max_iterations < 1) fail("max_iterations must be >= 1");
  if (num_threads < 1) fail("num_threads must be >= 1");
  if (!(tracker_position_sigma_m > 0) || !(tracker_rotation_sigma_rad > 0)) fail("tracker sigmas must be > 0");
}

Eigen::VectorXd GaussianSmooth(const Eigen::VectorXd& x, double sigma_samples) {
  const int n = static_cast<int>(x.size());
  if (sigma_samples <= 0.0 || n == 0) return x;
  const int r = static_cast<int>(std::ceil(4.0 * sigma_samples));
  std::vector<double> k(2 * r + 1);
  for (int i = -r; i <= r; ++i) k[i + r] = std::exp(-0.5 * i * i / (sigma_samples * sigma_samples));
  Eigen::VectorXd out(n);
  for (int i = 0; i < n; ++i) {
    double s = 0.0, w = 0.0;
    for (int d = std::max(-r, -i); d <= std::min(r, n - 1 - i); ++d) {
      s += k[d + r] * x[i + d];
      w += k[d + r];
    }
    out[i] = s / w;
  }
  return out;
}

double GroundTruthResult::OffsetAt(TimestampNs t_sensor_ns) const {
  const double t = SecondsSince(t_sensor_ns, offset_reference_ns);
  OffsetBasis b{offset_model, 0.0, knot_spacing_s, static_cast<int>(offset_params.size())};
  return b.Eval(offset_params, t);
}

double GroundTruthResult::OffsetStdAt(TimestampNs t_sensor_ns) const {
  const double t = SecondsSince(t_sensor_ns, offset_reference_ns);
  OffsetBasis b{offset_model, 0.0, knot_spacing_s, static_cast<int>(offset_params.size())};
  const OffsetWeights w = b.At(t);
  Eigen::VectorXd j = Eigen::VectorXd::Zero(offset_params.size());
  if (w.a >= 0) j[w.a] += w.wa;
  if (w.b >= 0) j[w.b] += w.wb;
  if (offset_cov.rows() != j.size()) return 0.0;
  return std::sqrt(std::max(0.0, j.dot(offset_cov * j)));
}

std::string GroundTruthResult::BriefReport() const {
  std::ostringstream os;
  const Eigen::AngleAxisd aa(body_from_sensor.rotation);
  os << "offset " << (offset_params.empty() ? 0.0 : offset_params[0]) << " s";
  if (offset_model == OffsetModel::kLinear && offset_params.size() > 1) os << ", drift " << offset_params[1] * 1e6 << " ppm";
  os << "; T_BS t = " << body_from_sensor.translation.transpose() << " m, rotation "
     << aa.angle() * kRadToDeg << " deg; tracker sigma " << tracker_position_sigma_m * 1e3 << " mm / "
     << tracker_rotation_sigma_rad * kRadToDeg << " deg; IMU whitened rms rot "
     << imu_rotation_whitened.rms << " pv " << imu_position_velocity_whitened.rms << "; "
     << cleaning.num_used << " tracker samples used, " << num_iterations << " iterations, "
     << solve_time_s << " s" << (usable ? "" : "; UNUSABLE: " + unusable_reason);
  return os.str();
}

double AngularRateRms(const ImuSamples& imu, const TrackerSamples& tracker, double offset_s,
                      const Eigen::Quaterniond& rotation_BS, double smoothing_s) {
  GroundTruthOptions opt;
  TrackerCleaning stats;
  const TimestampNs t0 = imu.t_ns.front();
  const CleanTracker tr = Clean(tracker, t0, opt, &stats);
  const Signals s = MakeSignals(imu, t0, tr, true, smoothing_s);
  std::vector<Vector3d> wb, ws;
  MatchedRates(s, offset_s, &wb, &ws);
  Vector3d mb = Vector3d::Zero();
  for (size_t i = 0; i < wb.size(); ++i) mb += wb[i] - rotation_BS * ws[i];
  if (!wb.empty()) mb /= wb.size();
  return RateRms(wb, ws, rotation_BS, mb);
}

GroundTruthResult AlignGroundTruth(const ImuSamples& imu, const io::ImuNoise& noise,
                                   const TrackerSamples& tracker, const GroundTruthOptions& opt,
                                   const std::function<bool()>& interrupted) {
  const auto clock_start = std::chrono::steady_clock::now();
  opt.Check();
  imu::CheckImuNoise(noise);
  const bool pose = opt.tracker == TrackerKind::kPose;
  const int m = static_cast<int>(imu.t_ns.size());
  if (m < 100) throw std::invalid_argument("IMU: fewer than 100 samples");
  if (imu.gyro.rows() != m || imu.accel.rows() != m) throw std::invalid_argument("IMU: row counts differ");
  for (int i = 1; i < m; ++i) {
    if (imu.t_ns[i] <= imu.t_ns[i - 1]) {
      throw std::invalid_argument("IMU: stamps not strictly increasing at row " + std::to_string(i + 1));
    }
  }
  const int nt = static_cast<int>(tracker.t_ns.size());
  if (tracker.position.rows() != nt || (pose && tracker.orientation_wxyz.rows() != nt)) {
    throw std::invalid_argument("tracker: row counts differ");
  }
  if (pose) {
    for (int i = 0; i < nt; ++i) {
      const double n = tracker.orientation_wxyz.row(i).norm();
      if (!(n > 0.5 && n < 1.5)) {
        throw std::invalid_argument("tracker: quaternion of row " + std::to_string(i + 1) + " has norm " +
                                    std::to_string(n) + " (expected about 1)");
      }
    }
  }

  GroundTruthResult res;
  res.offset_model = opt.offset_model;
  const TimestampNs t0 = imu.t_ns.front();
  const CleanTracker tr = Clean(tracker, t0, opt, &res.cleaning);
  std::vector<double> imu_t(m);
  for (int i = 0; i < m; ++i) imu_t[i] = SecondsSince(imu.t_ns[i], t0);
  auto gyro = [&](int k) { return Vector3d(imu.gyro.row(k).transpose()); };
  auto accel = [&](int k) { return Vector3d(imu.accel.row(k).transpose()); };

  // --- 1. Offset search.
  const double smoothing = pose ? opt.search_smoothing_s : 2.5 * opt.search_smoothing_s;
  // ^ a second derivative of positions amplifies noise far more than a first derivative of
  //   orientation, so the position search smooths 2.5x wider (both signals alike: no time bias).
  const Signals sig = MakeSignals(imu, t0, tr, pose, smoothing);
  res.search = SearchOffset(sig, pose, opt);
  const double o_init = res.search.best_lag_s;

  // --- 2. Rotation (pose) and initial body orientation.
  Quaterniond q_bs = Quaterniond::Identity();
  Vector3d bg0 = Vector3d::Zero();
  if (pose) {
    std::vector<Vector3d> wb, ws;
    MatchedRates(sig, o_init, &wb, &ws);
    q_bs = KabschWithBias(wb, ws, &bg0);
    res.angular_rate_rms_rad_s = RateRms(wb, ws, q_bs, bg0);
  }
  res.initial_rotation_BS = q_bs;
  res.initial_gyro_bias = bg0;

  // State span: IMU samples whose stamp maps into the tracked span.
  int k0 = 0, k1 = m - 1;
  while (k0 < m && imu_t[k0] < tr.t.front() + o_init) ++k0;
  while (k1 >= 0 && imu_t[k1] > tr.t.back() + o_init) --k1;
  if (k1 - k0 < 100) throw std::invalid_argument("IMU and tracker overlap by fewer than 100 IMU samples at the found offset");
  const int ns = k1 - k0 + 1;
  std::vector<std::array<double, 4>> qs(ns);  // x y z w
  std::vector<std::array<double, 12>> ss(ns);
  TrackerInterp interp{tr};
  std::vector<Quaterniond> r_rb(ns);
  std::vector<Vector3d> p_rb(ns);
  if (pose) {
    for (int k = 0; k < ns; ++k) {
      Quaterniond q;
      Vector3d p;
      interp.At(imu_t[k0 + k] - o_init, &q, &p);
      r_rb[k] = (q * q_bs.conjugate()).normalized();
      p_rb[k] = p;
    }
  } else {
    // Windows of 2 s: orientation at the window start by Kabsch between the gyro-integrated
    // specific force and the tracker acceleration, both centred (removes gravity).
    const int win = std::max(50, static_cast<int>(std::lround(2.0 / sig.h)));
    Quaterniond prev = Quaterniond::Identity();
    for (int w0 = 0; w0 < ns; w0 += win) {
      const int w1 = std::min(ns, w0 + win);
      std::vector<Quaterniond> rint(w1 - w0);
      rint[0] = Quaterniond::Identity();
      for (int k = 1; k < w1 - w0; ++k) {
        const int i = k0 + w0 + k - 1;
        rint[k] = rint[k - 1] * so3::Exp<double>(Vector3d(0.5 * (gyro(i) + gyro(i + 1)) * (imu_t[i + 1] - imu_t[i])));
      }
      std::vector<Vector3d> fa, ar;
      for (int k = 0; k < w1 - w0; ++k) {
        const double t = imu_t[k0 + w0 + k];
        Vector3d f, a;
        bool ok = true;
        for (int c = 0; c < 3 && ok; ++c) ok = SampleUniform(sig.accel.col(c), sig.imu_t0, sig.h, t, &f[c]);
        for (int c = 0; c < 3 && ok; ++c) ok = SampleUniform(sig.trk_vec.col(c), sig.trk_t0, sig.h, t - o_init, &a[c]);
        if (!ok) continue;
        fa.push_back(rint[k] * f);
        ar.push_back(a);
      }
      Quaterniond r0 = prev;
      if (fa.size() > 20) {
        Vector3d c;
        r0 = KabschWithBias(ar, fa, &c);
      }
      for (int k = 0; k < w1 - w0; ++k) r_rb[w0 + k] = (r0 * rint[k]).normalized();
      prev = r_rb[w1 - 1];
      for (int k = w0; k < w1; ++k) {
        Quaterniond q;
        interp.At(imu_t[k0 + k] - o_init, &q, &p_rb[k]);
      }
    }
  }
  // Velocity by central differences over +-4 samples of the interpolated tracker positions.
  for (int k = 0; k < ns; ++k) {
    const int a = std::max(0, k - 4), b = std::min(ns - 1, k + 4);
    const Vector3d v = (p_rb[b] - p_rb[a]) / (imu_t[k0 + b] - imu_t[k0 + a]);
    if (k > 0 && r_rb[k].dot(r_rb[k - 1]) < 0) r_rb[k].coeffs() *= -1.0;
    std::copy(r_rb[k].coeffs().data(), r_rb[k].coeffs().data() + 4, qs[k].begin());
    for (int c = 0; c < 3; ++c) {
      ss[k][c] = p_rb[k][c];
      ss[k][3 + c] = v[c];
      ss[k][6 + c] = bg0[c];
      ss[k][9 + c] = 0.0;
    }
  }
  // Gravity: g_R = a_R - R_RB f_B; a_R averages to ~0 over a sequence that starts and ends at rest.
  Vector3d g_sum = Vector3d::Zero();
  for (int k = 0; k < ns; ++k) g_sum -= r_rb[k] * accel(k0 + k);
  const Vector3d g_dir = g_sum.normalized();
  std::array<double, 4> q_wg;
  {
    const Quaterniond q = Quaterniond::FromTwoVectors(Vector3d(0, 0, -1), g_dir);
    std::copy(q.coeffs().data(), q.coeffs().data() + 4, q_wg.begin());
  }
  std::array<double, 4> q_bs_block;
  std::copy(q_bs.coeffs().data(), q_bs.coeffs().data() + 4, q_bs_block.begin());
  std::array<double, 3> t_bs_block = {0.0, 0.0, 0.0};

  // Offset parameters (tracker clock, s since t0 for t_ref).
  OffsetBasis basis;
  basis.model = opt.offset_model;
  basis.spacing = opt.knot_spacing_s;
  switch (opt.offset_model) {
    case OffsetModel::kConstant: basis.t_ref = tr.t.front(); basis.num_params = 1; break;
    case OffsetModel::kLinear: basis.t_ref = 0.5 * (tr.t.front() + tr.t.back()); basis.num_params = 2; break;
    case OffsetModel::kPiecewiseLinear:
      basis.t_ref = tr.t.front();
      basis.num_params = std::max(2, static_cast<int>(std::ceil((tr.t.back() - tr.t.front()) / opt.knot_spacing_s)) + 1);
      break;
  }
  std::vector<double> offset(basis.num_params, 0.0);
  if (opt.offset_model == OffsetModel::kPiecewiseLinear) {
    std::fill(offset.begin(), offset.end(), o_init);
  } else {
    offset[0] = o_init;
  }
  double zero_block = 0.0;

  // IMU step weights.
  std::vector<Eigen::Matrix<double, 15, 15>> sqrt_info(ns - 1);
  for (int k = 0; k + 1 < ns; ++k) sqrt_info[k] = imu::ImuStepSqrtInformation(noise, imu_t[k0 + k + 1] - imu_t[k0 + k]);

  double sigma_p = opt.tracker_position_sigma_m, sigma_r = opt.tracker_rotation_sigma_rad;
  std::vector<bool> tracker_used(tr.t.size(), true);
  std::vector<int> tracker_state(tr.t.size(), -1);
  ceres::Solver::Summary summary;
  int total_iterations = 0;
  std::unique_ptr<ceres::Problem> problem;
  std::vector<ceres::ResidualBlockId> imu_blocks, trk_blocks;
  std::vector<int> trk_index;

  auto build = [&](bool robust) {
    ceres::Problem::Options po;
    po.manifold_ownership = ceres::TAKE_OWNERSHIP;
    problem = std::make_unique<ceres::Problem>(po);
    imu_blocks.clear(); trk_blocks.clear(); trk_index.clear();
    ceres::Manifold* quat_manifold = new ceres::EigenQuaternionManifold();
    for (int k = 0; k < ns; ++k) {
      problem->AddParameterBlock(qs[k].data(), 4, quat_manifold);
      problem->AddParameterBlock(ss[k].data(), 12);
    }
    problem->AddParameterBlock(q_wg.data(), 4, NewGravityManifold());
    for (int k = 0; k + 1 < ns; ++k) {
      const int i = k0 + k;
      imu_blocks.push_back(problem->AddResidualBlock(
          imu::ImuStepResidual::Create(gyro(i), gyro(i + 1), accel(i), accel(i + 1), imu_t[i + 1] - imu_t[i],
                                       opt.gravity_magnitude, sqrt_info[k]),
          nullptr, qs[k].data(), ss[k].data(), qs[k + 1].data(), ss[k + 1].data(), q_wg.data()));
    }
    if (pose) problem->AddParameterBlock(q_bs_block.data(), 4, NewRotationManifold());
    problem->AddParameterBlock(t_bs_block.data(), 3);
    for (double& o : offset) problem->AddParameterBlock(&o, 1);
    problem->AddParameterBlock(&zero_block, 1);
    problem->SetParameterBlockConstant(&zero_block);
    const double half = 0.5 * sig.h;
    for (size_t j = 0; j < tr.t.size(); ++j) {
      tracker_state[j] = -1;
      if (!tracker_used[j]) continue;
      const double tb = tr.t[j] + basis.Eval(offset, tr.t[j]);
      auto it = std::lower_bound(imu_t.begin() + k0, imu_t.begin() + k1 + 1, tb);
      int k = static_cast<int>(it - imu_t.begin());
      if (k > k1 || (k > k0 && tb - imu_t[k - 1] < imu_t[k] - tb)) --k;
      if (k < k0 || std::abs(tb - imu_t[k]) > half * 1.5) continue;
      tracker_state[j] = k - k0;
      const OffsetWeights w = basis.At(tr.t[j]);
      double* oa = w.a >= 0 ? &offset[w.a] : &zero_block;
      double* ob = w.b >= 0 ? &offset[w.b] : &zero_block;
      const double dt0 = tr.t[j] - imu_t[k];
      ceres::LossFunction* loss = robust ? new ceres::HuberLoss(3.0) : nullptr;
      const int s = k - k0;
      if (pose) {
        trk_blocks.push_back(problem->AddResidualBlock(
            new ceres::AutoDiffCostFunction<TrackerPoseResidual, 6, 4, 12, 4, 4, 3, 1, 1>(
                new TrackerPoseResidual(dt0, w, gyro(k), accel(k), tr.p[j], tr.q[j], opt.gravity_magnitude,
                                        1.0 / sigma_p, 1.0 / sigma_r)),
            loss, qs[s].data(), ss[s].data(), q_wg.data(), q_bs_block.data(), t_bs_block.data(), oa, ob));
      } else {
        trk_blocks.push_back(problem->AddResidualBlock(
            new ceres::AutoDiffCostFunction<TrackerPositionResidual, 3, 4, 12, 4, 3, 1, 1>(
                new TrackerPositionResidual(dt0, w, gyro(k), accel(k), tr.p[j], opt.gravity_magnitude,
                                            1.0 / sigma_p)),
            loss, qs[s].data(), ss[s].data(), q_wg.data(), t_bs_block.data(), oa, ob));
      }
      trk_index.push_back(static_cast<int>(j));
    }
  };
  struct AbortCallback : ceres::IterationCallback {
    const std::function<bool()>* f;
    bool aborted = false;
    ceres::CallbackReturnType operator()(const ceres::IterationSummary&) override {
      if (*f && (*f)()) {
        aborted = true;
        return ceres::SOLVER_ABORT;
      }
      return ceres::SOLVER_CONTINUE;
    }
  } abort_cb;
  abort_cb.f = &interrupted;
  auto solve = [&](int max_iter, double function_tolerance) {
    ceres::Solver::Options so;
    so.callbacks.push_back(&abort_cb);
    so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
    so.max_num_iterations = max_iter;
    so.num_threads = opt.num_threads;
    so.function_tolerance = function_tolerance;
    so.gradient_tolerance = 1e-14;
    so.parameter_tolerance = 1e-12;
    so.logging_type = ceres::SILENT;
    // Initialised close to the optimum: start as Gauss-Newton (a large trust region) instead of
    // Ceres' cautious default, which costs 3-4x the iterations here for the same minimum.
    so.initial_trust_region_radius = 1e10;
    ceres::Solve(so, problem.get(), &summary);
    if (abort_cb.aborted) throw Interrupted();
    total_iterations += static_cast<int>(summary.iterations.size()) - 1;
  };
  // Unwhitened tracker residuals of the current solution (metres, radians).
  auto tracker_errors = [&](std::vector<double>* ep, std::vector<double>* er, std::vector<double>* comp_p,
                            std::vector<double>* comp_r) {
    for (size_t b = 0; b < trk_blocks.size(); ++b) {
      double r[6];
      problem->EvaluateResidualBlock(trk_blocks[b], false, nullptr, r, nullptr);
      const Vector3d rp = Eigen::Map<Vector3d>(r) * sigma_p;
      ep->push_back(rp.norm());
      for (int c = 0; c < 3; ++c) comp_p->push_back(std::abs(rp[c]));
      if (pose) {
        const Vector3d rr = Eigen::Map<Vector3d>(r + 3) * sigma_r;
        er->push_back(rr.norm());
        for (int c = 0; c < 3; ++c) comp_r->push_back(std::abs(rr[c]));
      }
    }
  };

  // Round 1: robust loss, prior tracker noise. Then tracker noise from the residuals, gating,
  // and plain least squares, repeated only while the tracker-to-state association changes (the
  // offset moved by more than half a sample).
  build(true);
  solve(opt.max_iterations, 1e-6);
  for (int round = 0; round < 3; ++round) {
    std::vector<double> ep, er, cp, cr;
    tracker_errors(&ep, &er, &cp, &cr);
    sigma_p = std::max(1e-6, 1.4826 * Median(cp));
    if (pose) sigma_r = std::max(1e-6, 1.4826 * Median(cr));
    if (round == 0) {
      for (size_t b = 0; b < trk_blocks.size(); ++b) {
        const double zp = ep[b] / (sigma_p * std::sqrt(3.0));
        const double zr = pose ? er[b] / (sigma_r * std::sqrt(3.0)) : 0.0;
        if (zp > opt.outlier_threshold || zr > opt.outlier_threshold) {
          tracker_used[trk_index[b]] = false;
          ++res.cleaning.num_residual_outliers;
        }
      }
    }
    std::vector<int> before = tracker_state;
    for (size_t j = 0; j < before.size(); ++j) if (!tracker_used[j]) before[j] = -1;
    build(false);
    if (round > 0 && before == tracker_state) break;
    solve(opt.max_iterations, 1e-9);
  }
  res.num_iterations = total_iterations;
  res.final_cost = summary.final_cost;
  res.converged = summary.termination_type == ceres::CONVERGENCE;
  res.tracker_position_sigma_m = sigma_p;
  res.tracker_rotation_sigma_rad = pose ? sigma_r : 0.0;
  res.cleaning.num_used = static_cast<int>(trk_blocks.size());
  res.cleaning.num_outside_imu = 0;
  for (size_t j = 0; j < tr.t.size(); ++j) {
    if (tracker_used[j] && tracker_state[j] < 0) ++res.cleaning.num_outside_imu;
  }

  // --- Residual statistics.
  {
    std::vector<double> ep, er, cp, cr;
    tracker_errors(&ep, &er, &cp, &cr);
    res.tracker_position_m = Stats(ep);
    res.tracker_rotation_rad = Stats(er);
    for (size_t b = 0; b < trk_blocks.size(); ++b) {
      res.residual_t_ns.push_back(tr.t_ns[trk_index[b]]);
      res.residual_position_m.push_back(ep[b]);
      res.residual_rotation_rad.push_back(pose ? er[b] : 0.0);
    }
    std::vector<double> rr, rpv, rb;
    for (auto id : imu_blocks) {
      double r[15];
      problem->EvaluateResidualBlock(id, false, nullptr, r, nullptr);
      for (int c = 0; c < 3; ++c) rr.push_back(std::abs(r[c]));
      for (int c = 3; c < 9; ++c) rpv.push_back(std::abs(r[c]));
      for (int c = 9; c < 15; ++c) rb.push_back(std::abs(r[c]));
    }
    res.imu_rotation_whitened = Stats(rr);
    res.imu_position_velocity_whitened = Stats(rpv);
    res.imu_bias_whitened = Stats(rb);
  }

  // --- Results.
  res.body_from_sensor = Rigid3d(Eigen::Map<const Quaterniond>(q_bs_block.data()),
                                 Eigen::Map<const Vector3d>(t_bs_block.data()));
  const Quaterniond q_wg_final(Eigen::Map<const Quaterniond>(q_wg.data()));
  res.gravity_in_tracker = q_wg_final * Vector3d(0, 0, -opt.gravity_magnitude);
  res.offset_reference_ns = NsFromSeconds(basis.t_ref, t0);
  res.knot_spacing_s = basis.spacing;
  res.offset_params = offset;
  res.state_t_ns.assign(imu.t_ns.begin() + k0, imu.t_ns.begin() + k1 + 1);
  res.p_RB.resize(ns, 3); res.v_RB.resize(ns, 3); res.gyro_bias.resize(ns, 3); res.accel_bias.resize(ns, 3);
  res.q_RB_wxyz.resize(ns, 4);
  for (int k = 0; k < ns; ++k) {
    Quaterniond q(Eigen::Map<const Quaterniond>(qs[k].data()));
    q.normalize();
    if (q.w() < 0) q.coeffs() *= -1.0;
    res.q_RB_wxyz.row(k) << q.w(), q.x(), q.y(), q.z();
    for (int c = 0; c < 3; ++c) {
      res.p_RB(k, c) = ss[k][c];
      res.v_RB(k, c) = ss[k][3 + c];
      res.gyro_bias(k, c) = ss[k][6 + c];
      res.accel_bias(k, c) = ss[k][9 + c];
    }
  }

  // --- Marginal covariance of the global parameters (tangent spaces as stated in the header).
  {
    ceres::Covariance::Options co;
    co.algorithm_type = ceres::SPARSE_QR;
    co.num_threads = opt.num_threads;
    ceres::Covariance cov(co);
    std::vector<const double*> blocks;
    if (pose) blocks.push_back(q_bs_block.data());
    blocks.push_back(t_bs_block.data());
    blocks.push_back(q_wg.data());
    for (const double& o : offset) blocks.push_back(&o);
    std::vector<std::pair<const double*, const double*>> pairs;
    for (size_t a = 0; a < blocks.size(); ++a) {
      for (size_t b = a; b < blocks.size(); ++b) pairs.emplace_back(blocks[a], blocks[b]);
    }
    const int nrot = pose ? 3 : 0;
    const int dim = nrot + 3 + 2 + basis.num_params;
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> c(dim, dim);
    if (cov.Compute(pairs, problem.get()) && cov.GetCovarianceMatrixInTangentSpace(blocks, c.data())) {
      if (pose) res.body_from_sensor_cov.topLeftCorner<3, 3>() = c.topLeftCorner(3, 3);
      res.body_from_sensor_cov.bottomRightCorner<3, 3>() = c.block(nrot, nrot, 3, 3);
      if (pose) {
        res.body_from_sensor_cov.topRightCorner<3, 3>() = c.block(0, nrot, 3, 3);
        res.body_from_sensor_cov.bottomLeftCorner<3, 3>() = c.block(nrot, 0, 3, 3);
      }
      res.gravity_direction_std_deg = std::sqrt(c.block(nrot + 3, nrot + 3, 2, 2).trace()) * kRadToDeg;
      res.offset_cov = c.bottomRightCorner(basis.num_params, basis.num_params);
    } else {
      res.unusable_reason = "covariance of the global parameters is rank deficient (unobservable: too little motion?)";
    }
  }

  // --- Trust checks.
  std::vector<std::string> reasons;
  if (!res.unusable_reason.empty()) reasons.push_back(res.unusable_reason);
  if (res.search.best_score < 0.5) reasons.push_back("offset search: best correlation " + std::to_string(res.search.best_score) + " < 0.5");
  if (res.search.second_peak_score > 0.95 * res.search.best_score) reasons.push_back("offset search is ambiguous (a second peak scores within 5% of the best)");
  if (res.cleaning.num_used < 100) reasons.push_back("fewer than 100 tracker samples used");
  if (summary.termination_type == ceres::FAILURE) reasons.push_back("solver failed: " + summary.message);
  if (res.imu_rotation_whitened.rms > 10.0 || res.imu_position_velocity_whitened.rms > 10.0) {
    reasons.push_back("IMU residuals exceed 10x the sensor.yaml noise (wrong noise model or wrong solution)");
  }
  res.usable = reasons.empty();
  res.unusable_reason.clear();
  for (size_t i = 0; i < reasons.size(); ++i) res.unusable_reason += (i ? "; " : "") + reasons[i];
  res.solve_time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - clock_start).count();
  return res;
}

}  // namespace eurocalib::solvers
