#include "calib/targets/aprilgrid_detector.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <stdexcept>

#include <apriltag/apriltag.h>
#include <apriltag/tag36h11.h>
#include <Eigen/LU>
#include <opencv2/imgproc.hpp>

#include "calib/core/homography.h"
#include "calib/targets/junction.h"
#include "calib/targets/tag_family.h"

namespace eurocalib::targets {
namespace {

// Tag cells: the black square of a 2-bit-border tag36h11 is 10 x 10 cells, cell (0, 0) at its
// top-left in the tag's own upright image (x right, y down). AprilTag's corner p[i] is the image
// of tag coordinates (-1, 1), (1, 1), (1, -1), (-1, -1) = cells (0, 10), (10, 10), (10, 0),
// (0, 0): bottom-left, bottom-right, top-right, top-left of the printed tag, which is Kalibr's
// corner order (BL, BR, TR, TL) for the grid ids of TargetConfig::TagCornerIds.
constexpr double kTagCells = 10.0;
// AprilTag's min_white_black_diff: pixels whose neighbourhood (3x3 tiles of 4x4 pixels of the
// decimated frame) spans fewer grey levels than this are left out of the quads as flat. Its
// default, 5, is below the spread of sensor noise over such a neighbourhood (about 6 sigma), so
// on real and rendered frames every flat region broke into specks of black and white whose
// boundaries AprilTag clustered and fitted quads to: two thirds of its time. A tag edge spans
// the frame's black-to-white contrast (minus blur, which the 36 px neighbourhood outlasts), so
// a neighbourhood spanning less than AprilGridOptions::flat_contrast_fraction of the frame's
// contrast (5th to 95th percentile) holds none. Capped at kMaxFlatLevels, and never below
// AprilTag's 5 on a dim frame. On the rendered, real EuRoC and TUM-VI frames, and on them with
// their contrast scaled down to 0.12 or shaded to 8 % with noise added, the tags and corners
// found are the same as with 5.
constexpr int kAprilTagFlatLevels = 5, kMaxFlatLevels = 20;

int FlatLevels(const cv::Mat& im, double fraction) {
  if (fraction <= 0) return kAprilTagFlatLevels;
  // The pixels AprilTag's decimation by 3 keeps are enough for two percentiles.
  std::array<int, 256> histogram{};
  int n = 0;
  for (int y = 0; y < im.rows; y += 3) {
    const uint8_t* row = im.ptr<uint8_t>(y);
    for (int x = 0; x < im.cols; x += 3, ++n) ++histogram[row[x]];
  }
  auto percentile = [&](double q) {
    const int rank = static_cast<int>(q * (n - 1));
    int below = 0;
    for (int v = 0; v < 256; ++v)
      if ((below += histogram[v]) > rank) return v;
    return 255;
  };
  const double contrast = percentile(0.95) - percentile(0.05);
  return std::clamp(static_cast<int>(std::lround(fraction * contrast)), kAprilTagFlatLevels, kMaxFlatLevels);
}

// Distance to the image border [px] below which a corner is not refined (the smallest window).
constexpr double kMinRefineRoomPx = 3.0;
constexpr std::array<std::array<double, 2>, 4> kCornerCells = {
    {{0.0, kTagCells}, {kTagCells, kTagCells}, {kTagCells, 0.0}, {0.0, 0.0}}};

struct Tag {
  int id = -1;
  std::array<Eigen::Vector2d, 4> raw;      // before refinement, px (OpenCV convention)
  std::array<Eigen::Vector2d, 4> refined;  // after refinement
  std::array<bool, 4> valid{};             // corner kept
  bool predicted = false;
  Tag() {
    for (int i = 0; i < 4; ++i) raw[i] = refined[i] = Eigen::Vector2d::Zero();
  }
  double EdgePx() const {
    double s = 0;
    for (int i = 0; i < 4; ++i) s += (raw[(i + 1) % 4] - raw[i]).norm();
    return s / 4.0;
  }
  int NumValid() const { return static_cast<int>(std::count(valid.begin(), valid.end(), true)); }
};

// Moves each side of a quad outwards by d px (the max filter moved every black/white edge d px
// into the black) and returns the new corners: corner i is where the shifted lines of sides
// (i-1, i) and (i, i+1) meet. With n the outward unit normal, a line n.x = k becomes n.x = k + d.
std::array<Eigen::Vector2d, 4> GrowQuad(const std::array<Eigen::Vector2d, 4>& q, double d) {
  Eigen::Vector2d centre = (q[0] + q[1] + q[2] + q[3]) / 4.0;
  std::array<Eigen::Vector2d, 4> n;
  std::array<double, 4> k;
  for (int i = 0; i < 4; ++i) {
    Eigen::Vector2d e = (q[(i + 1) % 4] - q[i]).normalized();
    Eigen::Vector2d ni(-e.y(), e.x());
    if (ni.dot(q[i] - centre) < 0) ni = -ni;
    n[i] = ni;
    k[i] = ni.dot(q[i]) + d;
  }
  std::array<Eigen::Vector2d, 4> out = q;
  for (int i = 0; i < 4; ++i) {
    const int a = (i + 3) % 4, b = i;  // sides meeting at corner i
    Eigen::Matrix2d A;
    A.row(0) = n[a].transpose();
    A.row(1) = n[b].transpose();
    const double det = A.determinant();
    if (std::abs(det) < 1e-9) continue;  // degenerate quad: leave the corner
    out[i] = A.inverse() * Eigen::Vector2d(k[a], k[b]);
  }
  return out;
}

// 3x3 homography from tag cells to pixels through the four corners.
Eigen::Matrix3d CellsToImage(const std::array<Eigen::Vector2d, 4>& corners) {
  std::vector<Eigen::Vector2d> cells, image(corners.begin(), corners.end());
  for (const auto& c : kCornerCells) cells.emplace_back(c[0], c[1]);
  Eigen::Matrix3d H = Eigen::Matrix3d::Identity();
  FitHomography(cells, image, &H);  // four corners of a refined quad: never degenerate
  return H;
}

}  // namespace

void AprilGridOptions::Check() const {
  if (!(quad_decimate >= 1.0 && quad_decimate <= 4.0))
    throw std::invalid_argument("AprilGridOptions.quad_decimate must be in [1, 4]");
  if (!(flat_contrast_fraction >= 0 && flat_contrast_fraction <= 0.5))
    throw std::invalid_argument("AprilGridOptions.flat_contrast_fraction must be in [0, 0.5]");
  if (max_hamming < 0 || max_hamming > 3)
    throw std::invalid_argument("AprilGridOptions.max_hamming must be in [0, 3]");
  if (!(border_margin_px >= 0)) throw std::invalid_argument("AprilGridOptions.border_margin_px must be >= 0");
  if (!(max_refine_shift_px > 0) || !(max_refine_shift_bits >= 0))
    throw std::invalid_argument("AprilGridOptions.max_refine_shift_* must be positive");
  if (!(max_neighbour_error > 0))
    throw std::invalid_argument("AprilGridOptions.max_neighbour_error must be > 0");
  if (max_bit_errors_predicted < 0 || max_bit_errors_predicted > 5)
    throw std::invalid_argument("AprilGridOptions.max_bit_errors_predicted must be in [0, 5]");
  if (!(min_tag_px > 0)) throw std::invalid_argument("AprilGridOptions.min_tag_px must be > 0");
}

struct AprilGridDetector::Impl {
  io::TargetConfig target;
  AprilGridOptions options;
  int min_tags = 0;
  apriltag_detector_t* td = nullptr;
  const apriltag_family_t* family = nullptr;  // shared by every detector (tag_family.h)
  cv::Mat filtered;                           // reused buffer for the max-filtered frame

