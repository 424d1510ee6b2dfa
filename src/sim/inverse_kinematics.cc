#include "armcal/sim/inverse_kinematics.h"

#include <ceres/ceres.h>

#include <cmath>

#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"

namespace armcal::sim {
namespace {

// FK with the readings as parameters: q_i is folded into theta_i, so the same
// templated FK serves (its joint readings are then zero).
struct ProbeTargetCost {
  ProbeTargetCost(const ArmModel& model, const Eigen::Vector3d& target)
      : model(model), target(target) {}
  template <typename T>
  bool operator()(T const* const* parameters, T* residual) const {
    const int n = model.num_joints();
    T links[kBetaLinkBlockSize * kMaxJoints];
    const T* blocks[kMaxJoints];
    for (int i = 0; i < n; ++i) {
      const DhLink& link = model.links[i];
      T* block = &links[kBetaLinkBlockSize * i];
      block[0] = T(link.theta) + parameters[0][i];
      block[1] = T(link.d);
      block[2] = T(link.a);
      block[3] = T(link.alpha);
      block[4] = T(link.beta);
      blocks[i] = block;
    }
    const T probe[3] = {T(model.probe.x), T(model.probe.y), T(model.probe.l)};
    static const double zeros[kMaxJoints] = {};
    const LinkForm form{model.convention, true};  // blocks of five; beta is 0 where absent
    const Eigen::Matrix<T, 3, 1> p = ProbePosition<T>(blocks, probe, zeros, n, form);
    for (int k = 0; k < 3; ++k) residual[k] = p[k] - T(target[k]);
    return true;
  }
  const ArmModel& model;
  Eigen::Vector3d target;
};

// The reading as the same angle plus whole turns within [min, max], if any.
std::optional<double> TurnedInto(double q, const JointLimit& limit) {
  constexpr double kTurn = 2.0 * kPi;
  if (!std::isfinite(q)) return std::nullopt;
  if (q > limit.max) q -= kTurn * std::ceil((q - limit.max) / kTurn);
  if (q < limit.min) q += kTurn * std::ceil((limit.min - q) / kTurn);
  if (q < limit.min || q > limit.max) return std::nullopt;
  return q;
}

}  // namespace

std::optional<std::vector<double>> SolveInverseKinematics(const ArmModel& model,
                                                          const Eigen::Vector3d& target,
                                                          const std::vector<double>& start,
                                                          JointLimitHandling limits,
                                                          double tolerance_mm) {
  const int n = model.num_joints();
  // What Ceres would otherwise see: a block of the wrong size, or NaN.
  if (static_cast<int>(start.size()) != n || !IsPositionMm(target) || !model.IsValid(nullptr)) {
    return std::nullopt;
  }
  std::vector<double> q = start;
  auto* cost = new ceres::DynamicAutoDiffCostFunction<ProbeTargetCost, 4>(
      new ProbeTargetCost(model, target));
  cost->AddParameterBlock(n);
  cost->SetNumResiduals(3);
  ceres::Problem problem;
  problem.AddResidualBlock(cost, nullptr, q.data());
  if (limits == JointLimitHandling::kTurnsAfterSolve) {
    // A joint with narrow limits is held at its start reading, which lies
    // within them: a free solve lands in so narrow a window too seldom.
    std::vector<int> held;
    for (int j = 0; j < n; ++j) {
      if (model.LimitOf(j).max - model.LimitOf(j).min <= DegToRad(kNarrowJointLimitsDeg)) {
        held.push_back(j);
      }
    }
    if (static_cast<int>(held.size()) == n) {
      problem.SetParameterBlockConstant(q.data());
    } else if (!held.empty()) {
      problem.SetManifold(q.data(), new ceres::SubsetManifold(n, held));
    }
  }
  if (limits == JointLimitHandling::kBounds) {
    for (int j = 0; j < n; ++j) {
      problem.SetParameterLowerBound(q.data(), j, model.LimitOf(j).min);
      problem.SetParameterUpperBound(q.data(), j, model.LimitOf(j).max);
    }
  }
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.max_num_iterations = 100;
  options.function_tolerance = 1e-20;
  options.gradient_tolerance = 1e-20;
  options.parameter_tolerance = 1e-16;
  options.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  if (limits == JointLimitHandling::kTurnsAfterSolve) {
    for (int j = 0; j < n; ++j) {
      const std::optional<double> turned = TurnedInto(q[j], model.LimitOf(j));
      if (!turned) return std::nullopt;
      q[j] = *turned;
    }
  }
  const Eigen::Vector3d reached = ProbePosition(model, q.data());
  if (!((reached - target).norm() <= tolerance_mm)) return std::nullopt;
  return q;
}

std::optional<std::vector<double>> ReachPoint(const ArmModel& model, const Eigen::Vector3d& target,
                                              Rng* rng, int attempts, JointLimitHandling limits) {
  auto from_random_starts = [&](JointLimitHandling handling) -> std::optional<std::vector<double>> {
    for (int a = 0; a < attempts; ++a) {
      const Eigen::VectorXd start = RandomJointReadings(model, rng);
      if (auto q = SolveInverseKinematics(model, target, {start.begin(), start.end()}, handling)) {
        return q;
      }
    }
    return std::nullopt;
  };
  if (auto q = from_random_starts(limits)) return q;
  if (limits == JointLimitHandling::kBounds) return std::nullopt;
  return from_random_starts(JointLimitHandling::kBounds);
}

}  // namespace armcal::sim
