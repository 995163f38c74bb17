#include "calib/targets/checkerboard_detector.h"

#include <cstdlib>
#include <filesystem>
#include <map>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "calib/targets/image.h"

namespace eurocalib::targets {
namespace {

namespace fs = std::filesystem;

std::string SharedData() {
  const char* p = std::getenv("EUROCALIB_SHARED_DATA");
  return p ? p : "";
}

io::TargetConfig Board(int cols, int rows) { return io::TargetConfig::Checkerboard(cols, rows, 0.025, 0.025); }

GreyView ViewOf(const cv::Mat& m) { return {m.data, m.cols, m.rows, static_cast<int>(m.step[0])}; }

cv::Mat Load(const std::string& path) {
  GreyImage im;
  if (LoadGreyImage(path, &im).status != LoadStatus::kOk) return cv::Mat();
  return cv::Mat(im.height, im.width, CV_8UC1, im.pixels.data()).clone();
}

std::map<int, Eigen::Vector2d> ById(const FrameDetection& d) {
  std::map<int, Eigen::Vector2d> m;
  for (size_t i = 0; i < d.corner_ids.size(); ++i) m[d.corner_ids[i]] = d.corners[i];
  return m;
}

// A board of `down` x `across` squares seen through a mild perspective: square (i down, j across)
// is black when i + j is even, so the top-left outer square is black. Rendered 8x larger,
// blurred there and warped down with interpolation (an anti-aliased, slightly soft frame). Returns the true inner corners: (i, j) inner
// corner between squares, i = 1..down-1, j = 1..across-1, in a map keyed by i * 100 + j.
cv::Mat RenderBoard(int down, int across, std::map<int, Eigen::Vector2d>* truth) {
  const int s = 36, margin = 60, k = 8;
  const int w = across * s + 2 * margin, h = down * s + 2 * margin;
  cv::Mat flat(h * k, w * k, CV_8UC1, cv::Scalar(230));
  for (int i = 0; i < down; ++i)
    for (int j = 0; j < across; ++j)
      if ((i + j) % 2 == 0)
        cv::rectangle(flat, cv::Rect((margin + j * s) * k, (margin + i * s) * k, s * k, s * k), cv::Scalar(25), cv::FILLED);
  // Perspective: flat (pixel-centre convention at k-scale) -> output.
  const std::vector<cv::Point2f> src{{0, 0}, {float(w), 0}, {float(w), float(h)}, {0, float(h)}};
  const std::vector<cv::Point2f> dst{{30, 20}, {float(w) + 10, 35}, {float(w) - 5, float(h) + 25}, {15, float(h) + 5}};
  const cv::Mat P = cv::getPerspectiveTransform(src, dst);  // unscaled flat coords -> output
  // Output pixel (u, v) samples flat at P^-1 (u, v) * k (+ (k-1)/2 for pixel centres).
  cv::Mat S = (cv::Mat_<double>(3, 3) << k, 0, (k - 1) / 2.0, 0, k, (k - 1) / 2.0, 0, 0, 1);
  cv::Mat big_to_out = P * S.inv();
  cv::Mat blurred;
  cv::GaussianBlur(flat, blurred, cv::Size(0, 0), 0.6 * k);
  cv::Mat out;
  cv::warpPerspective(blurred, out, big_to_out, cv::Size(w + 60, h + 60), cv::INTER_LINEAR);
  for (int i = 1; i < down; ++i) {
    for (int j = 1; j < across; ++j) {
      // The edge between big pixels m*k - 1 and m*k is at flat pixel-centre coordinate m - 0.5.
      std::vector<cv::Point2f> p{cv::Point2f(margin + j * s - 0.5f, margin + i * s - 0.5f)}, q;
      cv::perspectiveTransform(p, q, P);
      (*truth)[i * 100 + j] = Eigen::Vector2d(q[0].x, q[0].y);
    }
  }
  return out;
}

// The id convention of data_specs: corner 0's diagonal outer square is black, and c then r turn
// counter-clockwise seen from the front. With the black outer square at the top-left of a board
// 7 squares down and 6 across, corner 0 is the top-left inner corner, c runs down (6 corners)
// and r runs across (5 corners).
TEST(CheckerboardDetector, IdsFollowSquareColoursAndHandedness) {
  std::map<int, Eigen::Vector2d> truth;
  const cv::Mat im = RenderBoard(7, 6, &truth);
  CheckerboardDetector det(Board(6, 5));
  const FrameDetection d = det.Detect(ViewOf(im));
  ASSERT_EQ(d.status, FrameStatus::kOk) << d.message;
  ASSERT_EQ(d.corners.size(), 30u);
  double worst = 0;
  for (size_t n = 0; n < d.corner_ids.size(); ++n) {
    const int id = d.corner_ids[n], r = id / 6, c = id % 6;
    const Eigen::Vector2d expected = truth.at((c + 1) * 100 + (r + 1));  // c down, r across
    worst = std::max(worst, (d.corners[n] - expected).norm());
  }
  EXPECT_LT(worst, /*max_corner_error_px=*/0.1);
  EXPECT_TRUE(CheckerboardOrientationResolvable(Board(6, 5)));
}

// Turning the frame by 180 degrees must not change which physical corner gets which id.
TEST(CheckerboardDetector, IdsSurviveHalfTurnOfTheImage) {
  std::map<int, Eigen::Vector2d> truth;
  const cv::Mat im = RenderBoard(7, 6, &truth);
  cv::Mat turned;
  cv::rotate(im, turned, cv::ROTATE_180);
  CheckerboardDetector det(Board(6, 5));
  const auto a = ById(det.Detect(ViewOf(im)));
  const auto b = ById(det.Detect(ViewOf(turned)));
  ASSERT_EQ(a.size(), 30u);
  ASSERT_EQ(b.size(), 30u);
  const Eigen::Vector2d size(im.cols - 1, im.rows - 1);
  for (const auto& [id, p] : a) EXPECT_LT((size - b.at(id) - p).norm(), 0.05) << "corner " << id;
}

// A board with rows + cols even looks the same turned round: dropped unless allowed.
TEST(CheckerboardDetector, SymmetricBoardIsAmbiguous) {
  std::map<int, Eigen::Vector2d> truth;
  const cv::Mat im = RenderBoard(5, 7, &truth);  // 4 x 6 inner corners
  EXPECT_FALSE(CheckerboardOrientationResolvable(Board(6, 4)));
  CheckerboardDetector strict(Board(6, 4));
  const FrameDetection d = strict.Detect(ViewOf(im));
  EXPECT_EQ(d.status, FrameStatus::kAmbiguous);
  EXPECT_TRUE(d.corners.empty());
  CheckerboardOptions o;
  o.allow_ambiguous = true;
  CheckerboardDetector lenient(Board(6, 4), o);
  const FrameDetection e = lenient.Detect(ViewOf(im));
  ASSERT_EQ(e.status, FrameStatus::kOk);
  ASSERT_EQ(e.corners.size(), 24u);
  // Of the two ends the half turn allows, corner 0 is the one nearer the image's top-left.
  EXPECT_LT(e.corners.front().x() + e.corners.front().y(), e.corners.back().x() + e.corners.back().y());
}

// OpenCV's own stereo samples (9 x 6 inner corners): every frame is found, and in every
// left/right pair the same id is the same physical corner: the cameras sit side by side, so a
// corner's row differs little between them, while a turned labelling would move it across the
// board.
TEST(CheckerboardDetector, RealStereoPairsAgree) {
  const std::string dir = SharedData() + "/opencv_left_right";
  if (!fs::is_directory(dir)) GTEST_SKIP() << "missing " << dir;
  CheckerboardDetector det(Board(9, 6));
  int pairs = 0;
  for (int n = 1; n <= 14; ++n) {
    char name[32];
    std::snprintf(name, sizeof(name), "%02d.jpg", n);
    const std::string l = dir + "/left" + name, r = dir + "/right" + name;
    if (!fs::exists(l) || !fs::exists(r)) continue;
    const FrameDetection dl = det.Detect(ViewOf(Load(l)));
    const FrameDetection dr = det.Detect(ViewOf(Load(r)));
    ASSERT_EQ(dl.status, FrameStatus::kOk) << l << ": " << dl.message;
    ASSERT_EQ(dr.status, FrameStatus::kOk) << r << ": " << dr.message;
    const auto a = ById(dl), b = ById(dr);
    EXPECT_GE(a.size(), 50u) << l;
    double worst_same = 0, worst_turned = 1e9;
    for (const auto& [id, p] : a) {
      if (!b.count(id)) continue;
      worst_same = std::max(worst_same, std::abs(p.y() - b.at(id).y()));
      if (b.count(53 - id)) worst_turned = std::min(worst_turned, std::abs(p.y() - b.at(53 - id).y()));
    }
    EXPECT_LT(worst_same, 25.0) << name;
    ++pairs;
  }
  EXPECT_EQ(pairs, 13);
}

TEST(CheckerboardDetector, NothingOnBlank) {
  CheckerboardDetector det(Board(9, 6));
  cv::Mat blank(480, 640, CV_8UC1, cv::Scalar(200));
  EXPECT_EQ(det.Detect(ViewOf(blank)).status, FrameStatus::kNoTarget);
}

}  // namespace
}  // namespace eurocalib::targets
