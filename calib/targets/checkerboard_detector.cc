#include "calib/targets/checkerboard_detector.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>
#include <tuple>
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

  // Checks the labelling against the board's squares: every square of the (cols+1) x (rows+1)
  // pattern, the outer ring included, whose centre region is in view must have the colour the
  // labelling gives it (black where i + j has parity `black_parity`, square (i, j) spanning
  // corners (i, j) .. (i+1, j+1), i = -1 .. cols-1, j = -1 .. rows-1). A half-turned labelling
  // fails on every square. A grid found one line off (a line of corners made up along the
  // board's edge while the real last line is lost at the image border) keeps alternating
  // interior squares but puts its outer ring on the white sheet: the ring exposes it.
  // Square (i, j)'s centre region is mapped by the homography of the nearest 3 x 3 block of
  // corners (exact on its four outer corners; extrapolated by one square for the ring) and
  // read as the median of 3 x 3 samples +-0.2 square about its centre. The medians of the two
  // labelled populations must differ by kMinContrast; then every pair of edge-adjacent squares
  // in view must differ in the labelled direction by a sixth of that difference (a wrong
  // labelling puts pairs at 0 or below: the made-up line's ring squares on white paper read
  // within 4 % of the contrast of their neighbours on rendered boards). Comparing neighbours
  // rather than each square with one global threshold lets a smooth illumination gradient
  // across the board pass (real boards: white ring squares in the shade of the board's edge
  // read 70 % of the inner white ones). Returns "" when every square in view agrees, else why not.
  std::string SquareColoursDisagree(const cv::Mat& im, const std::vector<Eigen::Vector2d>& p,
                                    int black_parity) const {
    constexpr double kMinContrast = 10.0;  // DN between the median white and black square
    constexpr double kMinSquarePx = 4.0;   // squares smaller than this in the image are not read
    const auto median = [](std::vector<double> v) {
      std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
      return v[v.size() / 2];
    };
    const int w = cols + 1, h = rows + 1;                         // squares (i + 1, j + 1) in a w x h array
    std::vector<double> value(static_cast<size_t>(w) * h, -1.0);  // < 0: not in view
    const auto is_black = [&](int i, int j) { return ((i + j) % 2 + 2) % 2 == black_parity; };
    std::vector<double> black, white;
    for (int j = -1; j < rows; ++j) {
      for (int i = -1; i < cols; ++i) {
        const int c0 = std::clamp(i - 1, 0, std::max(cols - 3, 0)),
                  r0 = std::clamp(j - 1, 0, std::max(rows - 3, 0));
        const int c1 = std::min(c0 + 2, cols - 1), r1 = std::min(r0 + 2, rows - 1);
        const std::vector<cv::Point2f> board{
            {float(c0), float(r0)}, {float(c1), float(r0)}, {float(c1), float(r1)}, {float(c0), float(r1)}};
        std::vector<cv::Point2f> image;
        for (const auto& b : board) {
          const Eigen::Vector2d q = At(p, static_cast<int>(b.x), static_cast<int>(b.y));
          image.emplace_back(static_cast<float>(q.x()), static_cast<float>(q.y()));
        }
        const cv::Mat H = cv::getPerspectiveTransform(board, image);
        std::vector<cv::Point2f> in{{float(i), float(j)}, {float(i + 1), float(j + 1)}}, out;
        for (double a : {-0.2, 0.0, 0.2})
          for (double b : {-0.2, 0.0, 0.2}) in.emplace_back(float(i + 0.5 + a), float(j + 0.5 + b));
        cv::perspectiveTransform(in, out, H);
        // Too small a square (foreshortened at the board's far edge) has no centre region to read.
        if (std::hypot(out[1].x - out[0].x, out[1].y - out[0].y) < kMinSquarePx * std::sqrt(2.0)) continue;
        std::vector<double> samples;
        for (size_t k = 2; k < out.size(); ++k) {
          const cv::Point2f& q = out[k];
          if (q.x < 1 || q.y < 1 || q.x > im.cols - 2 || q.y > im.rows - 2) break;
          samples.push_back(BilinearSample(im, q.x, q.y));
        }
        if (samples.size() + 2 != out.size()) continue;  // not wholly in view
        const double v = median(samples);                // a sample that strays onto an edge does not count
        value[(j + 1) * w + (i + 1)] = v;
        (is_black(i, j) ? black : white).push_back(v);
      }
    }
    if (black.empty() || white.empty()) return "too few squares in view to check the labelling";
    const double lb = median(black), lw = median(white);
    if (lw - lb < kMinContrast) return "its black squares are not darker than its white ones";
    const double margin = (lw - lb) / 6;
    for (int j = -1; j < rows; ++j) {
      for (int i = -1; i < cols; ++i) {
        const double v = value[(j + 1) * w + (i + 1)];
        if (v < 0 || !is_black(i, j)) continue;
        for (const auto& [di, dj] : {std::pair{1, 0}, {-1, 0}, {0, 1}, {0, -1}}) {
          const int ni = i + di, nj = j + dj;
          if (ni < -1 || nj < -1 || ni >= cols || nj >= rows) continue;
          const double n = value[(nj + 1) * w + (ni + 1)];
          if (n < 0 || n - v >= margin) continue;
          const bool ring = std::min(i, ni) < 0 || std::min(j, nj) < 0 || std::max(i, ni) == cols - 1 ||
                            std::max(j, nj) == rows - 1;
          std::ostringstream s;
          s << (ring ? "outer-ring " : "") << "square (" << i + 1 << ", " << j + 1
            << ") should be black, its neighbour (" << ni + 1 << ", " << nj + 1 << ") white, but they read "
            << std::lround(v) << " and " << std::lround(n) << " (median black " << std::lround(lb)
            << ", white " << std::lround(lw) << ")";
          return s.str();
        }
      }
    }
    return "";
  }

  // Mean direction of increasing c and of increasing r in the image.
  void Axes(const std::vector<Eigen::Vector2d>& p, Eigen::Vector2d* dc, Eigen::Vector2d* dr) const {
    *dc = Eigen::Vector2d::Zero();
    *dr = Eigen::Vector2d::Zero();
    for (int r = 0; r < rows; ++r) *dc += At(p, cols - 1, r) - At(p, 0, r);
    for (int c = 0; c < cols; ++c) *dr += At(p, c, rows - 1) - At(p, c, 0);
  }

  // A labelled grid on its way through the stages of Detect: the refined corners p, OpenCV's
  // corners raw (for the colour checks) and per corner flag = (valid, not an X-junction), all
  // in the same labelling, so that a relabelling moves them together.
  struct Grid {
    std::vector<Eigen::Vector2d> p, raw, flag;
    template <typename F>
    void Relabel(F&& f) {
      p = f(p);
      raw = f(raw);
      flag = f(flag);
    }
  };

  // A frame's result when a stage rejects it.
  static FrameDetection Rejected(FrameDetection out, FrameStatus status, std::string message) {
    out.status = status;
    out.message = std::move(message);
    return out;
  }

  // OpenCV's inner corners of the whole board, in OpenCV's labelling; false when not found.
  bool FindCorners(const cv::Mat& im, std::vector<cv::Point2f>* found) const {
    // No CALIB_CB_ADAPTIVE_THRESH: on a board cut by the image border the adaptive pass retries
    // many block sizes and dilations, each linking every quad combination, and took 7-8 s on
    // about 7% of synthetic cam_checkerboard frames (2-30 ms otherwise); the global threshold
    // plus the fallback below finds the same frames.
    bool ok = cv::findChessboardCorners(im, cv::Size(cols, rows), *found,
                                        cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_FAST_CHECK);
    // The classic detector needs whole outer squares; when the board's edge is cut by the image
    // border but its inner corners are in view it fails, and the slower sector-based detector
    // (findChessboardCornersSB, ~0.15 s) still finds it. Tried only when the quick check sees a
    // board.
    if (!ok && options.sector_fallback && cv::checkChessboard(im, cv::Size(cols, rows))) {
      found->clear();
      ok = cv::findChessboardCornersSB(im, cv::Size(cols, rows), *found, 0);
    }
    return ok && static_cast<int>(found->size()) == cols * rows;
  }

  // Subpixel refinement of every corner on its X-junction, with the per-corner safeguards.
  Grid Refine(const cv::Mat& im, const std::vector<cv::Point2f>& found, DetectionStats* stats) const {
    Grid g;
    for (const cv::Point2f& f : found) g.p.emplace_back(f.x, f.y);
    g.raw = g.p;
    // Square size [px]: mean distance between neighbours along c.
    double square = 0;
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c + 1 < cols; ++c) square += (At(g.p, c + 1, r) - At(g.p, c, r)).norm();
    square /= rows * (cols - 1);
    JunctionParams jp;
    jp.half_window =
        std::clamp(static_cast<int>(std::lround(options.window_fraction * square)), 2, options.max_window_px);
    jp.check_radius = std::max(1.5, 0.3 * square);
    g.flag.assign(g.p.size(), Eigen::Vector2d(1.0, 0.0));
    for (size_t i = 0; i < g.p.size(); ++i) {
      const JunctionResult j = RefineXJunction(im, g.p[i], jp);
      if (!j.converged || (j.position - g.p[i]).norm() > options.max_refine_shift_fraction * square) {
        g.flag[i] = Eigen::Vector2d(0.0, 0.0);
        ++stats->corners_moved_too_far;
      } else if (!j.is_junction) {
        g.flag[i] = Eigen::Vector2d(0.0, 1.0);
        ++stats->corners_not_junction;
      }
      g.p[i] = j.position;
    }
    return g;
  }

  // Relabels the grid so that corner 0 is the board's corner 0, right-handed with z towards the
  // camera. Returns the reason when the board's orientation cannot be told, else "".
  std::string Orient(const cv::Mat& im, Grid* g) const {
    // Handedness: seen from the front, with y down in the image, increasing c then increasing r
    // turn clockwise on screen iff the labelling is right-handed with z towards the camera, i.e.
    // cross(dc, dr) < 0 in image coordinates.
    Eigen::Vector2d dc, dr;
    Axes(g->p, &dc, &dr);
    if (dc.x() * dr.y() - dc.y() * dr.x() > 0) g->Relabel([&](const auto& v) { return Mirror(v); });

    if (!CheckerboardOrientationResolvable(target)) {
      if (!options.allow_ambiguous)
        return "board looks the same turned round (rows + cols even); frame dropped";
      // Image rule: among the labellings the board's symmetry allows, corner 0 is the one
      // nearest the image's top-left (smallest u + v).
      auto score = [](const std::vector<Eigen::Vector2d>& v) { return v[0].x() + v[0].y(); };
      const auto turn = [&](const std::vector<Eigen::Vector2d>& v) {
        return cols == rows ? Turn90(v) : Turn180(v);
      };
      int best = 0;
      double best_score = score(g->p);
      std::vector<Eigen::Vector2d> cand = g->p;
      for (int k = 1; k < (cols == rows ? 4 : 2); ++k) {
        cand = turn(cand);
        if (score(cand) < best_score) {
          best = k;
          best_score = score(cand);
        }
      }
      for (int k = 0; k < best; ++k) g->Relabel(turn);
      return "";
    }
    // Interior square with corners (c, r) .. (c+1, r+1) is square (c+1, r+1) of the
    // (cols+1) x (rows+1) squares; it has the colour of the outer square at corner 0, square
    // (0, 0), when c + r is even. That colour must be black.
    double sum_even = 0, sum_odd = 0;
    int n_even = 0, n_odd = 0;
    for (int r = 0; r + 1 < rows; ++r) {
      for (int c = 0; c + 1 < cols; ++c) {
        const auto& p = g->p;
        const Eigen::Vector2d a = At(p, c, r), b = At(p, c + 1, r), d = At(p, c, r + 1),
                              e = At(p, c + 1, r + 1);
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
      return "square colours too faint to tell the board's orientation";
    }
    if (even > odd) g->Relabel([&](const auto& v) { return Turn180(v); });
    return "";
  }

  // The labelling is accepted only when the squares prove it; returns why not, else "".
  std::string ProveLabelling(const cv::Mat& im, const Grid& g) const {
    // A symmetric board may have either colour diagonal to corner 0 (the image rule of Orient
    // ignores colour), so its parity is taken from the squares; the check then still rejects a
    // grid one line off.
    int black_parity = 0;
    if (!CheckerboardOrientationResolvable(target)) {
      double even = 0, odd = 0;
      for (int r = 0; r + 1 < rows; ++r)
        for (int c = 0; c + 1 < cols; ++c) {
          const Eigen::Vector2d m = (At(g.raw, c, r) + At(g.raw, c + 1, r + 1)) / 2;
          ((c + r) % 2 ? odd : even) += BilinearSample(im, m.x(), m.y());
        }
      black_parity = even > odd ? 1 : 0;
    }
    // A line made up along the board's edge (see SquareColoursDisagree) passes through T- and
    // L-shaped corners: when every corner of an outer row or column is refined in place but is
    // no X-junction, that line is not the board's, whether or not the ring beyond it is in view.
    for (const auto& [name, first, step, n] : {std::tuple{"first row", 0, 1, cols},
                                               {"last row", (rows - 1) * cols, 1, cols},
                                               {"first column", 0, cols, rows},
                                               {"last column", cols - 1, cols, rows}}) {
      bool made_up = true;
      for (int k = 0; k < n && made_up; ++k) made_up = g.flag[first + k * step].y() > 0.5;
      if (made_up)
        return std::string("labelling not proven: the ") + name + " of the grid found has no X-junction";
    }
    const std::string disagreement = SquareColoursDisagree(im, g.raw, black_parity);
    if (!disagreement.empty()) return "labelling not proven by the squares: " + disagreement;
    return "";
  }

  FrameDetection Detect(const GreyView& view) {
    FrameDetection out;
    if (view.data == nullptr || view.width <= 0 || view.height <= 0)
      throw std::invalid_argument("CheckerboardDetector::Detect: empty image");
    const cv::Mat im(view.height, view.width, CV_8UC1, const_cast<uint8_t*>(view.data), view.stride);
    std::vector<cv::Point2f> found;
    if (!FindCorners(im, &found))
      return Rejected(out, FrameStatus::kNoTarget, "no complete checkerboard found");
    Grid g = Refine(im, found, &out.stats);
    if (const std::string why = Orient(im, &g); !why.empty())
      return Rejected(out, FrameStatus::kAmbiguous, why);
    if (const std::string why = ProveLabelling(im, g); !why.empty()) {
      return Rejected(out, FrameStatus::kLabelsUnproven, why);
    }
    for (size_t i = 0; i < g.p.size(); ++i) {
      if (g.flag[i].x() < 0.5) continue;
      out.corner_ids.push_back(static_cast<int>(i));
      out.corners.push_back(g.p[i]);
    }
    if (out.corners.empty()) return Rejected(out, FrameStatus::kNoTarget, "every corner failed refinement");
    out.status = FrameStatus::kOk;
    return out;
  }
};

CheckerboardDetector::CheckerboardDetector(const io::TargetConfig& target,
                                           const CheckerboardOptions& options) {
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
