// The information a least-squares problem holds about some of its parameter blocks, with the
// others eliminated, and its inverse: the covariances and score tests of every solver.
//
// At the current values, with J the Jacobian of the residuals r over [nuisance, interest]
// (tangent space) and W = diag(w) optional row weights, H = J^T W^2 J. Eliminating the nuisance
// blocks n from the interest blocks i gives the Schur complement
//   S = H_ii - H_ni^T H_nn^-1 H_ni,
// the information of i marginalised over n, and the gradient of 1/2 |W r|^2 in i,
//   g = (J^T W^2 r)_i.
// At a minimum S^-1 is the Gauss-Newton covariance of i, and g^T S^-1 g the score statistic of a
// block held at its value (its gradient does not vanish there).
//
// Time-correlated residuals. S^-1 is the covariance only when the whitened residuals are
// independent with unit variance. When neighbouring residuals share their error (IMU errors
// correlated over tens of ms, a camera's residuals over a few frames), the information double
// counts: the interest estimate solves the efficient score equation
//   sum_t G_t = 0,   G_t = sum_{rows k in time bin t} Jt_k^T w_k^2 r_k,   Jt = J_i - J_n A,
//   A = H_nn^-1 H_ni,
// (Jt_k: row k of the Jacobian of the interest blocks after eliminating the nuisance ones, which
// is orthogonal to every nuisance column: J_n^T W^2 Jt = 0), and a first-order expansion gives the
// sandwich
//   Cov(i) = S^-1 M S^-1,   M = Var(sum_t G_t) = sum_{l} Gamma_l,  Gamma_l = sum_t E[G_t G_{t+l}^T].
// With independent residuals of variance 1/w^2, M = Jt^T W^2 Jt = S and the sandwich is S^-1.
// M is estimated by Newey-West (Bartlett kernel, bandwidth L bins), which equals the mean outer
// product of the moving window sums B_t = sum_{j=t-L}^{t} G_j over all windows touching the data:
//   M = sum_{|l|<=L} (1 - |l|/(L+1)) Gamma_l = 1/(L+1) sum_t B_t B_t^T   (positive semi-definite),
// at a cost of one pass over the bins. Jt is formed from the sparse J and the dense n x i matrix
// A that the Schur complement already needs, so nothing larger than rows x interest is dense.
// L is Andrews' (1991) AR(1) plug-in rule for the Bartlett kernel over the standardised score
// columns a (lag-1 coefficient rho_a, innovation variance s_a^2):
//   alpha = sum_a 4 rho_a^2 s_a^4 / ((1-rho_a)^6 (1+rho_a)^2) / sum_a s_a^4 / (1-rho_a)^4,
//   L = 1.1447 (alpha n)^(1/3),
// and at least the same rule on each residual stream's own series (its rows summed per sample,
// lags converted from its samples to bins): a score series mixes streams of different rates (a
// camera frame every tenth IMU bin), which dilutes its lag-1 coefficient, while the streams'
// measured autocorrelation says directly how far their errors reach. Then floored at
// min_bandwidth_s: the residuals at the solution are orthogonal to each nuisance
// block over its support, so a window shorter than that support sees the fit's negative
// short-lag correlation and not the errors' (the bias of the window sums is the support over the
// window length), and capped at a tenth of the bins (the window sums of all bins sum to zero).
//
// Score tests with this middle term. A block t held at its value (the restricted fit, t = t0)
// is tested by LM = g_t^T V^-1 g_t, g_t the efficient score of t with the other interest blocks
// o eliminated, V its variance (B M B^T, B = [I, -S_to S_oo^+]). The robust LM test (Wooldridge
// 1990, Newey-West 1987) estimates M from the scores at the restricted fit: under the null they
// are the errors' and V is consistent. Under the alternative (t != t0) the restricted residuals
// also hold the misfit r_mis = -Jt_eff (t - t0), smooth in time (a scale error follows the
// motion), and its window sums grow with the bandwidth: M then grows with the very error
// tested, as (t - t0)^T S (t - t0) times the bandwidth, and LM stops growing with the sample
// (the non-monotonic power of HAC-robust tests whose variance is estimated under the null,
// Vogelsang 1999). The
// remedy is to estimate M from the scores at the unrestricted fit. Its residuals are, to first
// order, those of one Gauss-Newton step from the restricted fit with everything free:
//   (d_t, d_o) solving [S_tt S_to; S_ot S_oo] (d_t, d_o) = -(g_t, 0):
//   d_t = -C^-1 g_t, d_o = -S_oo^+ S_ot d_t,   C = S_tt - S_to S_oo^+ S_ot,
// and the nuisance re-fitted along (d_n = -A d), so W r1 = W r + Jt d (Jt the efficient
// Jacobian, which already carries -J_n A). MiddleTermAt(d) is M over the scores
// G1_t = sum_{k in t} Jt_k^T (W r1)_k, with the bandwidth chosen again by the same rule on them.
// Under the null d = O(n^-1/2) and G1 - G is of the order of the scores' own estimation noise,
// so the test's null distribution (chi^2) is unchanged; under the alternative the misfit is
// removed to first order and M is the errors' again.
#pragma once