  Impl(const io::TargetConfig& t, const AprilGridOptions& o) : target(t), options(o) {
    td = apriltag_detector_create();
    AttachSharedFamily(td, options.max_hamming);
    family = SharedKalibrFamily(options.max_hamming);
    td->nthreads = 1;  // frames run in parallel; one thread per detector
    td->quad_decimate = static_cast<float>(options.quad_decimate);
    td->quad_sigma = 0.0f;
    td->refine_edges = true;
    td->decode_sharpening = 0.25;
    min_tags = options.min_tags >= 0 ? options.min_tags : std::max(t.tag_rows, t.tag_cols) + 1;
  }
  ~Impl() {
    DetachSharedFamily(td);  // the shared table stays for the other detectors
    apriltag_detector_destroy(td);
  }

  // Runs AprilTag on `im` and returns grid tags with raw corners in OpenCV pixel convention.
  std::vector<Tag> RunAprilTag(const cv::Mat& im, double grow_px, DetectionStats* stats) {
    image_u8_t header{im.cols, im.rows, static_cast<int32_t>(im.step[0]), const_cast<uint8_t*>(im.data)};
    zarray_t* dets = apriltag_detector_detect(td, &header);
    std::vector<Tag> tags;
    for (int i = 0; i < zarray_size(dets); ++i) {
      apriltag_detection_t* det;
      zarray_get(dets, i, &det);
      if (det->id < 0 || det->id >= target.NumTags()) {
        if (stats) ++stats->ids_outside_grid;
        continue;
      }
      Tag tag;
      tag.id = det->id;
      std::array<Eigen::Vector2d, 4> q;
      // AprilTag puts the centre of the top-left pixel at (0.5, 0.5); we put it at (0, 0).
      for (int c = 0; c < 4; ++c) q[c] = Eigen::Vector2d(det->p[c][0] - 0.5, det->p[c][1] - 0.5);
      tag.raw = grow_px > 0 ? GrowQuad(q, grow_px) : q;
      tags.push_back(tag);
    }
    apriltag_detections_destroy(dets);
    std::sort(tags.begin(), tags.end(), [](const Tag& a, const Tag& b) { return a.id < b.id; });
    return tags;
  }

