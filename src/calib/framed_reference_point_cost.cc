// The run-time dispatch of cost_functions.h (see reference_point_cost.cc).
#include "calib/cost_functions.h"

namespace armcal {

ceres::CostFunction* CreateFramedReferencePointCost(int num_joints, const LinkForm& form,
                                                    const double* joints_rad,
                                                    const Eigen::Vector3d& position_mm,
                                                    const Eigen::Vector3d& inv_sigma) {
  return internal::CreateForJoints<FramedReferencePointCost>(num_joints, form, joints_rad,
                                                             position_mm, inv_sigma);
}

}  // namespace armcal
