#include "calib/solvers/groundtruth_alignment.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <unordered_map>

#include <ceres/ceres.h>

#include "calib/core/gaps.h"
#include "calib/core/kabsch.h"
#include "calib/core/manifolds.h"
#include "calib/core/so3.h"
#include "calib/core/statistics.h"
#include "calib/core/thread_pool.h"
#include "calib/imu/imu_intrinsics.h"
#include "calib/imu/imu_noise.h"
#include "calib/imu/imu_residuals.h"
#include "calib/solvers/groundtruth_chain.h"
#include "calib/solvers/groundtruth_residuals.h"
#include "calib/solvers/groundtruth_search.h"
#include "calib/solvers/groundtruth_tracker.h"
#include "calib/solvers/marginal.h"

namespace eurocalib::solvers {
namespace {

using Eigen::Quaterniond;
using Eigen::Vector3d;
using groundtruth::OffsetBasis;
using groundtruth::OffsetWeights;

// The plan of one run, in order (RunHooks progress and GroundTruthResult::stage_seconds).
constexpr const char* kStages[] = {"validate input", "clean tracker stream", "offset search",
                                   "initialise",     "robust solve",         "reweighted solves",
                                   "IMU model",      "statistics",           "covariance",
                                   "trust"};
constexpr int kNumStages = sizeof(kStages) / sizeof(kStages[0]);
// The gyroscope defines the body frame (calib/imu/imu_intrinsics.h says why).
constexpr imu::ImuMatrixShapes kShapes = imu::kGyroscopeDefinesBody;
constexpr int kMatrixDof = imu::NumMatrixParams(kShapes.gyro) + imu::NumMatrixParams(kShapes.accel);

ResidualStats Stats(const std::vector<double>& abs_values) {
  ResidualStats s;
  if (abs_values.empty()) return s;  // no residual of this kind: count 0, zeros
  s.count = static_cast<int>(abs_values.size());
  s.rms = stats::Rms(abs_values);
  s.p50 = stats::Percentile(abs_values, 50.0);
  s.p95 = stats::Percentile(abs_values, 95.0);
  s.max = *std::max_element(abs_values.begin(), abs_values.end());
  return s;
}

// The parameter blocks. Quaternions are stored x y z w (Eigen).
struct Blocks {
  std::vector<std::array<double, 4>> q;   // world_from_body per state
  std::vector<std::array<double, 12>> s;  // p_RB, v_RB, gyro bias, accel bias per state
  std::array<double, 4> world_q_gravity{};
  std::array<double, 4> q_bs{};  // body_from_sensor rotation (pose tracker only)
  std::array<double, 3> t_bs{};
  std::vector<double> offset;  // OffsetBasis parameters
  double dg = 0.0;             // |g| - gravity_magnitude, m/s^2 (groundtruth_residuals.h)
  double zero = 0.0;           // the constant block of an absent offset weight
  // M_g, M_a (kShapes; in the problem only with the matrices)
  std::array<double, 9> mg = imu::IdentityParams(kShapes.gyro);
  std::array<double, 9> ma = imu::IdentityParams(kShapes.accel);
};

// One problem and its residual layout: one 15-row IMU step block per pair of consecutive states,
// then one tracker block (6 rows for a pose, 3 for a position) per associated tracker sample,
// in sample order.
struct BuiltProblem {
  std::unique_ptr<ceres::Problem> problem;
  std::vector<ceres::ResidualBlockId> imu_blocks, tracker_blocks;
  std::vector<int> tracker_sample;  // index into the cleaned stream of each tracker block
  std::unordered_map<ceres::ResidualBlockId, double> block_time;  // s since t0 (IMU clock)
};

// Unwhitened tracker residuals of the current solution, per tracker block: norms (m, rad) and
// absolute components.
struct TrackerErrors {
  std::vector<double> position_norm, rotation_norm, position_abs, rotation_abs;
};

void CopyQuaternion(const Quaterniond& q, std::array<double, 4>* out) {
  std::copy(q.coeffs().data(), q.coeffs().data() + 4, out->begin());
}

class Solver {
 public:
  Solver(const ImuSamples& imu, const io::ImuNoise& noise, const TrackerSamples& tracker,
         const GroundTruthOptions& opt, const RunHooks& hooks)
      : imu_(imu),
        noise_(noise),
        tracker_(tracker),
        opt_(opt),
        hooks_(hooks),
        timer_(hooks, kNumStages),
        pose_(opt.tracker == TrackerKind::kPose) {}
  GroundTruthResult Run();

 private:
  void Validate() const;
  void CleanTrackerStream();
  void SearchTimeOffset();
  void Initialise();
  void InitialiseRotation();
  void ChooseStateSpan();
  void OrientationsFromPoses(std::vector<Quaterniond>* r_rb, std::vector<Vector3d>* p_rb) const;
  void OrientationsFromPositions(std::vector<Quaterniond>* r_rb, std::vector<Vector3d>* p_rb) const;
  void FillStates(std::vector<Quaterniond> r_rb, const std::vector<Vector3d>& p_rb);
  void InitialiseGravity();
  void InitialiseOffset();
  std::vector<int> Associate() const;
  BuiltProblem BuildProblem(bool robust, const std::vector<int>& state_of_sample);
  void Rebuild(bool robust);
  void Solve(int max_iterations, double function_tolerance);
  TrackerErrors Errors() const;
  void SolveRounds();
  void Reweight(bool gate);
  void ChooseImuModel();
  std::string ImplausibleMatrices() const;
  std::vector<std::vector<double*>> StateBlocks(const ceres::Problem& p);
  std::vector<double*> GlobalBlocks(bool matrices);
  void ScoreTest();
  void Statistics();
  void ExportStates();
  void Covariance();
  void StoreCovariance(const Eigen::MatrixXd& c, Trust* trust);  // trust: warnings go there (or nowhere)
  void ResidualCorrelation(const MarginalInformation& m);
  ScoreTimes Times(const BuiltProblem& b) const;
  void CheckTrust();
  Vector3d Gyro(int k) const { return imu_.gyro.row(k).transpose(); }
  Vector3d Accel(int k) const { return imu_.accel.row(k).transpose(); }

  const ImuSamples& imu_;
  const io::ImuNoise& noise_;
  const TrackerSamples& tracker_;
  const GroundTruthOptions& opt_;
  const RunHooks& hooks_;
  StageTimer timer_;
  const bool pose_;
  GroundTruthResult res_;

  TimestampNs t0_ = 0;         // first IMU stamp: the origin of every time in seconds
  std::vector<double> imu_t_;  // s since t0
  groundtruth::CleanTracker tr_;
  groundtruth::Signals sig_;
  double o_init_ = 0.0;  // offset found by the search, s
  Quaterniond q_bs_init_ = Quaterniond::Identity();
  Vector3d bg_init_ = Vector3d::Zero();
  int k0_ = 0, k1_ = 0, ns_ = 0;  // states: IMU samples k0..k1, ns of them
  // Segments between IMU gaps, as state index ranges [first, last]; states of a dropped segment
  // are neither parameters nor outputs, and no IMU step joins two segments.
  std::vector<std::pair<int, int>> seg_range_;
  std::vector<bool> seg_used_;
  std::vector<int> seg_of_;  // per state
  bool Active(int k) const { return seg_used_[seg_of_[k]]; }
  bool Bridged(int k) const { return seg_of_[k] == seg_of_[k + 1] && Active(k); }  // step k -> k+1

