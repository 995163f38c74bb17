#include "calib/targets/detection.h"

namespace eurocalib::targets {

const char* FrameStatusName(FrameStatus status) {
  switch (status) {
    case FrameStatus::kOk:
      return "ok";
    case FrameStatus::kNoTarget:
      return "no_target";
    case FrameStatus::kTooFewTags:
      return "too_few_tags";
    case FrameStatus::kAmbiguous:
      return "ambiguous_orientation";
    case FrameStatus::kLabelsUnproven:
      return "labels_unproven";
    case FrameStatus::kMissing:
      return "missing";
    case FrameStatus::kUnreadable:
      return "unreadable";
  }
  return "unknown";
}

DetectionStats& DetectionStats::operator+=(const DetectionStats& o) {
  tags_first_pass += o.tags_first_pass;
  tags_second_pass += o.tags_second_pass;
  ids_outside_grid += o.ids_outside_grid;
  duplicate_ids += o.duplicate_ids;
  tags_at_border += o.tags_at_border;
  tags_inconsistent += o.tags_inconsistent;
  corners_moved_too_far += o.corners_moved_too_far;
  corners_not_junction += o.corners_not_junction;
  finer_decimation_reruns += o.finer_decimation_reruns;
  max_filter_reruns += o.max_filter_reruns;
  return *this;
}

}  // namespace eurocalib::targets
