#include "calib/camera/camera_model.h"

#include <stdexcept>

#include <Eigen/Dense>

namespace eurocalib {

bool CameraModel::Unproject(const Eigen::Vector2d& uv, Eigen::Vector3d* ray) const {
  const Eigen::Vector2d target((uv.x() - params[2]) / params[0], (uv.y() - params[3]) / params[1]);
  Eigen::Vector2d xy = target;  // undistorted normalised coordinates, started at the distorted ones
  const double* d = params.data() + 4;
  auto distort = [&](const Eigen::Vector2d& p) {
    Eigen::Vector2d out;
    if (type == CameraModelType::kPinholeRadtan) {
      DistortRadtan(d, p.x(), p.y(), &out.x(), &out.y());
    } else {
      DistortEqui(d, p.x(), p.y(), &out.x(), &out.y());
    }
    return out;
  };
  for (int iter = 0; iter < 50; ++iter) {
    const Eigen::Vector2d f = distort(xy) - target;
    if (f.norm() * params[0] < 1e-10) break;
    // Numeric Jacobian of the distortion; central differences are exact enough here.
    Eigen::Matrix2d J;
    const double h = 1e-7;
    for (int k = 0; k < 2; ++k) {
      Eigen::Vector2d e = Eigen::Vector2d::Zero();
      e[k] = h;
      J.col(k) = (distort(xy + e) - distort(xy - e)) / (2 * h);
    }
    xy -= J.partialPivLu().solve(f);
    if (!xy.allFinite()) return false;
  }
  if ((distort(xy) - target).norm() * params[0] > 1e-6) return false;
  *ray = Eigen::Vector3d(xy.x(), xy.y(), 1.0);
  return true;
}

CameraModelType CameraModel::TypeFromDistortionModel(const std::string& name) {
  if (name == "radial-tangential" || name == "radtan") return CameraModelType::kPinholeRadtan;
  if (name == "equidistant" || name == "equi") return CameraModelType::kPinholeEqui;
  throw std::invalid_argument("unknown distortion model '" + name +
                              "' (expected radial-tangential or equidistant)");
}

CameraModelType CameraModel::TypeFromName(const std::string& name) {
  if (name == "pinhole-radtan") return CameraModelType::kPinholeRadtan;
  if (name == "pinhole-equi") return CameraModelType::kPinholeEqui;
  throw std::invalid_argument("unknown camera model '" + name +
                              "' (expected pinhole-radtan or pinhole-equi)");
}

std::string CameraModel::Name() const {
  return type == CameraModelType::kPinholeRadtan ? "pinhole-radtan" : "pinhole-equi";
}

std::string CameraModel::EurocDistortionModel() const {
  return type == CameraModelType::kPinholeRadtan ? "radial-tangential" : "equidistant";
}
std::string CameraModel::KalibrDistortionModel() const {
  return type == CameraModelType::kPinholeRadtan ? "radtan" : "equidistant";
}

}  // namespace eurocalib
