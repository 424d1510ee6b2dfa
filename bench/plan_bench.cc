// Planning time: 30 poses of the seed arm from 5,000 and 50,000 random
// candidates, each criterion (greedy, exchange passes, predictions); and 60
// seat touches from 5,000 articulations reaching the shipped three seats,
// with their two lengths (the candidates' inverse kinematics not timed); and
// that inverse kinematics, 1,000 articulations reaching the three seats, free
// solves turned into the joint limits against the limits as bounds.
//
//   build/bench/plan_bench
#include <benchmark/benchmark.h>

#include <set>

#include "armcal/io/artifacts.h"
#include "armcal/io/model_io.h"
#include "armcal/plan/planner.h"
#include "armcal/sim/inverse_kinematics.h"

namespace {

void BM_PlanPoses(benchmark::State& state) {
  static const armcal::ArmModel model =
      armcal::io::LoadModel(ARMCAL_SOURCE_DIR "/config/gao2016_nominal.yaml");
  const auto candidates =
      armcal::RandomCandidates(model, static_cast<int>(state.range(0)), /*seed=*/1);
  armcal::PlanOptions options;
  options.criterion = static_cast<armcal::PlanCriterion>(state.range(1));
  int swaps = 0, passes = 0;
  for (auto _ : state) {
    std::string error;
    const auto plan = armcal::PlanPoses(model, candidates, options, &error);
    if (!plan) {
      state.SkipWithError(error.c_str());
      break;
    }
    swaps = plan->summary.swaps;
    passes = plan->summary.exchange_passes;
  }
  state.counters["swaps"] = swaps;
  state.counters["exchange_passes"] = passes;
  state.SetLabel(armcal::PlanCriterionName(options.criterion));
}
BENCHMARK(BM_PlanPoses)
    ->ArgNames({"candidates", "criterion"})
    ->Args({5000, 0})
    ->Args({5000, 1})
    ->Args({5000, 2})
    ->Args({50000, 2})
    ->Unit(benchmark::kMillisecond);

void BM_PlanSeatTouches(benchmark::State& state) {
  static const armcal::ArmModel model =
      armcal::io::LoadModel(ARMCAL_SOURCE_DIR "/config/gao2016_nominal.yaml");
  const std::string seats_dir = ARMCAL_SOURCE_DIR "/datasets/gao2016_seats/";
  std::string error;
  const auto candidates = armcal::SeatCandidates(
      model, armcal::io::LoadSeatPositions(seats_dir + "seats.yaml"), 5000, 1, &error);
  if (!candidates) {
    state.SkipWithError(error.c_str());
    return;
  }
  armcal::PlanOptions options;
  options.num_poses = 60;
  std::set<std::string> seats = {"A", "B", "C"};
  options.existing.lengths = armcal::io::LoadArtifacts(seats_dir + "lengths.yaml", &seats);
  options.existing.num_joints = model.num_joints();
  for (auto _ : state) {
    const auto plan = armcal::PlanPoses(model, *candidates, options, &error);
    if (!plan) {
      state.SkipWithError(error.c_str());
      break;
    }
  }
}
BENCHMARK(BM_PlanSeatTouches)->Unit(benchmark::kMillisecond);

void BM_ReachSeats(benchmark::State& state) {
  static const armcal::ArmModel model =
      armcal::io::LoadModel(ARMCAL_SOURCE_DIR "/config/gao2016_nominal.yaml");
  std::vector<Eigen::Vector3d> seats;
  for (const auto& [name, position] :
       armcal::io::LoadSeatPositions(ARMCAL_SOURCE_DIR "/datasets/gao2016_seats/seats.yaml")) {
    seats.push_back(position);
  }
  const auto handling = static_cast<armcal::sim::JointLimitHandling>(state.range(0));
  int reached = 0;
  for (auto _ : state) {
    armcal::sim::Rng rng(1);
    reached = 0;
    for (int k = 0; k < 1000; ++k) {
      reached +=
          armcal::sim::ReachPoint(model, seats[k % seats.size()], &rng, 20, handling).has_value();
    }
  }
  state.counters["reached"] = reached;
  state.SetLabel(handling == armcal::sim::JointLimitHandling::kBounds ? "limits as bounds"
                                                                      : "turns after solve");
}
BENCHMARK(BM_ReachSeats)->ArgName("handling")->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
