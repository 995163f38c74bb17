#include "calib/targets/image.h"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <png.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace eurocalib::targets {
namespace {

namespace fs = std::filesystem;

class ImageTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("eurocalib_image_test_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    // A gradient with structure, so conversions can be checked pixel by pixel.
    grey_ = cv::Mat(40, 60, CV_8UC1);
    for (int y = 0; y < grey_.rows; ++y)
      for (int x = 0; x < grey_.cols; ++x)
        grey_.at<uint8_t>(y, x) = static_cast<uint8_t>((x * 4 + y * 2) % 256);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string Path(const std::string& name) const { return (dir_ / name).string(); }
  fs::path dir_;
  cv::Mat grey_;
};

cv::Mat AsMat(const GreyImage& im) {
  return cv::Mat(im.height, im.width, CV_8UC1, const_cast<uint8_t*>(im.pixels.data()));
}

// Writes `grey` (8-bit) as a PNG with libpng: every row with the given filter (PNG_FILTER_*),
// IDAT chunks of at most `idat_bytes`, optionally a tEXt chunk and Adam7 interlacing, so that
// each path of the decoder can be reached.
void WriteGrey8Png(const std::string& path, const cv::Mat& grey, int filter, size_t idat_bytes, bool text,
                   bool interlace) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  ASSERT_NE(f, nullptr);
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png_create_info_struct(png);
  png_init_io(png, f);
  png_set_IHDR(png, info, grey.cols, grey.rows, 8, PNG_COLOR_TYPE_GRAY,
               interlace ? PNG_INTERLACE_ADAM7 : PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  png_set_filter(png, 0, filter);
  png_set_compression_buffer_size(png, idat_bytes);
  if (text) {
    png_text t{};
    t.compression = PNG_TEXT_COMPRESSION_NONE;
    t.key = const_cast<char*>("Comment");
    t.text = const_cast<char*>("an ancillary chunk the decoder skips");
    png_set_text(png, info, &t, 1);
  }
  png_write_info(png, info);
  std::vector<png_bytep> rows;
  for (int y = 0; y < grey.rows; ++y) rows.push_back(const_cast<png_bytep>(grey.ptr<uint8_t>(y)));
  png_write_image(png, rows.data());
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  std::fclose(f);
}

TEST_F(ImageTest, Grey8BitRoundTrips) {
  cv::imwrite(Path("g8.png"), grey_);
  GreyImage im;
  ASSERT_EQ(LoadGreyImage(Path("g8.png"), &im).status, LoadStatus::kOk);
  EXPECT_EQ(cv::norm(AsMat(im), grey_, cv::NORM_INF), 0.0);
}

TEST_F(ImageTest, Grey16BitScaledByItsMaximum) {
  // 12-bit data in a 16-bit file: scaled so that the maximum maps to 255.
  cv::Mat g16;
  grey_.convertTo(g16, CV_16U, 16.0);  // max 252 * 16 = 4032
  cv::imwrite(Path("g16.png"), g16);
  GreyImage im;
  ASSERT_EQ(LoadGreyImage(Path("g16.png"), &im).status, LoadStatus::kOk);
  double lo, hi;
  cv::minMaxLoc(grey_, &lo, &hi);
  cv::Mat expected;
  grey_.convertTo(expected, CV_8U, 255.0 / hi);
  EXPECT_LE(cv::norm(AsMat(im), expected, cv::NORM_INF), 1.0);
}

TEST_F(ImageTest, ColourConvertedToGrey) {
  cv::Mat bgr;
  cv::cvtColor(grey_, bgr, cv::COLOR_GRAY2BGR);
  cv::imwrite(Path("c.png"), bgr);
  cv::Mat bgra;
  cv::cvtColor(grey_, bgra, cv::COLOR_GRAY2BGRA);
  cv::imwrite(Path("ca.png"), bgra);
  for (const char* name : {"c.png", "ca.png"}) {
    GreyImage im;
    ASSERT_EQ(LoadGreyImage(Path(name), &im).status, LoadStatus::kOk) << name;
    EXPECT_LE(cv::norm(AsMat(im), grey_, cv::NORM_INF), 1.0) << name;
  }
}

TEST_F(ImageTest, MissingTruncatedAndGarbageAreReported) {
  GreyImage im;
  LoadResult r = LoadGreyImage(Path("none.png"), &im);
  EXPECT_EQ(r.status, LoadStatus::kMissing);
  EXPECT_NE(r.message.find("none.png"), std::string::npos);

  cv::imwrite(Path("full.png"), grey_);
  std::ifstream in(Path("full.png"), std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::ofstream(Path("cut.png"), std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  r = LoadGreyImage(Path("cut.png"), &im);
  EXPECT_EQ(r.status, LoadStatus::kUnreadable);
  EXPECT_NE(r.message.find("cut.png"), std::string::npos);

  std::ofstream(Path("junk.png"), std::ios::binary) << "not an image at all";
  EXPECT_EQ(LoadGreyImage(Path("junk.png"), &im).status, LoadStatus::kUnreadable);
  fs::create_directories(Path("folder.png"));
  EXPECT_EQ(LoadGreyImage(Path("folder.png"), &im).status, LoadStatus::kMissing);
}

// Our PNG decoder must give exactly the grey image cv::imread + the documented conversion gives
// (8/16-bit, grey, BGR, BGRA), so detections do not change with the decoder.
TEST_F(ImageTest, PngDecoderMatchesOpenCv) {
  cv::Mat bgr(grey_.rows, grey_.cols, CV_8UC3), g16;
  for (int y = 0; y < bgr.rows; ++y)
    for (int x = 0; x < bgr.cols; ++x)
      bgr.at<cv::Vec3b>(y, x) = cv::Vec3b(x * 3 % 256, y * 5 % 256, (x + y) % 256);
  cv::Mat bgra, bgr16;
  cv::cvtColor(bgr, bgra, cv::COLOR_BGR2BGRA);
  grey_.convertTo(g16, CV_16U, 257.0);
  bgr.convertTo(bgr16, CV_16U, 100.0);
  struct Case {
    std::string name;
    cv::Mat image;
  };
  const std::vector<Case> cases = {
      {"g8.png", grey_}, {"g16.png", g16}, {"c8.png", bgr}, {"ca8.png", bgra}, {"c16.png", bgr16}};
  for (const Case& c : cases) {
    ASSERT_TRUE(cv::imwrite(Path(c.name), c.image)) << c.name;
    const cv::Mat raw = cv::imread(Path(c.name), cv::IMREAD_UNCHANGED);
    cv::Mat grey = raw;
    if (raw.channels() == 3) cv::cvtColor(raw, grey, cv::COLOR_BGR2GRAY);
    if (raw.channels() == 4) cv::cvtColor(raw, grey, cv::COLOR_BGRA2GRAY);
    if (grey.depth() == CV_16U) {
      double lo, hi;
      cv::minMaxLoc(grey, &lo, &hi);
      grey.convertTo(grey, CV_8U, 255.0 / hi);
    }
    GreyImage im;
    ASSERT_EQ(LoadGreyImage(Path(c.name), &im).status, LoadStatus::kOk) << c.name;
    EXPECT_EQ(cv::norm(AsMat(im), grey, cv::NORM_INF), 0.0) << c.name;
  }
}

// 8-bit grey frames (the camera streams' format) have a decoder of their own: each PNG row filter,
// many IDAT chunks, ancillary chunks and interlacing (left to libpng) give cv::imread's pixels
// exactly, on noise (every filter's arithmetic wraps) with an odd width.
TEST_F(ImageTest, Grey8EveryRowFilterMatchesOpenCv) {
  cv::Mat noise(37, 61, CV_8UC1);
  cv::randu(noise, 0, 256);
  struct Case {
    int filter;
    size_t idat_bytes;
    bool text, interlace;
  };
  const std::vector<Case> cases = {
      {PNG_FILTER_NONE, 8192, false, false},  {PNG_FILTER_SUB, 8192, false, false},
      {PNG_FILTER_UP, 8192, false, false},    {PNG_FILTER_AVG, 8192, false, false},
      {PNG_FILTER_PAETH, 8192, false, false}, {PNG_ALL_FILTERS, 64, true, false},
      {PNG_ALL_FILTERS, 8192, false, true}};
  for (size_t i = 0; i < cases.size(); ++i) {
    const Case& c = cases[i];
    const std::string path = Path("f" + std::to_string(i) + ".png");
    WriteGrey8Png(path, noise, c.filter, c.idat_bytes, c.text, c.interlace);
    GreyImage im;
    ASSERT_EQ(LoadGreyImage(path, &im).status, LoadStatus::kOk) << i;
    EXPECT_EQ(cv::norm(AsMat(im), cv::imread(path, cv::IMREAD_UNCHANGED), cv::NORM_INF), 0.0) << i;
    EXPECT_EQ(cv::norm(AsMat(im), noise, cv::NORM_INF), 0.0) << i;
  }
}

// A PNG cut short is reported in the frame's message; libpng prints nothing on stderr.
TEST_F(ImageTest, CorruptPngLeavesStderrQuiet) {
  cv::imwrite(Path("full.png"), grey_);
  std::ifstream in(Path("full.png"), std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::ofstream(Path("cut.png"), std::ios::binary) << bytes.substr(0, bytes.size() - 30);
  std::string flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x55;  // a corrupt data chunk (its CRC no longer matches)
  std::ofstream(Path("bad.png"), std::ios::binary) << flipped;
  for (const char* name : {"cut.png", "bad.png"}) {
    GreyImage im;
    ::testing::internal::CaptureStderr();
    const LoadResult r = LoadGreyImage(Path(name), &im);
    const std::string printed = ::testing::internal::GetCapturedStderr();
    EXPECT_EQ(r.status, LoadStatus::kUnreadable) << name;
    EXPECT_NE(r.message.find(name), std::string::npos) << r.message;
    EXPECT_EQ(printed, "") << name;
  }
}

}  // namespace
}  // namespace eurocalib::targets
