// FramedReferencePointCost for 1..12 joints (see cost_functions.h).
#include "cost_functions.h"

namespace armcal::internal {

ceres::CostFunction* CreateFramedReferencePointCost(int n, const double* q,
                                                    const Eigen::Vector3d& target,
                                                    const Eigen::Vector3d& inv_sigma) {
  return ForJoints(n, [&](auto N) {
    return Wrap<FramedReferencePointCost<N()>, 4, 3>(
        new FramedReferencePointCost<N()>(q, target, inv_sigma), std::make_index_sequence<N()>());
  });
}

}  // namespace armcal::internal
