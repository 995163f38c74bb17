#include "calib/targets/junction.h"

#include <algorithm>
#include <cmath>
#include <vector>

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
  // The patch as floats and its Sobel gradients (3x3, scaled by 1/8) in one scratch buffer per
  // thread: OpenCV's convertTo and Sobel on a patch this small cost more in set-up and allocation
  // than in arithmetic. The sums are of integers times 1/8, exact in float in any order, so the
  // gradients equal cv::Sobel's. Border pixels of the gradients are never read (see above: samples
  // stay 3 px inside the patch), so they are left at zero.
  thread_local std::vector<float> scratch;
  scratch.assign(3 * static_cast<size_t>(size) * size, 0.0f);
  float* const patch = scratch.data();
  float* const gx = patch + size * size;
  float* const gy = gx + size * size;
  for (int y = 0; y < size; ++y) {
    const uint8_t* row = grey.ptr<uint8_t>(y0 + y) + x0;
    for (int x = 0; x < size; ++x) patch[y * size + x] = row[x];
  }
  for (int y = 1; y < size - 1; ++y) {
    const float *up = patch + (y - 1) * size, *mid = patch + y * size, *down = patch + (y + 1) * size;
    for (int x = 1; x < size - 1; ++x) {
      gx[y * size + x] =
          ((up[x + 1] - up[x - 1]) + 2.0f * (mid[x + 1] - mid[x - 1]) + (down[x + 1] - down[x - 1])) * 0.125f;
      gy[y * size + x] =
          ((down[x - 1] - up[x - 1]) + 2.0f * (down[x] - up[x]) + (down[x + 1] - up[x + 1])) * 0.125f;
    }
  }
  // The Gaussian weights of the offsets d = (dx, dy), each pair {d, -d} once (dy > 0, or dy == 0
  // and dx > 0), in the order the sums below take them.
  const double sigma = 0.5 * h + 0.5;
  thread_local std::vector<double> weights;
  weights.clear();
  for (int dy = 0; dy <= h; ++dy)
    for (int dx = -h; dx <= h; ++dx)
      if (dy > 0 || dx > 0) weights.push_back(std::exp(-(dx * dx + dy * dy) / (2 * sigma * sigma)));
  // Every sample of an iteration lies at q + d or q - d with d integer, so all share the
  // fractional part of q and one set of bilinear weights: the patch and its gradients are
  // interpolated once per iteration over the (2h+1)^2 window about floor(q), where each pair
  // {d, -d} then reads its two samples.
  const int n = 2 * h + 1;
  thread_local std::vector<double> window;
  window.resize(3 * static_cast<size_t>(n) * n);
  const float* const planes[3] = {patch, gx, gy};
  const Eigen::Vector2d start = *p;
  Eigen::Vector2d q(p->x() - x0, p->y() - y0);  // in patch coordinates
  for (int iter = 0; iter < 20; ++iter) {
    const int ix = static_cast<int>(std::floor(q.x())), iy = static_cast<int>(std::floor(q.y()));
    const double fx = q.x() - ix, fy = q.y() - iy;
    const double w00 = (1 - fy) * (1 - fx), w01 = (1 - fy) * fx, w10 = fy * (1 - fx), w11 = fy * fx;
    for (int k = 0; k < 3; ++k) {
      double* out = &window[static_cast<size_t>(k) * n * n];
      for (int r = 0; r < n; ++r) {
        const float* r0 = planes[k] + (iy - h + r) * size + (ix - h);
        const float* r1 = r0 + size;
        for (int c = 0; c < n; ++c)
          out[r * n + c] = w00 * r0[c] + w01 * r0[c + 1] + w10 * r1[c] + w11 * r1[c + 1];
      }
    }
    const double *I = window.data(), *X = I + n * n, *Y = X + n * n;
    double a00 = 0, a01 = 0, a11 = 0, b0 = 0, b1 = 0;
    const double* w = weights.data();
    const int centre = h * n + h;
    for (int dy = 0; dy <= h; ++dy) {
      for (int dx = -h; dx <= h; ++dx) {
        if (dy == 0 && dx <= 0) continue;
        const int plus = centre + dy * n + dx, minus = centre - dy * n - dx;
        const double r = I[plus] - I[minus], jx = X[plus] - X[minus], jy = Y[plus] - Y[minus];
        a00 += *w * jx * jx;
        a01 += *w * jx * jy;
        a11 += *w * jy * jy;
        b0 += *w * jx * r;
        b1 += *w * jy * r;
        ++w;
      }
    }
    Eigen::Matrix2d A;
    A << a00, a01, a01, a11;
    const Eigen::Vector2d b(b0, b1);
    // Reject an ill-conditioned system (no junction: an edge or a flat patch), and take at most
    // half a pixel per step so that a poor start cannot throw the estimate away.
    // Eigenvalues of the symmetric 2x2 A: (trace -+ sqrt((a00 - a11)^2 + 4 a01^2)) / 2.
    const double half_trace = 0.5 * (a00 + a11), radius = std::hypot(0.5 * (a00 - a11), a01);
    if (!(half_trace - radius > 1e-3 * (half_trace + radius))) return false;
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
