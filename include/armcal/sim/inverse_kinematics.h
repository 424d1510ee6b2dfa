// Inverse kinematics of the probe position: joint readings that put the probe
// tip on a target point, by Levenberg–Marquardt in Ceres with the joint limits
// as bounds. Arms have more joints than the three position equations, so the
// answer depends on the start; random starts give diverse articulations of
// the same point (what a seat calibration needs).
//
// Thread safety: pure functions; the Rng passed must not be shared.
//
//   sim::Rng rng(1);
//   auto q = sim::ReachPoint(model, target_mm, &rng);   // radians, or nullopt
#pragma once

#include <Eigen/Core>
#include <optional>
#include <vector>

#include "armcal/kinematics/arm_model.h"
#include "armcal/sim/random.h"

namespace armcal::sim {

/// Joint readings (rad) within the limits with |FK(q) − target| below
/// tolerance_mm, solved from `start`; nullopt when it does not converge.
std::optional<std::vector<double>> SolveInverseKinematics(const ArmModel& model,
                                                          const Eigen::Vector3d& target_mm,
                                                          const std::vector<double>& start,
                                                          double tolerance_mm = 1e-9);

/// SolveInverseKinematics from up to `attempts` random starts within the
/// limits; the first that converges.
std::optional<std::vector<double>> ReachPoint(const ArmModel& model,
                                              const Eigen::Vector3d& target_mm, Rng* rng,
                                              int attempts = 20);

}  // namespace armcal::sim
