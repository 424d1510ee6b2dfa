// Can 30 planned poses do the work of 50 random ones (issue 22)? The best
// any 30 poses within the joint limits can do under the V criterion, against
// the plan and random sets, for the seed arm and the 7-joint test arm.
// Predicted workspace point RMS √(σ²·trace(M⁻¹A)), σ = 0.05 mm, A over 4,000
// random poses; the bounds are design_bound.h's:
//   - the relaxation on the planner's 5,000 candidates and the lower bound it
//     proves for every 30 of them;
//   - the lower bound 2·trace(M⁻¹A) − 30·max_x d(x) over every pose x within
//     the joint limits, max_x by pattern search from the 40 candidates of
//     largest d and 40 random poses; the poses found join the candidates and
//     the relaxation is solved again (3 rounds).
// Prints a table for docs/CALIBRATION.md. About a minute per arm.
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "../tests/testing/design_bound.h"
#include "../tests/testing/test_arms.h"
#include "armcal/io/model_io.h"
#include "armcal/plan/planner.h"

namespace {

using namespace armcal;

constexpr int kPoses = 30;
constexpr double kNoiseMm = 0.05;

double PointRms(double criterion) { return kNoiseMm * std::sqrt(std::max(0.0, criterion)); }

// The joint readings within the limits, from `start`, of the largest
// d(x) = tr(J_x·B·J_xᵀ) that coordinate steps halving from 0.3 rad reach.
Eigen::VectorXd LocalMaximum(const ArmModel& arm, const std::vector<ParameterId>& ids,
                             const Eigen::MatrixXd& b, Eigen::VectorXd x, double* value) {
  auto d = [&](const Eigen::VectorXd& joints) {
    const Eigen::MatrixXd j = testing::FiniteDifferenceJacobian(arm, ids, joints);
    return (j * b * j.transpose()).trace();
  };
  double best = d(x);
  for (double step = 0.3; step > 1e-4; step /= 2) {
    for (bool moved = true; moved;) {
      moved = false;
      for (int joint = 0; joint < arm.num_joints(); ++joint) {
        for (double sign : {1.0, -1.0}) {
          Eigen::VectorXd y = x;
          const JointLimit limit = arm.LimitOf(joint);
          y[joint] = std::clamp(y[joint] + sign * step, limit.min, limit.max);
          const double v = d(y);
          if (v > best * (1 + 1e-12)) {
            best = v;
            x = y;
            moved = true;
          }
        }
      }
    }
  }
  *value = best;
  return x;
}

void Study(const ArmModel& arm) {
  std::vector<Eigen::VectorXd> candidates = RandomCandidates(arm, 5000, 1);
  PlanOptions options;
  options.num_poses = kPoses;
  options.noise_mm = kNoiseMm;
  std::string error;
  const auto plan = PlanPoses(arm, candidates, options, &error);
  if (!plan) {
    std::fprintf(stderr, "%s: %s\n", arm.name.c_str(), error.c_str());
    return;
  }
  std::vector<ParameterId> ids;
  for (const std::string& name : plan->parameters) ids.push_back(*ParseParameterName(name, arm));
  const Eigen::MatrixXd workspace =
      testing::MeanInformation(arm, ids, RandomCandidates(arm, 4000, 77));
  auto criterion = [&](const std::vector<Eigen::VectorXd>& poses) {
    return (testing::Information(arm, ids, poses).inverse() * workspace).trace();
  };
  double random30 = 0.0, random50 = 0.0;
  for (int set = 0; set < 40; ++set) {
    random30 += PointRms(criterion(RandomCandidates(arm, 30, 1000 + set))) / 40;
    random50 += PointRms(criterion(RandomCandidates(arm, 50, 2000 + set))) / 40;
  }
  std::vector<Eigen::VectorXd> chosen;
  for (int i : plan->poses) chosen.push_back(candidates[i]);
  const double planned = PointRms(criterion(chosen));

  std::vector<Eigen::MatrixXd> rows;
  for (const Eigen::VectorXd& q : candidates) {
    rows.push_back(testing::FiniteDifferenceJacobian(arm, ids, q));
  }
  const testing::RelaxedDesign on_candidates =
      testing::RelaxedOptimum(rows, workspace, kPoses, 600);
  double bound_everywhere = 0.0;
  for (int round = 0; round < 3; ++round) {
    const testing::RelaxedDesign design = testing::RelaxedOptimum(rows, workspace, kPoses, 600);
    const Eigen::MatrixXd m = testing::WeightedInformation(rows, design.weights);
    const Eigen::MatrixXd p = m.inverse();
    const Eigen::MatrixXd b = p * workspace * p;
    const std::vector<double> d = testing::Sensitivities(rows, workspace, m);
    std::vector<int> order(rows.size());
    for (size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
    std::partial_sort(order.begin(), order.begin() + 40, order.end(),
                      [&](int l, int r) { return d[l] > d[r]; });
    std::vector<Eigen::VectorXd> starts;
    for (int k = 0; k < 40; ++k) starts.push_back(candidates[order[k]]);
    for (const Eigen::VectorXd& q : RandomCandidates(arm, 40, 500 + round)) starts.push_back(q);
    double max_d = d[order[0]];
    for (const Eigen::VectorXd& start : starts) {
      double value = 0.0;
      candidates.push_back(LocalMaximum(arm, ids, b, start, &value));
      rows.push_back(testing::FiniteDifferenceJacobian(arm, ids, candidates.back()));
      max_d = std::max(max_d, value);
    }
    bound_everywhere = std::max(bound_everywhere, 2 * design.criterion - kPoses * max_d);
  }
  std::printf("| %s | %.4f | %.4f | %.4f | %.4f (bound %.4f) | %.4f | %.3f× |\n", arm.name.c_str(),
              planned, random30, random50, PointRms(on_candidates.criterion),
              PointRms(on_candidates.lower_bound), PointRms(bound_everywhere),
              PointRms(bound_everywhere) / random50);
  std::fflush(stdout);
}

}  // namespace

int main() {
  std::printf(
      "Predicted workspace point RMS (mm), σ = %.2f mm; random: mean over 40 sets\n\n"
      "| arm | 30 planned (V) | 30 random | 50 random | best 30 of the 5,000 candidates | "
      "best 30 of all poses within the limits, at least | that / 50 random |\n"
      "|---|---|---|---|---|---|---|\n",
      kNoiseMm);
  Study(io::LoadModel(ARMCAL_SOURCE_DIR "/config/gao2016_nominal.yaml"));
  Study(testing::SevenJointArm());
}