  Blocks x_;
  OffsetBasis basis_;
  std::vector<Eigen::Matrix<double, 15, 15>> sqrt_info_;  // per IMU step
  double sigma_p_ = 0.0, sigma_r_ = 0.0;                  // tracker weights, m / rad
  std::vector<bool> tracker_used_;                        // false: gated as an outlier
  std::vector<int> state_of_sample_;                      // association of the last problem (-1: none)
  BuiltProblem built_;
  groundtruth::ChainSummary summary_;
  groundtruth::ChainStorage storage_;  // reused by every ChainSystem of the run
  bool with_matrices_ = false;         // the IMU matrices are parameter blocks of the problem
  bool estimate_matrices_ = false;     // ... and free (else held at identity)
  bool gravity_free_ = false;          // dg estimated (else held at 0: |g| = gravity_magnitude)
};

GroundTruthResult Solver::Run() {
  const auto clock_start = std::chrono::steady_clock::now();
  timer_.Begin(kStages[0]);
  Validate();
  timer_.Begin(kStages[1]);
  CleanTrackerStream();
  timer_.Begin(kStages[2]);
  SearchTimeOffset();
  timer_.Begin(kStages[3]);
  Initialise();
  SolveRounds();  // stages 4 and 5
  timer_.Begin(kStages[6]);
  ChooseImuModel();
  timer_.Begin(kStages[7]);
  Statistics();
  ExportStates();
  timer_.Begin(kStages[8]);
  Covariance();
  timer_.Begin(kStages[9]);
  CheckTrust();
  res_.stage_seconds = timer_.Finish();
  res_.solve_time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - clock_start).count();
  return std::move(res_);
}

void Solver::Validate() const {
  opt_.Check();
  imu::CheckImuNoise(noise_);
  groundtruth::CheckImu(imu_);
  const int nt = static_cast<int>(tracker_.t_ns.size());
  if (tracker_.position.rows() != nt || (pose_ && tracker_.orientation_wxyz.rows() != nt)) {
    throw std::invalid_argument("tracker: row counts differ");
  }
  for (int i = 0; pose_ && i < nt; ++i) {
    const double n = tracker_.orientation_wxyz.row(i).norm();
    if (!(n > 0.5 && n < 1.5)) {
      throw std::invalid_argument("tracker: quaternion of row " + std::to_string(i + 1) + " has norm " +
                                  std::to_string(n) + " (expected about 1)");
    }
  }
}

void Solver::CleanTrackerStream() {
  res_.offset_model = opt_.offset_model;
  t0_ = imu_.t_ns.front();
  tr_ = groundtruth::Clean(tracker_, t0_, opt_, &res_.cleaning);
  imu_t_.resize(imu_.t_ns.size());
  for (size_t i = 0; i < imu_t_.size(); ++i) imu_t_[i] = SecondsSince(imu_.t_ns[i], t0_);
}

void Solver::SearchTimeOffset() {
  // A second derivative of positions amplifies noise far more than a first derivative of
  // orientation, so the position search smooths 2.5x wider (both signals alike: no time bias).
  const double smoothing = pose_ ? opt_.search_smoothing_s : 2.5 * opt_.search_smoothing_s;
  sig_ = groundtruth::MakeSignals(imu_, t0_, tr_, pose_, smoothing);
  res_.search = groundtruth::SearchOffset(sig_, pose_, opt_);
  o_init_ = res_.search.best_lag_s;
}

void Solver::Initialise() {
  InitialiseRotation();
  ChooseStateSpan();
  std::vector<Quaterniond> r_rb(ns_);
  std::vector<Vector3d> p_rb(ns_);
  if (pose_) {
    OrientationsFromPoses(&r_rb, &p_rb);
  } else {
    OrientationsFromPositions(&r_rb, &p_rb);
  }
  FillStates(std::move(r_rb), p_rb);
  InitialiseGravity();
  InitialiseOffset();
  // Each step's whitening (a 15 x 15 Cholesky and inverse), in chunks on every core.
  sqrt_info_.resize(ns_ - 1);
  ParallelFor(ns_ - 1, 2048, [&](int begin, int end, int) {
    for (int k = begin; k < end; ++k)
      sqrt_info_[k] = imu::ImuStepSqrtInformation(noise_, imu_t_[k0_ + k + 1] - imu_t_[k0_ + k]);
  });
  with_matrices_ = estimate_matrices_ = opt_.imu_model == ImuModel::kScaleMisalignment;
  gravity_free_ = opt_.estimate_gravity_magnitude && !estimate_matrices_;
  sigma_p_ = opt_.tracker_position_sigma_m;
  sigma_r_ = opt_.tracker_rotation_sigma_rad;
  tracker_used_.assign(tr_.t.size(), true);
}

// Pose tracker: w_B = R_BS w_S + b_g over the matched, smoothed rates at the offset found.
void Solver::InitialiseRotation() {
  if (pose_) {
    const groundtruth::MatchedRates m = groundtruth::MatchRates(sig_, o_init_);
    if (m.body.empty()) {
      throw std::invalid_argument("tracker: no angular rate overlaps the gyroscope at the offset found (" +
                                  std::to_string(o_init_) + " s)");
    }
    q_bs_init_ = Quaterniond(FitRotationWithOffset(m.sensor, m.body, &bg_init_));
    res_.angular_rate_rms_rad_s = groundtruth::RateRms(m, q_bs_init_, bg_init_);
  }
  res_.initial_rotation_BS = q_bs_init_;
  res_.initial_gyro_bias = bg_init_;
  CopyQuaternion(q_bs_init_, &x_.q_bs);
  x_.t_bs = {0.0, 0.0, 0.0};
}

// States: the IMU samples whose stamps map into the tracked span at the offset found.
void Solver::ChooseStateSpan() {
  const int m = static_cast<int>(imu_t_.size());
  k0_ = 0;
  k1_ = m - 1;
  while (k0_ < m && imu_t_[k0_] < tr_.t.front() + o_init_) ++k0_;
  while (k1_ >= 0 && imu_t_[k1_] > tr_.t.back() + o_init_) --k1_;
  if (k1_ - k0_ < 100) {
    throw std::invalid_argument("IMU and tracker overlap by fewer than 100 IMU samples at the found offset");
  }
  // Segments between the IMU gaps inside the span (IMU indices), the short ones dropped; the
  // span is then trimmed to the first and last sample of the segments kept.
  std::vector<std::pair<int, int>> ranges;
  int first = k0_;
  for (const Gap& g : FindGaps(imu_.t_ns)) {
    const int i = static_cast<int>(g.index);
    if (i < k0_ || i >= k1_) continue;
    ranges.emplace_back(first, i);
    first = i + 1;
  }
  ranges.emplace_back(first, k1_);
  std::vector<bool> used;
  for (const auto& [a, b] : ranges) {
    used.push_back(imu_t_[b] - imu_t_[a] >= opt_.min_segment_s && b - a >= 100);
    res_.segments.push_back({imu_.t_ns[a], imu_.t_ns[b], b - a + 1, used.back()});
  }
  const auto kept = std::find(used.begin(), used.end(), true);
  if (kept == used.end()) {
    std::ostringstream os;
    os << "IMU: no stretch between gaps inside the tracked span lasts " << opt_.min_segment_s
       << " s (and 100 samples), the shortest the solver uses";
    throw std::invalid_argument(os.str());
  }
  const int s0 = static_cast<int>(kept - used.begin());
  const int s1 = static_cast<int>(used.size()) - 1 -
                 static_cast<int>(std::find(used.rbegin(), used.rend(), true) - used.rbegin());
  k0_ = ranges[s0].first;
  k1_ = ranges[s1].second;
  ns_ = k1_ - k0_ + 1;
  seg_of_.assign(ns_, 0);
  for (int j = s0; j <= s1; ++j) {
    seg_range_.emplace_back(ranges[j].first - k0_, ranges[j].second - k0_);
    seg_used_.push_back(used[j]);
    for (int k = seg_range_.back().first; k <= seg_range_.back().second; ++k) seg_of_[k] = j - s0;
  }
}

// R_RB = R_RS R_BS^-1 and p_RB = p_RS, interpolated at each state's stamp on the tracker clock.
void Solver::OrientationsFromPoses(std::vector<Quaterniond>* r_rb, std::vector<Vector3d>* p_rb) const {
  const groundtruth::TrackerInterp interp{tr_};
  for (int k = 0; k < ns_; ++k) {
    Quaterniond q;
    interp.At(imu_t_[k0_ + k] - o_init_, &q, &(*p_rb)[k]);
    (*r_rb)[k] = (q * q_bs_init_.conjugate()).normalized();
  }
}

// Position tracker, in windows of 2 s: the orientation at the window start by FitRotationWithOffset
// between the gyro-integrated specific force and the tracker acceleration (the offset absorbs
// gravity); within the window, the integrated gyro.
void Solver::OrientationsFromPositions(std::vector<Quaterniond>* r_rb, std::vector<Vector3d>* p_rb) const {
  const groundtruth::TrackerInterp interp{tr_};
  const int win = std::max(50, static_cast<int>(std::lround(2.0 / sig_.h)));
  Quaterniond prev = Quaterniond::Identity();
  // Windows restart at each segment: the gyro is not integrated across a gap.
  std::vector<std::pair<int, int>> windows;
  for (const auto& [a, b] : seg_range_) {
    for (int w0 = a; w0 <= b; w0 += win) windows.emplace_back(w0, std::min(b + 1, w0 + win));
  }
  for (const auto& [w0, w1] : windows) {
    std::vector<Quaterniond> rint(w1 - w0, Quaterniond::Identity());
    for (int k = 1; k < w1 - w0; ++k) {
      const int i = k0_ + w0 + k - 1;
      rint[k] = rint[k - 1] * so3::Exp<double>(0.5 * (Gyro(i) + Gyro(i + 1)) * (imu_t_[i + 1] - imu_t_[i]));
    }
    std::vector<Vector3d> fa, ar;
    for (int k = 0; k < w1 - w0; ++k) {
      const double t = imu_t_[k0_ + w0 + k];
      Vector3d f, a;
      bool ok = true;
      for (int c = 0; c < 3 && ok; ++c)
        ok = groundtruth::SampleUniform(sig_.accel.col(c), sig_.imu_t0, sig_.h, t, &f[c]);
      for (int c = 0; c < 3 && ok; ++c) {
        ok = groundtruth::SampleUniform(sig_.trk_vec.col(c), sig_.trk_t0, sig_.h, t - o_init_, &a[c]);
      }
      if (!ok) continue;
      fa.push_back(rint[k] * f);
      ar.push_back(a);
    }
    // Too few matched samples (a dropout): carry the previous window's last orientation.
    const Quaterniond r0 = fa.size() > 20 ? Quaterniond(FitRotationWithOffset(fa, ar, nullptr)) : prev;
    for (int k = 0; k < w1 - w0; ++k) (*r_rb)[w0 + k] = (r0 * rint[k]).normalized();
    prev = (*r_rb)[w1 - 1];
    for (int k = w0; k < w1; ++k) {
      Quaterniond q;
      interp.At(imu_t_[k0_ + k] - o_init_, &q, &(*p_rb)[k]);
    }
  }
}

// Velocity by central differences over +-4 samples of the interpolated tracker positions; the
// gyro bias from the rotation fit, the accelerometer bias zero.
void Solver::FillStates(std::vector<Quaterniond> r_rb, const std::vector<Vector3d>& p_rb) {
  x_.q.resize(ns_);
  x_.s.resize(ns_);
  for (int k = 0; k < ns_; ++k) {
    const int a = std::max(seg_range_[seg_of_[k]].first, k - 4);
    const int b = std::min(seg_range_[seg_of_[k]].second, k + 4);
    const Vector3d v = (p_rb[b] - p_rb[a]) / (imu_t_[k0_ + b] - imu_t_[k0_ + a]);
    if (k > 0 && r_rb[k].dot(r_rb[k - 1]) < 0) r_rb[k].coeffs() *= -1.0;
    CopyQuaternion(r_rb[k], &x_.q[k]);
    for (int c = 0; c < 3; ++c) {
      x_.s[k][c] = p_rb[k][c];
      x_.s[k][3 + c] = v[c];
      x_.s[k][6 + c] = bg_init_[c];
      x_.s[k][9 + c] = 0.0;
    }
  }
}

// g_R = a_R - R_RB f_B, and a_R averages to about 0 over a sequence that starts and ends at rest.
void Solver::InitialiseGravity() {
  Vector3d g_sum = Vector3d::Zero();
  for (int k = 0; k < ns_; ++k) {
    if (!Active(k)) continue;
    g_sum -= Eigen::Map<const Quaterniond>(x_.q[k].data()) * Accel(k0_ + k);
  }
  CopyQuaternion(GravityBlockFromDirection(g_sum), &x_.world_q_gravity);
}

// The offset parameters (tracker clock, s since t0 for t_ref), all at the offset found.
void Solver::InitialiseOffset() {
  basis_.model = opt_.offset_model;
  basis_.spacing = opt_.knot_spacing_s;
  switch (opt_.offset_model) {
    case OffsetModel::kConstant:
      basis_.t_ref = tr_.t.front();
      basis_.num_params = 1;
      break;
    case OffsetModel::kLinear:
      basis_.t_ref = 0.5 * (tr_.t.front() + tr_.t.back());
      basis_.num_params = 2;
      break;
    case OffsetModel::kPiecewiseLinear:
      basis_.t_ref = tr_.t.front();
      basis_.num_params =
          std::max(2, static_cast<int>(std::ceil((tr_.t.back() - tr_.t.front()) / opt_.knot_spacing_s)) + 1);
      break;
  }
  x_.offset.assign(basis_.num_params, 0.0);
  if (opt_.offset_model == OffsetModel::kPiecewiseLinear) {
    std::fill(x_.offset.begin(), x_.offset.end(), o_init_);
  } else {
    x_.offset[0] = o_init_;
  }
}

// The state each used tracker sample is tied to: the one at the IMU stamp nearest
// t_j + offset(t_j), if within 0.75 samples; -1 otherwise (or when gated out).
std::vector<int> Solver::Associate() const {
  std::vector<int> state(tr_.t.size(), -1);
  const double max_dt = 0.75 * sig_.h;
  for (size_t j = 0; j < tr_.t.size(); ++j) {
    if (!tracker_used_[j]) continue;
    const double tb = tr_.t[j] + basis_.Eval(x_.offset, tr_.t[j]);
    auto it = std::lower_bound(imu_t_.begin() + k0_, imu_t_.begin() + k1_ + 1, tb);
    int k = static_cast<int>(it - imu_t_.begin());
    if (k > k1_ || (k > k0_ && tb - imu_t_[k - 1] < imu_t_[k] - tb)) --k;
    if (k < k0_ || std::abs(tb - imu_t_[k]) > max_dt || !Active(k - k0_)) continue;
    state[j] = k - k0_;
  }
  return state;
}

BuiltProblem Solver::BuildProblem(bool robust, const std::vector<int>& state_of_sample) {
  BuiltProblem b;
  ceres::Problem::Options po;
  po.manifold_ownership = ceres::TAKE_OWNERSHIP;
  b.problem = std::make_unique<ceres::Problem>(po);
  ceres::Problem& p = *b.problem;
  ceres::Manifold* rotation = NewRotationManifold();  // shared: owned once by the problem
  for (int k = 0; k < ns_; ++k) {
    if (!Active(k)) continue;
    p.AddParameterBlock(x_.q[k].data(), 4, rotation);
    p.AddParameterBlock(x_.s[k].data(), 12);
  }
  double* g = x_.world_q_gravity.data();
  p.AddParameterBlock(g, 4, NewGravityManifold());
  p.AddParameterBlock(&x_.dg, 1);
  if (!gravity_free_) p.SetParameterBlockConstant(&x_.dg);
  if (with_matrices_) {
    p.AddParameterBlock(x_.mg.data(), imu::NumMatrixParams(kShapes.gyro));
    p.AddParameterBlock(x_.ma.data(), imu::NumMatrixParams(kShapes.accel));
    if (!estimate_matrices_) {
      p.SetParameterBlockConstant(x_.mg.data());
      p.SetParameterBlockConstant(x_.ma.data());
    }
  }
  for (int k = 0; k + 1 < ns_; ++k) {
    if (!Bridged(k)) continue;
    const int i = k0_ + k;
    const imu::ImuStepResidual step(Gyro(i), Gyro(i + 1), Accel(i), Accel(i + 1), imu_t_[i + 1] - imu_t_[i],
                                    opt_.gravity_magnitude, sqrt_info_[k]);
    const double dt = imu_t_[i + 1] - imu_t_[i];
    if (with_matrices_) {
      b.imu_blocks.push_back(p.AddResidualBlock(
          groundtruth::ImuStepGravityWithMatrices<kShapes.gyro, kShapes.accel>::Create(step, dt), nullptr,
          x_.q[k].data(), x_.s[k].data(), x_.q[k + 1].data(), x_.s[k + 1].data(), g, &x_.dg, x_.mg.data(),
          x_.ma.data()));
    } else {
      b.imu_blocks.push_back(p.AddResidualBlock(
          new groundtruth::ImuStepGravityAnalytic(step, 0.5 * (Gyro(i) + Gyro(i + 1)),
                                                  0.5 * (Accel(i) + Accel(i + 1)), dt,
                                                  opt_.gravity_magnitude),
          nullptr, x_.q[k].data(), x_.s[k].data(), x_.q[k + 1].data(), x_.s[k + 1].data(), g, &x_.dg));
    }
    b.block_time[b.imu_blocks.back()] = imu_t_[i];
  }
  if (pose_) p.AddParameterBlock(x_.q_bs.data(), 4, rotation);
  p.AddParameterBlock(x_.t_bs.data(), 3);
  for (double& o : x_.offset) p.AddParameterBlock(&o, 1);
  p.AddParameterBlock(&x_.zero, 1);
  p.SetParameterBlockConstant(&x_.zero);
  for (size_t j = 0; j < tr_.t.size(); ++j) {
    const int s = state_of_sample[j];
    if (s < 0) continue;
    const int k = k0_ + s;
    const OffsetWeights w = basis_.At(tr_.t[j]);
    double* oa = w.a >= 0 ? &x_.offset[w.a] : &x_.zero;
    double* ob = w.b >= 0 ? &x_.offset[w.b] : &x_.zero;
    ceres::LossFunction* loss = robust ? new ceres::HuberLoss(3.0) : nullptr;
    groundtruth::TrackerSample c;
    c.dt0 = tr_.t[j] - imu_t_[k];
    c.wa = w.wa;
    c.wb = w.wb;
    c.gyro = Gyro(k);
    c.accel = Accel(k);
    c.p = tr_.p[j];
    c.g = opt_.gravity_magnitude;
    c.inv_sp = 1.0 / sigma_p_;
    if (pose_) {
      c.q = tr_.q[j];
      c.inv_sr = 1.0 / sigma_r_;
      b.tracker_blocks.push_back(p.AddResidualBlock(groundtruth::TrackerPoseResidual::Create(c), loss,
                                                    x_.q[s].data(), x_.s[s].data(), g, x_.q_bs.data(),
                                                    x_.t_bs.data(), oa, ob));
    } else {
      b.tracker_blocks.push_back(p.AddResidualBlock(groundtruth::TrackerPositionResidual::Create(c), loss,
                                                    x_.q[s].data(), x_.s[s].data(), g, x_.t_bs.data(), oa,
                                                    ob));
    }
    b.tracker_sample.push_back(static_cast<int>(j));
    b.block_time[b.tracker_blocks.back()] = imu_t_[k];
  }
  return b;
}

// built_ for the current states and association; the old problem is released first, so that two
// problems are never held at once (with storage_, the run's peak memory).
void Solver::Rebuild(bool robust) {
  built_ = BuiltProblem();
  built_ = BuildProblem(robust, state_of_sample_);
}

// The time of every residual row of `b`, in Ceres' row order, for the correlation-robust
// covariance: bins of one IMU period; each state touches the rows of two IMU steps and its
// tracker samples, so a window of a few bins already spans a nuisance block's support.
ScoreTimes Solver::Times(const BuiltProblem& b) const {
  ScoreTimes times;
  std::vector<ceres::ResidualBlockId> ids;
  b.problem->GetResidualBlocks(&ids);
  std::unordered_map<ceres::ResidualBlockId, int> tracker;
  for (const ceres::ResidualBlockId id : b.tracker_blocks) tracker[id] = 1;
  // Streams for the bandwidth: IMU steps 0 (rotation and position-velocity rows; the bias rows
  // none), tracker position 1, tracker rotation 2.
  for (const ceres::ResidualBlockId id : ids) {
    const int n = b.problem->GetCostFunctionForResidualBlock(id)->num_residuals();
    times.row_time_s.insert(times.row_time_s.end(), n, b.block_time.at(id));
    for (int j = 0; j < n; ++j)
      times.row_stream.push_back(tracker.count(id) ? (j < 3 ? 1 : 2) : (j < 9 ? 0 : -1));
  }
  times.bin_s = sig_.h;
  times.min_bandwidth_s = 4.0 * sig_.h;
  return times;
}

// Levenberg-Marquardt on the chain's block-tridiagonal normal equations (groundtruth_chain.h),
// started as Gauss-Newton (a large trust region: initialised close to the optimum, a cautious
// start costs 3-4x the iterations here for the same minimum).
void Solver::Solve(int max_iterations, double function_tolerance) {
  groundtruth::ChainSolveOptions so;
  so.max_iterations = max_iterations;
  so.function_tolerance = function_tolerance;
  so.initial_trust_region_radius = 1e10;
  groundtruth::ChainSystem chain(built_.problem.get(), StateBlocks(*built_.problem),
                                 GlobalBlocks(estimate_matrices_), &storage_);
  summary_ = chain.Solve(so, hooks_, &timer_.current());
  res_.num_iterations += summary_.iterations;
}

TrackerErrors Solver::Errors() const {
  TrackerErrors e;
  for (const ceres::ResidualBlockId id : built_.tracker_blocks) {
    double r[6];
    built_.problem->EvaluateResidualBlock(id, false, nullptr, r, nullptr);
    const Vector3d rp = Eigen::Map<const Vector3d>(r) * sigma_p_;
    e.position_norm.push_back(rp.norm());
    for (int c = 0; c < 3; ++c) e.position_abs.push_back(std::abs(rp[c]));
    if (pose_) {
      const Vector3d rr = Eigen::Map<const Vector3d>(r + 3) * sigma_r_;
      e.rotation_norm.push_back(rr.norm());
      for (int c = 0; c < 3; ++c) e.rotation_abs.push_back(std::abs(rr[c]));
    }
  }
  return e;
}

// Round 1: robust loss, prior tracker noise. Then the tracker noise from the residuals, gating
// (once), and plain least squares, repeated only while the tracker-to-state association changes
// (the offset moved by more than half a sample). The last problem built is the one the
// statistics and the covariance read, weighted by the last noise estimate.
void Solver::SolveRounds() {
  timer_.Begin(kStages[4]);
  state_of_sample_ = Associate();
  Rebuild(/*robust=*/true);
  Solve(opt_.max_iterations, 1e-6);
  timer_.Begin(kStages[5]);
  Reweight(/*gate=*/true);
}

// Rounds of: tracker noise from the residuals, gating (once, if asked), re-association and a
// plain least-squares solve, until the association no longer changes (at most 3).
void Solver::Reweight(bool gate) {
  for (int round = 0; round < 3; ++round) {
    const TrackerErrors e = Errors();
    // Robust sigmas of the residual components; with no tracker block at all the weights stay
    // (and CheckTrust fails the result: fewer than 100 samples used).
    if (!e.position_abs.empty()) sigma_p_ = std::max(1e-6, stats::ZeroMadSigma(e.position_abs));
    if (pose_ && !e.rotation_abs.empty()) sigma_r_ = std::max(1e-6, stats::ZeroMadSigma(e.rotation_abs));
    if (gate && round == 0) {
      for (size_t b = 0; b < built_.tracker_blocks.size(); ++b) {
        const double zp = e.position_norm[b] / (sigma_p_ * std::sqrt(3.0));
        const double zr = pose_ ? e.rotation_norm[b] / (sigma_r_ * std::sqrt(3.0)) : 0.0;
        if (zp > opt_.outlier_threshold || zr > opt_.outlier_threshold) {
          tracker_used_[built_.tracker_sample[b]] = false;
          ++res_.cleaning.num_residual_outliers;
        }
      }
    }
    std::vector<int> before = state_of_sample_;
    for (size_t j = 0; j < before.size(); ++j) {
      if (!tracker_used_[j]) before[j] = -1;
    }
    state_of_sample_ = Associate();
    Rebuild(/*robust=*/false);
    if (round > 0 && before == state_of_sample_) break;
    Solve(opt_.max_iterations, 1e-9);
  }
  res_.final_cost = summary_.final_cost;
  res_.converged = summary_.converged;
  res_.tracker_position_sigma_m = sigma_p_;
  res_.tracker_rotation_sigma_rad = pose_ ? sigma_r_ : 0.0;
  res_.cleaning.num_used = static_cast<int>(built_.tracker_blocks.size());
  res_.cleaning.num_outside_imu = 0;
  for (size_t j = 0; j < tr_.t.size(); ++j) {
    if (tracker_used_[j] && state_of_sample_[j] < 0) ++res_.cleaning.num_outside_imu;
  }
}

// auto: the score test at the calibrated solution and, when it rejects, the scale-misalignment
// solve from there, kept only when its matrices are plausible (ImplausibleMatrices): a rejection
// says the calibrated model misfits, not that scale errors are the cause, and on real data
// (V2_03, data_specs/align_groundtruth_report.md) the refit absorbs other misfit into M_a. The
// other models were asked for and are not tested: the test costs a second covariance of the
// whole problem.
void Solver::ChooseImuModel() {
  ImuModelSelection& sel = res_.imu_model_selection;
  if (opt_.imu_model != ImuModel::kAuto) {
    sel.skipped = true;
    sel.reason = opt_.imu_model == ImuModel::kCalibrated
                     ? "not tested: the calibrated model was asked for (--imu-model auto runs the score test)"
                     : "not tested: the scale-misalignment model was asked for";
    res_.imu_model = opt_.imu_model;
    if (opt_.imu_model == ImuModel::kScaleMisalignment) {
      const std::string why = ImplausibleMatrices();
      if (!why.empty()) res_.trust.Fail(why + ": the scale-misalignment model does not explain this data");
    }
    return;
  }
  ScoreTest();
  if (!sel.rejected) return;
  // The calibrated solution, to return to when the refit is implausible.
  const Blocks x = x_;
  const double sigma_p = sigma_p_, sigma_r = sigma_r_;
  const std::vector<bool> tracker_used = tracker_used_;
  const std::vector<int> state_of_sample = state_of_sample_;
  const groundtruth::ChainSummary summary = summary_;
  with_matrices_ = estimate_matrices_ = true;
  gravity_free_ = false;  // held at the option under scale-misalignment (groundtruth_residuals.h)
  x_.dg = 0.0;
  Reweight(/*gate=*/false);
  const std::string why = ImplausibleMatrices();
  if (why.empty()) {
    res_.imu_model = ImuModel::kScaleMisalignment;
    return;
  }
  x_ = x;
  sigma_p_ = sigma_p, sigma_r_ = sigma_r;
  tracker_used_ = tracker_used;
  state_of_sample_ = state_of_sample;
  summary_ = summary;
  with_matrices_ = estimate_matrices_ = false;
  gravity_free_ = opt_.estimate_gravity_magnitude;
  Rebuild(/*robust=*/false);
  sel.reason += "; the scale-misalignment refit is implausible (" + why + "), so the calibrated fit is kept";
  res_.trust.Warn(
      "the score test rejects the calibrated IMU model, but a scale-misalignment refit does not explain "
      "the misfit (" +
      why + "): the calibrated fit is kept, and its residuals hold unmodelled errors");
}

// Empty when every entry of M_g - I and M_a - I is within max_imu_matrix_deviation, else a
// sentence naming the worst entry.
std::string Solver::ImplausibleMatrices() const {
  double worst = 0.0;
  std::string name;
  for (const bool gyro : {true, false}) {
    const imu::MatrixShape shape = gyro ? kShapes.gyro : kShapes.accel;
    const Eigen::Matrix3d d = imu::MatrixFromParams<double>(shape, gyro ? x_.mg.data() : x_.ma.data()) -
                              Eigen::Matrix3d::Identity();
    Eigen::Index i = 0, j = 0;
    const double m = d.cwiseAbs().maxCoeff(&i, &j);
    if (m > worst) {
      worst = m;
      std::ostringstream os;
      os.precision(4);
      os << (gyro ? "M_g(" : "M_a(") << i << "," << j << ") = " << d(i, j) + (i == j ? 1.0 : 0.0);
      name = os.str();
    }
  }
  if (worst <= opt_.max_imu_matrix_deviation) return "";
  std::ostringstream os;
  os.precision(3);
  os << name << ", " << worst * 100 << " % from the calibrated model, more than the "
     << opt_.max_imu_matrix_deviation * 100 << " % a MEMS IMU's scale and misalignment errors reach";
  return os.str();
}

// Score (Lagrange multiplier) test of the calibrated model against scale-misalignment, at the
// calibrated solution and without a second solve: with g = J^T r the gradient of the cost in the
// 15 matrix directions at M = I and C_MM their block of the inverse information of the full
// problem (every state free), LM = g^T C_MM g is chi^2 with 15 dof on a calibrated IMU. The other
// gradients vanish at the calibrated solution, so this is the efficient score. The IMU rows are
// whitened by sensor.yaml, the tracker rows by the noise estimated from the residuals.
void Solver::ScoreTest() {
  ImuModelSelection& sel = res_.imu_model_selection;
  with_matrices_ = estimate_matrices_ = true;
  BuiltProblem b = BuildProblem(/*robust=*/false, state_of_sample_);
  with_matrices_ = estimate_matrices_ = false;
  const ScoreTimes times = Times(b);
  groundtruth::ChainSystem chain(b.problem.get(), StateBlocks(*b.problem), GlobalBlocks(/*matrices=*/true),
                                 &storage_);
  const MarginalInformation m = chain.Marginal({x_.mg.data(), x_.ma.data()}, &times);
  std::vector<double> undetermined;
  const Eigen::MatrixXd c = InverseInformation(m.S, &undetermined);
  if (!m.nuisance_determined || !undetermined.empty()) {
    sel.skipped = true;
    sel.reason =
        "score test skipped: the motion does not excite the IMU scale/misalignment terms (their information "
        "is rank deficient)";
    return;
  }
  const Eigen::VectorXd sd = c.diagonal().cwiseMax(0.0).cwiseSqrt();
  Eigen::Index worst = 0;
  if (sd.maxCoeff(&worst) > opt_.max_imu_matrix_std) {
    std::ostringstream os;
    os.precision(3);
    const int ng = imu::NumMatrixParams(kShapes.gyro);
    const bool gyro = worst < ng;
    const std::array<int, 2> e =
        imu::MatrixEntry(gyro ? kShapes.gyro : kShapes.accel, static_cast<int>(gyro ? worst : worst - ng));
    const int row = e[0], col = e[1];
    os << "score test skipped: the motion does not excite the IMU scale/misalignment terms enough ("
       << (gyro ? "M_g" : "M_a") << "(" << row << "," << col << ") would have a standard deviation of "
       << sd[worst] << ", more than " << opt_.max_imu_matrix_std << ")";
    sel.skipped = true;
    sel.reason = os.str();
    return;
  }
  sel.tested = true;
  // The decision is the form robust to time-correlated residuals, as calibrate-imu-camera's:
  // g^T V^-1 g with V = AtLeast(M, S) the Newey-West variance of the score (marginal.h), never
  // below its white-noise variance, so that residuals correlated in time (which make g larger
  // than S predicts) are not read as an IMU error; the white g^T S^-1 g is reported beside it.
  // Its price: at the calibrated fit a real scale error makes the residuals smooth and
  // long-correlated, so V grows with the very error tested and a small one goes unseen.
  sel.statistic = m.gradient.dot(c * m.gradient);
  sel.statistic_robust = m.gradient.dot(InverseInformation(AtLeast(m.M, m.S)) * m.gradient);
  sel.dof = kMatrixDof;
  sel.p_value =
      imu::ChiSquareUpperTail(opt_.imu_model_check_robust ? sel.statistic_robust : sel.statistic, sel.dof);
  sel.rejected = sel.p_value < opt_.imu_model_check_p_value;
  std::ostringstream os;
  os.precision(4);
  if (opt_.imu_model_check_robust) {
    os << "score test of the IMU scale/misalignment terms, robust to time-correlated residuals: chi^2 = "
       << sel.statistic_robust << " on " << sel.dof << " dof (" << sel.statistic
       << " taking the residuals as white), p = " << sel.p_value;
  } else {
    os << "score test of the IMU scale/misalignment terms taking the residuals as white: chi^2 = "
       << sel.statistic << " on " << sel.dof << " dof (" << sel.statistic_robust
       << " in the form robust to time-correlated residuals), p = " << sel.p_value;
  }
  os << (sel.rejected ? ": the IMU shows scale/misalignment errors the calibrated model cannot represent"
                      : ": no scale/misalignment errors visible");
  sel.reason = os.str();
}

void Solver::Statistics() {
  const TrackerErrors e = Errors();
  res_.tracker_position_m = Stats(e.position_norm);
  res_.tracker_rotation_rad = Stats(e.rotation_norm);
  for (size_t b = 0; b < built_.tracker_blocks.size(); ++b) {
    res_.residual_t_ns.push_back(tr_.t_ns[built_.tracker_sample[b]]);
    res_.residual_position_m.push_back(e.position_norm[b]);
    res_.residual_rotation_rad.push_back(pose_ ? e.rotation_norm[b] : 0.0);
  }
  std::vector<double> rr, rpv, rb;
  for (const ceres::ResidualBlockId id : built_.imu_blocks) {
    double r[15];
    built_.problem->EvaluateResidualBlock(id, false, nullptr, r, nullptr);
    for (int c = 0; c < 3; ++c) rr.push_back(std::abs(r[c]));
    for (int c = 3; c < 9; ++c) rpv.push_back(std::abs(r[c]));
    for (int c = 9; c < 15; ++c) rb.push_back(std::abs(r[c]));
  }
  res_.imu_rotation_whitened = Stats(rr);
  res_.imu_position_velocity_whitened = Stats(rpv);
  res_.imu_bias_whitened = Stats(rb);
  FitCheck& f = res_.fit;
  const double sqrt3 = std::sqrt(3.0);
  f.tracker_position_rms_per_axis_m = res_.tracker_position_m.rms / sqrt3;
  f.tracker_rotation_rms_per_axis_rad = res_.tracker_rotation_rad.rms / sqrt3;
  f.tracker_position_whitened_rms = f.tracker_position_rms_per_axis_m / sigma_p_;
  f.tracker_rotation_whitened_rms = pose_ ? f.tracker_rotation_rms_per_axis_rad / sigma_r_ : 0.0;
  const int associated = res_.cleaning.num_used + res_.cleaning.num_residual_outliers;
  f.outlier_fraction =
      associated > 0 ? static_cast<double>(res_.cleaning.num_residual_outliers) / associated : 0.0;
  auto square = [](double x) { return x * x; };
  f.gyro_chi2_per_n = square(res_.imu_rotation_whitened.rms);
  f.accel_chi2_per_n = square(res_.imu_position_velocity_whitened.rms);
  f.bias_chi2_per_n = square(res_.imu_bias_whitened.rms);
}

void Solver::ExportStates() {
  res_.body_from_sensor =
      Rigid3d(Eigen::Map<const Quaterniond>(x_.q_bs.data()), Eigen::Map<const Vector3d>(x_.t_bs.data()));
  res_.gravity_magnitude_estimated = gravity_free_;
  res_.gravity_magnitude = opt_.gravity_magnitude + x_.dg;
  res_.gravity_in_tracker = GravityInWorld(x_.world_q_gravity.data(), res_.gravity_magnitude);
  res_.offset_reference_ns = NsFromSeconds(basis_.t_ref, t0_);
  res_.knot_spacing_s = basis_.spacing;
  res_.offset_params = x_.offset;
  res_.gyro_matrix = imu::MatrixFromParams<double>(kShapes.gyro, x_.mg.data());
  res_.accel_matrix = imu::MatrixFromParams<double>(kShapes.accel, x_.ma.data());
  // The states of the segments kept (a dropped segment has none).
  std::vector<int> rows;
  for (int k = 0; k < ns_; ++k) {
    if (Active(k)) rows.push_back(k);
  }
  const int n = static_cast<int>(rows.size());
  res_.state_t_ns.clear();
  res_.p_RB.resize(n, 3);
  res_.v_RB.resize(n, 3);
  res_.gyro_bias.resize(n, 3);
  res_.accel_bias.resize(n, 3);
  res_.q_RB_wxyz.resize(n, 4);
  for (int r = 0; r < n; ++r) {
    const int k = rows[r];
    res_.state_t_ns.push_back(imu_.t_ns[k0_ + k]);
    Quaterniond q = Eigen::Map<const Quaterniond>(x_.q[k].data()).normalized();
    if (q.w() < 0) q.coeffs() *= -1.0;
    res_.q_RB_wxyz.row(r) << q.w(), q.x(), q.y(), q.z();
    for (int c = 0; c < 3; ++c) {
      res_.p_RB(r, c) = x_.s[k][c];
      res_.v_RB(r, c) = x_.s[k][3 + c];
      res_.gyro_bias(r, c) = x_.s[k][6 + c];
      res_.accel_bias(r, c) = x_.s[k][9 + c];
    }
  }
}

// Marginal covariance of the global parameters, in the tangents of their manifolds:
// [R_BS (3, pose only), t_BS (3), gravity tilt (2), offset parameters].
// The per-state blocks in the problem, state by state (a dropped segment's states are not).
std::vector<std::vector<double*>> Solver::StateBlocks(const ceres::Problem& p) {
  std::vector<std::vector<double*>> blocks;
  for (int k = 0; k < ns_; ++k) {
    if (!p.HasParameterBlock(x_.q[k].data())) continue;
    blocks.push_back({x_.q[k].data(), x_.s[k].data()});
  }
  return blocks;
}

// The global blocks, in the order of Covariance's columns: R_BS (pose trackers), t_BS, gravity,
// the offset parameters, |g| (when estimated) and, when asked, M_g and M_a.
std::vector<double*> Solver::GlobalBlocks(bool matrices) {
  std::vector<double*> blocks;
  if (pose_) blocks.push_back(x_.q_bs.data());
  blocks.push_back(x_.t_bs.data());
  blocks.push_back(x_.world_q_gravity.data());
  for (double& o : x_.offset) blocks.push_back(&o);
  if (gravity_free_) blocks.push_back(&x_.dg);
  if (matrices) {
    blocks.push_back(x_.mg.data());
    blocks.push_back(x_.ma.data());
  }
  return blocks;
}

void Solver::Covariance() {
  const std::vector<double*> blocks = GlobalBlocks(estimate_matrices_);
  const ScoreTimes times = Times(built_);
  groundtruth::ChainSystem chain(built_.problem.get(), StateBlocks(*built_.problem), blocks, &storage_);
  const MarginalInformation m = chain.Marginal(blocks, &times);
  std::vector<double> undetermined;
  const Eigen::MatrixXd c_white = InverseInformation(m.S, &undetermined);
  if (!m.nuisance_determined || !undetermined.empty()) {
    res_.trust.Fail(
        "covariance of the global parameters is rank deficient (unobservable: too little motion?)");
    return;
  }
  ResidualCorrelation(m);
  // White first (kept as *_white), then the stated sandwich P M P.
  StoreCovariance(c_white, nullptr);
  res_.body_from_sensor_covariance_white = res_.body_from_sensor_covariance;
  res_.gravity_direction_std_white_rad = res_.gravity_direction_std_rad;
  res_.gravity_magnitude_std_white = res_.gravity_magnitude_std;
  res_.offset_cov_white = res_.offset_cov;
  res_.gyro_matrix_std_white = res_.gyro_matrix_std;
  res_.accel_matrix_std_white = res_.accel_matrix_std;
  StoreCovariance(SandwichCovariance(m.S, m.M), &res_.trust);
}

void Solver::ResidualCorrelation(const MarginalInformation& m) {
  // Each stream in time order (IMU steps: rotation, position-velocity rows; tracker samples:
  // position, rotation rows), whitened, and its variance inflation over the bandwidth.
  res_.covariance_bandwidth_s = m.bandwidth_s;
  std::vector<ceres::ResidualBlockId> ids;
  built_.problem->GetResidualBlocks(&ids);
  std::unordered_map<ceres::ResidualBlockId, long> first;
  long row = 0;
  for (const ceres::ResidualBlockId id : ids) {
    first[id] = row;
    row += built_.problem->GetCostFunctionForResidualBlock(id)->num_residuals();
  }
  auto stream = [&](const std::vector<ceres::ResidualBlockId>& blocks, int offset, int width) {
    Eigen::MatrixXd x(blocks.size(), width);
    for (size_t k = 0; k < blocks.size(); ++k)
      x.row(k) = m.residuals.segment(first.at(blocks[k]) + offset, width).transpose();
    return x;
  };
  const int imu_lags = static_cast<int>(std::lround(m.bandwidth_s / sig_.h));
  res_.imu_residual_autocorrelation = IntegratedAutocorrelation(stream(built_.imu_blocks, 0, 9), imu_lags);
  const auto& tb = built_.tracker_blocks;
  if (tb.size() < 2) return;
  const double span = tr_.t[built_.tracker_sample.back()] - tr_.t[built_.tracker_sample.front()];
  const double period = span / (tb.size() - 1);
  const int lags = period > 0 ? static_cast<int>(std::lround(m.bandwidth_s / period)) : 0;
  res_.tracker_position_residual_autocorrelation = IntegratedAutocorrelation(stream(tb, 0, 3), lags);
  if (pose_)
    res_.tracker_rotation_residual_autocorrelation = IntegratedAutocorrelation(stream(tb, 3, 3), lags);
}

void Solver::StoreCovariance(const Eigen::MatrixXd& c, Trust* trust) {
  const int nrot = pose_ ? 3 : 0;
  const int nm = estimate_matrices_ ? kMatrixDof : 0;
  Eigen::Matrix<double, 6, 6>& out = res_.body_from_sensor_covariance;
  out.bottomRightCorner<3, 3>() = c.block(nrot, nrot, 3, 3);
  if (pose_) {
    out.topLeftCorner<3, 3>() = c.topLeftCorner(3, 3);
    out.topRightCorner<3, 3>() = c.block(0, nrot, 3, 3);
    out.bottomLeftCorner<3, 3>() = c.block(nrot, 0, 3, 3);
  }
  res_.gravity_direction_std_rad = std::sqrt(c.block(nrot + 3, nrot + 3, 2, 2).trace());
  const int oo = nrot + 3 + 2;
  res_.offset_cov = c.block(oo, oo, basis_.num_params, basis_.num_params);
  const int og = oo + basis_.num_params;
  res_.gravity_magnitude_std = gravity_free_ ? std::sqrt(std::max(0.0, c(og, og))) : 0.0;
  if (estimate_matrices_) {
    const Eigen::VectorXd sd = c.diagonal().tail(nm).cwiseMax(0.0).cwiseSqrt();
    const int ng = imu::NumMatrixParams(kShapes.gyro);
    res_.gyro_matrix_std = imu::EntryMatrix(kShapes.gyro, sd.head(ng));
    res_.accel_matrix_std = imu::EntryMatrix(kShapes.accel, sd.tail(nm - ng));
    if (trust != nullptr && sd.maxCoeff() > opt_.max_imu_matrix_std) {
      std::ostringstream os;
      os.precision(3);
      os << "the motion does not determine the IMU scale/misalignment matrices well (largest standard "
            "deviation "
         << sd.maxCoeff() << ", more than " << opt_.max_imu_matrix_std << "): prefer the calibrated model";
      trust->Warn(os.str());
    }
  }
}

void Solver::CheckTrust() {
  Trust& t = res_.trust;
  const OffsetSearch& s = res_.search;
  if (s.best_score < 0.5)
    t.Fail("offset search: best correlation " + std::to_string(s.best_score) + " < 0.5");
  if (s.second_peak_score > 0.95 * s.best_score) {
    t.Fail("offset search is ambiguous (a second peak scores within 5% of the best)");
  }
  if (res_.cleaning.num_used < 100) t.Fail("fewer than 100 tracker samples used");
  if (summary_.failed) t.Fail("solver failed: " + summary_.message);
  // The fit against the noise model. The tracker residuals must be tracker noise: within
  // max_tracker_noise_ratio of the prior sigmas (motion capture and total stations measure to
  // about a millimetre; residuals ten times that are a trajectory that IMU and tracker disagree
  // on, not noise), close to Gaussian (RMS within max_tracker_whitened_rms of the robust sigma:
  // a misfit confined to part of the sequence inflates the RMS, not the MAD), and few gated.
  // With one state per IMU sample the IMU rows share the redundancy with the tracker, so a sound
  // fit has chi^2/n below 1 (V2_03: 0.1 gyro, 0.4 accel); chi^2/n = 9 is an IMU that disagrees
  // with the trajectory by 3 sigma throughout, which its sensor.yaml noise model does not allow.
  if (res_.cleaning.num_used == 0) return;
  const FitCheck& f = res_.fit;
  auto num = [](double x, int digits) {
    std::ostringstream os;
    os.precision(digits);
    os << x;
    return os.str();
  };
  const double ratio = opt_.max_tracker_noise_ratio;
  if (f.tracker_position_rms_per_axis_m > ratio * opt_.tracker_position_sigma_m) {
    t.Fail("tracker position residuals " + num(f.tracker_position_rms_per_axis_m * 1e3, 3) +
           " mm RMS per axis, more than " + num(ratio, 3) + "x the tracker noise of " +
           num(opt_.tracker_position_sigma_m * 1e3, 3) + " mm: the data contradict the fit");
  }
  if (pose_ && f.tracker_rotation_rms_per_axis_rad > ratio * opt_.tracker_rotation_sigma_rad) {
    t.Fail("tracker rotation residuals " + num(f.tracker_rotation_rms_per_axis_rad * kDegPerRad, 3) +
           " deg RMS per axis, more than " + num(ratio, 3) + "x the tracker noise of " +
           num(opt_.tracker_rotation_sigma_rad * kDegPerRad, 3) + " deg: the data contradict the fit");
  }
  const double w = std::max(f.tracker_position_whitened_rms, f.tracker_rotation_whitened_rms);
  if (w > opt_.max_tracker_whitened_rms) {
    t.Fail("tracker residuals are not noise: their RMS is " + num(w, 3) + "x the robust sigma (more than " +
           num(opt_.max_tracker_whitened_rms, 3) + "x: a misfit over part of the sequence)");
  }
  if (f.outlier_fraction > opt_.max_outlier_fraction) {
    t.Fail(num(100 * f.outlier_fraction, 3) + "% of the tracker samples were gated as outliers (more than " +
           num(100 * opt_.max_outlier_fraction, 3) + "%): the fit does not explain the data");
  }
  const std::pair<const char*, double> imu[] = {{"gyroscope", f.gyro_chi2_per_n},
                                                {"accelerometer", f.accel_chi2_per_n},
                                                {"bias random walk", f.bias_chi2_per_n}};
  for (const auto& [name, chi2] : imu) {
    if (chi2 > opt_.max_imu_chi2_per_n) {
      t.Fail(std::string("IMU ") + name + " residuals chi^2/n = " + num(chi2, 3) +
             " against the sensor.yaml noise (more than " + num(opt_.max_imu_chi2_per_n, 3) +
             "): wrong noise model or wrong solution");
    }
  }
}

}  // namespace

