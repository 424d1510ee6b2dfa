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

}  // namespace armcal::testing
