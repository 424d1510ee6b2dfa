// The best any set of poses can do under the V criterion (trace(M⁻¹A), the
// mean predicted point variance over the workspace), computed without the
// planner, for the planner test and bench/plan_bound_study.
//
//   M(w) = Σ_i w_i·J_iᵀJ_i,  w_i ≥ 0,  Σ_i w_i = n     (an approximate design)
//
// Every set of n poses is such a design (w_i ∈ {0, 1}), so the minimum over
// the weights, the convex relaxation, bounds every set of n from below. The
// multiplicative algorithm w_i ← w_i·√(tr(J_i·M⁻¹AM⁻¹·J_iᵀ)) (normalised)
// converges to it. Over the whole joint space, convexity gives for any
// design M of weight n, with d(x) = tr(J_x·M⁻¹AM⁻¹·J_xᵀ):
//
//   min over all designs of trace(M'⁻¹A) ≥ 2·trace(M⁻¹A) − n·max_x d(x)
//
// (Kiefer–Wolfowitz: equality at the optimum), a bound on every set of n
// poses within the joint limits, as good as the search for max_x d(x).
//
//   const auto ids = ...;  // the planned parameters
//   std::vector<Eigen::MatrixXd> rows;
//   for (const auto& q : candidates) rows.push_back(FiniteDifferenceJacobian(arm, ids, q));
//   const RelaxedDesign best = RelaxedOptimum(rows, MeanInformation(arm, ids, workspace), 30, 400);
//   // best.lower_bound ≤ trace(M⁻¹A) of every 30 of the candidates
#pragma once

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <vector>

#include "armcal/kinematics/arm_model.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"

namespace armcal::testing {

/// 3 × |ids| Jacobian of the probe point at `joints`, by central differences.
inline Eigen::MatrixXd FiniteDifferenceJacobian(const ArmModel& model,
                                                const std::vector<ParameterId>& ids,
                                                const Eigen::VectorXd& joints) {
  Eigen::MatrixXd j(3, ids.size());
  for (size_t k = 0; k < ids.size(); ++k) {
    ArmModel plus = model, minus = model;
    const double h = 1e-6, value = GetParameter(model, ids[k]);
    SetParameter(&plus, ids[k], value + h);
    SetParameter(&minus, ids[k], value - h);
    j.col(k) = (ProbePosition(plus, joints.data()) - ProbePosition(minus, joints.data())) / (2 * h);
  }
  return j;
}

/// Σ JᵀJ over `poses` (unit noise).
inline Eigen::MatrixXd Information(const ArmModel& model, const std::vector<ParameterId>& ids,
                                   const std::vector<Eigen::VectorXd>& poses) {
  Eigen::MatrixXd m = Eigen::MatrixXd::Zero(ids.size(), ids.size());
  for (const Eigen::VectorXd& q : poses) {
    const Eigen::MatrixXd j = FiniteDifferenceJacobian(model, ids, q);
    m += j.transpose() * j;
  }
  return m;
}

/// The mean of JᵀJ over a workspace sample: A of the V criterion.
inline Eigen::MatrixXd MeanInformation(const ArmModel& model, const std::vector<ParameterId>& ids,
                                       const std::vector<Eigen::VectorXd>& workspace) {
  return Information(model, ids, workspace) / static_cast<double>(workspace.size());
}

/// Σ_i w_i·J_iᵀJ_i.
inline Eigen::MatrixXd WeightedInformation(const std::vector<Eigen::MatrixXd>& rows,
                                           const std::vector<double>& weights) {
  Eigen::MatrixXd m = Eigen::MatrixXd::Zero(rows[0].cols(), rows[0].cols());
  for (size_t i = 0; i < rows.size(); ++i) {
    if (weights[i] > 0) m += weights[i] * rows[i].transpose() * rows[i];
  }
  return m;
}

/// The relaxation on a set of candidate poses: the value of the weights
/// reached, and the lower bound 2·trace(M⁻¹A) − n·max_i d_i that they prove
/// for every design on those candidates (equal at the optimum).
struct RelaxedDesign {
  std::vector<double> weights;
  double criterion = 0.0;    // trace(M(w)⁻¹A) at `weights`
  double lower_bound = 0.0;  // ≤ trace(M⁻¹A) of every set of n candidates
};

/// d_i = tr(J_i·M⁻¹AM⁻¹·J_iᵀ) for every candidate: the criterion's fall
/// per unit weight moved to candidate i.
inline std::vector<double> Sensitivities(const std::vector<Eigen::MatrixXd>& rows,
                                         const Eigen::MatrixXd& workspace,
                                         const Eigen::MatrixXd& information) {
  const Eigen::MatrixXd p = information.inverse();
  const Eigen::MatrixXd b = p * workspace * p;
  std::vector<double> d;
  for (const Eigen::MatrixXd& j : rows) d.push_back((j * b * j.transpose()).trace());
  return d;
}

/// Minimises trace(M(w)⁻¹A) over weights on `rows` summing to `num_poses`
/// by `iterations` multiplicative steps from uniform weights.
inline RelaxedDesign RelaxedOptimum(const std::vector<Eigen::MatrixXd>& rows,
                                    const Eigen::MatrixXd& workspace, int num_poses,
                                    int iterations) {
  RelaxedDesign design;
  design.weights.assign(rows.size(), static_cast<double>(num_poses) / rows.size());
  for (int iteration = 0; iteration < iterations; ++iteration) {
    const std::vector<double> d =
        Sensitivities(rows, workspace, WeightedInformation(rows, design.weights));
    double total = 0.0;
    for (size_t i = 0; i < rows.size(); ++i) {
      design.weights[i] *= std::sqrt(d[i]);
      total += design.weights[i];
    }
    for (double& w : design.weights) w *= num_poses / total;
  }
  const Eigen::MatrixXd m = WeightedInformation(rows, design.weights);
  const std::vector<double> d = Sensitivities(rows, workspace, m);
  design.criterion = (m.inverse() * workspace).trace();
  design.lower_bound = 2 * design.criterion - num_poses * *std::max_element(d.begin(), d.end());
  return design;
}

}  // namespace armcal::testing
