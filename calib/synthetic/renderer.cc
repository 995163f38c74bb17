#include "calib/synthetic/renderer.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include <opencv2/imgproc.hpp>

#include "calib/synthetic/random.h"

namespace eurocalib::synthetic {

namespace {

constexpr int kTile = 16;

// Standard-normal quantiles at the midpoints of 2^16 equal-probability bins: a lookup with 16
// random bits draws from the normal distribution quantised to 1/65536 in probability (tails cut
// at +-4.3 sigma). For image noise, where Box-Muller per pixel would cost more than rendering.
// Built at run time by a plain function: as an immediately called lambda in a header (implicitly
// constexpr) GCC evaluated all 65536 Newton solves at compile time, 18 s in every file that
// included it.
std::array<float, 65536> BuildNormalQuantiles() {
  std::array<float, 65536> t{};
  for (int i = 0; i < 65536; ++i) {
    const double p = (i + 0.5) / 65536.0;
    // Solve Phi(x) = p, Phi(x) = erfc(-x / sqrt 2) / 2, by Newton from x = 0.
    double x = 0.0;
    for (int it = 0; it < 60; ++it) {
      const double f = 0.5 * std::erfc(-x / std::sqrt(2.0)) - p;
      const double pdf = std::exp(-0.5 * x * x) / std::sqrt(2.0 * M_PI);
      const double step = f / pdf;
      x -= step;
      if (std::abs(step) < 1e-12) break;
    }
    t[i] = static_cast<float>(x);
  }
  return t;
}

const std::array<float, 65536>& NormalQuantiles() {
  static const std::array<float, 65536> table = BuildNormalQuantiles();
  return table;
}

// A pose in the form the inner loop wants: ray direction in the target frame d = R r, origin o.
struct PoseF {
  double R[9];
  double o[3];
};

PoseF ToPoseF(const Rigid3d& target_from_camera) {
  PoseF p;
  const Eigen::Matrix3d R = target_from_camera.rotation.toRotationMatrix();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) p.R[r * 3 + c] = R(r, c);
  for (int k = 0; k < 3; ++k) p.o[k] = target_from_camera.translation[k];
  return p;
}

// Intersection of camera ray (x, y, 1) with the board plane z = 0; false when it misses
// (parallel, behind the camera, or the camera behind the board).
inline bool Hit(const PoseF& p, double x, double y, double* X, double* Y) {
  const double dz = p.R[6] * x + p.R[7] * y + p.R[8];
  if (p.o[2] <= 0.0 || dz >= -1e-12) return false;
  const double lambda = -p.o[2] / dz;
  *X = p.o[0] + lambda * (p.R[0] * x + p.R[1] * y + p.R[2]);
  *Y = p.o[1] + lambda * (p.R[3] * x + p.R[4] * y + p.R[5]);
  return true;
}

}  // namespace

void RenderOptions::Check() const {
  if (supersampling < 1 || supersampling > 16) {
    throw std::invalid_argument("supersampling must be in 1..16");
  }
  if (!(blur_sigma_px >= 0) || !(vignetting >= 0 && vignetting < 1) || !(read_noise_dn >= 0) ||
      !(shot_noise_gain >= 0)) {
    throw std::invalid_argument("render options: blur >= 0, vignetting in [0, 1), noise >= 0");
  }
}

