// How far off may the initial parameters be? (seed §1 claims "not too
// exaggerated" is enough). For each offset size, many random starts: every
// length (d, a, l) moved by ±L mm and every angle (theta, alpha) by ±A deg
// with random signs; a start converges when its calibrated model predicts the
// 200 validation poses within 1e-6 mm of the calibration from the nominal.
// Prints a table for docs/CALIBRATION.md.
#include <cstdio>

#include "armcal/calib/calibrator.h"
#include "armcal/eval/error_statistics.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_csv.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/sim/random.h"

int main() {
  using namespace armcal;
  const ArmModel nominal = io::LoadModel(ARMCAL_SOURCE_DIR "/config/gao2016_nominal.yaml");
  const Observations ident =
      io::LoadPoses(ARMCAL_SOURCE_DIR "/datasets/gao2016_sim/ident_50.csv", 6);
  const Observations valid =
      io::LoadPoses(ARMCAL_SOURCE_DIR "/datasets/gao2016_sim/valid_200.csv", 6);
  std::string error;
  const auto reference = Calibrate(nominal, nominal, ident, {}, &error);
  if (!reference) {
    std::fprintf(stderr, "%s\n", error.c_str());
    return 1;
  }
  const int trials = 20;
  const double offsets[][2] = {{1, 0.5},  {5, 2},    {10, 5},   {20, 10}, {50, 20},
                               {100, 30}, {200, 45}, {300, 60}, {500, 90}};
  std::printf("| lengths ± (mm) | angles ± (deg) | converged | median iterations |\n");
  std::printf("|---|---|---|---|\n");
  sim::Rng rng(2016);
  for (const auto& o : offsets) {
    int converged = 0;
    std::vector<int> iterations;
    for (int t = 0; t < trials; ++t) {
      ArmModel start = nominal;
      for (const ParameterId& id : KinematicParameters(6, false)) {
        const double sign = rng.Uniform() < 0.5 ? -1.0 : 1.0;
        const double delta = IsAngle(id.kind) ? DegToRad(o[1]) : o[0];
        SetParameter(&start, id, GetParameter(start, id) + sign * delta);
      }
      const auto result = Calibrate(nominal, start, ident, {}, &error);
      if (!result) continue;
      double worst = 0.0;
      for (const ReferencePoint& p : valid.points) {
        worst = std::max(worst, (ProbePosition(result->model, p.joints_rad.data()) -
                                 ProbePosition(reference->model, p.joints_rad.data()))
                                    .norm());
      }
      if (worst < 1e-6) {
        ++converged;
        int its = 0;
        for (const SolvePass& pass : result->summary.passes) its += pass.iterations;
        iterations.push_back(its);
      }
    }
    std::sort(iterations.begin(), iterations.end());
    std::printf(
        "| %g | %g | %d/%d | %s |\n", o[0], o[1], converged, trials,
        iterations.empty() ? "-" : std::to_string(iterations[iterations.size() / 2]).c_str());
  }
  return 0;
}
