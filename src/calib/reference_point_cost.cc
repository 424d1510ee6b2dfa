// The run-time dispatch of cost_functions.h, one observation type per file
// so that the twelve instantiations of each compile in parallel.
#include "calib/cost_functions.h"

namespace armcal {

static_assert(kMaxJoints == 12, "CreateForJoints covers 1..12 joints");

ceres::CostFunction* CreateReferencePointCost(int num_joints, const LinkForm& form,
                                              const double* joints_rad,
                                              const Eigen::Vector3d& position_mm,
                                              const Eigen::Vector3d& inv_sigma) {
  return internal::CreateForJoints<ReferencePointCost>(num_joints, form, joints_rad, position_mm,
                                                       inv_sigma);
}

}  // namespace armcal
