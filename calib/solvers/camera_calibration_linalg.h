// The dense decompositions of calibrate-cameras, compiled in their own translation unit: Eigen's
// eigen solver, LDLT and column-pivoting QR instantiated in camera_calibration.cc were a quarter
// of its compile time (the slowest file of the build), and a call per frame costs nothing.
#pragma once

#include <Eigen/Core>

namespace eurocalib::solvers::camera_calibration_internal {

// Eigenvalues of the symmetric matrix A (lower triangle read), ascending.
Eigen::VectorXd SymmetricEigenvalues(const Eigen::MatrixXd& A);

// A^-1 of a symmetric positive semi-definite A through its LDLT factorisation (pivoted).
Eigen::MatrixXd LdltInverse(const Eigen::MatrixXd& A);
Eigen::Matrix<double, 6, 6> LdltInverse(const Eigen::Matrix<double, 6, 6>& A);

// The least-squares solution x of M x = b (column-pivoting Householder QR), M with two columns.
Eigen::Vector2d LeastSquares2(const Eigen::MatrixXd& M, const Eigen::VectorXd& b);

}  // namespace eurocalib::solvers::camera_calibration_internal
