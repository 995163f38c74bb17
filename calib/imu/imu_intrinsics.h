// IMU intrinsics, the scale-misalignment model (data_specs/sensor_yaml.md):
//   w_raw = M_g w + b_g,   a_raw = M_a a + b_a
// w, a the true angular rate and specific force in the body frame B. The calibrated model is
// M_g = M_a = I.
//
// One of the two triads defines B: its matrix is lower triangular (its x axis is B's x axis, its
// y axis lies in B's x-y plane: 6 parameters, scale and non-orthogonality only). The other's is
// full (9 parameters): its rotation part is the misalignment between the two triads. Two full
// matrices would let a rotation of B trade against every extrinsic rotation the solver estimates.
//   calibrate-imu-camera: the accelerometer defines B (M_g full, M_a lower; Kalibr's and OpenVINS'
//     "kalibr" convention, so the matrices read as theirs).
//   align-groundtruth: the gyroscope defines B (M_g lower, M_a full): the tracker's orientation is
//     compared with the gyroscope directly, while an accelerometer-defined B is fixed in rotation
//     only through gravity and the tracker's accelerations, which a smoother with free velocity
//     states determines weakly.
// Parameters of a lower-triangular matrix: the lower triangle row-major, (0,0) (1,0) (1,1) (2,0)
// (2,1) (2,2); of a full one: row-major.
#pragma once

#include <Eigen/Core>
#include <Eigen/LU>
#include <array>

namespace eurocalib::imu {

// Which model a solver fits. calibrated: M_g = M_a = I. scale-misalignment: both estimated.
// auto: calibrated, then a score test of the matrices; scale-misalignment when it rejects (each
// solver adds its own conditions: excitation, target scale, plausibility).
enum class ImuModel { kCalibrated, kScaleMisalignment, kAuto };

enum class MatrixShape { kFull, kLowerTriangular };

constexpr int NumMatrixParams(MatrixShape s) { return s == MatrixShape::kFull ? 9 : 6; }

// (row, column) of parameter k.
inline std::array<int, 2> MatrixEntry(MatrixShape s, int k) {
  static constexpr int kLower[6][2] = {{0, 0}, {1, 0}, {1, 1}, {2, 0}, {2, 1}, {2, 2}};
  if (s == MatrixShape::kFull) return {k / 3, k % 3};
  return {kLower[k][0], kLower[k][1]};
}

// Which triad defines B, and so the shape of each matrix.
struct ImuMatrixShapes {
  MatrixShape gyro, accel;
  int dof() const { return NumMatrixParams(gyro) + NumMatrixParams(accel); }
};
constexpr ImuMatrixShapes kAccelerometerDefinesBody{MatrixShape::kFull, MatrixShape::kLowerTriangular};
constexpr ImuMatrixShapes kGyroscopeDefinesBody{MatrixShape::kLowerTriangular, MatrixShape::kFull};

template <typename T>
Eigen::Matrix<T, 3, 3> MatrixFromParams(MatrixShape s, const T* p) {
  Eigen::Matrix<T, 3, 3> m = Eigen::Matrix<T, 3, 3>::Zero();
  for (int k = 0; k < NumMatrixParams(s); ++k) {
    const std::array<int, 2> e = MatrixEntry(s, k);
    m(e[0], e[1]) = p[k];
  }
  return m;
}

// The parameters of M = I (storage for up to 9).
inline std::array<double, 9> IdentityParams(MatrixShape s) {
  std::array<double, 9> p{};
  for (int k = 0; k < NumMatrixParams(s); ++k) {
    const std::array<int, 2> e = MatrixEntry(s, k);
    p[k] = e[0] == e[1] ? 1.0 : 0.0;
  }
  return p;
}

// A 3x3 of per-parameter values (e.g. standard deviations) at their entries, zero elsewhere.
inline Eigen::Matrix3d EntryMatrix(MatrixShape s, const Eigen::Ref<const Eigen::VectorXd>& values) {
  return MatrixFromParams<double>(s, values.data());
}

// The true quantity from a bias-corrected raw one, M^-1 x (Eigen's closed-form 3x3 inverse:
// autodiff-safe, and M is near identity, so well conditioned).
template <typename T>
Eigen::Matrix<T, 3, 1> Uncorrect(MatrixShape s, const T* p, const Eigen::Matrix<T, 3, 1>& x) {
  return MatrixFromParams(s, p).inverse() * x;
}

// P(chi^2_dof > statistic): the p-value of a score test.
double ChiSquareUpperTail(double statistic, int dof);

}  // namespace eurocalib::imu
