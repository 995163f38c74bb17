#include "calib/solvers/camera_calibration_linalg.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/QR>

namespace eurocalib::solvers::camera_calibration_internal {

Eigen::VectorXd SymmetricEigenvalues(const Eigen::MatrixXd& A) {
  return Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(A).eigenvalues();
}

Eigen::MatrixXd LdltInverse(const Eigen::MatrixXd& A) {
  return A.ldlt().solve(Eigen::MatrixXd::Identity(A.rows(), A.rows()));
}

Eigen::Matrix<double, 6, 6> LdltInverse(const Eigen::Matrix<double, 6, 6>& A) {
  return Eigen::LDLT<Eigen::Matrix<double, 6, 6>>(A).solve(Eigen::Matrix<double, 6, 6>::Identity());
}

Eigen::Vector2d LeastSquares2(const Eigen::MatrixXd& M, const Eigen::VectorXd& b) {
  return M.colPivHouseholderQr().solve(b);
}

}  // namespace eurocalib::solvers::camera_calibration_internal
