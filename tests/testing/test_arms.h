// Arms and helpers shared by the tests.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <string>

#include "armcal/kinematics/arm_model.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/sim/random.h"

namespace armcal::testing {

inline std::string SourcePath(const std::string& relative) {
  return std::string(ARMCAL_SOURCE_DIR) + "/" + relative;
}
inline std::string BinaryPath(const std::string& relative) {
  return std::string(ARMCAL_BINARY_DIR) + "/" + relative;
}

/// An arm with random DH values (lengths up to 500 mm, any angle).
inline ArmModel RandomArm(int joints, sim::Rng* rng) {
  ArmModel arm;
  arm.name = "random-" + std::to_string(joints);
  for (int i = 0; i < joints; ++i) {
    arm.links.push_back({rng->Uniform(-kPi, kPi), rng->Uniform(-500, 500), rng->Uniform(-500, 500),
                         rng->Uniform(-kPi, kPi)});
  }
  arm.probe = {rng->Uniform(-20, 20), rng->Uniform(-20, 20), rng->Uniform(50, 150)};
  return arm;
}

/// The nominal arm with every length moved by up to ±length_mm and every
/// angle by up to ±angle_deg (uniform), in canonical order.
inline ArmModel Perturbed(const ArmModel& nominal, double length_mm, double angle_deg,
                          sim::Rng* rng) {
  ArmModel truth = nominal;
  for (const ParameterId& id : KinematicParameters(nominal, false)) {
    const double step = IsAngle(id.kind) ? DegToRad(angle_deg) : length_mm;
    SetParameter(&truth, id, GetParameter(truth, id) + rng->Uniform(-step, step));
  }
  return truth;
}

/// RandomArm in `convention`, with beta (random, up to ±40°) on every link
/// that may carry it when `beta` is set (not the last link of a dh arm).
inline ArmModel RandomArmWithForm(int joints, sim::Rng* rng, DhConvention convention, bool beta) {
  ArmModel arm = RandomArm(joints, rng);
  arm.convention = convention;
  for (int i = 0; i < joints && beta; ++i) {
    if (convention == DhConvention::kStandard && i + 1 == joints) break;
    arm.links[i].has_beta = true;
    arm.links[i].beta = rng->Uniform(-0.7, 0.7);
  }
  return arm;
}

/// The same arm in Craig's modified convention: a dh link i's Tx(a)·Rx(alpha)
/// ·Ry(beta) becomes row i + 1's Rx(alpha)·Ry(beta)·Tx(a·cos beta) and
/// Tz(a·sin beta) moves into row i + 1's d; row 1 is {0, 0, theta_1, d_1};
/// the last link's Tx(a)·Rx(alpha) goes into the probe offset.
inline ArmModel ToModifiedDh(const ArmModel& dh) {
  ArmModel mdh = dh;
  mdh.convention = DhConvention::kModified;
  const int n = dh.num_joints();
  for (int i = 0; i < n; ++i) {
    DhLink& row = mdh.links[i];
    row = DhLink{};
    row.theta = dh.links[i].theta;
    row.d = dh.links[i].d;
    if (i > 0) {
      const DhLink& prev = dh.links[i - 1];
      row.alpha = prev.alpha;
      row.a = prev.a * std::cos(prev.beta);
      row.d += prev.a * std::sin(prev.beta);
      row.beta = prev.beta;
      row.has_beta = prev.has_beta;
    }
  }
  const DhLink& last = dh.links[n - 1];
  const double ca = std::cos(last.alpha), sa = std::sin(last.alpha);
  mdh.probe = {last.a + dh.probe.x, ca * dh.probe.y - sa * dh.probe.l,
               sa * dh.probe.y + ca * dh.probe.l};
  mdh.fixed.clear();
  return mdh;
}

/// A 7-joint AACMM-like arm (roll/hinge alternating, roll last, with the
/// probe off the last axis).
inline ArmModel SevenJointArm() {
  ArmModel arm;
  arm.name = "seven-joint";
  const double r = DegToRad(90.0);
  arm.links = {{0, 400, 0, -r}, {0, 0, 60, r}, {0, 700, 0, -r}, {0, 0, 60, r},
               {0, 550, 0, -r}, {0, 0, 40, r}, {0, 120, 20, -r}};
  arm.probe = {0, 0, 110};
  for (int j = 0; j < 7; ++j) {
    const double lim = DegToRad(j % 2 == 0 ? 180.0 : 130.0);
    arm.joint_limits.push_back({-lim, lim});
  }
  return arm;
}

/// A 3-joint mdh arm whose axes 2 and 3 are parallel and whose axis 3
/// carries only the probe, on it: joint 3 moves nothing, and no data can
/// tell axis 3's tilt (a beta on row 3 is coupled).
inline ArmModel ProbeOnAxisArm() {
  ArmModel arm;
  arm.name = "probe-on-axis-3";
  arm.convention = DhConvention::kModified;
  arm.links = {{DegToRad(2.0), 0, 164.4, DegToRad(90.0)},
               {DegToRad(20.0), -164.6, 0, DegToRad(-90.0)},
               {DegToRad(28.0), -129.9, -249.1, 0}};
  arm.probe = {0, 0, 57.95};
  return arm;
}

}  // namespace armcal::testing
