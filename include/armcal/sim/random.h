// A reproducible random source: the same seed gives the same numbers with
// every compiler and standard library.
//
// std::mt19937_64 is fully specified by the standard; the std:: distributions
// are not, so the transforms are our own:
//   Uniform()  = (next() >> 11) · 2^-53                      ∈ [0, 1)
//   Normal()   = Box–Muller: √(−2 ln(1 − u1)) · cos(2π u2),  one draw per call
//
//   armcal::sim::Rng rng(42);
//   double noise = 0.05 * rng.Normal();
//
// Thread safety: an Rng is mutable state; use one per thread.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <random>

#include "armcal/kinematics/arm_model.h"

namespace armcal::sim {

class Rng {
 public:
  explicit Rng(uint64_t seed) : engine_(seed) {}

  /// Uniform in [0, 1) with 53 random bits.
  double Uniform();
  /// Uniform in [lo, hi).
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  /// Standard normal (mean 0, standard deviation 1).
  double Normal();

 private:
  std::mt19937_64 engine_;
};

/// Joint readings (rad), each uniform within its limit (LimitOf): a random
/// pose, or a start for inverse kinematics. Draws one Uniform per joint, in
/// joint order.
Eigen::VectorXd RandomJointReadings(const ArmModel& model, Rng* rng);

}  // namespace armcal::sim
