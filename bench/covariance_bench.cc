// Covariance of the free parameters: our dense QR of the column-scaled
// Jacobian against ceres::Covariance with DENSE_SVD, at the solution of the
// seed arm's calibration.
#include <benchmark/benchmark.h>

#include <algorithm>

#include "armcal/calib/calibrator.h"
#include "armcal/calib/covariance.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_csv.h"
#include "armcal/sim/simulator.h"

namespace {

struct Fixture {
  armcal::ArmModel calibrated;
  armcal::Observations data;
  std::vector<std::string> held;
};

Fixture Make(int poses) {
  const armcal::ArmModel nominal =
      armcal::io::LoadModel(ARMCAL_SOURCE_DIR "/config/gao2016_nominal.yaml");
  const armcal::ArmModel truth =
      armcal::io::LoadModel(ARMCAL_SOURCE_DIR "/config/gao2016_table3.yaml");
  armcal::sim::SimulationOptions options;
  options.num_poses = poses;
  options.noise_mm = 0.05;
  Fixture f;
  f.data = armcal::io::ParsePoses(armcal::sim::SimulatePosesCsv(truth, options), "sim.csv",
                                  truth.num_joints());
  std::string error;
  const auto result = armcal::Calibrate(nominal, nominal, f.data, {}, &error);
  f.calibrated = result->model;
  f.held = result->held;
  return f;
}

void BM_Covariance(benchmark::State& state) {
  const Fixture f = Make(static_cast<int>(state.range(0)));
  armcal::CalibrationProblem problem(f.calibrated, f.data, {});
  std::vector<bool> held(problem.num_counted(), false);
  for (int k = 0; k < problem.num_counted(); ++k) {
    const std::string& name = problem.entries()[problem.counted()[k]].name;
    held[k] = std::find(f.held.begin(), f.held.end(), name) != f.held.end();
  }
  armcal::CovarianceOptions options;
  options.method = state.range(1) == 0 ? armcal::CovarianceMethod::kDenseQr
                                       : armcal::CovarianceMethod::kCeresDenseSvd;
  for (auto _ : state) {
    auto report = armcal::EstimateCovariance(problem, held, options);
    if (!report.ok) state.SkipWithError(report.failure.c_str());
    benchmark::DoNotOptimize(report);
  }
  state.SetLabel(armcal::CovarianceMethodName(options.method));
}
BENCHMARK(BM_Covariance)
    ->ArgNames({"poses", "method"})
    ->Args({50, 0})
    ->Args({50, 1})
    ->Args({10000, 0})
    ->Args({10000, 1})
    ->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
