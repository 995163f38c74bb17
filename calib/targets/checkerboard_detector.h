// Checkerboard detection: OpenCV's findChessboardCorners, subpixel refinement, and corner ids
// that name the same physical corner in every frame and camera.
//
// Orientation: OpenCV returns the inner corners row by row but may start at any of the board's
// ends, and its order may be mirrored. Ids follow data_specs/target_yaml.md: id = r * cols + c at
// (c * colSpacing, r * rowSpacing) with the board's z towards the camera, so seen from the front
// the c axis turned by +90 degrees about z gives the r axis. The detector first fixes the
// handedness (a mirrored order is reversed along c), then the remaining 180-degree ambiguity from
// the square colours: the outer square diagonal to corner 0 is black. That square's colour
// differs from the one at the opposite end only when rows + cols is odd; boards with rows + cols
// even (or rows == cols) look the same turned round, so their orientation cannot be read from
// the image and such frames are dropped as kAmbiguous unless `allow_ambiguous` is set (then ids
// follow the image: corner 0 is the end nearer the image's top-left).
#pragma once

#include <memory>

#include "calib/io/target_yaml.h"
#include "calib/targets/detection.h"
#include "calib/targets/image.h"

namespace eurocalib::targets {

struct CheckerboardOptions {
  // cornerSubPix half window [px] = clamp(window_fraction * square size, 2, max_window_px).
  double window_fraction = 0.4;
  // The point-symmetry refinement assumes the image is affine within the window; lens
  // distortion bends the edges, which shifts the symmetric centre towards the image centre by
  // about c h^2 (measured on synthetic EuRoC-like radtan beyond 200 px from the centre: 0.0084,
  // 0.0047, 0.0023, 0.0004 px at h = 11, 7, 5, 3, median error 0.016 to 0.026 px). A bias does
  // not average over the 1e4-1e5 corners of a calibration while the noise does (the mean's
  // std falls as 1/sqrt(N)), so the window stops at 5 px: at 11 px the biased corners put the
  // stereo rotation 4-9 reported sigmas off.
  int max_window_px = 5;
  // Retry with cv::findChessboardCornersSB when the classic detector fails on a frame that the
  // quick check says shows a board (e.g. outer squares cut by the image border).
  bool sector_fallback = true;
  // Keep symmetric boards (see above) with image-based ids instead of dropping their frames.
  bool allow_ambiguous = false;
  // Refinement may move a corner by at most this fraction of the square size.
  double max_refine_shift_fraction = 0.25;
  void Check() const;
};

// True when the board's orientation can be read from its square colours.
bool CheckerboardOrientationResolvable(const io::TargetConfig& target);

class CheckerboardDetector {
 public:
  CheckerboardDetector(const io::TargetConfig& target, const CheckerboardOptions& options = {});
  ~CheckerboardDetector();
  CheckerboardDetector(const CheckerboardDetector&) = delete;
  CheckerboardDetector& operator=(const CheckerboardDetector&) = delete;
  FrameDetection Detect(const GreyView& image);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace eurocalib::targets
