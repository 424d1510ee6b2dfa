// SeatTouchCost for 1..12 joints (see cost_functions.h).
#include "cost_functions.h"

namespace armcal::internal {

ceres::CostFunction* CreateSeatTouchCost(int n, const double* q, const Eigen::Vector3d& inv_sigma) {
  return ForJoints(n, [&](auto N) {
    return Wrap<SeatTouchCost<N()>, 3>(new SeatTouchCost<N()>(q, inv_sigma),
                                       std::make_index_sequence<N()>());
  });
}

}  // namespace armcal::internal
