#include "calib/targets/checkerboard_detector.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "calib/targets/junction.h"

namespace eurocalib::targets {

void CheckerboardOptions::Check() const {
  if (!(window_fraction > 0 && window_fraction < 1))
    throw std::invalid_argument("CheckerboardOptions.window_fraction must be in (0, 1)");
  if (max_window_px < 2) throw std::invalid_argument("CheckerboardOptions.max_window_px must be >= 2");
  if (!(max_refine_shift_fraction > 0))
    throw std::invalid_argument("CheckerboardOptions.max_refine_shift_fraction must be > 0");
}

bool CheckerboardOrientationResolvable(const io::TargetConfig& t) {
  return (t.target_rows + t.target_cols) % 2 == 1;
}

struct CheckerboardDetector::Impl {
  io::TargetConfig target;
  CheckerboardOptions options;
  int cols = 0, rows = 0;

  // pts[r * cols + c]; returns the board's orientation-fixed copy, or false when ambiguous.
  Eigen::Vector2d At(const std::vector<Eigen::Vector2d>& p, int c, int r) const { return p[r * cols + c]; }

  // Reverses c in every row (a mirrored labelling).
  std::vector<Eigen::Vector2d> Mirror(const std::vector<Eigen::Vector2d>& p) const {
    std::vector<Eigen::Vector2d> q(p.size());
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < cols; ++c) q[r * cols + c] = p[r * cols + (cols - 1 - c)];
    return q;
  }
  // Turns the labelling by 180 degrees: (c, r) -> (cols-1-c, rows-1-r).
  static std::vector<Eigen::Vector2d> Turn180(const std::vector<Eigen::Vector2d>& p) {
    return std::vector<Eigen::Vector2d>(p.rbegin(), p.rend());
  }
  // Turns a square board's labelling by 90 degrees: new (c, r) = old (r, n-1-c).
  std::vector<Eigen::Vector2d> Turn90(const std::vector<Eigen::Vector2d>& p) const {
    std::vector<Eigen::Vector2d> q(p.size());
    const int n = cols;
    for (int r = 0; r < n; ++r)
      for (int c = 0; c < n; ++c) q[r * n + c] = p[(n - 1 - c) * n + r];
    return q;
  }

  // Mean direction of increasing c and of increasing r in the image.
  void Axes(const std::vector<Eigen::Vector2d>& p, Eigen::Vector2d* dc, Eigen::Vector2d* dr) const {
    *dc = Eigen::Vector2d::Zero();
    *dr = Eigen::Vector2d::Zero();
    for (int r = 0; r < rows; ++r) *dc += At(p, cols - 1, r) - At(p, 0, r);
    for (int c = 0; c < cols; ++c) *dr += At(p, c, rows - 1) - At(p, c, 0);
  }

  FrameDetection Detect(const GreyView& view) {
    FrameDetection out;
    if (view.data == nullptr || view.width <= 0 || view.height <= 0)
      throw std::invalid_argument("CheckerboardDetector::Detect: empty image");
    const cv::Mat im(view.height, view.width, CV_8UC1, const_cast<uint8_t*>(view.data), view.stride);
    std::vector<cv::Point2f> found;
    // No CALIB_CB_ADAPTIVE_THRESH: on a board cut by the image border the adaptive pass retries
    // many block sizes and dilations, each linking every quad combination, and took 7-8 s on
    // about 7% of synthetic cam_checkerboard frames (2-30 ms otherwise); the global threshold
    // plus the fallback below finds the same frames.
    bool ok = cv::findChessboardCorners(im, cv::Size(cols, rows), found,
                                        cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_FAST_CHECK);
    // The classic detector needs whole outer squares; when the board's edge is cut by the image
    // border but its inner corners are in view it fails, and the slower sector-based detector
    // (findChessboardCornersSB, ~0.15 s) still finds it. Tried only when the quick check sees a
    // board.
    if (!ok && options.sector_fallback && cv::checkChessboard(im, cv::Size(cols, rows))) {
      found.clear();
      ok = cv::findChessboardCornersSB(im, cv::Size(cols, rows), found, 0);
    }
    if (!ok || static_cast<int>(found.size()) != cols * rows) {
      out.status = FrameStatus::kNoTarget;
      out.message = "no complete checkerboard found";
      return out;
    }
    std::vector<Eigen::Vector2d> p(found.size());
    for (size_t i = 0; i < found.size(); ++i) p[i] = Eigen::Vector2d(found[i].x, found[i].y);

    // Square size [px]: mean distance between neighbours along c.
    double square = 0;
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c + 1 < cols; ++c) square += (At(p, c + 1, r) - At(p, c, r)).norm();
    square /= rows * (cols - 1);

