#include "calib/solvers/groundtruth_search.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "calib/core/gaps.h"
#include "calib/core/so3.h"
#include "calib/core/statistics.h"
#include "calib/core/thread_pool.h"

namespace eurocalib::solvers::groundtruth {
namespace {

using Eigen::Quaterniond;
using Eigen::Vector3d;

// IMU rows resampled on the grid grid_t0 + i h, i < n, by linear interpolation.
Eigen::MatrixX3d ResampleImu(const ImuSamples& imu, TimestampNs t0, const Eigen::MatrixX3d& x, double grid_t0,
                             double h, int n) {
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

void InvalidateKernelReach(double sigma, bool ends, std::vector<bool>* valid_io);

void MakeImuSignals(const ImuSamples& imu, TimestampNs t0, bool pose, double sigma, Signals* s) {
  s->imu_t0 = 0.0;
  const double imu_t1 = SecondsSince(imu.t_ns.back(), t0);
  const int n = static_cast<int>(std::floor(imu_t1 / s->h)) + 1;
  s->imu_valid.assign(n, true);
  for (const Gap& g : FindGaps(imu.t_ns)) {
    const int a = std::max(0, static_cast<int>(std::floor(SecondsSince(g.start_ns, t0) / s->h)));
    const int b = std::min(n - 1, static_cast<int>(std::ceil(SecondsSince(g.end_ns, t0) / s->h)));
    for (int i = a; i <= b; ++i) s->imu_valid[i] = false;
  }
  InvalidateKernelReach(sigma, /*ends=*/false, &s->imu_valid);
  s->gyro = SmoothColumns(ResampleImu(imu, t0, imu.gyro, 0.0, s->h, n), sigma);
  s->accel = SmoothColumns(ResampleImu(imu, t0, imu.accel, 0.0, s->h, n), sigma);
  s->imu_norm.resize(n);
  for (int i = 0; i < n; ++i) s->imu_norm[i] = pose ? s->gyro.row(i).norm() : s->accel.row(i).squaredNorm();
}

// Pose tracker: angular rate in S at interval midpoints, w_S = Log(q_i^-1 q_i+1) / dt, resampled
// on the grid and smoothed. Grid samples next to a dropout are marked invalid.
void MakeTrackerRateSignal(const CleanTracker& tr, double sigma, Signals* s) {
  std::vector<double> tm;
  std::vector<Vector3d> wm;
  std::vector<bool> gap;
  for (size_t i = 0; i + 1 < tr.t.size(); ++i) {
    tm.push_back(0.5 * (tr.t[i] + tr.t[i + 1]));
    wm.push_back(so3::Log<double>(tr.q[i].conjugate() * tr.q[i + 1]) / (tr.t[i + 1] - tr.t[i]));
    gap.push_back(tr.gap_after[i]);
  }
  const int n = static_cast<int>(s->trk_valid.size());
  Eigen::MatrixX3d raw(n, 3);
  size_t k = 0;
  for (int i = 0; i < n; ++i) {
    const double t = s->trk_t0 + i * s->h;
    while (k + 2 < tm.size() && tm[k + 1] <= t) ++k;
    const double f = std::clamp((t - tm[k]) / (tm[k + 1] - tm[k]), 0.0, 1.0);
    raw.row(i) = ((1.0 - f) * wm[k] + f * wm[k + 1]).transpose();
    if (gap[k] || gap[k + 1]) s->trk_valid[i] = false;
  }
  s->trk_vec = SmoothColumns(raw, sigma);
}

// Position tracker: positions resampled, smoothed, then differentiated twice (central
// differences); the two end samples have no second difference.
void MakeTrackerAccelSignal(const CleanTracker& tr, double sigma, Signals* s) {
  const int n = static_cast<int>(s->trk_valid.size());
  Eigen::MatrixX3d raw(n, 3);
  const TrackerInterp interp{tr};
  for (int i = 0; i < n; ++i) {
    const double t = s->trk_t0 + i * s->h;
    Quaterniond q;
    Vector3d p;
    interp.At(t, &q, &p);
    raw.row(i) = p.transpose();
    if (tr.gap_after[interp.Find(t)]) s->trk_valid[i] = false;
  }
  const Eigen::MatrixX3d ps = SmoothColumns(raw, sigma);
  s->trk_vec = Eigen::MatrixX3d::Zero(n, 3);
  for (int i = 1; i + 1 < n; ++i)
    s->trk_vec.row(i) = (ps.row(i + 1) - 2.0 * ps.row(i) + ps.row(i - 1)) / (s->h * s->h);
  if (n > 0) s->trk_valid[0] = s->trk_valid[n - 1] = false;
}

// Samples within 3 sigma of an invalid one (or of the ends, if asked) see it through the
// smoothing kernel.
void InvalidateKernelReach(double sigma, bool ends, std::vector<bool>* valid_io) {
  const std::vector<bool>& in = *valid_io;
  const int n = static_cast<int>(in.size());
  std::vector<bool> valid = in;
  const int reach = static_cast<int>(std::ceil(3 * sigma)) + 1;
  for (int i = 0; i < n; ++i) {
    if (in[i]) continue;
    for (int d = std::max(-reach, -i); d <= reach && i + d < n; ++d) valid[i + d] = false;
  }
  for (int d = 0; ends && d < std::min(reach, n); ++d) valid[d] = valid[n - 1 - d] = false;
  *valid_io = std::move(valid);
}

// Pose: Pearson correlation of |w_B| and |w_S|.
double PoseScore(const Signals& s, double lag) {
  double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
  int m = 0;
  for (int i = 0; i < static_cast<int>(s.trk_norm.size()); ++i) {
    double y;
    const double t = s.trk_t0 + i * s.h + lag;
    if (!s.trk_valid[i] || !ImuValidAt(s, t) || !SampleUniform(s.imu_norm, s.imu_t0, s.h, t, &y)) continue;
    const double x = s.trk_norm[i];
    sx += x;
    sy += y;
    sxx += x * x;
    syy += y * y;
    sxy += x * y;
    ++m;
  }
  if (m < 50) return -1.0;
  const double cxx = sxx - sx * sx / m, cyy = syy - sy * sy / m, cxy = sxy - sx * sy / m;
  if (cxx <= 0 || cyy <= 0) return -1.0;
  return cxy / std::sqrt(cxx * cyy);
}

// Position: with f_B the specific force measured by the accelerometer and a_R the tracker
// acceleration, |f_B|^2 - |a_R|^2 = |g|^2 - 2 g.a_R for an unknown gravity g: regress
// y = |f_B|^2 - |a_R|^2 on [1, a_R]; score = 1 - SSR / SST(|f_B|^2), normalised by a quantity
// that does not depend on the lag.
double PositionScore(const Signals& s, double lag) {
  Eigen::Matrix4d ata = Eigen::Matrix4d::Zero();
  Eigen::Vector4d atb = Eigen::Vector4d::Zero();
  double yy = 0, sf = 0, sff = 0;
  int m = 0;
  for (int i = 0; i < static_cast<int>(s.trk_norm.size()); ++i) {
    double f2;
    const double t = s.trk_t0 + i * s.h + lag;
    if (!s.trk_valid[i] || !ImuValidAt(s, t) || !SampleUniform(s.imu_norm, s.imu_t0, s.h, t, &f2)) continue;
    const double y = f2 - s.trk_vec.row(i).squaredNorm();
    const Eigen::Vector4d a(1.0, s.trk_vec(i, 0), s.trk_vec(i, 1), s.trk_vec(i, 2));
    ata += a * a.transpose();
    atb += a * y;
    yy += y * y;
    sf += f2;
    sff += f2 * f2;
    ++m;
  }
  if (m < 50) return -1.0;
  const Eigen::Vector4d x = ata.ldlt().solve(atb);
  const double sst = sff - sf * sf / m;
  const double ssr = yy - 2.0 * x.dot(atb) + x.dot(ata * x);
  return sst > 0 ? 1.0 - ssr / sst : -1.0;
}

// Score of each lag (t_imu = t_tracker + lag), higher is better; the lags on every core (each
// score is one pass over the signals, computed alone: the same whatever the threads).
std::vector<double> Scores(const Signals& s, bool pose, const std::vector<double>& lags) {
  std::vector<double> scores(lags.size());
  ParallelFor(static_cast<int>(lags.size()), 8, [&](int begin, int end, int) {
    for (int i = begin; i < end; ++i) scores[i] = pose ? PoseScore(s, lags[i]) : PositionScore(s, lags[i]);
  });
  return scores;
}

}  // namespace

void CheckImu(const ImuSamples& imu) {
  const int m = static_cast<int>(imu.t_ns.size());
  if (m < 100) throw std::invalid_argument("IMU: fewer than 100 samples");
  if (imu.gyro.rows() != m || imu.accel.rows() != m) throw std::invalid_argument("IMU: row counts differ");
  for (int i = 1; i < m; ++i) {
    if (imu.t_ns[i] <= imu.t_ns[i - 1]) {
      throw std::invalid_argument("IMU: stamps not strictly increasing at row " + std::to_string(i + 1));
    }
  }
}

bool SampleUniform(const Eigen::Ref<const Eigen::VectorXd>& x, double t0, double h, double t, double* out) {
  const double u = (t - t0) / h;
  if (u < 0.0 || u > static_cast<double>(x.size() - 1)) return false;
  const int i = std::min(static_cast<int>(u), static_cast<int>(x.size()) - 2);
  const double f = u - i;
  *out = (1.0 - f) * x[i] + f * x[i + 1];
  return true;
}

bool ImuValidAt(const Signals& s, double t) {
  const double u = (t - s.imu_t0) / s.h;
  const int n = static_cast<int>(s.imu_valid.size());
  if (u < 0.0 || u > n - 1) return false;
  const int i = std::min(static_cast<int>(u), n - 2);
  return s.imu_valid[i] && s.imu_valid[i + 1];
}

Signals MakeSignals(const ImuSamples& imu, TimestampNs t0, const CleanTracker& tr, bool pose,
                    double smoothing_s) {
  Signals s;
  std::vector<double> dts;
  for (size_t i = 1; i < imu.t_ns.size(); ++i) dts.push_back((imu.t_ns[i] - imu.t_ns[i - 1]) * 1e-9);
  s.h = stats::Median(dts);  // CheckImu: >= 99 intervals, all > 0
  const double sigma = smoothing_s / s.h;
  MakeImuSignals(imu, t0, pose, sigma, &s);
  s.trk_t0 = tr.t.front();
  const int n_trk = static_cast<int>(std::floor((tr.t.back() - tr.t.front()) / s.h)) + 1;
  s.trk_valid.assign(n_trk, true);
  if (pose) {
    MakeTrackerRateSignal(tr, sigma, &s);
  } else {
    MakeTrackerAccelSignal(tr, sigma, &s);
  }
  InvalidateKernelReach(sigma, /*ends=*/true, &s.trk_valid);
  s.trk_norm.resize(n_trk);
  for (int i = 0; i < n_trk; ++i) s.trk_norm[i] = s.trk_vec.row(i).norm();
  return s;
}

OffsetSearch SearchOffset(const Signals& s, bool pose, const GroundTruthOptions& opt) {
  OffsetSearch r;
  const double step = opt.search_coarse_step_s;
  const int n = static_cast<int>(std::ceil(opt.search_range_s / step));
  for (int i = -n; i <= n; ++i) r.coarse_lag_s.push_back(i * step);
  r.coarse_score = Scores(s, pose, r.coarse_lag_s);
  // The best lag, the first of equal maxima (max_element), here and in the fine search.
  const int best = static_cast<int>(std::max_element(r.coarse_score.begin(), r.coarse_score.end()) -
                                    r.coarse_score.begin());
  const double coarse_best = r.coarse_lag_s[best];
  // Ambiguity: the best other local maximum of the coarse curve (a periodic motion has several).
  r.second_peak_score = -1.0;
  for (size_t i = 1; i + 1 < r.coarse_lag_s.size(); ++i) {
    const bool peak =
        r.coarse_score[i] >= r.coarse_score[i - 1] && r.coarse_score[i] >= r.coarse_score[i + 1];
    if (static_cast<int>(i) != best && peak && std::abs(r.coarse_lag_s[i] - coarse_best) > 2 * step) {
      r.second_peak_score = std::max(r.second_peak_score, r.coarse_score[i]);
    }
  }
  const double fine = step / 20.0;
  for (int i = -40; i <= 40; ++i) r.fine_lag_s.push_back(coarse_best + i * fine);
  r.fine_score = Scores(s, pose, r.fine_lag_s);
  const int fbest =
      static_cast<int>(std::max_element(r.fine_score.begin(), r.fine_score.end()) - r.fine_score.begin());
  r.best_lag_s = r.fine_lag_s[fbest];
  r.best_score = r.fine_score[fbest];
  if (fbest > 0 && fbest + 1 < static_cast<int>(r.fine_score.size())) {
    const double a = r.fine_score[fbest - 1], b = r.fine_score[fbest], c = r.fine_score[fbest + 1];
    const double den = a - 2 * b + c;
    if (den < 0) r.best_lag_s += 0.5 * fine * (a - c) / den;
  }
  return r;
}

MatchedRates MatchRates(const Signals& s, double lag) {
  MatchedRates m;
  for (int i = 0; i < static_cast<int>(s.trk_norm.size()); ++i) {
    const double t = s.trk_t0 + i * s.h + lag;
    if (!s.trk_valid[i] || !ImuValidAt(s, t)) continue;
    Vector3d g;
    bool ok = true;
    for (int c = 0; c < 3 && ok; ++c) ok = SampleUniform(s.gyro.col(c), s.imu_t0, s.h, t, &g[c]);
    if (!ok) continue;
    m.body.push_back(g);
    m.sensor.push_back(s.trk_vec.row(i).transpose());
  }
  return m;
}

double RateRms(const MatchedRates& m, const Quaterniond& rotation_BS, const Vector3d& bias) {
  if (m.body.empty()) return 0.0;
  double ss = 0.0;
  for (size_t i = 0; i < m.body.size(); ++i)
    ss += (m.body[i] - bias - rotation_BS * m.sensor[i]).squaredNorm();
  return std::sqrt(ss / m.body.size());
}

}  // namespace eurocalib::solvers::groundtruth

namespace eurocalib::solvers {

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

double AngularRateRms(const ImuSamples& imu, const TrackerSamples& tracker, double offset_s,
                      const Eigen::Quaterniond& rotation_BS, double smoothing_s) {
  groundtruth::CheckImu(imu);
  if (tracker.position.rows() != static_cast<Eigen::Index>(tracker.t_ns.size()) ||
      tracker.orientation_wxyz.rows() != static_cast<Eigen::Index>(tracker.t_ns.size())) {
    throw std::invalid_argument("tracker: row counts differ (the angular-rate check needs poses)");
  }
  GroundTruthOptions opt;
  TrackerCleaning cleaning;
  const TimestampNs t0 = imu.t_ns.front();
  const groundtruth::CleanTracker tr = groundtruth::Clean(tracker, t0, opt, &cleaning);
  const groundtruth::Signals s = groundtruth::MakeSignals(imu, t0, tr, true, smoothing_s);
  const groundtruth::MatchedRates m = groundtruth::MatchRates(s, offset_s);
  // The bias that best explains the difference for this rotation: the mean residual.
  Eigen::Vector3d bias = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < m.body.size(); ++i) bias += m.body[i] - rotation_BS * m.sensor[i];
  if (!m.body.empty()) bias /= static_cast<double>(m.body.size());
  return groundtruth::RateRms(m, rotation_BS, bias);
}

}  // namespace eurocalib::solvers
