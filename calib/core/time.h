// Time is int64 nanoseconds end to end (data_specs/conventions.md). Maths happens in double
// seconds relative to a reference t0, never on absolute stamps (1.4e18 ns exceeds the 53-bit
// mantissa of a double).
#pragma once

#include <cmath>
#include <cstdint>

namespace eurocalib {

using TimestampNs = std::int64_t;

inline double SecondsSince(TimestampNs t, TimestampNs t0) { return static_cast<double>(t - t0) * 1e-9; }
inline TimestampNs NsFromSeconds(double seconds_since_t0, TimestampNs t0) {
  return t0 + static_cast<TimestampNs>(std::llround(seconds_since_t0 * 1e9));
}

}  // namespace eurocalib
