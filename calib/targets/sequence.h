// Detection over a camera stream: frames read and detected in parallel, results in frame order.
//
// Memory stays flat in the number of frames: each worker holds one image at a time, and at most
// `jobs * 4` finished frames wait to be handed over in order. Every frame is detected by the
// same deterministic code whatever thread runs it, so results are identical for any `jobs`.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "calib/core/time.h"
#include "calib/io/csv.h"
#include "calib/io/target_yaml.h"
#include "calib/targets/aprilgrid_detector.h"
#include "calib/targets/checkerboard_detector.h"
#include "calib/targets/detection.h"

namespace eurocalib::targets {

struct SequenceOptions {
  int jobs = 0;  // worker threads; 0 = all cores
  AprilGridOptions aprilgrid;
  CheckerboardOptions checkerboard;
  void Check() const;
};

struct FrameReport {
  TimestampNs t_ns = 0;
  std::string path;
  FrameStatus status = FrameStatus::kNoTarget;
  std::string message;
  int num_tags = 0;
  int num_corners = 0;
  int width = 0, height = 0;
  double seconds = 0;  // reading + detection, on the worker
  DetectionStats stats;
};

struct SequenceResult {
  io::Detections detections;        // rows of kOk frames, sorted by (t_ns, corner_id)
  std::vector<FrameReport> frames;  // one per input frame, in input order
  double wall_seconds = 0;
  int jobs = 0;
  bool cancelled = false;  // progress returned false; frames holds what was done
};

// One detector for either target type (one per thread).
class TargetDetector {
 public:
  TargetDetector(const io::TargetConfig& target, const SequenceOptions& options);
  ~TargetDetector();
  FrameDetection Detect(const GreyView& image);

 private:
  std::unique_ptr<AprilGridDetector> april_;
  std::unique_ptr<CheckerboardDetector> checker_;
};

// Detects the target in every image. `progress(done, total)` is called on the calling thread
// after each frame in order; returning false cancels the run. Throws std::invalid_argument on
// bad arguments; a missing or unreadable image is a FrameReport, never an exception.
SequenceResult DetectSequence(const std::vector<std::string>& image_paths,
                              const std::vector<TimestampNs>& t_ns, const io::TargetConfig& target,
                              const SequenceOptions& options,
                              const std::function<bool(int, int)>& progress = nullptr);

}  // namespace eurocalib::targets
