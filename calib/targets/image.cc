#include "calib/targets/image.h"

#include <png.h>
#include <sys/stat.h>

#include <csetjmp>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>

#ifdef EUROCALIB_HAVE_LIBDEFLATE
#include <libdeflate.h>
#endif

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

#ifdef EUROCALIB_HAVE_LIBDEFLATE
// The fast path for the frames of a camera stream: 8-bit grey, non-interlaced PNG (EuRoC's
// format), inflated by libdeflate (about twice zlib's speed on these frames) and unfiltered here
// straight into the output buffer. Every check libpng makes on such a file is made here too
// (chunk CRCs, the zlib stream's Adler-32 and length, filter types); on anything else, or on
// anything not quite clean, it returns false and the file goes to libpng, which then decides
// (and words the error). Pixels are exact integers either way: the same bytes as libpng's.
std::uint32_t BigEndian32(const std::uint8_t* p) {
  return (std::uint32_t{p[0]} << 24) | (std::uint32_t{p[1]} << 16) | (std::uint32_t{p[2]} << 8) | p[3];
}

// PNG row filters (PNG spec, section 9) for one byte per pixel; `prior` is the previous
// unfiltered row (zeros above the first).
bool Unfilter(int type, const std::uint8_t* in, const std::uint8_t* prior, std::uint8_t* out, int n) {
  switch (type) {
    case 0:
      std::memcpy(out, in, n);
      return true;
    // The left neighbour is carried in a register: reloading out[i - 1] (which may alias in and
    // prior, for all the compiler knows) waits on the store just made.
    case 1: {  // Sub
      std::uint8_t a = 0;
      for (int i = 0; i < n; ++i) out[i] = a = static_cast<std::uint8_t>(in[i] + a);
      return true;
    }
    case 2:  // Up
      for (int i = 0; i < n; ++i) out[i] = static_cast<std::uint8_t>(in[i] + prior[i]);
      return true;
    case 3: {  // Average
      int a = 0;
      for (int i = 0; i < n; ++i)
        out[i] = static_cast<std::uint8_t>(a = (in[i] + ((a + prior[i]) >> 1)) & 0xff);
      return true;
    }
    case 4: {  // Paeth, without branches: the pixels are noise, so branches would mispredict
      out[0] = static_cast<std::uint8_t>(in[0] + prior[0]);
      int a = out[0];
      for (int i = 1; i < n; ++i) {
        const int b = prior[i], c = prior[i - 1];
        const int pa = std::abs(b - c), pb = std::abs(a - c), pc = std::abs(a + b - 2 * c);
        const int not_a = (pb < pa) | (pc < pa);  // the spec's order of preference: a, b, c
        const int bc = pc < pb ? c : b;
        a = static_cast<std::uint8_t>(in[i] + (not_a ? bc : a));
        out[i] = static_cast<std::uint8_t>(a);
      }
      return true;
    }
    default:
      return false;
  }
}

struct FastPngScratch {
  std::vector<std::uint8_t> file, idat, raw;
  libdeflate_decompressor* inflater = nullptr;
  ~FastPngScratch() {
    if (inflater) libdeflate_free_decompressor(inflater);
  }
};

bool DecodeGrey8PngFast(const std::string& path, std::size_t file_size, GreyImage* image) {
  thread_local FastPngScratch s;  // one set of buffers per worker thread, reused frame after frame
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (f == nullptr) return false;
  s.file.resize(file_size);
  const bool read = std::fread(s.file.data(), 1, file_size, f) == file_size;
  std::fclose(f);
  const std::uint8_t* p = s.file.data();
  const std::uint8_t* const end = p + file_size;
  if (!read || file_size < 8 + 25 || png_sig_cmp(p, 0, 8) != 0) return false;
  p += 8;
  // IHDR: width, height, bit depth 8, colour type 0 (grey), compression 0, filter 0, no interlace.
  if (BigEndian32(p) != 13 || std::memcmp(p + 4, "IHDR", 4) != 0) return false;
  const std::uint32_t width = BigEndian32(p + 8), height = BigEndian32(p + 12);
  if (width == 0 || height == 0 || width > (1u << 15) || height > (1u << 15)) return false;
  if (p[16] != 8 || p[17] != 0 || p[18] != 0 || p[19] != 0 || p[20] != 0) return false;
  s.idat.clear();
  bool seen_end = false, idat_done = false;  // the IDAT chunks must be consecutive
  while (!seen_end) {
    if (end - p < 12) return false;
    const std::uint32_t length = BigEndian32(p);
    if (length > static_cast<std::uint32_t>(end - p - 12)) return false;
    const std::uint8_t* type = p + 4;
    const std::uint8_t* data = p + 8;
    if (libdeflate_crc32(0, type, length + 4) != BigEndian32(data + length)) return false;
    const bool critical = (type[0] & 0x20) == 0;
    const bool is_idat = std::memcmp(type, "IDAT", 4) == 0;
    if (is_idat && idat_done) return false;
    idat_done = !is_idat && !s.idat.empty();
    if (is_idat) {
      s.idat.insert(s.idat.end(), data, data + length);
    } else if (std::memcmp(type, "IEND", 4) == 0) {
      seen_end = true;
    } else if (critical && (std::memcmp(type, "IHDR", 4) != 0 || p != s.file.data() + 8)) {
      return false;  // a second IHDR, PLTE in a grey image, an unknown critical chunk: libpng decides
    }
    p = data + length + 4;
  }
  if (s.idat.empty()) return false;
  const std::size_t stride = width + 1;  // the filter-type byte, then the row
  s.raw.resize(stride * height);
  if (s.inflater == nullptr && (s.inflater = libdeflate_alloc_decompressor()) == nullptr) return false;
  std::size_t used = 0, produced = 0;
  if (libdeflate_zlib_decompress_ex(s.inflater, s.idat.data(), s.idat.size(), s.raw.data(), s.raw.size(),
                                    &used, &produced) != LIBDEFLATE_SUCCESS ||
      used != s.idat.size() || produced != s.raw.size())
    return false;
  image->pixels.resize(static_cast<std::size_t>(width) * height);
  thread_local std::vector<std::uint8_t> zeros;
  zeros.assign(width, 0);
  for (std::uint32_t y = 0; y < height; ++y) {
    const std::uint8_t* prior =
        y == 0 ? zeros.data() : &image->pixels[(y - 1) * static_cast<std::size_t>(width)];
    const std::uint8_t* row = &s.raw[y * stride];
    if (!Unfilter(row[0], row + 1, prior, &image->pixels[y * static_cast<std::size_t>(width)],
                  static_cast<int>(width)))
      return false;
  }
  image->width = static_cast<int>(width);
  image->height = static_cast<int>(height);
  return true;
}
#endif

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
#ifdef EUROCALIB_HAVE_LIBDEFLATE
  if (DecodeGrey8PngFast(path, static_cast<std::size_t>(st.st_size), image)) return r;
#endif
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