void GroundTruthOptions::Check() const {
  auto fail = [](const std::string& m) { throw std::invalid_argument("GroundTruthOptions: " + m); };
  if (!(knot_spacing_s > 0)) fail("knot_spacing_s must be > 0");
  if (!(search_range_s >= 1.0)) fail("search_range_s must be >= 1 s");
  if (!(search_coarse_step_s > 0 && search_coarse_step_s <= 0.05))
    fail("search_coarse_step_s must be in (0, 0.05] s");
  if (!(search_smoothing_s > 0 && search_smoothing_s < 0.5)) fail("search_smoothing_s must be in (0, 0.5) s");
  if (!(gravity_magnitude > 9 && gravity_magnitude < 10.5))
    fail("gravity_magnitude must be in (9, 10.5) m/s^2");
  if (!(max_tracker_rate_rad_s > 0) || !(max_tracker_speed_m_s > 0)) fail("jump limits must be > 0");
  if (!(outlier_threshold > 2)) fail("outlier_threshold must be > 2 sigma");
  if (!(dropout_factor > 1)) fail("dropout_factor must be > 1");
  if (!(irregular_fraction > 0 && irregular_fraction < dropout_factor - 1)) {
    fail("irregular_fraction must be in (0, dropout_factor - 1)");
  }
  if (!(min_segment_s > 0)) fail("min_segment_s must be > 0");
  if (!(max_tracker_noise_ratio > 1) || !(max_tracker_whitened_rms > 1))
    fail("residual ratio limits must be > 1");
  if (!(max_outlier_fraction > 0 && max_outlier_fraction < 1)) fail("max_outlier_fraction must be in (0, 1)");
  if (!(max_imu_chi2_per_n > 1)) fail("max_imu_chi2_per_n must be > 1");
  if (max_iterations < 1) fail("max_iterations must be >= 1");
  if (!(imu_model_check_p_value > 0 && imu_model_check_p_value < 1))
    fail("imu_model_check_p_value must be in (0, 1)");
  if (!(max_imu_matrix_std > 0)) fail("max_imu_matrix_std must be > 0");
  if (!(max_imu_matrix_deviation > 0)) fail("max_imu_matrix_deviation must be > 0");
  if (!(tracker_position_sigma_m > 0) || !(tracker_rotation_sigma_rad > 0))
    fail("tracker sigmas must be > 0");
}

