// Internal: the tag36h11 family for Kalibr's AprilGrid tags, whose black border is two cells
// wide instead of one (field notes): the detected black square is 10 cells across
// (width_at_border), 12 with the white ring (total_width), and every data cell sits one cell
// further in (bit_x, bit_y + 1). Codes are tag36h11's.
#pragma once

#include <apriltag/apriltag.h>
#include <apriltag/tag36h11.h>

namespace eurocalib::targets {

class KalibrTagFamily {
 public:
  KalibrTagFamily() : fam_(tag36h11_create()) {
    fam_->width_at_border = 10;
    fam_->total_width = 12;
    for (uint32_t i = 0; i < fam_->nbits; ++i) {
      fam_->bit_x[i] += 1;
      fam_->bit_y[i] += 1;
    }
  }
  ~KalibrTagFamily() { tag36h11_destroy(fam_); }
  KalibrTagFamily(const KalibrTagFamily&) = delete;
  KalibrTagFamily& operator=(const KalibrTagFamily&) = delete;
  apriltag_family_t* get() const { return fam_; }

 private:
  apriltag_family_t* fam_;
};

// The family with AprilTag's quick-decode table for `bits_corrected` (0..3) built, one per
// process and value: the table (about 400k entries for 2 bits) took 30 ms per detector, paid
// again for every thread's detector. It is read-only once built, so detectors on any threads
// share it; add it with AttachSharedFamily and take it off with DetachSharedFamily before
// apriltag_detector_destroy, which would otherwise free the table.
apriltag_family_t* SharedKalibrFamily(int bits_corrected);
void AttachSharedFamily(apriltag_detector_t* td, int bits_corrected);
void DetachSharedFamily(apriltag_detector_t* td);

}  // namespace eurocalib::targets
