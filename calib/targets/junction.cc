#include "calib/targets/junction.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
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
  return (1 - fy) * ((1 - fx) * at(x0, y0) + fx * at(x1, y0)) +
         fy * ((1 - fx) * at(x0, y1) + fx * at(x1, y1));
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
    if (x > mean + 0.2 * range)
      cls.push_back(1);
    else if (x < mean - 0.2 * range)
      cls.push_back(-1);
  }
  if (cls.size() < 4) return false;
  int changes = 0;
  for (size_t i = 0; i < cls.size(); ++i) changes += cls[i] != cls[(i + 1) % cls.size()];
  return changes == 4;
}

// Point-symmetry refinement (as in Schops et al. 2019, "Why having 10,000 parameters in your
// camera model is better than twelve"): an X-junction seen through any affine map and blurred
// by a symmetric PSF is symmetric under a half turn about its centre, I(p + d) = I(p - d).
// Gauss-Newton on E(p) = sum_d w(d) (I(p + d) - I(p - d))^2 over the window's offsets d, with
// dE/dp from the image gradients g: J_d = g(p + d) - g(p - d). Unlike cornerSubPix's gradient
// orthogonality it weighs every pixel of the window, not only the edges, and has no bias from
// the edges' blur profile. Returns false when it does not converge within the window.
bool RefineSymmetric(const cv::Mat& grey, Eigen::Vector2d* p, int half_window) {
  // The estimate may move h from its start and is then sampled h further out (+1 for bilinear
  // and the Sobel stencil): the patch margin must be at least 2h + 1 or the loop reads outside it.
  const int h = half_window, m = 2 * h + 3;
  const int x0 = static_cast<int>(std::floor(p->x())) - m, y0 = static_cast<int>(std::floor(p->y())) - m;
  const int size = 2 * m + 2;
  if (x0 < 0 || y0 < 0 || x0 + size > grey.cols || y0 + size > grey.rows) return false;
  cv::Mat patch;
  grey(cv::Rect(x0, y0, size, size)).convertTo(patch, CV_32F);
  cv::Mat gx, gy;
  cv::Sobel(patch, gx, CV_32F, 1, 0, 3, 1.0 / 8.0);
  cv::Sobel(patch, gy, CV_32F, 0, 1, 3, 1.0 / 8.0);
  auto bilinear = [&](const cv::Mat& im, double x, double y) {
    const int ix = static_cast<int>(std::floor(x)), iy = static_cast<int>(std::floor(y));
    const double fx = x - ix, fy = y - iy;
    const float* r0 = im.ptr<float>(iy);
    const float* r1 = im.ptr<float>(iy + 1);
    return (1 - fy) * ((1 - fx) * r0[ix] + fx * r0[ix + 1]) + fy * ((1 - fx) * r1[ix] + fx * r1[ix + 1]);
  };
  const Eigen::Vector2d start = *p;
  Eigen::Vector2d q(p->x() - x0, p->y() - y0);  // in patch coordinates
  const double sigma = 0.5 * h + 0.5;
  for (int iter = 0; iter < 20; ++iter) {
    Eigen::Matrix2d A = Eigen::Matrix2d::Zero();
    Eigen::Vector2d b = Eigen::Vector2d::Zero();
    for (int dy = -h; dy <= h; ++dy) {
      for (int dx = -h; dx <= h; ++dx) {
        if (dy < 0 || (dy == 0 && dx <= 0)) continue;  // each pair {d, -d} once
        const double w = std::exp(-(dx * dx + dy * dy) / (2 * sigma * sigma));
        const double xa = q.x() + dx, ya = q.y() + dy, xb = q.x() - dx, yb = q.y() - dy;
        const double r = bilinear(patch, xa, ya) - bilinear(patch, xb, yb);
        const Eigen::Vector2d J(bilinear(gx, xa, ya) - bilinear(gx, xb, yb),
                                bilinear(gy, xa, ya) - bilinear(gy, xb, yb));
        A += w * J * J.transpose();
        b += w * J * r;
      }
    }
    // Reject an ill-conditioned system (no junction: an edge or a flat patch), and take at most
    // half a pixel per step so that a poor start cannot throw the estimate away.
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(A);
    if (!(eig.eigenvalues()(0) > 1e-3 * eig.eigenvalues()(1))) return false;
    Eigen::Vector2d step = -A.inverse() * b;
    if (step.norm() > 0.5) step *= 0.5 / step.norm();
    q += step;
    if (std::abs(q.x() - (p->x() - x0)) > h || std::abs(q.y() - (p->y() - y0)) > h) return false;
    if (q.x() < m - h || q.y() < m - h || q.x() > size - 1 - (m - h) - 1 || q.y() > size - 1 - (m - h) - 1)
      return false;
    if (step.norm() < 1e-4) break;
  }
  *p = Eigen::Vector2d(q.x() + x0, q.y() + y0);
  return (*p - start).norm() <= h;
}

JunctionResult RefineXJunction(const cv::Mat& grey, const Eigen::Vector2d& initial,
                               const JunctionParams& params) {
  JunctionResult r;
  std::vector<cv::Point2f> pts{cv::Point2f(static_cast<float>(initial.x()), static_cast<float>(initial.y()))};
  const cv::TermCriteria criteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 40, 0.001);
  bool reset = false;
  // cornerSubPix returns its start point unchanged when it wandered out of its window.
  auto pass = [&](int hw) {
    const cv::Point2f before = pts[0];
    cv::cornerSubPix(grey, pts, cv::Size(hw, hw), cv::Size(-1, -1), criteria);
    reset = reset || (pts[0].x == before.x && pts[0].y == before.y);
  };
  int reach = params.half_window;
  if (params.coarse_half_window > params.half_window) {
    pass(params.coarse_half_window);
    reach += params.coarse_half_window;
  }
  pass(params.half_window);
  r.position = Eigen::Vector2d(pts[0].x, pts[0].y);
  // Where the symmetry refinement does not converge (a junction in uneven light, or distorted
  // beyond affine within the window) cornerSubPix's position stands.
  if (!reset) {
    Eigen::Vector2d sym = r.position;
    if (RefineSymmetric(grey, &sym, params.half_window)) r.position = sym;
  }
  const Eigen::Vector2d d = r.position - initial;
  r.converged = !reset && std::isfinite(d.x()) && std::isfinite(d.y()) && std::abs(d.x()) <= reach &&
                std::abs(d.y()) <= reach;
  r.is_junction = r.converged && LooksLikeXJunction(grey, r.position, params.check_radius);
  return r;
}

}  // namespace eurocalib::targets
