// Forward-kinematics throughput on one core: the scalar ProbePosition() loop
// against BatchKinematics (vectorised across poses), seed arm, random poses.
#include <benchmark/benchmark.h>

#include <vector>

#include "armcal/io/model_io.h"
#include "armcal/kinematics/batch_kinematics.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/sim/random.h"

namespace {

struct Poses {
  armcal::ArmModel model = armcal::io::LoadModel(ARMCAL_SOURCE_DIR "/config/gao2016_table3.yaml");
  std::vector<double> joints;
  size_t count = 1 << 16;
  Poses() {
    armcal::sim::Rng rng(1);
    joints.resize(count * 6);
    for (double& q : joints) q = rng.Uniform(-3.14, 3.14);
  }
};

void BM_ScalarFk(benchmark::State& state) {
  static const Poses poses;
  std::vector<double> out(poses.count * 3);
  for (auto _ : state) {
    for (size_t i = 0; i < poses.count; ++i) {
      const Eigen::Vector3d p = armcal::ProbePosition(poses.model, &poses.joints[i * 6]);
      out[3 * i] = p[0];
      out[3 * i + 1] = p[1];
      out[3 * i + 2] = p[2];
    }
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(state.iterations() * poses.count);
}
BENCHMARK(BM_ScalarFk);

void BM_BatchFk(benchmark::State& state) {
  static const Poses poses;
  const armcal::BatchKinematics fk(poses.model);
  std::vector<double> out(poses.count * 3);
  for (auto _ : state) {
    fk.ProbePositions(poses.joints.data(), poses.count, out.data());
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(state.iterations() * poses.count);
}
BENCHMARK(BM_BatchFk);

}  // namespace

BENCHMARK_MAIN();
