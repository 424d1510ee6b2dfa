#include "armcal/sim/random.h"

#include <cmath>

namespace armcal::sim {

double Rng::Uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }

double Rng::Normal() {
  const double u1 = Uniform();
  const double u2 = Uniform();
  return std::sqrt(-2.0 * std::log(1.0 - u1)) * std::cos(2.0 * M_PI * u2);
}

Eigen::VectorXd RandomJointReadings(const ArmModel& model, Rng* rng) {
  Eigen::VectorXd q(model.num_joints());
  for (int j = 0; j < model.num_joints(); ++j) {
    q[j] = rng->Uniform(model.LimitOf(j).min, model.LimitOf(j).max);
  }
  return q;
}

}  // namespace armcal::sim