  // Bit size [px] of a tag from its mean edge length.
  static double BitPx(const Tag& t) { return t.EdgePx() / kTagCells; }

  // Refines the four corners of `tag` on the original frame and applies the per-corner
  // safeguards. Returns the number of corners kept.
  // A predicted corner (extrapolated through lens distortion) may move up to 1.5 bits, first
  // with a window of 2 bits: the nearest other structures a refinement could snap to (the inner
  // corner of the two-bit border, an L-corner, and the far corners of the corner square) are
  // 2.8 and 3 bits away, the X-junction check rejects the former, and the bit check afterwards
  // rejects a tag placed wrongly.
  int Refine(const cv::Mat& im, Tag* tag, DetectionStats* stats) const {
    const double bit = BitPx(*tag);
    JunctionParams jp = JunctionParamsForBit(bit);
    if (tag->predicted && options.coarse_window_bits > 0)
      jp.coarse_half_window =
          std::clamp(static_cast<int>(std::lround(options.coarse_window_bits * bit)), 3, 16);
    // Near the image border the window shrinks so that it stays inside the frame.
    double room = 1e9;
    for (const auto& p : tag->raw)
      room = std::min({room, p.x(), p.y(), im.cols - 1 - p.x(), im.rows - 1 - p.y()});
    const int fit = std::max(2, static_cast<int>(std::floor(room)) - 1);
    jp.half_window = std::min(jp.half_window, fit);
    jp.check_radius = std::min(jp.check_radius, static_cast<double>(jp.half_window));
    if (jp.coarse_half_window > 0) jp.coarse_half_window = std::min(jp.coarse_half_window, fit);
    const double max_shift = tag->predicted
                                 ? std::max(options.max_refine_shift_px, 1.5 * bit)
                                 : std::max(options.max_refine_shift_px, options.max_refine_shift_bits * bit);
    for (int c = 0; c < 4; ++c) {
      Eigen::Vector2d p = tag->raw[c];
      const JunctionResult r = RefineXJunction(im, p, jp);
      tag->refined[c] = r.position;
      tag->valid[c] = false;
      if (!r.converged || (r.position - p).norm() > max_shift) {
        if (stats) ++stats->corners_moved_too_far;
        continue;
      }
      if (!r.is_junction) {
        if (stats) ++stats->corners_not_junction;
        continue;
      }
      tag->valid[c] = true;
    }
    return tag->NumValid();
  }