double GroundTruthResult::OffsetAt(TimestampNs t_sensor_ns) const {
  const OffsetBasis b{offset_model, 0.0, knot_spacing_s, static_cast<int>(offset_params.size())};
  return b.Eval(offset_params, SecondsSince(t_sensor_ns, offset_reference_ns));
}

double GroundTruthResult::OffsetStdAt(TimestampNs t_sensor_ns) const {
  const OffsetBasis b{offset_model, 0.0, knot_spacing_s, static_cast<int>(offset_params.size())};
  const OffsetWeights w = b.At(SecondsSince(t_sensor_ns, offset_reference_ns));
  Eigen::VectorXd j = Eigen::VectorXd::Zero(offset_params.size());
  if (w.a >= 0) j[w.a] += w.wa;
  if (w.b >= 0) j[w.b] += w.wb;
  if (offset_cov.rows() != j.size()) return 0.0;  // no covariance (rank deficient): see trust
  return std::sqrt(std::max(0.0, j.dot(offset_cov * j)));
}

std::string GroundTruthResult::BriefReport() const {
  std::ostringstream os;
  os << "offset " << (offset_params.empty() ? 0.0 : offset_params[0]) << " s";
  if (offset_model == OffsetModel::kLinear && offset_params.size() > 1)
    os << ", drift " << offset_params[1] * 1e6 << " ppm";
  os << "; T_BS t = " << body_from_sensor.translation.transpose() << " m, rotation "
     << so3::Angle(body_from_sensor.rotation) * kDegPerRad << " deg; tracker sigma "
     << tracker_position_sigma_m * 1e3 << " mm / " << tracker_rotation_sigma_rad * kDegPerRad
     << " deg; IMU whitened rms rot " << imu_rotation_whitened.rms << " pv "
     << imu_position_velocity_whitened.rms << "; " << cleaning.num_used << " tracker samples used, "
     << num_iterations << " iterations, " << solve_time_s << " s";
  for (const std::string& p : trust.problems) os << "; UNUSABLE: " << p;
  return os.str();
}

GroundTruthResult AlignGroundTruth(const ImuSamples& imu, const io::ImuNoise& noise,
                                   const TrackerSamples& tracker, const GroundTruthOptions& options,
                                   const RunHooks& hooks) {
  return Solver(imu, noise, tracker, options, hooks).Run();
}

}  // namespace eurocalib::solvers
