#include "calib/solvers/marginal.h"

#include <numeric>

#include <Eigen/Eigenvalues>
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <ceres/crs_matrix.h>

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

MarginalInformation Marginalise(ceres::Problem* problem, const std::vector<double*>& nuisance,
                                const std::vector<double*>& interest, int num_threads,
                                const RowWeights& row_weights) {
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
  if (ns > 0) {
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(Hss);
    if (ldlt.info() == Eigen::Success) {
      m.S -= Hsi.transpose() * ldlt.solve(Hsi);
    } else {
      m.nuisance_determined = false;
    }
  }
  m.S = 0.5 * (m.S + m.S.transpose());
  m.gradient = (Jt * r.cwiseProduct(w)).tail(n_interest);
  return m;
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
