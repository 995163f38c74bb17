// Kalibr AprilGrid detection: AprilTag 3 with a tag36h11 family for Kalibr's 2-bit black border,
// a prediction pass for the tags AprilTag misses, and subpixel X-junction corners.
//
// Why more than AprilTag: the printed grid has a black square in every gap crossing that
// touches four tag corners, so the white ring a quad detector needs around each tag is broken,
// and blurred or small tags merge with the squares into one blob. Pass 1 runs AprilTag on the
// frame. Pass 2 predicts each missing tag from a homography fitted to the refined corners of
// found tags nearby, refines its four corners as X-junctions and accepts it only if its 36 data
// bits, sampled through the refined corners, match the code of the id expected there (at most
// `max_bit_errors_predicted` errors; codes of tag36h11 differ in at least 11 bits), so pass 2
// cannot invent a wrong id. When pass 1 found too few tags, or pass 2 could not confirm a tag it
// predicted well inside the frame, pass 1 is repeated on a copy of the frame whose white regions
// are grown by a 3x3 max filter (which cuts the dark bridges between tag corners and squares;
// the quads are grown back by the same pixel), followed by pass 2 again. The filter is the
// second choice because on small tags it also erodes one-bit black cells and spoils decoding.
//
// Safeguards (after Kalibr): corners moved too far by refinement or not at an X-junction are
// dropped; tags touching the image border are dropped; an id seen twice drops all its copies;
// ids the grid does not have are ignored; a pass-1 tag that disagrees with more adjacent tags
// than it agrees with is dropped (pass 2 may find it again only where its neighbours put it);
// a frame with fewer than `min_tags` tags returns no corners.
#pragma once

#include <memory>

#include "calib/io/target_yaml.h"
#include "calib/targets/detection.h"
#include "calib/targets/image.h"

namespace eurocalib::targets {

struct AprilGridOptions {
  // Repeat pass 1 on a 3x3 max-filtered copy of the frame when tags are likely missing (above).
  bool max_filter = true;
  // Pass 2: predict and verify missing tags from found neighbours.
  bool predict_missing = true;
  // AprilTag: quad detection on an image decimated by this factor (1 = full resolution; on
  // 752x480 frames 2 is about 5x and 3 about 10x faster than 1). Decoding and refinement always
  // use the full-resolution frame, and pass 2 recovers from a few seeds the tags decimation
  // lost, so AprilTag is run again at the next finer integer factor (3 -> 2 -> 1) only while the
  // frame has fewer than min_seed_tags grid tags or the median tag of the last run is narrower
  // than full_resolution_below_px [px]. Finer is not always better: at full resolution the
  // corner squares stay bridged to the tag corners more often than after decimation.
  double quad_decimate = 3.0;
  int min_seed_tags = 2;
  // AprilTag leaves out of its quads, as flat, pixels whose neighbourhood (36 px at decimation 3)
  // spans fewer grey levels than this fraction of the frame's contrast (5th to 95th percentile),
  // 5 to 20 levels; 0 = AprilTag's fixed 5, which sensor noise exceeds, so that flat regions
  // break into specks it spends two thirds of its time on (see the .cc).
  double flat_contrast_fraction = 0.12;
  double full_resolution_below_px = 0.0;
  // Bit errors corrected when decoding (AprilTag's bits_corrected, and pass 2's acceptance).
  int max_hamming = 2;
  // Pass 2: a first refinement pass with a window of this many bits for predicted corners
  // (0 = none: the normal window of 1.2 bits only).
  double coarse_window_bits = 0.0;
  // Pass 2 accepts a predicted tag with at most this many wrong cells among its 36 data bits
  // (the id is fixed by the grid position, and a different tag would differ in >= 11 bits;
  // a random pattern matches within 4 bits with probability ~1e-6, and must also show a
  // black two-cell border and four X-junctions).
  int max_bit_errors_predicted = 4;
  // Frames with fewer tags return no corners; < 0 means Kalibr's max(tagRows, tagCols) + 1.
  int min_tags = -1;
  // Tags with a corner closer than this to the image border are dropped [px] (Kalibr: 4).
  double border_margin_px = 4.0;
  // Refinement may move a corner by at most max(max_refine_shift_px, max_refine_shift_bits *
  // bit size) [px]. Kalibr uses sqrt(1.5) px on full-resolution quads; quads found on a
  // decimated frame (and blurred corners merged with the corner squares) are off by up to a
  // decimated pixel or more, which would leave frames with a few seeds of two corners each and
  // nothing to predict from. The relative part is the limit of predicted corners (1.5 bits): the
  // nearest other structures a refinement could end on are 2.8 bits away or fail the
  // X-junction check, and the tag's id is already decoded.
  double max_refine_shift_px = 1.2247;
  double max_refine_shift_bits = 1.5;
  // Neighbour check: tag A agrees with an adjacent tag B when the homography through A's four
  // corners puts B's corners within this fraction of B's edge length (both ways). A misdecoded
  // tag is off by a tag pitch (1.3 edges); lens distortion over one pitch stays well below 0.5.
  double max_neighbour_error = 0.5;
  // Tags smaller than this edge length [px] are not predicted in pass 2.
  double min_tag_px = 8.0;
  void Check() const;  // throws std::invalid_argument
};

class AprilGridDetector {
 public:
  // Throws std::invalid_argument unless target is an AprilGrid and options are valid.
  AprilGridDetector(const io::TargetConfig& target, const AprilGridOptions& options = {});
  ~AprilGridDetector();
  AprilGridDetector(const AprilGridDetector&) = delete;
  AprilGridDetector& operator=(const AprilGridDetector&) = delete;

  // Not thread-safe (AprilTag's detector holds per-call state): use one detector per thread.
  FrameDetection Detect(const GreyView& image);

  // Raw AprilTag 3 with the 2-bit-border family on the unmodified frame, no refinement and no
  // second pass: the baseline of bench/bench_detect.py. Returns the number of grid tags.
  int DetectRawTagsOnly(const GreyView& image);

  int min_tags() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace eurocalib::targets
