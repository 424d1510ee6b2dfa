// End-to-end calibration of the seed arm (analysis, solve, re-analysis,
// covariance) on simulated reference points.
#include <benchmark/benchmark.h>

#include "armcal/calib/calibrator.h"
#include "armcal/io/model_io.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/sim/simulator.h"

namespace {

armcal::Observations Simulate(const armcal::ArmModel& truth, int poses) {
  armcal::sim::SimulationOptions options;
  options.num_poses = poses;
  options.noise_mm = 0.05;
  armcal::Observations data;
  data.num_joints = truth.num_joints();
  for (const auto& p : armcal::sim::SimulatePoses(truth, options)) {
    armcal::ReferencePoint point;
    point.joints_rad.resize(truth.num_joints());
    for (int j = 0; j < truth.num_joints(); ++j) {
      point.joints_rad[j] = armcal::DegToRad(p.joints_deg[j]);
    }
    point.position_mm = {p.position_mm[0], p.position_mm[1], p.position_mm[2]};
    data.points.push_back(point);
  }
  return data;
}

void BM_CalibrateSeedArm(benchmark::State& state) {
  const armcal::ArmModel nominal =
      armcal::io::LoadModel(ARMCAL_SOURCE_DIR "/config/gao2016_nominal.yaml");
  const armcal::ArmModel truth =
      armcal::io::LoadModel(ARMCAL_SOURCE_DIR "/config/gao2016_table3.yaml");
  const armcal::Observations data = Simulate(truth, static_cast<int>(state.range(0)));
  armcal::CalibrationOptions options;
  options.num_threads = static_cast<int>(state.range(1));
  for (auto _ : state) {
    std::string error;
    auto result = armcal::Calibrate(nominal, nominal, data, options, &error);
    if (!result) state.SkipWithError(error.c_str());
    benchmark::DoNotOptimize(result);
  }
  state.counters["poses"] = static_cast<double>(state.range(0));
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_CalibrateSeedArm)
    ->Args({50, 1})
    ->Args({10000, 1})
    ->Args({10000, 2})
    ->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
