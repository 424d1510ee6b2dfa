// Simulated calibrations for the planner's tests and bench/plan_study: what
// calibrations from planned and from random poses achieve on simulated arms.
//
//   const RealisedErrors e = CalibrateSimulatedArms(nominal, planned, 40);
//   RootMeanSquare(e.planned) / RootMeanSquare(e.random_30);
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <vector>

#include "armcal/calib/calibrator.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/plan/planner.h"
#include "armcal/sim/random.h"
#include "test_arms.h"

namespace armcal::testing {

/// Measurements of `truth` at `poses`, N(0, noise²) on each axis.
inline Observations Measure(const ArmModel& truth, const std::vector<Eigen::VectorXd>& poses,
                            double noise, sim::Rng* rng) {
  Observations data;
  data.num_joints = truth.num_joints();
  for (const Eigen::VectorXd& q : poses) {
    ReferencePoint p;
    p.joints_rad = q;
    p.position_mm = ProbePosition(truth, q.data());
    for (int a = 0; a < 3; ++a) p.position_mm[a] += noise * rng->Normal();
    data.points.push_back(p);
  }
  return data;
}

inline std::vector<Eigen::VectorXd> Pick(const std::vector<Eigen::VectorXd>& all,
                                         const std::vector<int>& indices) {
  std::vector<Eigen::VectorXd> out;
  for (int i : indices) out.push_back(all[i]);
  return out;
}

inline double Median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

inline double RootMeanSquare(const std::vector<double>& v) {
  double sum = 0.0;
  for (double x : v) sum += x * x;
  return std::sqrt(sum / v.size());
}

/// 3-D RMS model error over noise-free validation poses.
inline double WorkspaceError(const ArmModel& model, const ArmModel& truth,
                             const std::vector<Eigen::VectorXd>& validation) {
  double sum = 0.0;
  for (const Eigen::VectorXd& q : validation) {
    sum += (ProbePosition(model, q.data()) - ProbePosition(truth, q.data())).squaredNorm();
  }
  return std::sqrt(sum / validation.size());
}

/// Per simulated arm, the workspace error of three calibrations.
struct RealisedErrors {
  std::vector<double> planned, random_30, random_50;
};

/// Over `draws` simulated arms (`nominal` moved by up to 0.3 mm / 0.05°,
/// σ = 0.05 mm; draw k seeds its arm, noise and poses from k), the workspace
/// errors (300 validation poses within the limits) of calibrations from
/// `planned` and from 30 and 50 random poses drawn afresh for each arm.
/// A calibration that fails counts as an infinite error.
inline RealisedErrors CalibrateSimulatedArms(const ArmModel& nominal,
                                             const std::vector<Eigen::VectorXd>& planned,
                                             int draws) {
  RealisedErrors errors;
  for (int draw = 0; draw < draws; ++draw) {
    sim::Rng rng(900 + draw);
    const ArmModel truth = Perturbed(nominal, 0.3, 0.05, &rng);
    const std::vector<Eigen::VectorXd> validation = RandomCandidates(nominal, 300, 4000 + draw);
    auto calibrate = [&](const std::vector<Eigen::VectorXd>& poses) {
      std::string error;
      const auto r = Calibrate(nominal, nominal, Measure(truth, poses, 0.05, &rng), {}, &error);
      return r ? WorkspaceError(r->model, truth, validation) : INFINITY;
    };
    errors.planned.push_back(calibrate(planned));
    errors.random_30.push_back(calibrate(RandomCandidates(nominal, 30, 6000 + draw)));
    errors.random_50.push_back(calibrate(RandomCandidates(nominal, 50, 5000 + draw)));
  }
  return errors;
}

}  // namespace armcal::testing
