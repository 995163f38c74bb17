#include "calib/core/homography.h"

#include <random>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>

namespace eurocalib {
namespace {

// A board-to-image homography like an oblique view of a 0.8 m grid on a 752x480 frame.
Eigen::Matrix3d ObliqueView() {
  Eigen::Matrix3d H;
  H << 610.0, -95.0, 120.0, 40.0, 540.0, 60.0, 0.35, -0.22, 1.0;
  return H;
}

double Cost(const Eigen::Matrix3d& H, const std::vector<Eigen::Vector2d>& board,
            const std::vector<Eigen::Vector2d>& image) {
  double c = 0;
  for (size_t i = 0; i < board.size(); ++i)
    c += (ApplyHomography(H, board[i].x(), board[i].y()) - image[i]).squaredNorm();
  return c;
}

TEST(FitHomography, FourPointsExactly) {
  const Eigen::Matrix3d truth = ObliqueView();
  const std::vector<Eigen::Vector2d> board{{0.1, 0.1}, {0.188, 0.1}, {0.188, 0.188}, {0.1, 0.188}};
  std::vector<Eigen::Vector2d> image;
  for (const auto& b : board) image.push_back(ApplyHomography(truth, b.x(), b.y()));
  Eigen::Matrix3d H;
  ASSERT_TRUE(FitHomography(board, image, &H));
  constexpr double kExactPx = 1e-9;  // rounding only
  for (size_t i = 0; i < board.size(); ++i)
    EXPECT_LT((ApplyHomography(H, board[i].x(), board[i].y()) - image[i]).norm(), kExactPx);
  // Inside the quad too, not only at its corners.
  EXPECT_LT((ApplyHomography(H, 0.14, 0.15) - ApplyHomography(truth, 0.14, 0.15)).norm(), kExactPx);
}

// With noisy corners of several tags it is cv::findHomography's least-squares estimate: the same
// predictions (OpenCV works on float copies of the points, 1e-5 px apart at 500 px) and a cost no
// higher than OpenCV's.
TEST(FitHomography, LeastSquaresAsOpenCv) {
  const Eigen::Matrix3d truth = ObliqueView();
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0.0, 0.1);  // refined corners: well under a pixel
  for (int trial = 0; trial < 20; ++trial) {
    std::vector<Eigen::Vector2d> board, image;
    std::vector<cv::Point2d> cv_board, cv_image;
    // The corners of 2 to 6 tags (0.088 m, spacing 0.3) of a 6x6 grid, as LocalHomography fits.
    std::uniform_int_distribution<int> pick(0, 35);
    const int tags = 2 + trial % 5;
    for (int t = 0; t < tags; ++t) {
      const int id = pick(rng);
      const double x0 = 0.1144 * (id % 6), y0 = 0.1144 * (id / 6);
      for (const auto& [dx, dy] : {std::pair{0.0, 0.0}, {0.088, 0.0}, {0.088, 0.088}, {0.0, 0.088}}) {
        const Eigen::Vector2d b(x0 + dx, y0 + dy);
        const Eigen::Vector2d m =
            ApplyHomography(truth, b.x(), b.y()) + Eigen::Vector2d(noise(rng), noise(rng));
        board.push_back(b);
        image.push_back(m);
        cv_board.emplace_back(b.x(), b.y());
        cv_image.emplace_back(m.x(), m.y());
      }
    }
    Eigen::Matrix3d H;
    ASSERT_TRUE(FitHomography(board, image, &H));
    Eigen::Matrix3d H_cv;
    const cv::Mat h = cv::findHomography(cv_board, cv_image, 0);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) H_cv(r, c) = h.at<double>(r, c);
    constexpr double kSamePredictionPx = 1e-3;
    for (const auto& b : board)
      EXPECT_LT((ApplyHomography(H, b.x(), b.y()) - ApplyHomography(H_cv, b.x(), b.y())).norm(),
                kSamePredictionPx);
    EXPECT_LE(Cost(H, board, image), Cost(H_cv, board, image) * (1 + 1e-9));
  }
}

TEST(FitHomography, DegenerateInputs) {
  Eigen::Matrix3d H;
  const std::vector<Eigen::Vector2d> three{{0, 0}, {1, 0}, {0, 1}};
  EXPECT_FALSE(FitHomography(three, three, &H));
  const std::vector<Eigen::Vector2d> line{{0, 0}, {1, 0}, {2, 0}, {3, 0}};  // no spread in y
  EXPECT_FALSE(FitHomography(line, line, &H));
  const std::vector<Eigen::Vector2d> square{{0, 0}, {1, 0}, {1, 1}, {0, 1}};
  EXPECT_FALSE(FitHomography(square, three, &H));  // sizes differ
}

}  // namespace
}  // namespace eurocalib
