// Probe positions of many poses at once: ProbePosition() of
// forward_kinematics.h for each row of a row-major array of joint readings,
// with the same results bit for bit.
//
// Thread safety: a BatchKinematics is immutable after construction; any
// number of threads may call its const methods at once.
//
//   armcal::BatchKinematics fk(model);
//   std::vector<double> joints(n * model.num_joints());    // radians, row-major
//   std::vector<double> tips(n * 3);                        // mm, row-major
//   fk.ProbePositions(joints.data(), n, tips.data());
#pragma once

#include <cstddef>

#include "armcal/kinematics/arm_model.h"

namespace armcal {

class BatchKinematics {
 public:
  explicit BatchKinematics(const ArmModel& model) : model_(model) {}

  int num_joints() const { return model_.num_joints(); }

  /// joints_rad: num_poses × N readings (row-major); positions_mm: num_poses
  /// × 3 (row-major), written.
  void ProbePositions(const double* joints_rad, size_t num_poses, double* positions_mm) const;

 private:
  ArmModel model_;
};

}  // namespace armcal
