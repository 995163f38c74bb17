// Camera models (data_specs/conventions.md): pinhole with radial-tangential distortion (EuRoC,
// Kalibr `radtan`, OpenCV (k1,k2,p1,p2), mrcal LENSMODEL_OPENCV4) and pinhole with equidistant
// distortion (Kalibr `equidistant`, OpenCV fisheye). Pixel coordinates put the centre of the
// top-left pixel at (0, 0).
//
// Parameters: [fu, fv, cu, cv, d0, d1, d2, d3].
// With x = X/Z, y = Y/Z, r^2 = x^2 + y^2:
//   radtan: x' = x (1 + k1 r^2 + k2 r^4) + 2 p1 x y + p2 (r^2 + 2 x^2)
//           y' = y (1 + k1 r^2 + k2 r^4) + p1 (r^2 + 2 y^2) + 2 p2 x y
//   equi:   theta = atan(r), theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8),
//           x' = (theta_d / r) x, y' = (theta_d / r) y
//   u = fu x' + cu, v = fv y' + cv.
// The templates are Jet-safe so Ceres can differentiate them.
#pragma once

#include <array>
#include <cmath>
#include <string>

#include <Eigen/Core>

namespace eurocalib {

enum class CameraModelType { kPinholeRadtan, kPinholeEqui };

constexpr int kNumCameraParams = 8;

// Points with Z below this are behind the camera and do not project.
constexpr double kMinDepth = 1e-6;

template <typename T>
void DistortRadtan(const T* d, const T& x, const T& y, T* xd, T* yd) {
  const T r2 = x * x + y * y;
  const T radial = T(1) + d[0] * r2 + d[1] * r2 * r2;
  *xd = x * radial + T(2) * d[2] * x * y + d[3] * (r2 + T(2) * x * x);
  *yd = y * radial + d[2] * (r2 + T(2) * y * y) + T(2) * d[3] * x * y;
}

template <typename T>
void DistortEqui(const T* d, const T& x, const T& y, T* xd, T* yd) {
  using std::atan;
  using std::sqrt;
  const T r2 = x * x + y * y;
  if (r2 < T(1e-18)) {  // theta_d / r -> 1 as r -> 0; avoids 0/0 in value and derivative
    *xd = x;
    *yd = y;
    return;
  }
  const T r = sqrt(r2);
  const T theta = atan(r);
  const T t2 = theta * theta;
  const T theta_d = theta * (T(1) + t2 * (d[0] + t2 * (d[1] + t2 * (d[2] + t2 * d[3]))));
  const T s = theta_d / r;
  *xd = s * x;
  *yd = s * y;
}

// Projects a point in the camera frame; returns false behind the camera.
template <typename T>
bool ProjectPoint(CameraModelType type, const T* params, const T* point_in_cam, T* uv) {
  if (point_in_cam[2] < T(kMinDepth)) return false;
  const T x = point_in_cam[0] / point_in_cam[2];
  const T y = point_in_cam[1] / point_in_cam[2];
  T xd, yd;
  if (type == CameraModelType::kPinholeRadtan) {
    DistortRadtan(params + 4, x, y, &xd, &yd);
  } else {
    DistortEqui(params + 4, x, y, &xd, &yd);
  }
  uv[0] = params[0] * xd + params[2];
  uv[1] = params[1] * yd + params[3];
  return true;
}

struct CameraModel {
  CameraModelType type = CameraModelType::kPinholeRadtan;
  int width = 0;                                  // px
  int height = 0;                                 // px
  std::array<double, kNumCameraParams> params{};  // fu fv cu cv d0 d1 d2 d3

  bool Project(const Eigen::Vector3d& point_in_cam, Eigen::Vector2d* uv) const {
    return ProjectPoint(type, params.data(), point_in_cam.data(), uv->data());
  }
  // Ray (z = 1) whose projection is uv: Gauss-Newton on the distortion, then pinhole inverse.
  // Returns false when it does not converge to 1e-10 px (outside the model's valid range).
  bool Unproject(const Eigen::Vector2d& uv, Eigen::Vector3d* ray) const;

  // eurocalib's names (calibrate-cameras --model, compare): "pinhole-radtan" | "pinhole-equi".
  static CameraModelType TypeFromName(const std::string& name);  // throws std::invalid_argument
  std::string Name() const;
  // EuRoC / Kalibr names: "radial-tangential" / "radtan", "equidistant" / "equi".
  static CameraModelType TypeFromDistortionModel(const std::string& name);  // throws
  std::string EurocDistortionModel() const;   // "radial-tangential" | "equidistant"
  std::string KalibrDistortionModel() const;  // "radtan" | "equidistant"
};

}  // namespace eurocalib
