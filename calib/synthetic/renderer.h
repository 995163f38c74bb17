// Renders a grey camera image of the target through a camera model.
//
// Image formation, per pixel p with footprint A_p (one pixel), exposure [t_mid - e/2, t_mid + e/2]:
//   L(p) = mean over A_p and the exposure of rho(hit(ray(q), T_target_cam(t)))      (supersampled)
//   I = round(clamp(vignetting(p) * k * (G_sigma * L)(p) + n))
// with rho the target reflectance (background off the sheet), ray(q) the camera model's inverse at
// a sub-pixel position q, G_sigma the optical point-spread function (Gaussian), k the DN per unit
// reflectance (exposure times gain), n ~ N(0, read^2 + shot * signal). The ss x ss sub-pixel
// samples each get their own instant in the exposure (a fixed permutation per pixel), so motion
// blur costs nothing extra. Rays are the exact inverse of the camera model at pixel centres plus
// its local Jacobian for the sub-pixel offsets (error far below 1e-3 px).
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "calib/camera/camera_model.h"
#include "calib/core/rigid3d.h"
#include "calib/synthetic/target_texture.h"

namespace eurocalib::synthetic {

struct RenderOptions {
  int supersampling = 3;          // ss x ss samples per pixel (>= 1)
  double blur_sigma_px = 0.7;     // optical blur (Gaussian PSF sigma); 0 = none
  double vignetting = 0.25;       // relative brightness loss at the image corner (cos^4-like)
  bool noise = true;              // read + shot noise
  double read_noise_dn = 1.5;     // DN, standard deviation
  double shot_noise_gain = 0.03;  // DN of variance per DN of signal
  void Check() const;             // throws std::invalid_argument
};

class CameraRenderer {
 public:
  CameraRenderer(const CameraModel& camera, const TargetTexture* texture);

  // target_from_camera at n instants spread evenly over the exposure (n = 1: no motion blur).
  // dn_per_reflectance: grey level of reflectance 1 before vignetting. Deterministic in `seed`.
  cv::Mat Render(const std::vector<Rigid3d>& target_from_camera, double dn_per_reflectance,
                 const RenderOptions& options, std::uint64_t seed) const;

  // The mean reflectance image (no PSF, no vignetting, no noise), float, for tests.
  cv::Mat RenderRadiance(const std::vector<Rigid3d>& target_from_camera, int supersampling) const;

  const CameraModel& camera() const { return camera_; }

 private:
  struct PixelRay {
    float x, y;                    // ray (x, y, 1) through the pixel centre
    float dxdu, dxdv, dydu, dydv;  // its derivatives w.r.t. the pixel position
    bool valid;
  };
  CameraModel camera_;
  const TargetTexture* texture_;
  std::vector<PixelRay> rays_;        // row-major, width x height
  std::vector<float> vignetting_r2_;  // squared radius from the principal point / its maximum
};

}  // namespace eurocalib::synthetic
