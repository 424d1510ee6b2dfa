// Inverse kinematics of the probe position: joint readings that put the probe
// tip on a target point, by Levenberg–Marquardt in Ceres. Arms have more
// joints than the three position equations, so the answer depends on the
// start; random starts give diverse articulations of the same point (what a
// seat calibration needs).
//
// The joint limits are met in one of two ways (JointLimitHandling). By
// default the solve is free and each reading is then brought into its limits
// by whole turns: LM converges quadratically, and the articulation lies inside
// the limits. With the limits as bounds of the solve, LM also finds
// articulations that need a joint at its limit, but Ceres projects each step
// onto the bounds, so along an active bound it converges only linearly (the
// residual halves per iteration). For the seed arm's shipped seats: 15
// iterations per solve free, of which 2 in 3 turn into the limits; 41 per
// reached seat bounded, where a hinge often ends at its limit.
//
// The free solve holds a joint whose limits are at most kNarrowJointLimitsDeg
// wide at its start reading: a free solve seldom lands in so narrow a window.
// With the seed arm's joint 2 within [0°, 2°], armcal_plan --seats then
// reaches all of its 5,000 candidate touches in 0.9 s; moving the joint, it
// left 1,449 out after 40 starts each, in 11 s.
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

/// Limits at most this wide (deg) hold their joint in a free solve.
constexpr double kNarrowJointLimitsDeg = 20.0;

enum class JointLimitHandling {
  kTurnsAfterSolve,  ///< free solve, then each reading into its limits by whole turns
  kBounds,           ///< the limits bound the solve
};

/// Joint readings (rad) within the limits with |FK(q) − target| ≤
/// tolerance_mm, solved from `start`; nullopt when the solve does not reach
/// the target or (kTurnsAfterSolve) a reading cannot be turned into its limits,
/// and before any solve for a start not of the model's joint count, a target
/// not within ±1e6 mm, or a model that is not ArmModel::IsValid.
/// kTurnsAfterSolve keeps the start's reading of a joint with narrow limits.
std::optional<std::vector<double>> SolveInverseKinematics(
    const ArmModel& model, const Eigen::Vector3d& target_mm, const std::vector<double>& start,
    JointLimitHandling limits = JointLimitHandling::kTurnsAfterSolve, double tolerance_mm = 1e-9);

/// SolveInverseKinematics from up to `attempts` random starts within the
/// limits, the first that reaches the target. With kTurnsAfterSolve, when none
/// does, up to `attempts` more starts with the limits as bounds (a target that
/// only articulations at a limit reach). kBounds alone is the solve that
/// armcal_simulate's seat touches have always used: the shipped seat data
/// regenerate byte for byte.
std::optional<std::vector<double>> ReachPoint(
    const ArmModel& model, const Eigen::Vector3d& target_mm, Rng* rng, int attempts = 20,
    JointLimitHandling limits = JointLimitHandling::kTurnsAfterSolve);

}  // namespace armcal::sim
