#include "calib/solvers/groundtruth_alignment.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <memory>
#include <sstream>
#include <stdexcept>

#include <ceres/ceres.h>

#include "calib/core/kabsch.h"
#include "calib/core/manifolds.h"
#include "calib/core/so3.h"
#include "calib/core/statistics.h"
#include "calib/imu/imu_noise.h"
#include "calib/imu/imu_residuals.h"
#include "calib/solvers/groundtruth_residuals.h"
#include "calib/solvers/groundtruth_search.h"
#include "calib/solvers/groundtruth_tracker.h"

namespace eurocalib::solvers {
namespace {

using Eigen::Quaterniond;
using Eigen::Vector3d;
using groundtruth::OffsetBasis;
using groundtruth::OffsetWeights;

// The plan of one run, in order (RunHooks progress and GroundTruthResult::stage_seconds).
constexpr const char* kStages[] = {"validate input", "clean tracker stream", "offset search",
                                   "initialise",     "robust solve",         "reweighted solves",
                                   "statistics",     "covariance",           "trust"};
constexpr int kNumStages = sizeof(kStages) / sizeof(kStages[0]);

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
  std::vector<double> offset;    // OffsetBasis parameters
  double zero = 0.0;             // the constant block of an absent offset weight
};

// One problem and its residual layout: one 15-row IMU step block per pair of consecutive states,
// then one tracker block (6 rows for a pose, 3 for a position) per associated tracker sample,
// in sample order.
struct BuiltProblem {
  std::unique_ptr<ceres::Problem> problem;
  std::vector<ceres::ResidualBlockId> imu_blocks, tracker_blocks;
  std::vector<int> tracker_sample;  // index into the cleaned stream of each tracker block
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
      : imu_(imu), noise_(noise), tracker_(tracker), opt_(opt), hooks_(hooks), timer_(hooks, kNumStages),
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
  void Solve(int max_iterations, double function_tolerance);
  TrackerErrors Errors() const;
  void SolveRounds();
  void Statistics();
  void ExportStates();
  void Covariance();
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

  TimestampNs t0_ = 0;        // first IMU stamp: the origin of every time in seconds
  std::vector<double> imu_t_;  // s since t0
  groundtruth::CleanTracker tr_;
  groundtruth::Signals sig_;
  double o_init_ = 0.0;        // offset found by the search, s
  Quaterniond q_bs_init_ = Quaterniond::Identity();
  Vector3d bg_init_ = Vector3d::Zero();
  int k0_ = 0, k1_ = 0, ns_ = 0;  // states: IMU samples k0..k1, ns of them

