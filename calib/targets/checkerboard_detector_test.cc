#include "calib/targets/checkerboard_detector.h"

#include <cstdlib>
#include <filesystem>
#include <map>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "calib/synthetic/random.h"
#include "calib/synthetic/renderer.h"
#include "calib/synthetic/target_texture.h"
#include "calib/targets/image.h"

namespace eurocalib::targets {
namespace {

namespace fs = std::filesystem;

std::string SharedData() {
  const char* p = std::getenv("EUROCALIB_SHARED_DATA");
  return p ? p : "";
}

io::TargetConfig Board(int cols, int rows) {
  return io::TargetConfig::Checkerboard(cols, rows, 0.025, 0.025);
}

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
// blurred there and warped down with interpolation (an anti-aliased, slightly soft frame). Returns the true
// inner corners: (i, j) inner corner between squares, i = 1..down-1, j = 1..across-1, in a map keyed by i *
// 100 + j.
cv::Mat RenderBoard(int down, int across, std::map<int, Eigen::Vector2d>* truth) {
  const int s = 36, margin = 60, k = 8;
  const int w = across * s + 2 * margin, h = down * s + 2 * margin;
  cv::Mat flat(h * k, w * k, CV_8UC1, cv::Scalar(230));
  for (int i = 0; i < down; ++i)
    for (int j = 0; j < across; ++j)
      if ((i + j) % 2 == 0)
        cv::rectangle(flat, cv::Rect((margin + j * s) * k, (margin + i * s) * k, s * k, s * k),
                      cv::Scalar(25), cv::FILLED);
  // Perspective: flat (pixel-centre convention at k-scale) -> output.
  const std::vector<cv::Point2f> src{{0, 0}, {float(w), 0}, {float(w), float(h)}, {0, float(h)}};
  const std::vector<cv::Point2f> dst{
      {30, 20}, {float(w) + 10, 35}, {float(w) - 5, float(h) + 25}, {15, float(h) + 5}};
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

// Boards rendered by the generator's renderer (optical blur, noise, vignetting) through an
// EuRoC-like lens, cut by the image border: turned about the optical axis by any angle, tilted up
// to 35 degrees, at 0.45-1.05 m. Every other board has its outermost row or column of corners
// placed within -1.5..3 px of an image border with the rest of the board in view (the case that
// once came out turned by 180 degrees); the others lie anywhere with some corners outside or
// within one square of the border and at least half in view. `truth` holds the true projection
// of every corner id.
struct CutBoard {
  cv::Mat image;
  std::vector<Eigen::Vector2d> truth;  // by id
};

std::vector<CutBoard> RenderCutBoards(const io::TargetConfig& target, int count, std::uint64_t seed) {
  CameraModel cam;
  cam.width = 752;
  cam.height = 480;
  cam.params = {458.0, 457.0, 367.0, 248.0, -0.28, 0.07, 0.0002, 0.00002};
  const synthetic::TargetTexture texture(target);
  const synthetic::CameraRenderer renderer(cam, &texture);
  synthetic::RenderOptions ro;
  synthetic::Rng rng(seed);
  const int cols = target.target_cols, rows = target.target_rows;
  const double cs = target.col_spacing_m, rs = target.row_spacing_m;
  const Eigen::Vector3d centre((cols - 1) * cs / 2, (rows - 1) * rs / 2, 0);
  // Room of a point to image side k (0 top, 1 bottom, 2 left, 3 right), px.
  const auto room_to = [&](const Eigen::Vector2d& uv, int k) {
    return k == 0 ? uv.y() : k == 1 ? cam.height - 1 - uv.y() : k == 2 ? uv.x() : cam.width - 1 - uv.x();
  };
  const auto room = [&](const Eigen::Vector2d& uv) {
    return std::min({room_to(uv, 0), room_to(uv, 1), room_to(uv, 2), room_to(uv, 3)});
  };
  std::vector<CutBoard> boards;
  while (static_cast<int>(boards.size()) < count) {
    const bool at_border = boards.size() % 2 == 0;
    const int side = static_cast<int>(rng.Uniform() * 4);
    // At the border: one of the board's axes roughly along the image side (within 15 degrees).
    const double roll = at_border ? (std::floor(rng.Uniform() * 4) * M_PI / 2 + (rng.Uniform() - 0.5) * 0.5)
                                  : 2 * M_PI * rng.Uniform();
    const double tx = (rng.Uniform() - 0.5) * 1.2, ty = (rng.Uniform() - 0.5) * 1.2;
    const Eigen::Quaterniond q =
        Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(tx, Eigen::Vector3d::UnitX()) *
        Eigen::AngleAxisd(ty, Eigen::Vector3d::UnitY()) * Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX());
    const double depth = 0.45 + 0.6 * rng.Uniform();
    const double au = rng.Uniform() * 1.3 - 0.15, av = rng.Uniform() * 1.3 - 0.15;
    const double gap = -1.5 + 4.5 * rng.Uniform();  // px from the border to the outermost line
    Eigen::Vector2d at(au * cam.width, av * cam.height);
    CutBoard b;
    bool ok = false;
    Rigid3d cam_from_target;
    for (int iter = 0; iter < 4; ++iter) {
      Eigen::Vector3d ray;
      if (!cam.Unproject(at, &ray)) break;
      cam_from_target = Rigid3d(q, depth * ray - (q * centre));
      b.truth.clear();
      ok = true;
      for (int r = 0; r < rows && ok; ++r) {
        for (int c = 0; c < cols && ok; ++c) {
          Eigen::Vector2d uv;
          ok = cam.Project(cam_from_target * Eigen::Vector3d(c * cs, r * rs, 0), &uv);
          b.truth.push_back(uv);
        }
      }
      if (!ok || !at_border) break;
      // Move the board across the side until its nearest corner is `gap` px from it.
      double nearest = 1e9;
      for (const Eigen::Vector2d& uv : b.truth) nearest = std::min(nearest, room_to(uv, side));
      const double move = nearest - gap;
      at += side == 0   ? Eigen::Vector2d(0, -move)
            : side == 1 ? Eigen::Vector2d(0, move)
            : side == 2 ? Eigen::Vector2d(-move, 0)
                        : Eigen::Vector2d(move, 0);
    }
    if (!ok) continue;
    const double square_px = (b.truth[1] - b.truth[0]).norm();
    int in_view = 0, near = 0;
    double least = 1e9;
    for (const Eigen::Vector2d& uv : b.truth) {
      in_view += room(uv) >= 0;
      near += room(uv) < square_px;
      least = std::min(least, room(uv));
    }
    if (at_border ? (least < gap - 0.5 || square_px < 15)
                  : (near == 0 || 2 * in_view < static_cast<int>(b.truth.size()))) {
      continue;  // at the border: no corner beyond another side; the board's squares >= 15 px
    }
    b.image = renderer.Render({cam_from_target.Inverse()}, 235.0, ro, seed * 1000003 + boards.size());
    boards.push_back(std::move(b));
  }
  return boards;
}

// The failure this guards against: a board whose outer row of corners lay at the image border
// came out with its labels turned by 180 degrees (findChessboardCornersSB made up a line along
// the board's far edge). Every id the detector gives must be within 1 px of its true corner, on
// boards cut by the border at many positions and orientations. EUROCALIB_CUT_BOARDS=N,SEED runs
// N other boards (a longer, held-out sweep).
TEST(CheckerboardDetector, NoWrongIdsOnBoardsCutByTheBorder) {
  int count = 64;
  unsigned long long seed = 11;
  if (const char* env = std::getenv("EUROCALIB_CUT_BOARDS")) std::sscanf(env, "%d,%llu", &count, &seed);
  const io::TargetConfig target = io::TargetConfig::Checkerboard(7, 6, 0.06, 0.06);
  CheckerboardDetector det(target);
  int frames_ok = 0, wrong = 0, corners = 0, dropped = 0;
  for (const CutBoard& b : RenderCutBoards(target, count, seed)) {
    const FrameDetection d = det.Detect(ViewOf(b.image));
    if (d.status == FrameStatus::kLabelsUnproven) ++dropped;
    if (d.status != FrameStatus::kOk) continue;
    ++frames_ok;
    for (size_t k = 0; k < d.corner_ids.size(); ++k) {
      ++corners;
      wrong += (d.corners[k] - b.truth[d.corner_ids[k]]).norm() > /*max_corner_error_px=*/1.0;
    }
  }
  std::printf(
      "%d boards cut by the border (seed %llu): %d with the board found, %d corners, %d wrong ids; "
      "%d dropped as unproven\n",
      count, seed, frames_ok, corners, wrong, dropped);
  EXPECT_EQ(wrong, 0);
  EXPECT_GE(frames_ok, count / 10);  // the test sees boards, not only rejections
}

TEST(CheckerboardDetector, NothingOnBlank) {
  CheckerboardDetector det(Board(9, 6));
  cv::Mat blank(480, 640, CV_8UC1, cv::Scalar(200));
  EXPECT_EQ(det.Detect(ViewOf(blank)).status, FrameStatus::kNoTarget);
}

}  // namespace
}  // namespace eurocalib::targets
