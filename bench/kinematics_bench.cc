// Forward-kinematics throughput on one core, seed arm, random poses: the
// probe position (BatchKinematics, double) and the position with its
// derivatives w.r.t. the 27 parameters (ceres::Jet, as the calibration's
// cost functions and ProbeCovariance take them).
#include <benchmark/benchmark.h>
#include <ceres/jet.h>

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

void BM_ProbePositions(benchmark::State& state) {
  static const Poses poses;
  const armcal::BatchKinematics fk(poses.model);
  std::vector<double> out(poses.count * 3);
  for (auto _ : state) {
    fk.ProbePositions(poses.joints.data(), poses.count, out.data());
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(state.iterations() * poses.count);
}
BENCHMARK(BM_ProbePositions);

void BM_ProbePositionJacobians(benchmark::State& state) {
  static const Poses poses;
  using Jet = ceres::Jet<double, 27>;
  const armcal::ArmModel& m = poses.model;
  Jet values[27];
  for (int i = 0; i < 6; ++i) {
    values[4 * i] = Jet(m.links[i].theta, 4 * i);
    values[4 * i + 1] = Jet(m.links[i].d, 4 * i + 1);
    values[4 * i + 2] = Jet(m.links[i].a, 4 * i + 2);
    values[4 * i + 3] = Jet(m.links[i].alpha, 4 * i + 3);
  }
  values[24] = Jet(m.probe.x, 24);
  values[25] = Jet(m.probe.y, 25);
  values[26] = Jet(m.probe.l, 26);
  const Jet* links[6] = {&values[0], &values[4], &values[8], &values[12], &values[16], &values[20]};
  for (auto _ : state) {
    for (size_t i = 0; i < poses.count; ++i) {
      Eigen::Matrix<Jet, 3, 1> p =
          armcal::ProbePosition<Jet>(links, &values[24], &poses.joints[i * 6], 6);
      benchmark::DoNotOptimize(p);  // every derivative, not only those read
    }
  }
  state.SetItemsProcessed(state.iterations() * poses.count);
}
BENCHMARK(BM_ProbePositionJacobians);

}  // namespace

BENCHMARK_MAIN();