  // True when a corner is closer than border_margin_px (and than `min_room`, what the smallest
  // refinement window needs) to the image border.
  bool NearBorder(const Tag& t, int width, int height, double min_room) const {
    return CloserToBorder(t.raw, width, height, std::max(options.border_margin_px, min_room));
  }

  static bool CloserToBorder(const std::array<Eigen::Vector2d, 4>& corners, int width, int height,
                             double margin) {
    for (const Eigen::Vector2d& p : corners) {
      if (p.x() < margin || p.y() < margin || p.x() > width - 1 - margin || p.y() > height - 1 - margin)
        return true;
    }
    return false;
  }

  // Homography from board (metres, z = 0) to pixels fitted to the valid refined corners of the
  // tags in `tags` within Chebyshev grid distance `radius` of tag `id` (excluding `id`). Returns
  // false when too few corners support it (see below).
  bool LocalHomography(const std::map<int, Tag>& tags, int id, int radius, bool allow_single,
                       Eigen::Matrix3d* H) const {
    const int row = id / target.tag_cols, col = id % target.tag_cols;
    std::vector<Eigen::Vector2d> board, image;
    int support = 0;
    for (const auto& [other_id, t] : tags) {
      if (other_id == id) continue;
      const int r = other_id / target.tag_cols, c = other_id % target.tag_cols;
      if (std::max(std::abs(r - row), std::abs(c - col)) > radius) continue;
      const auto ids = target.TagCornerIds(other_id);
      int n = 0;
      for (int k = 0; k < 4; ++k) {
        if (!t.valid[k]) continue;
        const Eigen::Vector3d X = target.Point(ids[k]);
        board.emplace_back(X.x(), X.y());
        image.emplace_back(t.refined[k].x(), t.refined[k].y());
        ++n;
      }
      if (n >= 3) ++support;
    }
    // Two tags over-determine the homography; a single tag with all four corners fixes it
    // exactly, which is enough to predict its direct neighbours (the bit check decides).
    const bool enough =
        (support >= 2 && board.size() >= 8) || (allow_single && radius == 1 && board.size() == 4);
    if (!enough) return false;
    return FitHomography(board, image, H);
  }

  // Homography from the valid refined corners of tag `id` itself and of its adjacent tags.
  bool LocalHomographyAround(const std::map<int, Tag>& tags, int id, Eigen::Matrix3d* H) const {
    const int row = id / target.tag_cols, col = id % target.tag_cols;
    std::vector<Eigen::Vector2d> board, image;
    for (const auto& [other_id, t] : tags) {
      const int r = other_id / target.tag_cols, c = other_id % target.tag_cols;
      if (std::max(std::abs(r - row), std::abs(c - col)) > 1) continue;
      const auto ids = target.TagCornerIds(other_id);
      for (int k = 0; k < 4; ++k) {
        if (!t.valid[k]) continue;
        const Eigen::Vector3d X = target.Point(ids[k]);
        board.emplace_back(X.x(), X.y());
        image.emplace_back(t.refined[k].x(), t.refined[k].y());
      }
    }
    if (board.size() < 6) return false;
    return FitHomography(board, image, H);
  }

  std::array<Eigen::Vector2d, 4> PredictCorners(const Eigen::Matrix3d& H, int id) const {
    const auto ids = target.TagCornerIds(id);
    std::array<Eigen::Vector2d, 4> out;
    for (int k = 0; k < 4; ++k) {
      const Eigen::Vector3d X = target.Point(ids[k]);
      out[k] = ApplyHomography(H, X.x(), X.y());
    }
    return out;
  }

