#include "calib/synthetic/target_texture.h"

#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>

extern "C" {
#include <apriltag/apriltag.h>
#include <apriltag/tag36h11.h>
}

namespace eurocalib::synthetic {

std::array<bool, 100> Tag36h11Cells(int id) {
  std::unique_ptr<apriltag_family_t, void (*)(apriltag_family_t*)> family(tag36h11_create(),
                                                                          tag36h11_destroy);
  if (id < 0 || id >= static_cast<int>(family->ncodes)) {
    throw std::invalid_argument("tag id " + std::to_string(id) + " outside tag36h11 (0.." +
                                std::to_string(family->ncodes - 1) + ")");
  }
  std::array<bool, 100> cells{};  // all black: the 2-cell border
  const uint64_t code = family->codes[id];
  const int nbits = static_cast<int>(family->nbits);
  for (int i = 0; i < nbits; ++i) {
    // libapriltag's bit positions count from the outer corner of a 1-cell border; Kalibr's
    // border is 2 cells, hence +1 (field notes).
    const int cx = static_cast<int>(family->bit_x[i]) + 1;
    const int cy = static_cast<int>(family->bit_y[i]) + 1;
    const bool white = (code >> (nbits - 1 - i)) & 1u;
    cells[cy * 10 + cx] = white;
  }
  return cells;
}

TargetTexture::TargetTexture(const io::TargetConfig& target, const TargetAppearance& appearance)
    : target_(target), appearance_(appearance) {
  target_.Check();
  double width, height, margin;
  if (target_.type == io::TargetConfig::Type::kAprilGrid) {
    const double gap = target_.tag_spacing * target_.tag_size;
    width = target_.tag_cols * target_.tag_size + (target_.tag_cols - 1) * gap;
    height = target_.tag_rows * target_.tag_size + (target_.tag_rows - 1) * gap;
    margin = appearance_.margin_m >= 0 ? appearance_.margin_m : target_.tag_size;
    // The outer corner squares stick out by one gap; the sheet must hold them.
    sheet_ << -gap - margin, width + gap + margin, -gap - margin, height + gap + margin;
    tag_cells_.reserve(target_.NumTags());
    for (int k = 0; k < target_.NumTags(); ++k) tag_cells_.push_back(Tag36h11Cells(k));
    const double cell = target_.tag_size / 10.0;
    for (int m = 1; m <= 8; ++m) {
      const double n = gap / (cell / m);
      if (std::abs(n - std::round(n)) < 1e-6) {
        const double texel = cell / m;
        texel_origin_x_ = texel_origin_y_ = -gap;
        texels_w_ = static_cast<int>(std::lround((width + 2 * gap) / texel));
        texels_h_ = static_cast<int>(std::lround((height + 2 * gap) / texel));
        inv_texel_x_ = inv_texel_y_ = 1.0 / texel;
        break;
      }
    }
  } else {
    width = (target_.target_cols - 1) * target_.col_spacing_m;
    height = (target_.target_rows - 1) * target_.row_spacing_m;
    margin = appearance_.margin_m >= 0 ? appearance_.margin_m
                                       : std::max(target_.col_spacing_m, target_.row_spacing_m);
    sheet_ << -target_.col_spacing_m - margin, width + target_.col_spacing_m + margin,
        -target_.row_spacing_m - margin, height + target_.row_spacing_m + margin;
    texel_origin_x_ = -target_.col_spacing_m;
    texel_origin_y_ = -target_.row_spacing_m;
    texels_w_ = target_.target_cols + 1;
    texels_h_ = target_.target_rows + 1;
    inv_texel_x_ = 1.0 / target_.col_spacing_m;
    inv_texel_y_ = 1.0 / target_.row_spacing_m;
  }
  if (texels_w_ > 0 && texels_h_ > 0) {
    // Sample each texel at its centre with the exact geometry.
    texels_.resize(static_cast<size_t>(texels_w_) * texels_h_);
    for (int r = 0; r < texels_h_; ++r) {
      for (int c = 0; c < texels_w_; ++c) {
        const double x = texel_origin_x_ + (c + 0.5) / inv_texel_x_;
        const double y = texel_origin_y_ + (r + 0.5) / inv_texel_y_;
        texels_[static_cast<size_t>(r) * texels_w_ + c] =
            target_.type == io::TargetConfig::Type::kAprilGrid ? AprilGrid(x, y) : Checkerboard(x, y);
      }
    }
  }
}

float TargetTexture::ReflectanceSlow(double x, double y) const {
  return target_.type == io::TargetConfig::Type::kAprilGrid ? AprilGrid(x, y) : Checkerboard(x, y);
}

// The lattice along one axis: period p = size (1 + spacing), gap cell j covers
// [j p - gap, j p), tag cell j covers [j p, j p + size).
float TargetTexture::AprilGrid(double x, double y) const {
  const double size = target_.tag_size;
  const double gap = target_.tag_spacing * size;
  const double period = size + gap;
  const double sx = x + gap, sy = y + gap;
  const int ix = static_cast<int>(std::floor(sx / period));
  const int iy = static_cast<int>(std::floor(sy / period));
  const double lx = sx - ix * period, ly = sy - iy * period;  // in [0, period)
  const bool gap_x = lx < gap, gap_y = ly < gap;
  if (gap_x && gap_y) {  // a gap crossing: black square if within the grid's crossings
    return (ix >= 0 && ix <= target_.tag_cols && iy >= 0 && iy <= target_.tag_rows) ? appearance_.black
                                                                                    : appearance_.white;
  }
  if (gap_x || gap_y) return appearance_.white;
  if (ix < 0 || ix >= target_.tag_cols || iy < 0 || iy >= target_.tag_rows) return appearance_.white;
  const double cell = size / 10.0;
  int cx = static_cast<int>((lx - gap) / cell);
  int cy = 9 - static_cast<int>((ly - gap) / cell);  // cell rows count from the tag's top
  cx = std::min(std::max(cx, 0), 9);
  cy = std::min(std::max(cy, 0), 9);
  const int tag = iy * target_.tag_cols + ix;
  return tag_cells_[tag][cy * 10 + cx] ? appearance_.white : appearance_.black;
}

float TargetTexture::Checkerboard(double x, double y) const {
  const double cs = target_.col_spacing_m, rs = target_.row_spacing_m;
  const int ix = static_cast<int>(std::floor(x / cs));  // -1 .. cols-1 on the squares
  const int iy = static_cast<int>(std::floor(y / rs));
  if (ix < -1 || ix >= target_.target_cols || iy < -1 || iy >= target_.target_rows) {
    return appearance_.white;
  }
  return ((ix + iy) % 2 == 0) ? appearance_.black : appearance_.white;
}

}  // namespace eurocalib::synthetic
