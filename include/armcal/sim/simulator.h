// Synthetic calibration data with a known truth.
//
// Joint readings are drawn uniformly within the model's joint limits. The
// written reading is rounded to `joint_decimals` degrees *before* the probe
// position is computed, so the written position is exactly FK(written reading)
// + measurement noise (printed with `position_decimals`, 1e-10 mm by default).
// With joint_noise_deg > 0 the true angle differs from the written reading by
// Gaussian encoder noise: position = FK(true angle) + noise.
//
//   armcal::sim::SimulationOptions options;
//   options.num_poses = 50;  options.noise_mm = 0.05;  options.seed = 1;
//   std::string csv = armcal::sim::SimulatePosesCsv(truth, options);
//
// Thread safety: the functions keep no state (each draws from its own Rng);
// PerturbModel uses the caller's Rng, which must not be shared between threads.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "armcal/kinematics/arm_model.h"
#include "armcal/sim/random.h"

namespace armcal::sim {

/// The most rows one simulation writes (poses and touches): ten million
/// rows are about 1.2 GB of CSV and 4 GB of memory; 2e9 filled 24 GiB and
/// were killed after 5 minutes.
inline constexpr int kMaxSimulatedRows = 10'000'000;

struct SimulationOptions {
  int num_poses = 50;            // reference-point poses to draw (≥ 0 with seats)
  double noise_mm = 0.0;         // σ of Gaussian noise on x, y, z (mm)
  double joint_noise_deg = 0.0;  // σ of Gaussian encoder noise (deg)
  uint64_t seed = 1;             // seeds the generator of random.h
  int joint_decimals = 6;        // decimals of the written readings (deg)
  int position_decimals = 10;    // decimals of the written positions (mm)
  // Seat touches: for each seat, touches_per_seat articulations reaching the
  // seat (inverse kinematics from random starts within the limits), the
  // touched point displaced by Gaussian touch noise.
  std::map<std::string, Eigen::Vector3d> seats;  // mm, arm base frame
  int touches_per_seat = 20;
  double touch_noise_mm = 0.0;
  // Reference points written in an instrument's frame: x = R·p_base + T.
  bool instrument_frame = false;
  Eigen::Vector3d frame_rotation_deg = Eigen::Vector3d::Zero();    // rotation vector
  Eigen::Vector3d frame_translation_mm = Eigen::Vector3d::Zero();  // T

  bool IsValid(std::string* why) const;
};

struct SimulatedPose {
  std::vector<double> joints_deg;  // as written
  double position_mm[3];           // as written (rounded); unused for seat rows
  std::string seat;                // non-empty for a seat touch
};

/// A seat touch that no articulation within the joint limits reaches.
class UnreachableSeat : public std::runtime_error {
 public:
  UnreachableSeat(std::string seat, const std::string& message)
      : std::runtime_error(message), seat_(std::move(seat)) {}
  const std::string& seat() const { return seat_; }

 private:
  std::string seat_;
};

/// Draws the poses (same options → same poses, bit for bit). Throws
/// std::invalid_argument for options or a model that are not IsValid,
/// std::overflow_error for a written reading or coordinate that the readers
/// would refuse (beyond ±1e6° or ±1e6 mm), and UnreachableSeat when no
/// articulation within the joint limits reaches a seat touch (50 bounded,
/// then 200 free and 200 bounded random starts).
std::vector<SimulatedPose> SimulatePoses(const ArmModel& truth, const SimulationOptions& options);

/// The poses as a pose CSV with header "id,q1..qN,x,y,z" (and ",seat" when
/// there are seat touches); the comment lines (may be empty) come first.
std::string PosesToCsv(const std::vector<SimulatedPose>& poses, int num_joints,
                       const SimulationOptions& options, const std::string& comment);

/// SimulatePoses then PosesToCsv.
std::string SimulatePosesCsv(const ArmModel& truth, const SimulationOptions& options,
                             const std::string& comment = "");

/// The artifact YAML for calibrated lengths between the given seat pairs,
/// at their true distances. Throws std::invalid_argument for a distance
/// beyond ±1e6 mm, which the artifact reader would refuse.
std::string LengthsYaml(const std::map<std::string, Eigen::Vector3d>& seats,
                        const std::vector<std::pair<std::string, std::string>>& pairs,
                        double sigma_mm);

/// A "true" arm: each length (d, a, l) moved by N(0, length_sigma_mm²) and each
/// angle (theta, alpha, and beta where given) by N(0, angle_sigma_deg²), in
/// canonical order. probe_x, probe_y unchanged. Throws std::invalid_argument
/// for a σ that is neither 0 nor 1e-6 to 1e6.
ArmModel PerturbModel(const ArmModel& nominal, double length_sigma_mm, double angle_sigma_deg,
                      Rng* rng);

}  // namespace armcal::sim