  // Samples the tag's cells through its refined corners and counts data bits that differ from
  // the code of `id`, with the threshold halfway between the black border ring and the white gap
  // just outside the tag. Returns -1 when there is too little contrast to decide.
  int BitErrors(const cv::Mat& im, const Tag& tag, int id) const {
    const Eigen::Matrix3d H = CellsToImage(tag.refined);
    auto sample = [&](double cx, double cy) {
      const Eigen::Vector2d p = ApplyHomography(H, cx, cy);
      return BilinearSample(im, p.x(), p.y());
    };
    // Every cell's centre, once: the border ring gives the black level and the data cells the bits.
    constexpr int kCells = static_cast<int>(kTagCells);
    std::array<std::array<double, kCells>, kCells> cell;
    for (int y = 0; y < kCells; ++y)
      for (int x = 0; x < kCells; ++x) cell[y][x] = sample(x + 0.5, y + 0.5);
    // Black: the two-cell border ring, cells 0, 1, 8, 9 (centres, away from the corners).
    std::vector<double> black, white;
    for (int i = 2; i <= 7; ++i) {
      const double m = i + 0.5;
      for (int b : {0, 1, 8, 9}) {
        black.push_back(cell[b][i]);
        black.push_back(cell[i][b]);
      }
      // White: the gap, one and a half cells outside each side (the corner squares lie beyond
      // cells 0 and 10 along the sides, so stay within cells 2..7).
      for (double w : {-1.5, kTagCells + 1.5}) {
        white.push_back(sample(m, w));
        white.push_back(sample(w, m));
      }
    }
    auto median = [](std::vector<double> v) {
      std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
      return v[v.size() / 2];
    };
    const double b = median(black), w = median(white);
    if (w - b < 10.0) return -1;
    const double threshold = 0.5 * (b + w);
    int errors = 0;
    for (double v : black) errors += v > threshold;  // a white border cell is an error too
    // Data cells through AprilTag's decode sharpening, v + s (4 v - sum of the 4 neighbours) with
    // the detector's s: blur pulls a lone white cell among black ones (or the reverse) towards the
    // threshold once a cell is under about 2 px, and the Laplacian restores its contrast.
    const double s = td->decode_sharpening;
    const uint64_t code = family->codes[id];
    const int nbits = static_cast<int>(family->nbits);
    for (int i = 0; i < nbits; ++i) {
      const int x = static_cast<int>(family->bit_x[i]), y = static_cast<int>(family->bit_y[i]);
      const double v = cell[y][x] + s * (4.0 * cell[y][x] - cell[y - 1][x] - cell[y + 1][x] - cell[y][x - 1] -
                                         cell[y][x + 1]);
      const bool expected_white = (code >> (nbits - 1 - i)) & 1;
      errors += expected_white != (v > threshold);
    }

    return errors;
  }

  // Adds the tags of one AprilTag run to `tags` (ids not there yet): an id seen twice in the
  // run drops every copy, also one already accepted, and is never predicted (banned); tags at
  // the border are dropped and banned; the rest are refined.
  void Accept(const cv::Mat& im, const std::vector<Tag>& run, std::map<int, Tag>* tags,
              std::vector<bool>* banned, DetectionStats* st) const {
    std::map<int, int> count;
    for (const Tag& t : run) ++count[t.id];
    for (Tag t : run) {
      const int id = t.id;
      if ((*banned)[id]) continue;
      if (count[id] > 1) {
        st->duplicate_ids += count[id];
        (*banned)[id] = true;
        tags->erase(id);
        continue;
      }
      if (tags->count(id)) continue;
      // Only what refinement cannot work with is dropped here: a decimated quad's corners can be
      // a few px off, so Kalibr's margin is applied to the refined corners in Detect.
      if (CloserToBorder(t.raw, im.cols, im.rows, kMinRefineRoomPx)) {
        ++st->tags_at_border;
        (*banned)[id] = true;  // a tag cut by the border: never predict it either
        continue;
      }
      if (Refine(im, &t, st) == 0) continue;
      tags->emplace(id, t);
    }
  }

