// Private to the library: the check, at the public functions that take
// observations, that every pose has the model's count of joint readings.
// The kinematics read that many readings through a pointer, so another
// count is a caller's mistake that would read beyond the vector; Calibrate
// and Evaluate validate their data first (ValidateObservations), and the
// readers never make such a pose.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

#include "armcal/kinematics/arm_model.h"

namespace armcal::internal {

// Throws std::invalid_argument naming `function` and the first such pose.
template <typename Pose>
void RequireJointCounts(const std::vector<Pose>& poses, const ArmModel& model,
                        const char* function) {
  for (size_t k = 0; k < poses.size(); ++k) {
    if (poses[k].joints_rad.size() != model.num_joints()) {
      throw std::invalid_argument(std::string(function) + ": pose " + std::to_string(k + 1) +
                                  " has " + std::to_string(poses[k].joints_rad.size()) +
                                  " joint readings, the model " +
                                  std::to_string(model.num_joints()));
    }
  }
}

}  // namespace armcal::internal
