#include "armcal/kinematics/batch_kinematics.h"

#include "armcal/kinematics/forward_kinematics.h"

namespace armcal {

void BatchKinematics::ProbePositions(const double* joints_rad, size_t num_poses,
                                     double* positions_mm) const {
  const int n = model_.num_joints();
  for (size_t k = 0; k < num_poses; ++k) {
    const Eigen::Vector3d p = ProbePosition(model_, joints_rad + k * n);
    for (int c = 0; c < 3; ++c) positions_mm[3 * k + c] = p[c];
  }
}

}  // namespace armcal