  // Pass 1: AprilTag on `input` (the frame, or its max-filtered copy with quads grown back by
  // `grow` px) at quad_decimate, then at each finer integer factor down to full resolution
  // while fewer than min_seed_tags tags (with those in `tags` before) survive refinement and
  // the neighbour check, or the last run's median tag is narrower than
  // full_resolution_below_px. Counting survivors, not AprilTag's tags, matters: two seeds that
  // condemn each other leave pass 2 nothing, and a finer run usually finds better ones.
  void Pass1(const cv::Mat& im, const cv::Mat& input, double grow, std::map<int, Tag>* tags,
             std::vector<bool>* banned, DetectionStats* st) {
    int ids_outside_grid = 0;
    for (double decimate = options.quad_decimate;; decimate = std::max(1.0, std::ceil(decimate) - 1.0)) {
      if (decimate != options.quad_decimate) ++st->finer_decimation_reruns;
      td->quad_decimate = static_cast<float>(decimate);
      DetectionStats run_stats;
      const std::vector<Tag> run = RunAprilTag(input, grow, &run_stats);
      // Every run sees the same frame: an id outside the grid found by several runs is one id.
      ids_outside_grid = std::max(ids_outside_grid, run_stats.ids_outside_grid);
      Accept(im, run, tags, banned, st);
      CheckConsistency(tags, st);
      if (decimate <= 1.0) break;
      std::vector<double> edges;
      for (const Tag& t : run) edges.push_back(t.EdgePx());
      std::sort(edges.begin(), edges.end());
      const bool small = edges.empty() || edges[edges.size() / 2] < options.full_resolution_below_px;
      if (static_cast<int>(tags->size()) >= options.min_seed_tags && !small) break;
    }
    st->ids_outside_grid += ids_outside_grid;
  }

  void CheckConsistency(std::map<int, Tag>* tags_ptr, DetectionStats* st) const {
    std::map<int, Tag>& tags = *tags_ptr;
    // Neighbour consistency: a misdecoded tag or a bad quad sits where its grid neighbours do
    // not put it. Every pair of adjacent tags (including diagonal neighbours) is checked both
    // ways with the homography through one tag's four corners; a tag is dropped when it
    // disagrees with more adjacent tags than it agrees with. Judging pairs, not homographies
    // pooled over neighbours, keeps one bad tag from condemning its good neighbours.
    {
      auto corner = [](const Tag& t, int k) { return t.valid[k] ? t.refined[k] : t.raw[k]; };
      std::map<int, Eigen::Matrix3d> own;
      for (const auto& [id, t] : tags) {
        std::vector<Eigen::Vector2d> board, image;
        const auto ids = target.TagCornerIds(id);
        for (int k = 0; k < 4; ++k) {
          const Eigen::Vector3d X = target.Point(ids[k]);
          board.emplace_back(X.x(), X.y());
          image.emplace_back(corner(t, k).x(), corner(t, k).y());
        }
        Eigen::Matrix3d h;
        if (FitHomography(board, image, &h)) own[id] = h;
      }
      auto agrees = [&](int a, int b) {  // a's homography predicts b
        if (!own.count(a)) return true;
        const auto pred = PredictCorners(own.at(a), b);
        const Tag& tb = tags.at(b);
        double err = 0;
        for (int k = 0; k < 4; ++k) err = std::max(err, (pred[k] - corner(tb, k)).norm());
        return err <= options.max_neighbour_error * tb.EdgePx();
      };
      std::vector<int> drop;
      for (const auto& [id, t] : tags) {
        const int row = id / target.tag_cols, col = id % target.tag_cols;
        int agree = 0, disagree = 0;
        for (const auto& [other, u] : tags) {
          const int r = other / target.tag_cols, c = other % target.tag_cols;
          if (other == id || std::max(std::abs(r - row), std::abs(c - col)) > 1) continue;
          (agrees(id, other) && agrees(other, id)) ? ++agree : ++disagree;
        }
        if (disagree > agree) drop.push_back(id);
      }
      for (int id : drop) {
        tags.erase(id);
        ++st->tags_inconsistent;
      }
    }
  }

