// The seed arm's models and the shipped datasets, loaded once per test binary,
// and simulated observations of a known arm.
#pragma once

#include <map>
#include <string>

#include "armcal/calib/calibrator.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_csv.h"
#include "armcal/sim/simulator.h"
#include "test_arms.h"

namespace armcal::testing {

struct SeedData {
  ArmModel nominal = io::LoadModel(SourcePath("config/gao2016_nominal.yaml"));
  ArmModel table3 = io::LoadModel(SourcePath("config/gao2016_table3.yaml"));
  Observations ident = io::LoadPoses(SourcePath("datasets/gao2016_sim/ident_50.csv"), 6);
  Observations valid = io::LoadPoses(SourcePath("datasets/gao2016_sim/valid_200.csv"), 6);
};

inline const SeedData& Seed() {
  static const SeedData* data = new SeedData;
  return *data;
}

/// Observations simulated from `truth`, through the CSV text a user would get.
inline Observations SimulateObservations(const ArmModel& truth,
                                         const sim::SimulationOptions& options) {
  return io::ParsePoses(sim::SimulatePosesCsv(truth, options), "sim.csv", truth.num_joints());
}

inline Observations SimulateObservations(const ArmModel& truth, int poses, double noise_mm,
                                         uint64_t seed) {
  sim::SimulationOptions options;
  options.num_poses = poses;
  options.noise_mm = noise_mm;
  options.seed = seed;
  return SimulateObservations(truth, options);
}

/// A calibrated length between two of `seats`, at their distance.
inline ArtifactLength BallBar(const std::map<std::string, Eigen::Vector3d>& seats,
                              const std::string& from, const std::string& to, double sigma_mm) {
  ArtifactLength bar;
  bar.from = from;
  bar.to = to;
  bar.length_mm = (seats.at(from) - seats.at(to)).norm();
  bar.sigma_mm = sigma_mm;
  return bar;
}

/// `data` with every point and touch stating the σ a calibration weighed
/// its kind by (FitReport::sigma_points_mm, sigma_seat_touches_mm).
inline Observations WithKindSigmas(Observations data, const FitReport& fit) {
  for (ReferencePoint& p : data.points) {
    p.sigma_mm.setConstant(fit.sigma_points_mm);
    p.has_sigma = true;
  }
  for (SeatTouch& t : data.seat_touches) {
    t.sigma_mm.setConstant(fit.sigma_seat_touches_mm);
    t.has_sigma = true;
  }
  return data;
}

}  // namespace armcal::testing
