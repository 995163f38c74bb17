// Physical constants and unit factors used across the core (data_specs/conventions.md).
#pragma once

#include <cmath>

namespace eurocalib {

// Magnitude of gravity, m/s^2, held fixed by the solvers unless a caller passes another value.
// Kalibr's value, so that our T_BS and biases match Kalibr's on the same data; synth writes the
// value it simulated with into truth.yaml and tests pass that on.
constexpr double kDefaultGravityMagnitude = 9.80655;

constexpr double kDegPerRad = 180.0 / M_PI;
constexpr double kRadPerDeg = M_PI / 180.0;

}  // namespace eurocalib