  // Pass 2; returns how many tags were predicted well inside the frame in the last round but
  // could not be confirmed there.
  int Pass2(const cv::Mat& im, std::map<int, Tag>* tags_ptr, const std::vector<bool>& banned,
            DetectionStats* st) const {
    std::map<int, Tag>& tags = *tags_ptr;
    int misses = 0;
    // Rounds of prediction from the tags known so far, until nothing new is found.
    for (int round = 0; round < target.NumTags(); ++round) {
      std::vector<Tag> added;
      misses = 0;
      for (int id = 0; id < target.NumTags(); ++id) {
        if (banned[id] || tags.count(id)) continue;
        Eigen::Matrix3d H;
        if (!LocalHomography(tags, id, 1, true, &H) && !LocalHomography(tags, id, 2, true, &H)) continue;
        Tag t;
        t.id = id;
        t.predicted = true;
        t.raw = PredictCorners(H, id);
        if (t.EdgePx() < options.min_tag_px) continue;
        if (NearBorder(t, im.cols, im.rows, kMinRefineRoomPx)) continue;
        const bool well_inside = !NearBorder(t, im.cols, im.rows, 0.5 * t.EdgePx());
        DetectionStats local;
        int valid = Refine(im, &t, &local);
        if (valid == 2 || valid == 3) {
          // Re-predict the corners that failed from a homography that adds this tag's refined
          // corners to its neighbours' (the far corner of a tag is the worst extrapolated).
          std::map<int, Tag> with = tags;
          with.emplace(id, t);
          Eigen::Matrix3d H2;
          if (LocalHomographyAround(with, id, &H2)) {
            const auto again = PredictCorners(H2, id);
            Tag retry = t;
            for (int k = 0; k < 4; ++k) retry.raw[k] = t.valid[k] ? t.refined[k] : again[k];
            if (Refine(im, &retry, &local) == 4) {
              t = retry;
              valid = 4;
            }
          }
        }
        const bool ok = valid == 4 &&  // a predicted tag must show all four corners
                        [&] {
                          const int errors = BitErrors(im, t, id);
                          return errors >= 0 && errors <= options.max_bit_errors_predicted;
                        }();
        if (ok) {
          added.push_back(t);
        } else if (well_inside) {
          ++misses;
        }
      }
      if (added.empty()) break;
      for (const Tag& t : added) tags.emplace(t.id, t);
      st->tags_second_pass += static_cast<int>(added.size());
    }
    return misses;
  }

  // Corners of AprilTag's tags that failed refinement (a raw quad corner further off than the
  // refinement may move) get a second try from where this tag's other corners and its
  // neighbours put them, with the limits of a predicted corner.
  void RepairCorners(const cv::Mat& im, std::map<int, Tag>* tags) const {
    for (auto& [id, t] : *tags) {
      if (t.NumValid() == 4 || t.predicted) continue;
      Eigen::Matrix3d H;
      if (!LocalHomographyAround(*tags, id, &H)) continue;
      const auto again = PredictCorners(H, id);
      Tag retry = t;
      retry.predicted = true;
      for (int k = 0; k < 4; ++k) retry.raw[k] = t.valid[k] ? t.refined[k] : again[k];
      DetectionStats local;
      Refine(im, &retry, &local);
      for (int k = 0; k < 4; ++k) {
        if (t.valid[k] || !retry.valid[k]) continue;
        t.refined[k] = retry.refined[k];
        t.valid[k] = true;
      }
    }
  }