  Blocks x_;
  OffsetBasis basis_;
  std::vector<Eigen::Matrix<double, 15, 15>> sqrt_info_;  // per IMU step
  double sigma_p_ = 0.0, sigma_r_ = 0.0;                  // tracker weights, m / rad
  std::vector<bool> tracker_used_;   // false: gated as an outlier
  std::vector<int> state_of_sample_;  // association of the last problem (-1: none)
  BuiltProblem built_;
  ceres::Solver::Summary summary_;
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
  Statistics();
  ExportStates();
  timer_.Begin(kStages[7]);
  Covariance();
  timer_.Begin(kStages[8]);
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
  sqrt_info_.resize(ns_ - 1);
  for (int k = 0; k + 1 < ns_; ++k) {
    sqrt_info_[k] = imu::ImuStepSqrtInformation(noise_, imu_t_[k0_ + k + 1] - imu_t_[k0_ + k]);
  }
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
  ns_ = k1_ - k0_ + 1;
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
  for (int w0 = 0; w0 < ns_; w0 += win) {
    const int w1 = std::min(ns_, w0 + win);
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
      for (int c = 0; c < 3 && ok; ++c) ok = groundtruth::SampleUniform(sig_.accel.col(c), sig_.imu_t0, sig_.h, t, &f[c]);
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
    const int a = std::max(0, k - 4), b = std::min(ns_ - 1, k + 4);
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
    if (k < k0_ || std::abs(tb - imu_t_[k]) > max_dt) continue;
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
    p.AddParameterBlock(x_.q[k].data(), 4, rotation);
    p.AddParameterBlock(x_.s[k].data(), 12);
  }
  double* g = x_.world_q_gravity.data();
  p.AddParameterBlock(g, 4, NewGravityManifold());
  for (int k = 0; k + 1 < ns_; ++k) {
    const int i = k0_ + k;
    b.imu_blocks.push_back(p.AddResidualBlock(
        imu::ImuStepResidual::Create(Gyro(i), Gyro(i + 1), Accel(i), Accel(i + 1), imu_t_[i + 1] - imu_t_[i],
                                     opt_.gravity_magnitude, sqrt_info_[k]),
        nullptr, x_.q[k].data(), x_.s[k].data(), x_.q[k + 1].data(), x_.s[k + 1].data(), g));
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
    const double dt0 = tr_.t[j] - imu_t_[k];
    ceres::LossFunction* loss = robust ? new ceres::HuberLoss(3.0) : nullptr;
    if (pose_) {
      b.tracker_blocks.push_back(p.AddResidualBlock(
          groundtruth::TrackerPoseResidual::Create(dt0, w, Gyro(k), Accel(k), tr_.p[j], tr_.q[j],
                                                   opt_.gravity_magnitude, 1.0 / sigma_p_, 1.0 / sigma_r_),
          loss, x_.q[s].data(), x_.s[s].data(), g, x_.q_bs.data(), x_.t_bs.data(), oa, ob));
    } else {
      b.tracker_blocks.push_back(p.AddResidualBlock(
          groundtruth::TrackerPositionResidual::Create(dt0, w, Gyro(k), Accel(k), tr_.p[j],
                                                       opt_.gravity_magnitude, 1.0 / sigma_p_),
          loss, x_.q[s].data(), x_.s[s].data(), g, x_.t_bs.data(), oa, ob));
    }
    b.tracker_sample.push_back(static_cast<int>(j));
  }
  return b;
}

void Solver::Solve(int max_iterations, double function_tolerance) {
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.max_num_iterations = max_iterations;
  so.num_threads = opt_.num_threads;
  so.function_tolerance = function_tolerance;
  so.gradient_tolerance = 1e-14;
  so.parameter_tolerance = 1e-12;
  so.logging_type = ceres::SILENT;
  // Initialised close to the optimum: start as Gauss-Newton (a large trust region) instead of
  // Ceres' cautious default, which costs 3-4x the iterations here for the same minimum.
  so.initial_trust_region_radius = 1e10;
  summary_ = SolveWithHooks(so, built_.problem.get(), hooks_, &timer_.current());
  res_.num_iterations += static_cast<int>(summary_.iterations.size()) - 1;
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
  built_ = BuildProblem(/*robust=*/true, state_of_sample_);
  Solve(opt_.max_iterations, 1e-6);
  timer_.Begin(kStages[5]);
  for (int round = 0; round < 3; ++round) {
    const TrackerErrors e = Errors();
    // Robust sigmas of the residual components; with no tracker block at all the weights stay
    // (and CheckTrust fails the result: fewer than 100 samples used).
    if (!e.position_abs.empty()) sigma_p_ = std::max(1e-6, stats::ZeroMadSigma(e.position_abs));
    if (pose_ && !e.rotation_abs.empty()) sigma_r_ = std::max(1e-6, stats::ZeroMadSigma(e.rotation_abs));
    if (round == 0) {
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
    built_ = BuildProblem(/*robust=*/false, state_of_sample_);
    if (round > 0 && before == state_of_sample_) break;
    Solve(opt_.max_iterations, 1e-9);
  }
  res_.final_cost = summary_.final_cost;
  res_.converged = summary_.termination_type == ceres::CONVERGENCE;
  res_.tracker_position_sigma_m = sigma_p_;
  res_.tracker_rotation_sigma_rad = pose_ ? sigma_r_ : 0.0;
  res_.cleaning.num_used = static_cast<int>(built_.tracker_blocks.size());
  res_.cleaning.num_outside_imu = 0;
  for (size_t j = 0; j < tr_.t.size(); ++j) {
    if (tracker_used_[j] && state_of_sample_[j] < 0) ++res_.cleaning.num_outside_imu;
  }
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
}

void Solver::ExportStates() {
  res_.body_from_sensor = Rigid3d(Eigen::Map<const Quaterniond>(x_.q_bs.data()), Eigen::Map<const Vector3d>(x_.t_bs.data()));
  res_.gravity_in_tracker = GravityInWorld(x_.world_q_gravity.data(), opt_.gravity_magnitude);
  res_.offset_reference_ns = NsFromSeconds(basis_.t_ref, t0_);
  res_.knot_spacing_s = basis_.spacing;
  res_.offset_params = x_.offset;
  res_.state_t_ns.assign(imu_.t_ns.begin() + k0_, imu_.t_ns.begin() + k1_ + 1);
  res_.p_RB.resize(ns_, 3);
  res_.v_RB.resize(ns_, 3);
  res_.gyro_bias.resize(ns_, 3);
  res_.accel_bias.resize(ns_, 3);
  res_.q_RB_wxyz.resize(ns_, 4);
  for (int k = 0; k < ns_; ++k) {
    Quaterniond q = Eigen::Map<const Quaterniond>(x_.q[k].data()).normalized();
    if (q.w() < 0) q.coeffs() *= -1.0;
    res_.q_RB_wxyz.row(k) << q.w(), q.x(), q.y(), q.z();
    for (int c = 0; c < 3; ++c) {
      res_.p_RB(k, c) = x_.s[k][c];
      res_.v_RB(k, c) = x_.s[k][3 + c];
      res_.gyro_bias(k, c) = x_.s[k][6 + c];
      res_.accel_bias(k, c) = x_.s[k][9 + c];
    }
  }
}

// Marginal covariance of the global parameters, in the tangents of their manifolds:
// [R_BS (3, pose only), t_BS (3), gravity tilt (2), offset parameters].
void Solver::Covariance() {
  ceres::Covariance::Options co;
  co.algorithm_type = ceres::SPARSE_QR;
  co.num_threads = opt_.num_threads;
  ceres::Covariance cov(co);
  std::vector<const double*> blocks;
  if (pose_) blocks.push_back(x_.q_bs.data());
  blocks.push_back(x_.t_bs.data());
  blocks.push_back(x_.world_q_gravity.data());
  for (const double& o : x_.offset) blocks.push_back(&o);
  std::vector<std::pair<const double*, const double*>> pairs;
  for (size_t a = 0; a < blocks.size(); ++a) {
    for (size_t b = a; b < blocks.size(); ++b) pairs.emplace_back(blocks[a], blocks[b]);
  }
  const int nrot = pose_ ? 3 : 0;
  const int dim = nrot + 3 + 2 + basis_.num_params;
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> c(dim, dim);
  if (!cov.Compute(pairs, built_.problem.get()) || !cov.GetCovarianceMatrixInTangentSpace(blocks, c.data())) {
    res_.trust.Fail("covariance of the global parameters is rank deficient (unobservable: too little motion?)");
    return;
  }
  Eigen::Matrix<double, 6, 6>& out = res_.body_from_sensor_covariance;
  out.bottomRightCorner<3, 3>() = c.block(nrot, nrot, 3, 3);
  if (pose_) {
    out.topLeftCorner<3, 3>() = c.topLeftCorner(3, 3);
    out.topRightCorner<3, 3>() = c.block(0, nrot, 3, 3);
    out.bottomLeftCorner<3, 3>() = c.block(nrot, 0, 3, 3);
  }
  res_.gravity_direction_std_rad = std::sqrt(c.block(nrot + 3, nrot + 3, 2, 2).trace());
  res_.offset_cov = c.bottomRightCorner(basis_.num_params, basis_.num_params);
}

void Solver::CheckTrust() {
  Trust& t = res_.trust;
  const OffsetSearch& s = res_.search;
  if (s.best_score < 0.5) t.Fail("offset search: best correlation " + std::to_string(s.best_score) + " < 0.5");
  if (s.second_peak_score > 0.95 * s.best_score) {
    t.Fail("offset search is ambiguous (a second peak scores within 5% of the best)");
  }
  if (res_.cleaning.num_used < 100) t.Fail("fewer than 100 tracker samples used");
  if (summary_.termination_type == ceres::FAILURE) t.Fail("solver failed: " + summary_.message);
  if (res_.imu_rotation_whitened.rms > 10.0 || res_.imu_position_velocity_whitened.rms > 10.0) {
    t.Fail("IMU residuals exceed 10x the sensor.yaml noise (wrong noise model or wrong solution)");
  }
}

}  // namespace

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
  if (!(irregular_fraction > 0 && irregular_fraction < dropout_factor - 1)) {
    fail("irregular_fraction must be in (0, dropout_factor - 1)");
  }
  if (max_iterations < 1) fail("max_iterations must be >= 1");
  if (num_threads < 1) fail("num_threads must be >= 1");
  if (!(tracker_position_sigma_m > 0) || !(tracker_rotation_sigma_rad > 0)) fail("tracker sigmas must be > 0");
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
  if (offset_model == OffsetModel::kLinear && offset_params.size() > 1) os << ", drift " << offset_params[1] * 1e6 << " ppm";
  os << "; T_BS t = " << body_from_sensor.translation.transpose() << " m, rotation "
     << so3::Angle(body_from_sensor.rotation) * kDegPerRad << " deg; tracker sigma "
     << tracker_position_sigma_m * 1e3 << " mm / " << tracker_rotation_sigma_rad * kDegPerRad
     << " deg; IMU whitened rms rot " << imu_rotation_whitened.rms << " pv " << imu_position_velocity_whitened.rms
     << "; " << cleaning.num_used << " tracker samples used, " << num_iterations << " iterations, " << solve_time_s
     << " s";
  for (const std::string& p : trust.problems) os << "; UNUSABLE: " << p;
  return os.str();
}

GroundTruthResult AlignGroundTruth(const ImuSamples& imu, const io::ImuNoise& noise, const TrackerSamples& tracker,
                                   const GroundTruthOptions& options, const RunHooks& hooks) {
  return Solver(imu, noise, tracker, options, hooks).Run();
}

}  // namespace eurocalib::solvers
