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
#pragma once

#include <functional>
#include <map>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <ceres/problem.h>

namespace eurocalib::solvers {

struct MarginalInformation {
  Eigen::MatrixXd S;         // information of the interest blocks, in their order
  Eigen::VectorXd gradient;  // g, same columns
  std::map<const double*, std::pair<int, int>> columns;  // block -> (first column, tangent size)
  bool nuisance_determined = true;  // false: H_nn is singular (S is then H_ii alone)

  std::vector<int> Columns(const double* block) const;
  // The columns of `blocks`, in that order.
  std::vector<int> Columns(const std::vector<const double*>& blocks) const;
};

// Row weights w from the residuals r at the current values (e.g. variance components); null: 1.
using RowWeights = std::function<Eigen::VectorXd(const Eigen::VectorXd& residuals)>;

// Every residual of `problem` enters; blocks in neither list are held at their values.
MarginalInformation Marginalise(ceres::Problem* problem, const std::vector<double*>& nuisance,
                                const std::vector<double*>& interest, int num_threads,
                                const RowWeights& row_weights = nullptr);

// The pseudo-inverse of a symmetric information matrix: a direction whose eigenvalue is at most
// 1e-12 of the largest (or not positive) is not determined by the data and is left out (it
// gets zero variance). Its eigenvalues are appended to *undetermined when given.
Eigen::MatrixXd InverseInformation(const Eigen::MatrixXd& S, std::vector<double>* undetermined = nullptr);

}  // namespace eurocalib::solvers
