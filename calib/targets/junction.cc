#include "calib/targets/junction.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <opencv2/imgproc.hpp>

namespace eurocalib::targets {

JunctionParams JunctionParamsForBit(double bit_px) {
  JunctionParams p;
  p.half_window = std::clamp(static_cast<int>(std::lround(1.2 * bit_px)), 2, 10);
  p.check_radius = std::clamp(0.9 * bit_px, 1.5, static_cast<double>(p.half_window));
  return p;
}

double BilinearSample(const cv::Mat& grey, double x, double y) {
  x = std::clamp(x, 0.0, grey.cols - 1.0);
  y = std::clamp(y, 0.0, grey.rows - 1.0);
  const int x0 = std::min(static_cast<int>(x), grey.cols - 2 < 0 ? 0 : grey.cols - 2);
  const int y0 = std::min(static_cast<int>(y), grey.rows - 2 < 0 ? 0 : grey.rows - 2);
  const int x1 = std::min(x0 + 1, grey.cols - 1), y1 = std::min(y0 + 1, grey.rows - 1);
  const double fx = x - x0, fy = y - y0;
  const auto at = [&](int xx, int yy) { return static_cast<double>(grey.at<uint8_t>(yy, xx)); };
  return (1 - fy) * ((1 - fx) * at(x0, y0) + fx * at(x1, y0)) + fy * ((1 - fx) * at(x0, y1) + fx * at(x1, y1));
}

bool LooksLikeXJunction(const cv::Mat& grey, const Eigen::Vector2d& p, double radius) {
  constexpr int kSamples = 24;
  std::vector<double> v(kSamples);
  for (int i = 0; i < kSamples; ++i) {
    const double a = 2.0 * M_PI * i / kSamples;
    v[i] = BilinearSample(grey, p.x() + radius * std::cos(a), p.y() + radius * std::sin(a));
  }
  const auto [lo, hi] = std::minmax_element(v.begin(), v.end());
  const double range = *hi - *lo;
  if (range < 8.0) return false;
  double mean = 0;
  for (double x : v) mean += x;
  mean /= kSamples;
  std::vector<int> cls;
  for (double x : v) {
    if (x > mean + 0.2 * range) cls.push_back(1);
    else if (x < mean - 0.2 * range) cls.push_back(-1);
  }
  if (cls.size() < 4) return false;
  int changes = 0;
  for (size_t i = 0; i < cls.size(); ++i) changes += cls[i] != cls[(i + 1) % cls.size()];
  return changes == 4;
}

JunctionResult RefineXJunction(const cv::Mat& grey, const Eigen::Vector2d& initial, const JunctionParams& params) {
  JunctionResult r;
  std::vector<cv::Point2f> pts{cv::Point2f(static_cast<float>(initial.x()), static_cast<float>(initial.y()))};
  const cv::Size win(params.half_window, params.half_window);
  cv::cornerSubPix(grey, pts, win, cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 40, 0.001));
  r.position = Eigen::Vector2d(pts[0].x, pts[0].y);
  const Eigen::Vector2d d = r.position - initial;
  // cornerSubPix returns the initial point unchanged when it wandered out of its window.
  const bool reset = pts[0].x == static_cast<float>(initial.x()) && pts[0].y == static_cast<float>(initial.y());
  r.converged = !reset && std::isfinite(d.x()) && std::isfinite(d.y()) && std::abs(d.x()) <= params.half_window &&
                std::abs(d.y()) <= params.half_window;
  r.is_junction = r.converged && LooksLikeXJunction(grey, r.position, params.check_radius);
  return r;
}

}  // namespace eurocalib::targets
