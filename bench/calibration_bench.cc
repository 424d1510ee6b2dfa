// End-to-end calibration of the seed arm (checks, structural and data
// analysis, solve, analysis at the solution, fit statistics, covariance) on
// simulated reference points and seat touches, and the evaluations the
// analyses spend their time in (bench/ceres_floor times ceres::Solve alone).
//
//   build/bench/calibration_bench --benchmark_filter=Calibrate
//   scripts/bench.sh            # the whole table, with process time and memory
#include <benchmark/benchmark.h>

#include <map>

#include "armcal/calib/calibration_problem.h"
#include "armcal/calib/calibrator.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_csv.h"
#include "armcal/sim/simulator.h"

namespace {

const armcal::ArmModel& Nominal() {
  static const armcal::ArmModel model =
      armcal::io::LoadModel(ARMCAL_SOURCE_DIR "/config/gao2016_nominal.yaml");
  return model;
}
const armcal::ArmModel& Truth() {
  static const armcal::ArmModel model =
      armcal::io::LoadModel(ARMCAL_SOURCE_DIR "/config/gao2016_table3.yaml");
  return model;
}

// Through the CSV text, so that the data are exactly what a file would hold.
armcal::Observations Simulate(const armcal::sim::SimulationOptions& options) {
  return armcal::io::ParsePoses(armcal::sim::SimulatePosesCsv(Truth(), options), "sim.csv",
                                Truth().num_joints());
}

// Simulated once per size and kept for the whole run.
const armcal::Observations& ReferencePoints(int poses) {
  static std::map<int, armcal::Observations> cache;
  auto it = cache.find(poses);
  if (it == cache.end()) {
    armcal::sim::SimulationOptions options;
    options.num_poses = poses;
    options.noise_mm = 0.05;
    it = cache.emplace(poses, Simulate(options)).first;
  }
  return it->second;
}

// Three seats, touches found by inverse kinematics (about 4 s per 20,000),
// and the two calibrated lengths A–B, B–C.
const armcal::Observations& SeatPoses(int poses) {
  static std::map<int, armcal::Observations> cache;
  auto it = cache.find(poses);
  if (it == cache.end()) {
    armcal::sim::SimulationOptions options;
    options.num_poses = 0;
    options.seats = {{"A", {600, 300, 100}}, {"B", {400, -500, 300}}, {"C", {-300, 600, -100}}};
    options.touches_per_seat = poses / 3;
    options.touch_noise_mm = 0.01;
    options.joint_noise_deg = 1.0 / 3600.0;
    armcal::Observations data = Simulate(options);
    for (const auto& [from, to] : {std::pair<const char*, const char*>{"A", "B"}, {"B", "C"}}) {
      data.lengths.push_back(
          {from, to, (options.seats.at(from) - options.seats.at(to)).norm(), 0.001, {}});
    }
    it = cache.emplace(poses, std::move(data)).first;
  }
  return it->second;
}

void RunCalibration(benchmark::State& state, const armcal::Observations& data) {
  armcal::CalibrationOptions options;
  options.solver.num_threads = static_cast<int>(state.range(1));
  int jacobian_evaluations = 0;
  for (auto _ : state) {
    std::string error;
    auto result = armcal::Calibrate(Nominal(), Nominal(), data, options, &error);
    if (!result) {
      state.SkipWithError(error.c_str());
      break;
    }
    jacobian_evaluations = 0;
    for (const auto& pass : result->summary.passes)
      jacobian_evaluations += pass.jacobian_evaluations;
    benchmark::DoNotOptimize(result);
  }
  state.counters["poses"] = static_cast<double>(data.num_poses());
  state.counters["jacobian_evaluations"] = jacobian_evaluations;
  state.SetItemsProcessed(state.iterations() * data.num_poses());
}

void BM_CalibrateReferencePoints(benchmark::State& state) {
  RunCalibration(state, ReferencePoints(static_cast<int>(state.range(0))));
}
BENCHMARK(BM_CalibrateReferencePoints)
    ->ArgNames({"poses", "threads"})
    ->Args({50, 1})
    ->Args({1000, 1})
    ->Args({10000, 1})
    ->Args({10000, 2})
    ->Args({100000, 1})
    ->Args({100000, 2})
    ->Unit(benchmark::kMillisecond);

void BM_CalibrateSeatPoses(benchmark::State& state) {
  RunCalibration(state, SeatPoses(static_cast<int>(state.range(0))));
}
BENCHMARK(BM_CalibrateSeatPoses)
    ->ArgNames({"poses", "threads"})
    ->Args({60000, 1})
    ->Args({60000, 2})
    ->Unit(benchmark::kMillisecond);

// One Jacobian of every pose by ceres::Problem::Evaluate (3 × 25 per pose),
// as the analyses take it, factored into R (QR, chunk by chunk).
void BM_JacobianFactor(benchmark::State& state) {
  const armcal::CalibrationProblem problem(Nominal(),
                                           ReferencePoints(static_cast<int>(state.range(0))), {});
  const int threads = static_cast<int>(state.range(1));
  for (auto _ : state) benchmark::DoNotOptimize(problem.Factor(false, threads));
  state.SetItemsProcessed(state.iterations() * state.range(0));  // pose Jacobians
}
BENCHMARK(BM_JacobianFactor)
    ->ArgNames({"poses", "threads"})
    ->Args({100000, 1})
    ->Args({100000, 2})
    ->Unit(benchmark::kMillisecond);

// Residuals only (the cost of a trial step).
void BM_ResidualEvaluation(benchmark::State& state) {
  const armcal::CalibrationProblem problem(Nominal(),
                                           ReferencePoints(static_cast<int>(state.range(0))), {});
  const int threads = static_cast<int>(state.range(1));
  for (auto _ : state) benchmark::DoNotOptimize(problem.Cost(threads));
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_ResidualEvaluation)
    ->ArgNames({"poses", "threads"})
    ->Args({100000, 1})
    ->Args({100000, 2})
    ->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
