// What a target detector returns for one frame (data_specs/detections_csv.md, detect_report.md).
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

namespace eurocalib::targets {

enum class FrameStatus {
  kOk,              // target found; corners returned
  kNoTarget,        // nothing of the target was found
  kTooFewTags,      // AprilGrid: fewer tags than the minimum; counted, no corners returned
  kAmbiguous,       // checkerboard found but its orientation could not be resolved; dropped
  kLabelsUnproven,  // checkerboard found but its square colours contradict the labelling; dropped
  kMissing,         // image file missing
  kUnreadable,      // image file undecodable or truncated
};
const char* FrameStatusName(FrameStatus status);

// Counters of what the safeguards removed, summed over frames in the report.
struct DetectionStats {
  int tags_first_pass = 0;          // AprilGrid: tags AprilTag decoded (ids inside the grid)
  int tags_second_pass = 0;         // AprilGrid: tags recovered from the prediction pass
  int ids_outside_grid = 0;         // decoded tags whose id the grid does not have
  int duplicate_ids = 0;            // ids seen more than once in a frame (all copies dropped)
  int tags_at_border = 0;           // tags dropped for touching the image border
  int tags_inconsistent = 0;        // tags dropped for disagreeing with their neighbours
  int corners_moved_too_far = 0;    // corners dropped because refinement moved them too far
  int corners_not_junction = 0;     // corners dropped because no X-junction was found there
  int finer_decimation_reruns = 0;  // AprilGrid: AprilTag runs redone at a finer decimation (too few seeds)
  int max_filter_reruns = 0;        // AprilGrid: frames that needed AprilTag on the max-filtered frame
  DetectionStats& operator+=(const DetectionStats& o);
};

struct FrameDetection {
  FrameStatus status = FrameStatus::kNoTarget;
  std::string message;                   // why, for non-ok frames
  int num_tags = 0;                      // AprilGrid tags kept (0 for checkerboards)
  std::vector<int> corner_ids;           // ascending
  std::vector<Eigen::Vector2d> corners;  // px, centre of the top-left pixel at (0, 0)
  DetectionStats stats;
};

}  // namespace eurocalib::targets
