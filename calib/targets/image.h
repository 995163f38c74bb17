// Camera frames as 8-bit grey images, whatever the file holds (8/16-bit PNG, grey or colour).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace eurocalib::targets {

// A borrowed 8-bit grey image: pixel (x, y) is data[y * stride + x].
struct GreyView {
  const std::uint8_t* data = nullptr;
  int width = 0;
  int height = 0;
  int stride = 0;  // bytes per row, >= width
};

// An owned 8-bit grey image, rows packed (stride == width).
struct GreyImage {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> pixels;
  GreyView View() const { return {pixels.data(), width, height, width}; }
};

// Why a frame could not be used; kOk when it was read.
enum class LoadStatus { kOk, kMissing, kUnreadable };

struct LoadResult {
  LoadStatus status = LoadStatus::kOk;
  std::string message;  // empty when kOk; otherwise "path: what went wrong"
};

// Reads an image file into 8-bit grey. Colour is converted with OpenCV's BGR->grey weights;
// 16-bit images are scaled by 255 / (their maximum value), so 12-bit data stored in 16 bits
// keeps its full contrast (detection only needs relative intensities). A missing, undecodable or
// truncated file is reported in the result, never thrown.
LoadResult LoadGreyImage(const std::string& path, GreyImage* image);

}  // namespace eurocalib::targets