CameraRenderer::CameraRenderer(const CameraModel& camera, const TargetTexture* texture)
    : camera_(camera), texture_(texture) {
  if (camera_.width <= 0 || camera_.height <= 0) throw std::invalid_argument("camera without size");
  rays_.resize(static_cast<size_t>(camera_.width) * camera_.height);
  const double* d = camera_.params.data() + 4;
  auto distort = [&](double x, double y, double* xd, double* yd) {
    if (camera_.type == CameraModelType::kPinholeRadtan) {
      DistortRadtan(d, x, y, xd, yd);
    } else {
      DistortEqui(d, x, y, xd, yd);
    }
  };
  for (int v = 0; v < camera_.height; ++v) {
    for (int u = 0; u < camera_.width; ++u) {
      PixelRay& pr = rays_[static_cast<size_t>(v) * camera_.width + u];
      Eigen::Vector3d ray;
      pr.valid = camera_.Unproject(Eigen::Vector2d(u, v), &ray);
      if (!pr.valid) continue;
      // d(u, v)/d(x, y) = diag(fu, fv) * dDistort/d(x, y); its inverse maps pixel offsets to rays.
      const double h = 1e-6;
      double xp, yp, xm, ym;
      Eigen::Matrix2d J;
      distort(ray.x() + h, ray.y(), &xp, &yp);
      distort(ray.x() - h, ray.y(), &xm, &ym);
      J(0, 0) = camera_.params[0] * (xp - xm) / (2 * h);
      J(1, 0) = camera_.params[1] * (yp - ym) / (2 * h);
      distort(ray.x(), ray.y() + h, &xp, &yp);
      distort(ray.x(), ray.y() - h, &xm, &ym);
      J(0, 1) = camera_.params[0] * (xp - xm) / (2 * h);
      J(1, 1) = camera_.params[1] * (yp - ym) / (2 * h);
      const Eigen::Matrix2d Ji = J.inverse();
      pr.x = static_cast<float>(ray.x());
      pr.y = static_cast<float>(ray.y());
      pr.dxdu = static_cast<float>(Ji(0, 0));
      pr.dxdv = static_cast<float>(Ji(0, 1));
      pr.dydu = static_cast<float>(Ji(1, 0));
      pr.dydv = static_cast<float>(Ji(1, 1));
      pr.valid = Ji.allFinite();
    }
  }
  const double cu = camera_.params[2], cv0 = camera_.params[3];
  const int W = camera_.width, H = camera_.height;
  const double r2_max =
      std::max(cu * cu, (W - 1 - cu) * (W - 1 - cu)) + std::max(cv0 * cv0, (H - 1 - cv0) * (H - 1 - cv0));
  vignetting_r2_.resize(static_cast<size_t>(W) * H);
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u)
      vignetting_r2_[static_cast<size_t>(v) * W + u] =
          static_cast<float>(((u - cu) * (u - cu) + (v - cv0) * (v - cv0)) / r2_max);
}

cv::Mat CameraRenderer::RenderRadiance(const std::vector<Rigid3d>& target_from_camera, int ss) const {
  if (target_from_camera.empty()) throw std::invalid_argument("no pose to render");
  const int W = camera_.width, H = camera_.height;
  const float background = texture_->appearance().background;
  cv::Mat img(H, W, CV_32F, cv::Scalar(background));
  std::vector<PoseF> poses;
  for (const auto& p : target_from_camera) poses.push_back(ToPoseF(p));
  const int n_time = static_cast<int>(poses.size());
  const int n_samples = ss * ss;
  // Sample k of a pixel is taken at instant (k * stride + offset(pixel)) mod n_time; a stride
  // coprime with n_time makes this a permutation when n_time == n_samples.
  int stride = std::max(1, static_cast<int>(n_time * 0.618));
  while (std::gcd(stride, n_time) != 1) ++stride;

  // Board sheet, grown so that a tile whose corner hits miss it by less than this cannot
  // contain a sheet pixel (the tile edges are nearly straight lines on the board).
  const Eigen::Vector4d& sheet = texture_->SheetExtent();
  const double grow = 0.05 * std::max(sheet[1] - sheet[0], sheet[3] - sheet[2]);
  const double sx0 = sheet[0] - grow, sx1 = sheet[1] + grow, sy0 = sheet[2] - grow, sy1 = sheet[3] + grow;
  const float inv_samples = 1.0f / n_samples;
  // Sub-pixel positions: a rank-1 lattice u_k = (k + 1/2)/N, v_k = ((g k mod N) + 1/2)/N with
  // the generator g that spreads the N points best (largest minimum distance on the torus).
  // Unlike an ss x ss grid, its N points have N distinct u and N distinct v, so the coverage of
  // an edge near a grid direction takes N levels instead of ss: far less structured edge bias
  // for the same cost. Fixed, so renders stay deterministic.
  const int N = n_samples;
  int g = 1;
  double best = -1;
  for (int cand = 1; cand < std::max(N, 2); ++cand) {
    if (std::gcd(cand, N) != 1) continue;
    double dmin = 1e9;
    for (int k = 1; k < N; ++k) {
      double du = static_cast<double>(k) / N, dv = static_cast<double>((cand * k) % N) / N;
      du = std::min(du, 1 - du);
      dv = std::min(dv, 1 - dv);
      dmin = std::min(dmin, du * du + dv * dv);
    }
    if (dmin > best + 1e-12) best = dmin, g = cand;
  }
  std::vector<double> sub_u(n_samples), sub_v(n_samples);
  std::vector<int> time_index(static_cast<size_t>(n_samples) * n_time);  // [k][offset]
  for (int k = 0; k < n_samples; ++k) {
    sub_u[k] = (k + 0.5) / N - 0.5;
    sub_v[k] = ((g * k) % N + 0.5) / N - 0.5;
    for (int off = 0; off < n_time; ++off) time_index[k * n_time + off] = (k * stride + off) % n_time;
  }

  for (int ty = 0; ty < H; ty += kTile) {
    for (int tx = 0; tx < W; tx += kTile) {
      const int x1 = std::min(tx + kTile, W), y1 = std::min(ty + kTile, H);
      // Cull: render the tile only if some instant maps its corner rays near the sheet.
      bool render = false;
      const int cu[4] = {tx, x1 - 1, tx, x1 - 1}, cv_[4] = {ty, ty, y1 - 1, y1 - 1};
      const double du[4] = {-0.5, 0.5, -0.5, 0.5}, dv[4] = {-0.5, -0.5, 0.5, 0.5};
      for (int k = 0; k < 4 && !render; ++k) {
        if (!rays_[static_cast<size_t>(cv_[k]) * W + cu[k]].valid) render = true;
      }
      for (int t = 0; t < n_time && !render; ++t) {
        double bx0 = 1e300, bx1 = -1e300, by0 = 1e300, by1 = -1e300;
        for (int k = 0; k < 4; ++k) {
          const PixelRay& r = rays_[static_cast<size_t>(cv_[k]) * W + cu[k]];
          double X, Y;
          if (!Hit(poses[t], r.x + r.dxdu * du[k] + r.dxdv * dv[k], r.y + r.dydu * du[k] + r.dydv * dv[k], &X,
                   &Y)) {
            render = true;  // near the horizon or behind: no cheap bound, render it
            break;
          }
          bx0 = std::min(bx0, X), bx1 = std::max(bx1, X);
          by0 = std::min(by0, Y), by1 = std::max(by1, Y);
        }
        if (!render && bx1 >= sx0 && bx0 <= sx1 && by1 >= sy0 && by0 <= sy1) render = true;
      }
      if (!render) continue;
      for (int v = ty; v < y1; ++v) {
        float* row = img.ptr<float>(v);
        for (int u = tx; u < x1; ++u) {
          const PixelRay& r = rays_[static_cast<size_t>(v) * W + u];
          if (!r.valid) continue;
          const int offset = (u * 7 + v * 13) % n_time;
          float acc = 0.0f;
          for (int k = 0; k < n_samples; ++k) {
            const double su = sub_u[k], sv = sub_v[k];
            const PoseF& pose = poses[time_index[k * n_time + offset]];
            double X, Y;
            if (Hit(pose, r.x + r.dxdu * su + r.dxdv * sv, r.y + r.dydu * su + r.dydv * sv, &X, &Y)) {
              acc += texture_->Reflectance(X, Y);
            } else {
              acc += background;
            }
          }
          row[u] = acc * inv_samples;
        }
      }
    }
  }
  return img;
}

