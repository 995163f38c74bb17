#include "calib/solvers/marginal.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <stdexcept>

#include <ceres/crs_matrix.h>
#include <Eigen/Eigenvalues>
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>

namespace eurocalib::solvers {

std::vector<int> MarginalInformation::Columns(const double* block) const {
  const auto [first, size] = columns.at(block);
  std::vector<int> c(size);
  std::iota(c.begin(), c.end(), first);
  return c;
}

std::vector<int> MarginalInformation::Columns(const std::vector<const double*>& blocks) const {
  std::vector<int> c;
  for (const double* b : blocks) {
    const std::vector<int> own = Columns(b);
    c.insert(c.end(), own.begin(), own.end());
  }
  return c;
}

namespace {

// Andrews' AR(1) rule on the standardised columns of a series (rows: samples in time order).
double AndrewsBandwidth(const Eigen::MatrixXd& series) {
  const Eigen::Index n = series.rows();
  double num = 0.0, den = 0.0;
  for (Eigen::Index a = 0; a < series.cols() && n > 2; ++a) {
    const Eigen::VectorXd x = series.col(a).array() - series.col(a).mean();
    const double x0 = x.head(n - 1).squaredNorm();
    if (!(x0 > 0)) continue;
    const double rho = std::clamp(x.head(n - 1).dot(x.tail(n - 1)) / x0, -0.97, 0.97);
    const double var = x.squaredNorm() / n;
    const double s2 = (x.tail(n - 1) - rho * x.head(n - 1)).squaredNorm() / (n - 1) / var;
    num += 4 * rho * rho * s2 * s2 / (std::pow(1 - rho, 6) * std::pow(1 + rho, 2));
    den += s2 * s2 / std::pow(1 - rho, 4);
  }
  const double alpha = den > 0 ? num / den : 0.0;
  return 1.1447 * std::cbrt(alpha * n);  // in samples
}

// The Newey-West middle term of the efficient scores G_t = sum_{k in bin t} Je_k^T wr_k (the
// top of marginal.h), with its bandwidth (bins) chosen by the rule stated there.
Eigen::MatrixXd NeweyWest(const Eigen::MatrixXd& Je, const Eigen::VectorXd& wr, const ScoreTimes& times,
                          int* bandwidth_bins) {
  const Eigen::Index n_interest = Je.cols();
  const auto [lo, hi] = std::minmax_element(times.row_time_s.begin(), times.row_time_s.end());
  const int nb = wr.size() ? static_cast<int>(std::floor((*hi - *lo) / times.bin_s)) + 1 : 0;
  Eigen::MatrixXd G = Eigen::MatrixXd::Zero(nb, n_interest);
  for (Eigen::Index k = 0; k < wr.size(); ++k) {
    const int b = static_cast<int>(std::floor((times.row_time_s[k] - *lo) / times.bin_s));
    G.row(b) += wr[k] * Je.row(k);
  }
  double L_bins = AndrewsBandwidth(G);
  if (times.row_stream.size() == static_cast<size_t>(wr.size())) {
    // Each stream's whitened residuals summed per bin, over the bins it has rows in.
    std::map<int, std::map<int, double>> per_stream;
    for (Eigen::Index k = 0; k < wr.size(); ++k) {
      const int s = times.row_stream[k];
      if (s < 0) continue;
      per_stream[s][static_cast<int>(std::floor((times.row_time_s[k] - *lo) / times.bin_s))] += wr[k];
    }
    for (const auto& [s, bins] : per_stream) {
      if (bins.size() < 3) continue;
      Eigen::MatrixXd x(static_cast<Eigen::Index>(bins.size()), 1);
      Eigen::Index i = 0;
      for (const auto& [b, v] : bins) x(i++, 0) = v;
      const double bins_per_sample = static_cast<double>(bins.rbegin()->first - bins.begin()->first) /
                                     static_cast<double>(bins.size() - 1);
      L_bins = std::max(L_bins, AndrewsBandwidth(x) * bins_per_sample);
    }
  }
  int L = static_cast<int>(std::ceil(L_bins));
  L = std::max(L, static_cast<int>(std::ceil(times.min_bandwidth_s / times.bin_s)));
  L = std::max(0, std::min(L, nb / 10));
  *bandwidth_bins = L;
  // Window sums B_t = sum_{j=t-L}^{t} G_j, t = 0 .. nb-1+L, from the cumulative sum.
  Eigen::MatrixXd B(nb + L, n_interest);
  Eigen::RowVectorXd run = Eigen::RowVectorXd::Zero(n_interest);
  for (int t = 0; t < nb + L; ++t) {
    if (t < nb) run += G.row(t);
    if (t - L - 1 >= 0) run -= G.row(t - L - 1);
    B.row(t) = run;
  }
  const Eigen::MatrixXd M = B.transpose() * B / (L + 1.0);
  return 0.5 * (M + M.transpose());
}

}  // namespace

Eigen::MatrixXd MarginalInformation::MiddleTermAt(const Eigen::VectorXd& step, int* bandwidth_bins) const {
  if (score_jacobian.size() == 0 || step.size() != score_jacobian.cols()) {
    throw std::logic_error(
        "MarginalInformation::MiddleTermAt: no ScoreTimes, or the step's size is not the interest's");
  }
  int L = 0;
  const Eigen::MatrixXd M =
      NeweyWest(score_jacobian, weighted_residuals + score_jacobian * step, score_times, &L);
  if (bandwidth_bins != nullptr) *bandwidth_bins = L;
  return M;
}

MarginalInformation Marginalise(ceres::Problem* problem, const std::vector<double*>& nuisance,
                                const std::vector<double*>& interest, int num_threads,
                                const RowWeights& row_weights, const ScoreTimes* times) {
  std::vector<double*> all = nuisance;
  all.insert(all.end(), interest.begin(), interest.end());
  ceres::Problem::EvaluateOptions eo;
  eo.parameter_blocks = all;
  eo.num_threads = num_threads;
  double cost = 0.0;
  std::vector<double> residuals;
  ceres::CRSMatrix crs;
  problem->Evaluate(eo, &cost, &residuals, nullptr, &crs);
  MarginalInformation m;
  int n_interest = 0;
  for (double* p : interest) {
    const int size = problem->ParameterBlockTangentSize(p);
    m.columns[p] = {n_interest, size};
    n_interest += size;
  }
  const int n = crs.num_cols, ns = n - n_interest;
  const Eigen::Map<const Eigen::SparseMatrix<double, Eigen::RowMajor, int>> J(
      crs.num_rows, crs.num_cols, static_cast<int>(crs.values.size()), crs.rows.data(), crs.cols.data(),
      crs.values.data());
  const Eigen::Map<const Eigen::VectorXd> r(residuals.data(), static_cast<Eigen::Index>(residuals.size()));
  const Eigen::VectorXd w = row_weights ? row_weights(r) : Eigen::VectorXd::Ones(r.size());
  const Eigen::SparseMatrix<double> Jw = w.asDiagonal() * Eigen::SparseMatrix<double>(J);
  const Eigen::SparseMatrix<double> Jt = Jw.transpose();
  const Eigen::SparseMatrix<double> H = Jt * Jw;
  const Eigen::SparseMatrix<double> Hss = H.topLeftCorner(ns, ns);
  const Eigen::MatrixXd Hsi = Eigen::MatrixXd(H.topRightCorner(ns, n_interest));
  m.S = Eigen::MatrixXd(H.bottomRightCorner(n_interest, n_interest));
  Eigen::MatrixXd A;  // H_nn^-1 H_ni
  if (ns > 0) {
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(Hss);
    if (ldlt.info() == Eigen::Success) {
      A = ldlt.solve(Hsi);
      m.S -= Hsi.transpose() * A;
    } else {
      m.nuisance_determined = false;
    }
  }
  m.S = 0.5 * (m.S + m.S.transpose());
  const Eigen::VectorXd wr = r.cwiseProduct(w);
  m.gradient = (Jt * wr).tail(n_interest);
  m.residuals = r;
  if (times != nullptr) {
    if (static_cast<Eigen::Index>(times->row_time_s.size()) != r.size() || !(times->bin_s > 0)) {
      throw std::logic_error("Marginalise: ScoreTimes does not match the residual rows");
    }
    // Efficient-score Jacobian of the interest columns, W Jt = W J_i - W J_n A (rows x interest).
    m.score_jacobian = Eigen::MatrixXd(Jw.rightCols(n_interest));
    if (A.size() > 0) m.score_jacobian -= Jw.leftCols(ns) * A;
    m.weighted_residuals = wr;
    SetMiddleTerm(*times, &m);
  }
  return m;
}

void SetMiddleTerm(const ScoreTimes& times, MarginalInformation* m) {
  const Eigen::Index rows = m->weighted_residuals.size();
  if (static_cast<Eigen::Index>(times.row_time_s.size()) != rows || !(times.bin_s > 0) ||
      m->score_jacobian.rows() != rows) {
    throw std::logic_error("SetMiddleTerm: ScoreTimes does not match the residual rows");
  }
  m->score_times = times;
  m->M = NeweyWest(m->score_jacobian, m->weighted_residuals, times, &m->bandwidth_bins);
  m->bandwidth_s = m->bandwidth_bins * times.bin_s;
}

Eigen::MatrixXd SandwichCovariance(const Eigen::MatrixXd& S, const Eigen::MatrixXd& M) {
  const Eigen::MatrixXd P = InverseInformation(S);
  const Eigen::MatrixXd C = P * M * P;
  return AtLeast(0.5 * (C + C.transpose()), P);
}

Eigen::MatrixXd AtLeast(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B) {
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eb(B);
  const double max_ev = B.rows() ? eb.eigenvalues().maxCoeff() : 0.0;
  std::vector<int> kept;
  for (Eigen::Index k = 0; k < B.rows(); ++k) {
    if (eb.eigenvalues()[k] > 1e-12 * max_ev && eb.eigenvalues()[k] > 0) kept.push_back(static_cast<int>(k));
  }
  const Eigen::Index n = static_cast<Eigen::Index>(kept.size());
  if (n == 0) return Eigen::MatrixXd::Zero(B.rows(), B.cols());  // B leaves every direction out
  Eigen::MatrixXd L(B.rows(), n), Linv(n, B.rows());
  for (Eigen::Index j = 0; j < n; ++j) {
    const double s = std::sqrt(eb.eigenvalues()[kept[j]]);
    L.col(j) = eb.eigenvectors().col(kept[j]) * s;
    Linv.row(j) = eb.eigenvectors().col(kept[j]).transpose() / s;
  }
  Eigen::MatrixXd R = Linv * A * Linv.transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> er(0.5 * (R + R.transpose()));
  const Eigen::VectorXd d = er.eigenvalues().cwiseMax(1.0);
  const Eigen::MatrixXd X =
      L * er.eigenvectors() * d.asDiagonal() * er.eigenvectors().transpose() * L.transpose();
  return 0.5 * (X + X.transpose());
}

double IntegratedAutocorrelation(const Eigen::MatrixXd& x, int bandwidth) {
  const Eigen::Index n = x.rows();
  const int L = std::max(0, bandwidth);
  if (n < 2 || x.cols() == 0) return 1.0;
  double sum = 0.0;
  int used = 0;
  for (Eigen::Index a = 0; a < x.cols(); ++a) {
    const Eigen::VectorXd c = x.col(a).array() - x.col(a).mean();
    const double var = c.squaredNorm();
    if (!(var > 0)) continue;
    // 1/(L+1) sum_t B_t^2 over the window sums = sum_{|l|<=L} (1 - |l|/(L+1)) gamma_l.
    double run = 0.0, s = 0.0;
    for (Eigen::Index t = 0; t < n + L; ++t) {
      if (t < n) run += c[t];
      if (t - L - 1 >= 0) run -= c[t - L - 1];
      s += run * run;
    }
    sum += s / (L + 1.0) / var;
    ++used;
  }
  return used ? sum / used : 1.0;
}

Eigen::MatrixXd InverseInformation(const Eigen::MatrixXd& S, std::vector<double>* undetermined) {
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(S);
  const double max_ev = S.rows() ? es.eigenvalues().maxCoeff() : 0.0;
  Eigen::MatrixXd inv = Eigen::MatrixXd::Zero(S.rows(), S.cols());
  for (Eigen::Index k = 0; k < S.rows(); ++k) {
    const double ev = es.eigenvalues()[k];
    if (ev > 1e-12 * max_ev && ev > 0) {
      inv += es.eigenvectors().col(k) * es.eigenvectors().col(k).transpose() / ev;
    } else if (undetermined != nullptr) {
      undetermined->push_back(ev);
    }
  }
  return inv;
}

}  // namespace eurocalib::solvers
