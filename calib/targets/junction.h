// Internal: subpixel X-junction refinement shared by the target detectors.
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace eurocalib::targets {

struct JunctionParams {
  int half_window = 2;        // cornerSubPix half window [px]
  double check_radius = 2.0;  // radius of the junction check circle [px]
  // > 0: a first cornerSubPix pass with this larger half window [px], for initial guesses
  // further off than half_window (predicted corners); the final pass uses half_window.
  int coarse_half_window = 0;
};

// Window and check radius for an AprilGrid corner whose tag bit is `bit_px` wide. The window must
// stay inside the two-bit black border and the three-bit corner square around the junction,
// so its half size is 1.2 bits (at least 2 px, at most 10 px).
JunctionParams JunctionParamsForBit(double bit_px);

struct JunctionResult {
  Eigen::Vector2d position;  // px, OpenCV convention
  bool converged = false;    // the refinement ended inside its window
  bool is_junction = false;  // four alternating dark/bright sectors around the position
};

// cv::cornerSubPix from `initial` (OpenCV pixel convention) on an 8-bit grey image, then
// point-symmetry refinement (RefineSymmetric, below) for the final position, then the
// X-junction check: on a circle of radius check_radius, samples classified as dark or bright
// (with a dead band of 20 % of their range about the mean) must alternate exactly four times
// and span at least 8 grey levels.
JunctionResult RefineXJunction(const cv::Mat& grey, const Eigen::Vector2d& initial,
                               const JunctionParams& params);

// Moves *p to the centre of point symmetry of the image within a (2h+1)^2 window (see the .cc).
// False when it does not converge inside the window or the window leaves the image.
bool RefineSymmetric(const cv::Mat& grey, Eigen::Vector2d* p, int half_window);

// Bilinear interpolation at (x, y), OpenCV pixel convention; clamped at the image border.
double BilinearSample(const cv::Mat& grey, double x, double y);

// The junction check alone (see RefineXJunction).
bool LooksLikeXJunction(const cv::Mat& grey, const Eigen::Vector2d& p, double radius);

}  // namespace eurocalib::targets
