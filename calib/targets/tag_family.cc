#include "calib/targets/tag_family.h"

#include <array>
#include <mutex>
#include <stdexcept>

#include <apriltag/common/zarray.h>

namespace eurocalib::targets {

apriltag_family_t* SharedKalibrFamily(int bits_corrected) {
  if (bits_corrected < 0 || bits_corrected > 3)
    throw std::invalid_argument("SharedKalibrFamily: bits_corrected must be in [0, 3]");
  static std::mutex mutex;
  // Never destroyed: detectors held by Python objects may be destroyed after static objects.
  static std::array<KalibrTagFamily*, 4> families{};
  const std::lock_guard<std::mutex> lock(mutex);
  KalibrTagFamily*& f = families[bits_corrected];
  if (f == nullptr) {
    auto* family = new KalibrTagFamily;
    // AprilTag builds the quick-decode table when a family is first added to a detector.
    apriltag_detector_t* builder = apriltag_detector_create();
    apriltag_detector_add_family_bits(builder, family->get(), bits_corrected);
    DetachSharedFamily(builder);
    apriltag_detector_destroy(builder);
    f = family;
  }
  return f->get();
}

void AttachSharedFamily(apriltag_detector_t* td, int bits_corrected) {
  // The table exists, so AprilTag only records the family.
  apriltag_detector_add_family_bits(td, SharedKalibrFamily(bits_corrected), bits_corrected);
}

void DetachSharedFamily(apriltag_detector_t* td) { zarray_clear(td->tag_families); }

}  // namespace eurocalib::targets
