// armcal_apply's engine (io::ConvertPoseStream) on a 1,000,000-row pose file:
// read, parse, batch FK, format, write.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <fstream>

#include "armcal/io/atomic_file.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_stream.h"
#include "armcal/sim/simulator.h"

namespace {

const char kInput[] = "/tmp/armcal_apply_bench_1M.csv";
const char kOutput[] = "/tmp/armcal_apply_bench_1M.out.csv";

void BM_ConvertPoseStream(benchmark::State& state) {
  const armcal::ArmModel model =
      armcal::io::LoadModel(ARMCAL_SOURCE_DIR "/config/gao2016_table3.yaml");
  const size_t rows = static_cast<size_t>(state.range(0));
  armcal::sim::SimulationOptions options;
  options.num_poses = static_cast<int>(rows);
  armcal::io::WriteFileAtomically(kInput, armcal::sim::SimulatePosesCsv(model, options));
  for (auto _ : state) {
    const auto summary = armcal::io::ConvertPoseStream(model, kInput, kOutput, {});
    if (summary.rows != rows) state.SkipWithError("row count");
  }
  state.SetItemsProcessed(state.iterations() * rows);
  std::remove(kInput);
  std::remove(kOutput);
}
BENCHMARK(BM_ConvertPoseStream)->Arg(1000000)->Unit(benchmark::kMillisecond)->Iterations(3);

}  // namespace

BENCHMARK_MAIN();
