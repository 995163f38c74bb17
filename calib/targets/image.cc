#include "calib/targets/image.h"

#include <png.h>
#include <sys/stat.h>

#include <csetjmp>
#include <cstdio>
#include <cstring>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace eurocalib::targets {
namespace {

// PNGs are decoded with libpng here rather than by cv::imread: OpenCV leaves libpng's default
// handlers in place, which print "libpng error: ..." / "libpng warning: ..." on stderr for every
// corrupt or cut-short frame. The handlers below keep the message for the frame's report
// instead. The transforms are those of OpenCV's PNG decoder for IMREAD_UNCHANGED (16-bit kept,
// palette and low-bit grey expanded, RGB delivered as BGR), with alpha stripped because only the
// grey image is used (OpenCV's BGRA->grey ignores alpha), so the grey result is the same.
struct PngErrors {
  std::jmp_buf jump;
  char message[160] = "";
};

void PngError(png_structp png, png_const_charp text) {
  auto* e = static_cast<PngErrors*>(png_get_error_ptr(png));
  std::snprintf(e->message, sizeof(e->message), "%s", text ? text : "unknown error");
  std::longjmp(e->jump, 1);
}

void PngWarning(png_structp, png_const_charp) {}

// Decodes FILE (already opened, positioned at the start) into *out (CV_8U/16U, 1 or 3 channels).
// Returns false with *error set on failure. No object with a destructor lives in this frame
// across setjmp/longjmp.
bool DecodePng(std::FILE* file, cv::Mat* out, std::string* error) {
  PngErrors errors;
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &errors, PngError, PngWarning);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (info == nullptr) {
    png_destroy_read_struct(&png, nullptr, nullptr);
    *error = "out of memory";
    return false;
  }
  png_bytep* rows = nullptr;
  if (setjmp(errors.jump) != 0) {
    png_destroy_read_struct(&png, &info, nullptr);
    std::free(rows);
    // libpng says "Read Error" when the file ends before the image data does.
    *error = std::strcmp(errors.message, "Read Error") == 0 ? std::string("the PNG file is cut short")
                                                            : std::string("PNG: ") + errors.message;
    return false;
  }
  png_init_io(png, file);
  png_read_info(png, info);
  const int color_type = png_get_color_type(png, info);
  const int bit_depth = png_get_bit_depth(png, info);
  if (color_type == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(png);
  if ((color_type & PNG_COLOR_MASK_COLOR) == 0 && bit_depth < 8) png_set_expand_gray_1_2_4_to_8(png);
  png_set_strip_alpha(png);
  if (bit_depth == 16) png_set_swap(png);  // host order (little-endian hosts)
  if (color_type & PNG_COLOR_MASK_COLOR) png_set_bgr(png);
  png_set_interlace_handling(png);
  png_read_update_info(png, info);
  const int channels = png_get_channels(png, info);
  const int depth = png_get_bit_depth(png, info) == 16 ? CV_16U : CV_8U;
  const png_uint_32 width = png_get_image_width(png, info), height = png_get_image_height(png, info);
  if (channels != 1 && channels != 3) png_error(png, "unexpected channel count after expansion");
  out->create(static_cast<int>(height), static_cast<int>(width), CV_MAKETYPE(depth, channels));
  rows = static_cast<png_bytep*>(std::malloc(sizeof(png_bytep) * height));
  if (rows == nullptr) png_error(png, "out of memory");
  for (png_uint_32 y = 0; y < height; ++y) rows[y] = out->ptr<png_byte>(static_cast<int>(y));
  png_read_image(png, rows);
  png_read_end(png, nullptr);
  png_destroy_read_struct(&png, &info, nullptr);
  std::free(rows);
  return true;
}

// cv::Mat of the file; empty with *error set when it cannot be decoded.
cv::Mat ReadImageFile(const std::string& path, std::string* error) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (f == nullptr) {
    *error = std::strerror(errno);
    return {};
  }
  unsigned char signature[8] = {};
  const bool png = std::fread(signature, 1, 8, f) == 8 && png_sig_cmp(signature, 0, 8) == 0;
  cv::Mat raw;
  if (png) {
    std::rewind(f);
    if (!DecodePng(f, &raw, error)) raw.release();
    std::fclose(f);
    return raw;
  }
  std::fclose(f);
  try {
    raw = cv::imread(path, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    raw.release();
  }
  if (raw.empty()) *error = "unsupported, corrupt or truncated";
  return raw;
}

}  // namespace

LoadResult LoadGreyImage(const std::string& path, GreyImage* image) {
  LoadResult r;
  struct stat st;
  if (stat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode)) {
    r.status = LoadStatus::kMissing;
    r.message = path + ": no such image file";
    return r;
  }
  std::string error;
  const cv::Mat raw = ReadImageFile(path, &error);
  if (raw.empty()) {
    r.status = LoadStatus::kUnreadable;
    r.message = path + ": cannot decode the image (" + error + ")";
    return r;
  }
  cv::Mat grey;
  if (raw.channels() == 1) {
    grey = raw;
  } else if (raw.channels() == 3) {
    cv::cvtColor(raw, grey, cv::COLOR_BGR2GRAY);
  } else if (raw.channels() == 4) {
    cv::cvtColor(raw, grey, cv::COLOR_BGRA2GRAY);
  } else {
    r.status = LoadStatus::kUnreadable;
    r.message = path + ": " + std::to_string(raw.channels()) + " channels (expected grey or colour)";
    return r;
  }
  image->width = grey.cols;
  image->height = grey.rows;
  image->pixels.resize(static_cast<size_t>(grey.cols) * grey.rows);
  cv::Mat out(grey.rows, grey.cols, CV_8UC1, image->pixels.data());
  if (grey.depth() == CV_8U) {
    grey.copyTo(out);
  } else if (grey.depth() == CV_16U) {
    double lo, hi;
    cv::minMaxLoc(grey, &lo, &hi);
    grey.convertTo(out, CV_8U, hi > 0 ? 255.0 / hi : 1.0);
  } else {
    r.status = LoadStatus::kUnreadable;
    r.message = path + ": pixel depth " + std::to_string(grey.depth()) + " (expected 8 or 16 bit)";
    return r;
  }
  return r;
}

}  // namespace eurocalib::targets