    // Subpixel refinement with the per-corner safeguards.
    const int hw = std::clamp(static_cast<int>(std::lround(options.window_fraction * square)), 2,
                              options.max_window_px);
    JunctionParams jp;
    jp.half_window = hw;
    jp.check_radius = std::max(1.5, 0.3 * square);
    std::vector<bool> valid(p.size(), true);
    for (size_t i = 0; i < p.size(); ++i) {
      const JunctionResult j = RefineXJunction(im, p[i], jp);
      if (!j.converged || (j.position - p[i]).norm() > options.max_refine_shift_fraction * square) {
        valid[i] = false;
        ++out.stats.corners_moved_too_far;
      } else if (!j.is_junction) {
        valid[i] = false;
        ++out.stats.corners_not_junction;
      }
      p[i] = j.position;
    }
    // Carry the validity with the points through the relabelling below.
    std::vector<Eigen::Vector2d> flag(p.size());
    for (size_t i = 0; i < p.size(); ++i) flag[i] = Eigen::Vector2d(valid[i] ? 1.0 : 0.0, 0.0);
    auto relabel = [&](auto&& f) {
      p = f(p);
      flag = f(flag);
    };

    // Handedness: seen from the front, with y down in the image, increasing c then increasing r
    // turn clockwise on screen iff the labelling is right-handed with z towards the camera, i.e.
    // cross(dc, dr) < 0 in image coordinates.
    Eigen::Vector2d dc, dr;
    Axes(p, &dc, &dr);
    if (dc.x() * dr.y() - dc.y() * dr.x() > 0) relabel([&](const auto& v) { return Mirror(v); });

    if (CheckerboardOrientationResolvable(target)) {
      // Interior square with corners (c, r) .. (c+1, r+1) is square (c+1, r+1) of the
      // (cols+1) x (rows+1) squares; it has the colour of the outer square at corner 0, square
      // (0, 0), when c + r is even. That colour must be black.
      double sum_even = 0, sum_odd = 0;
      int n_even = 0, n_odd = 0;
      for (int r = 0; r + 1 < rows; ++r) {
        for (int c = 0; c + 1 < cols; ++c) {
          const Eigen::Vector2d a = At(p, c, r), b = At(p, c + 1, r), d = At(p, c, r + 1), e = At(p, c + 1, r + 1);
          const Eigen::Vector2d centre = (a + b + d + e) / 4.0;
          double v = 0;
          for (const Eigen::Vector2d& q : {a, b, d, e}) {
            const Eigen::Vector2d s = centre + 0.3 * (q - centre);  // inside the square, off its edges
            v += BilinearSample(im, s.x(), s.y());
          }
          v += BilinearSample(im, centre.x(), centre.y());
          if ((c + r) % 2 == 0) {
            sum_even += v / 5;
            ++n_even;
          } else {
            sum_odd += v / 5;
            ++n_odd;
          }
        }
      }
      const double even = sum_even / std::max(n_even, 1), odd = sum_odd / std::max(n_odd, 1);
      if (n_even == 0 || n_odd == 0 || std::abs(even - odd) < 10.0) {
        out.status = FrameStatus::kAmbiguous;
        out.message = "square colours too faint to tell the board's orientation";
        return out;
      }
      if (even > odd) relabel([&](const auto& v) { return Turn180(v); });
    } else {
      if (!options.allow_ambiguous) {
        out.status = FrameStatus::kAmbiguous;
        out.message = "board looks the same turned round (rows + cols even); frame dropped";
        return out;
      }
      // Image rule: among the labellings the board's symmetry allows, corner 0 is the one
      // nearest the image's top-left (smallest u + v).
      auto score = [](const std::vector<Eigen::Vector2d>& v) { return v[0].x() + v[0].y(); };
      std::vector<Eigen::Vector2d> best = p, best_flag = flag;
      std::vector<Eigen::Vector2d> cand = p, cand_flag = flag;
      const int turns = cols == rows ? 4 : 2;
      for (int k = 1; k < turns; ++k) {
        if (cols == rows) {
          cand = Turn90(cand);
          cand_flag = Turn90(cand_flag);
        } else {
          cand = Turn180(cand);
          cand_flag = Turn180(cand_flag);
        }
        if (score(cand) < score(best)) {
          best = cand;
          best_flag = cand_flag;
        }
      }
      p = best;
      flag = best_flag;
    }

    for (size_t i = 0; i < p.size(); ++i) {
      if (flag[i].x() < 0.5) continue;
      out.corner_ids.push_back(static_cast<int>(i));
      out.corners.push_back(p[i]);
    }
    if (out.corners.empty()) {
      out.status = FrameStatus::kNoTarget;
      out.message = "every corner failed refinement";
      return out;
    }
    out.status = FrameStatus::kOk;
    return out;
  }
};

CheckerboardDetector::CheckerboardDetector(const io::TargetConfig& target, const CheckerboardOptions& options) {
  if (target.type != io::TargetConfig::Type::kCheckerboard)
    throw std::invalid_argument("CheckerboardDetector: the target is not a checkerboard");
  target.Check();
  options.Check();
  if (target.target_cols < 2 || target.target_rows < 2)
    throw std::invalid_argument("CheckerboardDetector: need at least 2 x 2 inner corners");
  impl_ = std::make_unique<Impl>();
  impl_->target = target;
  impl_->options = options;
  impl_->cols = target.target_cols;
  impl_->rows = target.target_rows;
}

CheckerboardDetector::~CheckerboardDetector() = default;

FrameDetection CheckerboardDetector::Detect(const GreyView& image) { return impl_->Detect(image); }

}  // namespace eurocalib::targets