cv::Mat CameraRenderer::Render(const std::vector<Rigid3d>& target_from_camera, double dn_per_reflectance,
                               const RenderOptions& options, std::uint64_t seed) const {
  options.Check();
  cv::Mat radiance = RenderRadiance(target_from_camera, options.supersampling);
  if (options.blur_sigma_px > 0) {
    cv::GaussianBlur(radiance, radiance, cv::Size(0, 0), options.blur_sigma_px, options.blur_sigma_px,
                     cv::BORDER_REFLECT);
  }
  const int W = camera_.width, H = camera_.height;
  cv::Mat out(H, W, CV_8U);
  Rng rng(seed);
  const std::array<float, 65536>& quantiles = NormalQuantiles();
  const float read2 = static_cast<float>(options.read_noise_dn * options.read_noise_dn);
  const float shot = static_cast<float>(options.shot_noise_gain);
  const float vig = static_cast<float>(options.vignetting);
  const float scale = static_cast<float>(dn_per_reflectance);
  std::uint64_t bits = 0;
  int bits_left = 0;
  for (int v = 0; v < H; ++v) {
    const float* in = radiance.ptr<float>(v);
    const float* r2 = vignetting_r2_.data() + static_cast<size_t>(v) * W;
    uint8_t* o = out.ptr<uint8_t>(v);
    for (int u = 0; u < W; ++u) {
      // Vignetting 1 - a r^2 (2 - r^2): smooth, flat at the centre, 1 - a at the far corner.
      float value = scale * (1.0f - vig * r2[u] * (2.0f - r2[u])) * in[u];
      if (options.noise) {
        if (bits_left == 0) {
          bits = rng.Next();
          bits_left = 4;
        }
        const float n = quantiles[bits & 0xffff];
        bits >>= 16;
        --bits_left;
        value += std::sqrt(read2 + shot * std::max(value, 0.0f)) * n;
      }
      o[u] = static_cast<uint8_t>(std::min(std::max(value + 0.5f, 0.0f), 255.0f));
    }
  }
  return out;
}

}  // namespace eurocalib::synthetic
