#include "calib/targets/coverage_image.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

namespace eurocalib::targets {
namespace {

cv::Mat Decode(const std::vector<std::uint8_t>& png) { return cv::imdecode(png, cv::IMREAD_COLOR); }

// Corners in the top-left bin only: that bin coloured, its 8x8 cell not hatched, the empty cells
// hatched in grey, and the picture framed by its margins (48 left, 150 right, 46 above, 40 below).
TEST(DrawCoveragePng, ColoursSeenBinsAndHatchesEmptyCells) {
  const int w = 160, h = 96;
  Eigen::MatrixXd counts = Eigen::MatrixXd::Zero(8, 10);  // 16 x 12 px bins
  counts(0, 0) = 5;
  Eigen::MatrixXi cells = Eigen::MatrixXi::Zero(8, 8);
  cells(0, 0) = 5;
  const cv::Mat im = Decode(DrawCoveragePng(counts, cells, w, h, "title", "subtitle"));
  ASSERT_EQ(im.cols, w + 48 + 150);
  ASSERT_EQ(im.rows, h + 46 + 40);
  const auto at = [&](int x, int y) { return im.at<cv::Vec3b>(46 + y, 48 + x); };
  // The seen bin: the top of viridis (yellow: B low, G and R high).
  EXPECT_LT(at(5, 5)[0], 100);
  EXPECT_GT(at(5, 5)[1], 200);
  // An empty cell holds grey hatching; the seen cell outside its bin stays white.
  int grey = 0;
  for (int y = 60; y < 72; ++y)
    for (int x = 100; x < 120; ++x) grey += at(x, y) != cv::Vec3b(255, 255, 255);
  EXPECT_GT(grey, 0);
  EXPECT_EQ(at(18, 6), cv::Vec3b(255, 255, 255));
}

TEST(DrawCoveragePng, NoCornersIsAllHatched) {
  const cv::Mat im =
      Decode(DrawCoveragePng(Eigen::MatrixXd(0, 0), Eigen::MatrixXi::Zero(8, 8), 64, 48, "t", "s"));
  ASSERT_EQ(im.cols, 64 + 198);
  ASSERT_EQ(im.rows, 48 + 86);
  EXPECT_THROW(DrawCoveragePng(Eigen::MatrixXd(0, 0), Eigen::MatrixXi::Zero(8, 7), 64, 48, "t", "s"),
               std::invalid_argument);
}

}  // namespace
}  // namespace eurocalib::targets
