// What 30 planned poses can do (issue 22), for the seed arm and the 7-joint
// test arm: the best any 30 poses within the joint limits can do, and what
// calibrations of 400 simulated arms realise.
//
// 1. Predicted workspace point RMS √(σ²·trace(M⁻¹A)), σ = 0.05 mm, A over
//    4,000 random poses, of the plan (V, 5,000 candidates), of random sets
//    (mean over 40) and the bounds of design_bound.h:
//    - the relaxation on the 5,000 candidates and the lower bound it proves
//      for every 30 of them;
//    - the lower bound 2·trace(M⁻¹A) − 30·max_x d(x) over every pose x
//      within the joint limits, max_x by pattern search from the 40
//      candidates of largest d and 40 random poses; the poses found join
//      the candidates and the relaxation is solved again (3 rounds).
// 2. Realised (plan_trials.h): the workspace error of calibrations from the
//    plan and from 30 and 50 random poses over 400 simulated arms, RMS and
//    median, and in how many of the 40 blocks of 10 arms the issue's
//    measure (medians over 10) meets its two targets.
// Prints the tables of docs/CALIBRATION.md. About 1.5 minutes per arm.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "../tests/testing/design_bound.h"
#include "../tests/testing/plan_trials.h"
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

// One row of the realised table.
std::string Realised(const ArmModel& arm, const std::vector<Eigen::VectorXd>& planned) {
  constexpr int kDraws = 400, kBlock = 10;
  const testing::RealisedErrors e = testing::CalibrateSimulatedArms(arm, planned, kDraws);
  using testing::Median;
  using testing::RootMeanSquare;
  int beats_30 = 0, near_50 = 0;
  for (int block = 0; block < kDraws / kBlock; ++block) {
    auto part = [&](const std::vector<double>& v) {
      return Median(
          std::vector<double>(v.begin() + block * kBlock, v.begin() + (block + 1) * kBlock));
    };
    beats_30 += part(e.planned) <= 0.85 * part(e.random_30);
    near_50 += part(e.planned) <= 1.05 * part(e.random_50);
  }
  char row[400];
  std::snprintf(row, sizeof(row),
                "| %s | %.4f (%.4f) | %.4f (%.4f) | %.4f (%.4f) | %.3f (%.3f) | %.3f (%.3f) | "
                "%d of %d | %d of %d |\n",
                arm.name.c_str(), RootMeanSquare(e.planned), Median(e.planned),
                RootMeanSquare(e.random_30), Median(e.random_30), RootMeanSquare(e.random_50),
                Median(e.random_50), RootMeanSquare(e.planned) / RootMeanSquare(e.random_30),
                Median(e.planned) / Median(e.random_30),
                RootMeanSquare(e.planned) / RootMeanSquare(e.random_50),
                Median(e.planned) / Median(e.random_50), beats_30, kDraws / kBlock, near_50,
                kDraws / kBlock);
  return row;
}

void Study(const ArmModel& arm, std::string* realised) {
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
  *realised += Realised(arm, chosen);
}

}  // namespace

int main() {
  std::printf(
      "Predicted workspace point RMS (mm), σ = %.2f mm; random: mean over 40 sets\n\n"
      "| arm | 30 planned (V) | 30 random | 50 random | best 30 of the 5,000 candidates | "
      "best 30 of all poses within the limits, at least | that / 50 random |\n"
      "|---|---|---|---|---|---|---|\n",
      kNoiseMm);
  std::string realised;
  Study(io::LoadModel(ARMCAL_SOURCE_DIR "/config/gao2016_nominal.yaml"), &realised);
  Study(testing::SevenJointArm(), &realised);
  std::printf(
      "\nRealised workspace error (mm) of calibrations of 400 simulated arms (Table 1 moved by "
      "up to 0.3 mm / 0.05°, σ = 0.05 mm): RMS (median)\n\n"
      "| arm | 30 planned | 30 random | 50 random | planned ÷ 30 random | planned ÷ 50 random | "
      "blocks of 10 with planned ≤ 0.85× 30 random | with planned ≤ 1.05× 50 random |\n"
      "|---|---|---|---|---|---|---|---|\n%s",
      realised.c_str());
}
