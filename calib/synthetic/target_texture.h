// The printed calibration target as a reflectance function on the board plane (z = 0 of the
// target frame, metres, Kalibr geometry of calib/io/target_yaml.h).
//
// AprilGrid, like Kalibr's kalibr_create_target_pdf: tag36h11 codes from libapriltag, each tag
// tagSize wide made of 10 cells (a 2-cell black border around the 6x6 data bits; bit i of the
// code sits at cell (bit_x[i] + 1, bit_y[i] + 1) counted from the tag's top-left corner, rows
// downwards, a set bit printed white), and a black square tagSpacing*tagSize wide in every gap
// crossing, including the outer ones, so every tag corner is an X-junction. Cell row 0 is at
// the tag's top (largest target y). This matches the printed EuRoC board: OpenCV's ArUco
// DICT_APRILTAG_36h11 reports each tag's own top-left, top-right, bottom-right, bottom-left
// corners at Kalibr's BR, BL, TL, TR on both (Kalibr prints its tags rotated by 180 degrees),
// checked on the real frames in tests/test_synth_truth.py.
//
// Checkerboard: (targetCols+1) x (targetRows+1) squares; inner corner (r, c) at
// (c*colSpacing, r*rowSpacing); the square whose lower-left corner is inner corner (0, 0) is black.
//
// Both sit on a white sheet with a margin; outside the sheet is the background wall.
#pragma once

#include <array>
#include <vector>

#include <Eigen/Core>

#include "calib/io/target_yaml.h"

namespace eurocalib::synthetic {

struct TargetAppearance {
  float black = 0.04f;       // reflectance of the ink
  float white = 0.85f;       // reflectance of the paper
  float background = 0.30f;  // reflectance of the wall behind the board
  double margin_m = -1.0;    // white sheet margin around the pattern; < 0: one tag / square
};

class TargetTexture {
 public:
  TargetTexture(const io::TargetConfig& target, const TargetAppearance& appearance = {});

  // Reflectance at (x, y) on the board plane, metres in the target frame. Inline: the
  // renderer calls it for every sub-pixel sample.
  float Reflectance(double x, double y) const {
    if (x < sheet_[0] || x > sheet_[1] || y < sheet_[2] || y > sheet_[3]) return appearance_.background;
    if (texels_.empty()) return ReflectanceSlow(x, y);
    const double fx = (x - texel_origin_x_) * inv_texel_x_, fy = (y - texel_origin_y_) * inv_texel_y_;
    if (fx < 0 || fy < 0 || fx >= texels_w_ || fy >= texels_h_) return appearance_.white;
    return texels_[static_cast<size_t>(static_cast<int>(fy)) * texels_w_ + static_cast<int>(fx)];
  }

  // The printed sheet [x_min, x_max] x [y_min, y_max]; outside it Reflectance is the background.
  const Eigen::Vector4d& SheetExtent() const { return sheet_; }
  const io::TargetConfig& target() const { return target_; }
  const TargetAppearance& appearance() const { return appearance_; }

 private:
  float ReflectanceSlow(double x, double y) const;  // on the sheet, from the geometry
  float AprilGrid(double x, double y) const;
  float Checkerboard(double x, double y) const;

  io::TargetConfig target_;
  TargetAppearance appearance_;
  Eigen::Vector4d sheet_;  // x_min, x_max, y_min, y_max
  // AprilGrid: 10x10 cells per tag, row-major from the top-left, true = white.
  std::vector<std::array<bool, 100>> tag_cells_;
  // The pattern as a texel grid whose texel edges include every edge of the pattern (exact,
  // not an approximation): texel = cell / m with gap / texel an integer. Empty when no small m
  // exists (then Reflectance evaluates the geometry directly).
  std::vector<float> texels_;
  int texels_w_ = 0, texels_h_ = 0;
  double texel_origin_x_ = 0, texel_origin_y_ = 0, inv_texel_x_ = 0, inv_texel_y_ = 0;
};

// The 10x10 cell pattern of tag36h11 code `id` with a 2-bit border, row-major from the top-left,
// true = white. Throws std::invalid_argument for an id outside the family.
std::array<bool, 100> Tag36h11Cells(int id);

}  // namespace eurocalib::synthetic