  FrameDetection Detect(const GreyView& view) {
    FrameDetection out;
    if (view.data == nullptr || view.width <= 0 || view.height <= 0)
      throw std::invalid_argument("AprilGridDetector::Detect: empty image");
    const cv::Mat im(view.height, view.width, CV_8UC1, const_cast<uint8_t*>(view.data), view.stride);
    DetectionStats& st = out.stats;
    std::vector<bool> banned(target.NumTags(), false);
    std::map<int, Tag> tags;
    td->qtp.min_white_black_diff = FlatLevels(im, options.flat_contrast_fraction);

    // Pass 1 on the frame as it is, pass 2 from what it found.
    Pass1(im, im, 0.0, &tags, &banned, &st);
    int misses = 0;
    if (options.predict_missing && !tags.empty()) misses = Pass2(im, &tags, banned, &st);

    // Pass 1 again on the max-filtered frame when tags are likely missing: too few found, or
    // tags predicted in view that could not be confirmed. (The filter cuts the bridges between
    // tag corners and squares, but on small tags it also erodes one-bit black cells, so it is
    // the second choice, not the first.)
    if (options.max_filter && (static_cast<int>(tags.size()) < min_tags || misses > 0)) {
      ++st.max_filter_reruns;
      cv::dilate(im, filtered, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(3, 3)));
      // The tags found so far are seeds too: finer reruns only when they are too few.
      Pass1(im, filtered, 1.0, &tags, &banned, &st);
      if (options.predict_missing && !tags.empty()) Pass2(im, &tags, banned, &st);
    }
    RepairCorners(im, &tags);
    // Kalibr's border margin, judged on the refined corners (see Accept).
    for (auto it = tags.begin(); it != tags.end();) {
      const Tag& t = it->second;
      std::array<Eigen::Vector2d, 4> best;  // a corner that failed refinement is still a corner
      for (int k = 0; k < 4; ++k) best[k] = t.valid[k] ? t.refined[k] : t.raw[k];
      if (!CloserToBorder(best, im.cols, im.rows, options.border_margin_px)) {
        ++it;
        continue;
      }
      if (t.predicted) --st.tags_second_pass;
      ++st.tags_at_border;
      it = tags.erase(it);
    }
    st.tags_first_pass = static_cast<int>(tags.size()) - st.tags_second_pass;

    out.num_tags = static_cast<int>(tags.size());
    if (out.num_tags == 0) {
      out.status = FrameStatus::kNoTarget;
      out.message = "no tag of the grid found";
      return out;
    }
    if (out.num_tags < min_tags) {
      out.status = FrameStatus::kTooFewTags;
      out.message =
          std::to_string(out.num_tags) + " tags, fewer than the minimum " + std::to_string(min_tags);
      return out;
    }
    std::vector<std::pair<int, Eigen::Vector2d>> corners;
    for (const auto& [id, t] : tags) {
      const auto ids = target.TagCornerIds(id);
      for (int k = 0; k < 4; ++k)
        if (t.valid[k]) corners.emplace_back(ids[k], t.refined[k]);
    }
    std::sort(corners.begin(), corners.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    for (const auto& [cid, p] : corners) {
      out.corner_ids.push_back(cid);
      out.corners.push_back(p);
    }
    out.status = FrameStatus::kOk;
    return out;
  }
};

AprilGridDetector::AprilGridDetector(const io::TargetConfig& target, const AprilGridOptions& options) {
  if (target.type != io::TargetConfig::Type::kAprilGrid)
    throw std::invalid_argument("AprilGridDetector: the target is not an aprilgrid");
  target.Check();
  options.Check();
  if (target.NumTags() > 587)
    throw std::invalid_argument("AprilGridDetector: tag36h11 has 587 codes; the grid needs " +
                                std::to_string(target.NumTags()));
  impl_ = std::make_unique<Impl>(target, options);
}

AprilGridDetector::~AprilGridDetector() = default;

FrameDetection AprilGridDetector::Detect(const GreyView& image) { return impl_->Detect(image); }

int AprilGridDetector::DetectRawTagsOnly(const GreyView& view) {
  const cv::Mat im(view.height, view.width, CV_8UC1, const_cast<uint8_t*>(view.data), view.stride);
  impl_->td->quad_decimate = 1.0f;
  impl_->td->qtp.min_white_black_diff = kAprilTagFlatLevels;
  return static_cast<int>(impl_->RunAprilTag(im, 0.0, nullptr).size());
}

int AprilGridDetector::min_tags() const { return impl_->min_tags; }

}  // namespace eurocalib::targets
