// The engine's floor: ceres::Solve alone on the problem armcal_calibrate
// builds from the same files (the same residual blocks, the mask of its
// first solve pass, the same solver options), from the same start every
// iteration. scripts/bench.sh sets the whole armcal_calibrate process
// against it.
//
//   build/bench/ceres_floor --model=config/gao2016_nominal.yaml
//       --poses=datasets/gao2016_sim/ident_50.csv [--artifacts=A.yaml]
//       [--estimate_base_frame] [--num_threads=2] [--linear_solver=DENSE_QR]
//       [--benchmark_* flags]
//
// --linear_solver overrides armcal's choice by size (to measure the
// crossover of CalibrationOptions::dense_qr_max_residuals).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cstring>
#include <iostream>
#include <set>
#include <string>

#include "armcal/calib/calibration_problem.h"
#include "armcal/calib/calibrator.h"
#include "armcal/io/artifacts.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_csv.h"

namespace {

struct Inputs {
  std::string model = ARMCAL_SOURCE_DIR "/config/gao2016_nominal.yaml";
  std::string poses = ARMCAL_SOURCE_DIR "/datasets/gao2016_sim/ident_50.csv";
  std::string artifacts;
  bool estimate_base_frame = false;
  int num_threads = 1;
  std::string linear_solver;  // empty: armcal's choice by size
};

void SolveOnly(benchmark::State& state, const Inputs& inputs) {
  const armcal::ArmModel nominal = armcal::io::LoadModel(inputs.model);
  armcal::Observations data = armcal::io::LoadPoses(inputs.poses, nominal.num_joints());
  if (!inputs.artifacts.empty()) {
    std::set<std::string> seats;
    for (const armcal::SeatTouch& t : data.seat_touches) seats.insert(t.seat);
    data.lengths = armcal::io::LoadArtifacts(inputs.artifacts, &seats);
  }
  // Calibrate once for the mask its first pass solved with.
  armcal::CalibrationOptions options;
  options.solver.num_threads = inputs.num_threads;
  options.estimate_base_frame = inputs.estimate_base_frame;
  std::string error;
  const auto result = armcal::Calibrate(nominal, nominal, data, options, &error);
  if (!result) {
    state.SkipWithError(error.c_str());
    return;
  }
  armcal::CalibrationProblem::Options problem_options;  // as Calibrate sets them
  problem_options.estimate_base_frame = inputs.estimate_base_frame;
  if (inputs.estimate_base_frame) {
    problem_options.initial_frame = armcal::FitBaseFrame(nominal, data.points);
  }
  armcal::CalibrationProblem problem(nominal, data, problem_options);
  std::vector<bool> held(problem.num_counted(), false);
  for (const std::string& name : result->summary.passes.front().held) {
    const auto column =
        std::find(problem.counted().begin(), problem.counted().end(), problem.Find(name)) -
        problem.counted().begin();
    held[column] = true;
  }
  ceres::Solver::Options solver = armcal::SolverOptionsFor(options, problem.num_residuals());
  if (!inputs.linear_solver.empty() &&
      !ceres::StringToLinearSolverType(inputs.linear_solver, &solver.linear_solver_type)) {
    state.SkipWithError(("unknown linear solver " + inputs.linear_solver).c_str());
    return;
  }
  const std::vector<double> start = problem.Values();
  const armcal::CalibrationProblem::ScopedMask mask(&problem, held);
  ceres::Solver::Summary summary;
  for (auto _ : state) {
    state.PauseTiming();
    size_t offset = 0;
    for (double* block : problem.BlockPointers()) {
      const int size = problem.ceres_problem().ParameterBlockSize(block);
      std::copy(start.begin() + offset, start.begin() + offset + size, block);
      offset += size;
    }
    state.ResumeTiming();
    ceres::Solve(solver, &problem.ceres_problem(), &summary);
  }
  state.counters["poses"] = data.num_poses();
  state.counters["jacobian_evaluations"] = summary.num_jacobian_evaluations;
  state.counters["linear_solver_ms"] = 1e3 * summary.linear_solver_time_in_seconds;
  state.SetLabel(ceres::LinearSolverTypeToString(summary.linear_solver_type_used));
}

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  Inputs inputs;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&](const char* flag) -> const char* {
      const size_t n = std::strlen(flag);
      return arg.compare(0, n, flag) == 0 ? argv[i] + n : nullptr;
    };
    if (const char* v = value("--model=")) {
      inputs.model = v;
    } else if (const char* v = value("--poses=")) {
      inputs.poses = v;
    } else if (const char* v = value("--artifacts=")) {
      inputs.artifacts = v;
    } else if (const char* v = value("--num_threads=")) {
      inputs.num_threads = std::max(1, std::atoi(v));
    } else if (const char* v = value("--linear_solver=")) {
      inputs.linear_solver = v;
    } else if (arg == "--estimate_base_frame") {
      inputs.estimate_base_frame = true;
    } else {
      std::cerr << "ceres_floor: unknown argument " << arg << "\n";
      return 1;
    }
  }
  benchmark::RegisterBenchmark("CeresSolve", SolveOnly, inputs)
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime();
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
