// The camera-IMU solver's covariance, residual correlation, variance scales and score tests (the
// IMU model's and the target scale's) (camera_imu_internal.h).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include <ceres/ceres.h>
#include <Eigen/Eigenvalues>

#include "calib/core/so3.h"
#include "calib/core/statistics.h"
#include "calib/imu/imu_noise.h"
#include "calib/solvers/camera_imu_internal.h"

namespace eurocalib::solvers::camera_imu_internal {

template <int N>
void Solver<N>::Covariance() {
  // The covariance problem always carries the IMU matrices: the scale-misalignment model
  // estimates them; the calibrated model has them at identity for its score test, and its
  // covariance is then the one with them held there.
  // The target scale is always held at 1 (scored only).
  ceres::Problem problem;
  ProblemSpec spec;
  spec.imu_matrices = true;
  spec.target_scale_free = true;
  spec.hold_given = false;
  const ProblemLayout layout = BuildProblem(&problem, spec);
  const MarginalInformation info = Marginalise(&problem, layout);
  ResidualCorrelation(info, layout);
  std::vector<double*> kept = layout.interest;
  const bool calibrated = model_ == ImuModel::kCalibrated;
  kept.erase(std::remove_if(kept.begin(), kept.end(),
                            [&](double* p) {
                              return p == target_scale_ ||
                                     (calibrated && (p == mg_.data() || p == ma_.data())) ||
                                     (p == gravity_magnitude_ && !GravityMagnitudeEstimated());
                            }),
             kept.end());
  TargetScaleTest(info, kept);
  if (calibrated) ImuModelTest(info, kept);
  std::map<const double*, int> column;
  const Eigen::MatrixXd cov_white = InvertInformation(info, kept, &column);
  StoreCovariance(cov_white, column);
  if (!opt_.held.empty() && opt_.held.steps) HeldSteps(&problem, layout, kept);
  for (auto& cr : result_.cameras) {
    cr.body_from_sensor_covariance_white = cr.body_from_sensor_covariance;
    cr.rotation_std_white = cr.rotation_std;
    cr.translation_std_white = cr.translation_std;
    cr.rotation_std_total_white = cr.rotation_std_total;
    cr.translation_std_total_white = cr.translation_std_total;
    cr.time_offset_std_white_s = cr.time_offset_std_s;
  }
  result_.gravity_direction_std_white = result_.gravity_direction_std;
  result_.gravity_magnitude_std_white = result_.gravity_magnitude_std;
  result_.gyro_matrix_std_white = result_.gyro_matrix_std;
  result_.accel_matrix_std_white = result_.accel_matrix_std;
  // The stated covariance: the sandwich over the kept blocks (the others held at their values,
  // so their rows and columns of S and M are simply dropped).
  std::vector<int> cols;
  for (double* b : kept) {
    const std::vector<int> own = info.Columns(b);
    cols.insert(cols.end(), own.begin(), own.end());
  }
  StoreCovariance(SandwichCovariance(info.S(cols, cols), info.M(cols, cols)), column);
}

template <int N>
void Solver<N>::HeldSteps(ceres::Problem* problem, const ProblemLayout& layout,
                          const std::vector<double*>& kept) {
  // The step of the solver's own (unweighted) problem: the trajectory, biases and estimated
  // quantities are at its optimum, so their gradient vanishes and the held columns' gradient
  // alone moves them. With the variance scales' weights instead, a held value far off (whose
  // sensor they down-weight) leaves a gradient on the trajectory that the interest columns
  // without it would misattribute to the other sensors' held values.
  const MarginalInformation u =
      solvers::Marginalise(problem, layout.nuisance, layout.interest, opt_.num_threads);
  std::vector<int> cols;
  std::map<const double*, int> column;
  for (double* b : kept) {
    column[b] = static_cast<int>(cols.size());
    const std::vector<int> own = u.Columns(b);
    cols.insert(cols.end(), own.begin(), own.end());
  }
  Eigen::VectorXd g = u.gradient(cols);
  std::vector<bool> held(g.size(), false);
  auto mark = [&](const double* b, int size) {
    for (int k = 0; k < size; ++k) held[column.at(b) + k] = true;
  };
  const size_t num_ext = opt_.refine_camera_chain ? cams_.size() : 1;
  for (size_t c = 0; c < num_ext && !opt_.held.body_from_sensor.empty(); ++c)
    mark(cams_[c].q, 3), mark(cams_[c].t, 3);
  for (size_t c = 0; c < cams_.size() && !opt_.held.time_offset_s.empty(); ++c) mark(&cams_[c].offset, 1);
  if (opt_.held.imu_matrices && column.count(mg_.data())) {
    mark(mg_.data(), imu::NumMatrixParams(kShapes.gyro));
    mark(ma_.data(), imu::NumMatrixParams(kShapes.accel));
  }
  for (Eigen::Index k = 0; k < g.size(); ++k)
    if (!held[k]) g[k] = 0.0;
  const Eigen::VectorXd delta = -(InverseInformation(u.S(cols, cols)) * g);
  for (size_t c = 0; c < cams_.size(); ++c) {
    auto& cr = result_.cameras[c];
    if (!opt_.held.body_from_sensor.empty()) {
      // The block's tangent mapped to body_from_cam as in StoreCovariance.
      Eigen::Matrix<double, 6, 6> Jm = Eigen::Matrix<double, 6, 6>::Identity();
      Jm.block<3, 3>(3, 0) = -so3::Hat<double>(QuatFromXyzw(QBlock(c)) * RefFromCam(c).translation);
      Eigen::Matrix<double, 6, 1> d;
      d << delta.segment<3>(column.at(QBlock(c))), delta.segment<3>(column.at(TBlock(c)));
      cr.held_step = Jm * d;
    }
    if (!opt_.held.time_offset_s.empty()) cr.held_time_offset_step_s = delta[column.at(&cams_[c].offset)];
  }
}

template <int N>
void Solver<N>::ResidualCorrelation(const MarginalInformation& m, const ProblemLayout& layout) {
  // Each stream's residuals (whitened by the stated noise) in time order, and the inflation of
  // the variance of their sum by their autocorrelation over the covariance's bandwidth.
  result_.covariance_bandwidth_s = m.bandwidth_s;
  const Eigen::VectorXd& r = m.residuals;
  auto stream = [&](const ResidualRows& rows) {
    Eigen::MatrixXd x(rows.count, rows.width);
    for (long k = 0; k < rows.count; ++k)
      x.row(k) = r.segment(rows.first + k * rows.stride, rows.width).transpose();
    return x;
  };
  const int imu_lags = static_cast<int>(std::lround(m.bandwidth_s / imu_dt_));
  result_.gyro_residual_autocorrelation = IntegratedAutocorrelation(stream(layout.gyro), imu_lags);
  result_.accel_residual_autocorrelation = IntegratedAutocorrelation(stream(layout.accel), imu_lags);
  if (opt_.exact_reprojection) return;  // per-corner rows: no fixed width per frame
  for (size_t c = 0; c < cams_.size(); ++c) {
    const auto& frames = cams_[c].frames;
    const ResidualRows& rows = layout.cameras[c];
    if (frames.size() < 2) continue;
    const double period = (frames.back().t_cam - frames.front().t_cam) / (frames.size() - 1);
    const int lags = period > 0 ? static_cast<int>(std::lround(m.bandwidth_s / period)) : 0;
    result_.cameras[c].residual_autocorrelation =
        IntegratedAutocorrelation(stream({rows.first, static_cast<long>(frames.size()), 6, 6}), lags);
  }
}

template <int N>
MarginalInformation Solver<N>::Marginalise(ceres::Problem* problem, const ProblemLayout& layout) {
  // Time bins of one IMU period; the bandwidth at least four times a pose knot's support
  // (N knot spacings), see ScoreTimes.
  ScoreTimes times;
  times.row_time_s = layout.row_time;
  times.bin_s = imu_dt_;
  times.min_bandwidth_s = 4.0 * N * grid_.dt;
  // Streams: gyro 0, accel 1, camera c 2 + c; the bias prior none.
  times.row_stream.assign(layout.num_rows, -1);
  for (long k = 0; k < layout.gyro.count; ++k) {
    for (long j = 0; j < 3; ++j) {
      times.row_stream[layout.gyro.first + k * layout.gyro.stride + j] = 0;
      times.row_stream[layout.accel.first + k * layout.accel.stride + j] = 1;
    }
  }
  for (size_t c = 0; c < layout.cameras.size(); ++c) {
    const ResidualRows& rows = layout.cameras[c];
    for (long k = rows.first; k < rows.first + rows.size(); ++k)
      times.row_stream[k] = 2 + static_cast<int>(c);
  }
  MarginalInformation m = solvers::Marginalise(
      problem, layout.nuisance, layout.interest, opt_.num_threads,
      [&](const Eigen::VectorXd& r) {
        if (r.size() != layout.num_rows) {
          throw std::logic_error("CalibrateCameraImu: residual layout mismatch");
        }
        return VarianceScales(layout, r);
      },
      &times);
  if (!m.nuisance_determined)
    result_.trust.Fail("the trajectory and biases are not determined (singular information matrix)");
  return m;
}

template <int N>
Eigen::VectorXd Solver<N>::VarianceScales(const ProblemLayout& layout, const Eigen::VectorXd& r) {
  // Variance components. Each sensor's residuals are whitened by its stated noise; when its chi^2
  // per residual exceeds 1 the stated noise is optimistic for this data (noise or unmodelled
  // motion the spline cannot follow), and that sensor's information is divided by the excess,
  // s_k = max(1, chi^2_k / n_k), rather than inflating every sensor by the pooled chi^2 / dof
  // (which would let the many well-modelled residuals of one sensor hide another's misfit).
  // A camera's excess is measured on its pose residuals: the spline pose against each frame's own
  // best pose, 6 per frame. The compressed form is exactly that; the exact form's chi^2 also
  // holds each frame's own residual sum at its best pose, which is subtracted, so both forms get
  // the same scale. The bias random-walk prior is not rescaled. Returns the row weights
  // 1 / sqrt(s_k).
  Eigen::VectorXd weight = Eigen::VectorXd::Ones(layout.num_rows);
  auto scale = [&](const ResidualRows& rows, double chi2, double n) {
    const double s = std::max(1.0, chi2 / std::max(1.0, n));
    rows.Fill(1.0 / std::sqrt(s), &weight);
    return s;
  };
  result_.gyro_variance_scale = scale(layout.gyro, layout.gyro.SquaredNorm(r), layout.gyro.size());
  result_.accel_variance_scale = scale(layout.accel, layout.accel.SquaredNorm(r), layout.accel.size());
  for (size_t c = 0; c < cams_.size(); ++c) {
    const CameraState& cs = cams_[c];
    double chi2 = layout.cameras[c].SquaredNorm(r);
    if (opt_.exact_reprojection) {
      for (const auto& f : cs.frames) chi2 -= f.sum_sq_px / (cs.pixel_sigma_px * cs.pixel_sigma_px);
    }
    result_.cameras[c].variance_scale = scale(layout.cameras[c], chi2, 6.0 * cs.frames.size());
  }
  return weight;
}

template <int N>
typename Solver<N>::Score Solver<N>::ScoreOf(const MarginalInformation& m, const std::vector<double*>& tested,
                                             const std::vector<double*>& others) const {
  std::vector<int> ct, co;
  for (double* b : tested)
    for (int k : m.Columns(b)) ct.push_back(k);
  for (double* b : others)
    for (int k : m.Columns(b)) co.push_back(k);
  const Eigen::MatrixXd Soo = m.S(co, co), Sto = m.S(ct, co);
  // An undetermined direction of the others drops out of their pseudo-inverse.
  const Eigen::MatrixXd Soo_pinv = InverseInformation(Soo);
  Score s;
  s.information = m.S(ct, ct) - Sto * Soo_pinv * Sto.transpose();
  s.information = 0.5 * (s.information + s.information.transpose());
  // The tested gradient alone: the others' (and the trajectory's) gradients vanish at the
  // solution of the unweighted problem; after the variance scales reweight the sensors they do
  // not quite, and correcting for the others but not the trajectory would be inconsistent.
  const Eigen::VectorXd g = m.gradient(ct);
  const Eigen::VectorXd x = s.information.ldlt().solve(g);
  s.statistic_white = g.dot(x);
  s.step = -x;
  // The tested efficient score per time bin is G_t - S_to S_oo^+ G_o: its variance is
  // V = B M B^T with B = [I, -S_to S_oo^+] over the columns [tested, others], M estimated from
  // the scores at the one-step unrestricted fit (marginal.h: at the restricted fit the misfit of
  // a true alternative inflates M and takes the test's power): the step d_t = -C^-1 g on the
  // tested columns, d_o = -S_oo^+ S_ot d_t on the others, zero on blocks in neither.
  std::vector<int> cto = ct;
  cto.insert(cto.end(), co.begin(), co.end());
  Eigen::MatrixXd B(ct.size(), cto.size());
  B << Eigen::MatrixXd::Identity(ct.size(), ct.size()), -Sto * Soo_pinv;
  Eigen::VectorXd d = Eigen::VectorXd::Zero(m.S.rows());
  d(ct) = s.step;
  d(co) = -Soo_pinv * Sto.transpose() * s.step;
  s.variance = B * m.MiddleTermAt(d)(cto, cto) * B.transpose();
  // Never below the information C, g's variance if the residuals were white (AtLeast, marginal.h):
  // the robust statistic is then at most the white one.
  s.variance = AtLeast(0.5 * (s.variance + s.variance.transpose()), s.information);
  s.statistic = g.dot(InverseInformation(s.variance) * g);
  return s;
}

namespace {
std::string PValueText(double p) {
  char t[32];
  if (p > 1e-16) {
    std::snprintf(t, sizeof t, "= %.1e", p);
  } else {
    std::snprintf(t, sizeof t, "< 1e-16");
  }
  return t;
}
}  // namespace

template <int N>
void Solver<N>::ImuModelTest(const MarginalInformation& m, const std::vector<double*>& estimated) {
  // Score (Lagrange multiplier) test of the calibrated model against scale-misalignment, at no
  // extra solve: with g the gradient J^T r of the (weighted) cost in the IMU-matrix directions
  // at M = I, LM = g^T V^-1 g is chi^2 with 15 dof when the IMU is calibrated, V the variance of
  // g: the Newey-West estimate of the efficient score's variance (ScoreOf), so that residuals
  // correlated in time (which make g larger than C, their information with the estimated
  // quantities eliminated, predicts) are not read as an IMU error; g^T C^-1 g is kept beside
  // it. It holds only where the data determine every tested term: a direction of C with little information
  // (rotation about one axis leaves the other axes' gyro terms free) turns trajectory misfit into an apparent
  // IMU error, so the test is skipped when the worst-determined combination's std 1 / sqrt(min eig C) exceeds
  // imu_model_check_max_std.
  const Score s = ScoreOf(m, {mg_.data(), ma_.data()}, estimated);
  result_.imu_model_score = s.statistic;
  result_.imu_model_score_white = s.statistic_white;
  result_.imu_model_score_dof = static_cast<int>(s.step.size());
  const double min_ev =
      Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(s.information).eigenvalues().minCoeff();
  result_.imu_model_check_max_std =
      min_ev > 0 ? 1.0 / std::sqrt(min_ev) : std::numeric_limits<double>::infinity();
  char msg[400];
  if (!(result_.imu_model_check_max_std <= opt_.imu_model_check_max_std)) {
    result_.imu_model_check_skipped = true;
    result_.imu_model_score_p_value = 1.0;
    result_.imu_model_misspecified = false;
    std::snprintf(
        msg, sizeof msg,
        "IMU model not tested: the motion does not excite the scale/misalignment terms (their weakest "
        "combination has std %.3g > %.3g; rotate and accelerate about every axis)",
        result_.imu_model_check_max_std, opt_.imu_model_check_max_std);
    result_.imu_model_check = msg;
    return;
  }
  // P(chi^2_k > x) = Q(k/2, x/2), the regularised upper incomplete gamma function.
  const double dof = result_.imu_model_score_dof, stat = result_.imu_model_score;
  result_.imu_model_score_p_value = imu::ChiSquareUpperTail(stat, static_cast<int>(dof));
  result_.imu_model_misspecified = result_.imu_model_score_p_value < opt_.imu_model_check_p_value;
  const std::string p_text = PValueText(result_.imu_model_score_p_value);
  if (result_.imu_model_misspecified) {
    std::snprintf(msg, sizeof msg,
                  "the IMU shows scale/misalignment errors the calibrated model cannot represent (score test "
                  "chi^2 = %.0f on %d dof, p %s): T_BS may be biased by several standard deviations; rerun "
                  "with the scale-misalignment IMU model (--imu-model scale-misalignment or auto)",
                  stat, result_.imu_model_score_dof, p_text.c_str());
  } else {
    std::snprintf(msg, sizeof msg,
                  "no scale/misalignment errors visible to the score test (chi^2 = %.1f on %d dof, p %s)",
                  stat, result_.imu_model_score_dof, p_text.c_str());
  }
  result_.imu_model_check = msg;
}

template <int N>
void Solver<N>::TargetScaleTest(const MarginalInformation& m, const std::vector<double*>& estimated) {
  // A target s times the size target.yaml states makes every camera-derived position 1/s of the
  // truth; the accelerometer then sees s times the spline's acceleration. Score test of s = 1
  // (chi^2, 1 dof) with the solution's estimated quantities free, and the Gauss-Newton estimate
  // of s from it. Named only when it rejects and s is further than max_target_scale_error from
  // 1 (an accelerometer scale error of a few 1e-3 is visible to the test but is not a target
  // error); checked before the IMU model is, so that an IMU model never absorbs it.
  // The white form decides here: a target of the wrong size makes the calibrated fit's residuals
  // grossly and smoothly wrong (accelerometer residuals of 15 sigma), and the Newey-West
  // variance estimated from them grows with the very error tested (the robust form missed a
  // target twice its size in simulation). The IMU model test, which looks for errors of a few
  // 1e-3, keeps its power in the robust form and uses it.
  // With scale-misalignment and |g| estimated the accelerometer sees k s (dynamic part) and k |g|
  // (static part, GravityMagnitudeEstimated), k its common scale: s = 1 is untestable there
  // (k, s, |g| -> c k, s / c, |g| / c fits alike), and a target s times its stated size shows as
  // |g| = g_given / s instead. So the test compares |g| with the given value: s = g_given / |g|,
  // std s sd(|g|) / |g| (sd from the white information, as above), chi^2 = ((|g| - g_given) /
  // sd)^2 on 1 dof; named as above when it rejects and |s - 1| > max_target_scale_error (a 5 %
  // error: Earth's gravity varies by 0.5 %).
  if (model_ == ImuModel::kScaleMisalignment && GravityMagnitudeEstimated()) {
    const std::vector<int> cols = m.Columns(std::vector<const double*>(estimated.begin(), estimated.end()));
    std::vector<const double*> before;
    for (double* b : estimated) {
      if (b == gravity_magnitude_) break;
      before.push_back(b);
    }
    const int k = static_cast<int>(m.Columns(before).size());
    const double var = InverseInformation(m.S(cols, cols))(k, k);
    const double g = gravity_magnitude_[0],
                 sd = var > 0 ? std::sqrt(var) : std::numeric_limits<double>::infinity();
    result_.target_scale = opt_.gravity_magnitude / g;
    result_.target_scale_std = result_.target_scale * sd / g;
    result_.target_scale_score = std::pow((g - opt_.gravity_magnitude) / sd, 2);
  } else {
    const Score s = ScoreOf(m, {target_scale_}, estimated);
    result_.target_scale_score = s.statistic_white;
    result_.target_scale = 1.0 + s.step[0];
    const double info = s.information(0, 0);
    result_.target_scale_std = info > 0 ? 1.0 / std::sqrt(info) : std::numeric_limits<double>::infinity();
  }
  result_.target_scale_p_value = imu::ChiSquareUpperTail(result_.target_scale_score, 1);
  result_.target_scale_wrong = result_.target_scale_p_value < opt_.imu_model_check_p_value &&
                               std::abs(result_.target_scale - 1.0) > opt_.max_target_scale_error;
  result_.target_scale_check = TargetScaleMessage();
}

template <int N>
std::string Solver<N>::TargetScaleMessage() const {
  const double s = result_.target_scale;
  char msg[400];
  if (result_.target_scale_wrong) {
    std::snprintf(
        msg, sizeof msg,
        "the target appears %.*fx the size in target.yaml: check tagSize (or squareSize) and tagSpacing "
        "(the accelerometer contradicts the metric scale of the camera poses: estimated scale %.4f, "
        "score test chi^2 = %.0f on 1 dof, p %s)",
        s < 10 ? 1 : 0, s, s, result_.target_scale_score, PValueText(result_.target_scale_p_value).c_str());
  } else {
    std::snprintf(msg, sizeof msg, "the target size agrees with the accelerometer (scale %.4f +- %.4f)", s,
                  result_.target_scale_std);
  }
  return msg;
}

template <int N>
Eigen::MatrixXd Solver<N>::InvertInformation(const MarginalInformation& m, const std::vector<double*>& blocks,
                                             std::map<const double*, int>* column) {
  // The columns of `blocks` (in that order), and the inverse of their information with every
  // direction below 1e-12 of the largest eigenvalue reported as unobservable (and left out).
  std::vector<int> cols;
  for (double* b : blocks) {
    (*column)[b] = static_cast<int>(cols.size());
    const std::vector<int> own = m.Columns(b);
    cols.insert(cols.end(), own.begin(), own.end());
  }
  std::vector<double> undetermined;
  const Eigen::MatrixXd cov = InverseInformation(m.S(cols, cols), &undetermined);
  for (const double ev : undetermined) {
    result_.trust.Fail("the calibration has an unobservable direction (information eigenvalue " +
                       std::to_string(ev) + ")");
  }
  return cov;
}

template <int N>
void Solver<N>::StoreCovariance(const Eigen::MatrixXd& cov, const std::map<const double*, int>& column) {
  for (size_t c = 0; c < cams_.size(); ++c) {
    auto& cr = result_.cameras[c];
    const int oq = column.at(QBlock(c)), ot = column.at(TBlock(c));
    // Blocks are body_from_ref; body_from_cam = body_from_ref * ref_from_cam. A left
    // perturbation R_bref <- Exp(d) R_bref (the block's tangent) moves body_from_cam by the same
    // d, and its translation t_bc = R_bref t_refc + t_bref by -[R_bref t_refc]x d + dt.
    Eigen::Matrix<double, 6, 6> Jm = Eigen::Matrix<double, 6, 6>::Identity();
    const Eigen::Vector3d lever = QuatFromXyzw(QBlock(c)) * RefFromCam(c).translation;
    Jm.block<3, 3>(3, 0) = -so3::Hat<double>(lever);
    Eigen::Matrix<double, 6, 6> C;
    C.block<3, 3>(0, 0) = cov.block(oq, oq, 3, 3);
    C.block<3, 3>(0, 3) = cov.block(oq, ot, 3, 3);
    C.block<3, 3>(3, 0) = cov.block(ot, oq, 3, 3);
    C.block<3, 3>(3, 3) = cov.block(ot, ot, 3, 3);
    const Eigen::Matrix<double, 6, 6>& P = cr.body_from_sensor_covariance = Jm * C * Jm.transpose();
    cr.rotation_std = P.diagonal().head<3>().cwiseSqrt();
    cr.translation_std = P.diagonal().tail<3>().cwiseSqrt();
    cr.rotation_std_total = std::sqrt(P.block<3, 3>(0, 0).trace());
    cr.translation_std_total = std::sqrt(P.block<3, 3>(3, 3).trace());
    if (opt_.estimate_time_offset) {
      const int od = column.at(&cams_[c].offset);
      cr.time_offset_std_s = std::sqrt(cov(od, od));
    }
  }
  const int og = column.at(gravity_);
  result_.gravity_direction_std = cov.block(og, og, 2, 2).diagonal().cwiseSqrt();
  const auto gm = column.find(gravity_magnitude_);
  result_.gravity_magnitude_std = gm == column.end() ? 0.0 : std::sqrt(cov(gm->second, gm->second));
  if (column.count(mg_.data())) {
    const int om = column.at(mg_.data()), oa = column.at(ma_.data());
    const int ng = imu::NumMatrixParams(kShapes.gyro), na = imu::NumMatrixParams(kShapes.accel);
    result_.gyro_matrix_std = imu::EntryMatrix(kShapes.gyro, cov.diagonal().segment(om, ng).cwiseSqrt());
    result_.accel_matrix_std = imu::EntryMatrix(kShapes.accel, cov.diagonal().segment(oa, na).cwiseSqrt());
  }
}

// The members the solver's other files call.
template void Solver<4>::Covariance();
template std::string Solver<4>::TargetScaleMessage() const;
template void Solver<6>::Covariance();
template std::string Solver<6>::TargetScaleMessage() const;

}  // namespace eurocalib::solvers::camera_imu_internal