#include <functional>
#include <map>
#include <utility>
#include <vector>

#include <ceres/problem.h>
#include <Eigen/Core>

namespace eurocalib::solvers {

// The time of each residual row, for the correlation-robust middle term M (see the top).
struct ScoreTimes {
  std::vector<double> row_time_s;  // per residual row, in the problem's row order, s
  double bin_s = 0.005;            // width of a time bin (e.g. the IMU period), s
  double min_bandwidth_s = 0.0;    // floor of the Bartlett bandwidth, s
  // Optional: per row its residual stream (0, 1, ...; -1: none, e.g. a prior), for the bandwidth.
  std::vector<int> row_stream;
};

struct MarginalInformation {
  Eigen::MatrixXd S;                                     // information of the interest blocks, in their order
  Eigen::VectorXd gradient;                              // g, same columns
  std::map<const double*, std::pair<int, int>> columns;  // block -> (first column, tangent size)
  bool nuisance_determined = true;                       // false: H_nn is singular (S is then H_ii alone)
  // With ScoreTimes: M, the Newey-West variance of the efficient score (same columns as S), and
  // its bandwidth; empty otherwise.
  Eigen::MatrixXd M;
  int bandwidth_bins = 0;
  double bandwidth_s = 0.0;
  Eigen::VectorXd residuals;  // r at the current values (unweighted), in the problem's row order
  // With ScoreTimes, what MiddleTermAt needs: W Jt (rows x interest), W r, and the times.
  Eigen::MatrixXd score_jacobian;
  Eigen::VectorXd weighted_residuals;
  ScoreTimes score_times;

  // M at the residuals moved by an interest step (the one-step unrestricted fit of a score test,
  // see the top): the Newey-West variance of the scores over W r + W Jt step, its bandwidth
  // chosen again (*bandwidth_bins when given). Needs ScoreTimes.
  Eigen::MatrixXd MiddleTermAt(const Eigen::VectorXd& step, int* bandwidth_bins = nullptr) const;

  std::vector<int> Columns(const double* block) const;
  // The columns of `blocks`, in that order.
  std::vector<int> Columns(const std::vector<const double*>& blocks) const;
};

// Row weights w from the residuals r at the current values (e.g. variance components); null: 1.
using RowWeights = std::function<Eigen::VectorXd(const Eigen::VectorXd& residuals)>;

// Every residual of `problem` enters; blocks in neither list are held at their values.
MarginalInformation Marginalise(ceres::Problem* problem, const std::vector<double*>& nuisance,
                                const std::vector<double*>& interest, int num_threads,
                                const RowWeights& row_weights = nullptr, const ScoreTimes* times = nullptr);

// M and its bandwidth (m->M, bandwidth_bins, bandwidth_s, score_times) from m->score_jacobian
// and m->weighted_residuals, as Marginalise does with ScoreTimes: for a caller that forms the
// efficient scores itself (a structured elimination). Throws std::logic_error when `times` does
// not match the rows.
void SetMiddleTerm(const ScoreTimes& times, MarginalInformation* m);

// The sandwich covariance P M P, P the pseudo-inverse of S (InverseInformation), never below P:
// AtLeast(P M P, P). The white-noise covariance P is what the stated noise (with the variance
// scales) already allows; a sandwich below it in some direction is the Newey-West estimate's own
// noise and its downward bias (the residuals at the solution are shorter than the errors by the
// fitted part, most where many local nuisance blocks fit), not information the data hold, as
// the variance scales are max(1, chi^2/n) for the same reason.
Eigen::MatrixXd SandwichCovariance(const Eigen::MatrixXd& S, const Eigen::MatrixXd& M);

// The symmetric X >= A and X >= B (Loewner order) that agrees with the larger of the two along
// each generalised eigenvector: with B = L L^T (its positive eigen-directions),
// X = L max(L^+ A L^+T, I) L^T, the max taken on the eigenvalues. Directions B leaves out are
// left out (a sandwich vanishes where the inverse information does).
Eigen::MatrixXd AtLeast(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B);

// Variance inflation of a stream's sum by its autocorrelation, averaged over its components:
// x holds the stream's samples in time order (rows) and components (columns); per column, with
// the mean removed, tau = sum_{|l|<=L} (1 - |l|/(L+1)) rho_l, rho_l its autocorrelation at lag l
// (1 for white residuals; the factor by which the variance of a sum over many samples exceeds
// what independent samples give). L in samples.
double IntegratedAutocorrelation(const Eigen::MatrixXd& x, int bandwidth);

// The pseudo-inverse of a symmetric information matrix: a direction whose eigenvalue is at most
// 1e-12 of the largest (or not positive) is not determined by the data and is left out (it
// gets zero variance). Its eigenvalues are appended to *undetermined when given.
Eigen::MatrixXd InverseInformation(const Eigen::MatrixXd& S, std::vector<double>* undetermined = nullptr);

}  // namespace eurocalib::solvers
