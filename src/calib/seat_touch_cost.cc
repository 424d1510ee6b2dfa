// The run-time dispatch of cost_functions.h (see reference_point_cost.cc).
#include "calib/cost_functions.h"

namespace armcal {

ceres::CostFunction* CreateSeatTouchCost(int num_joints, const LinkForm& form,
                                         const double* joints_rad,
                                         const Eigen::Vector3d& inv_sigma) {
  return internal::CreateForJoints<SeatTouchCost>(num_joints, form, joints_rad, inv_sigma);
}

}  // namespace armcal
