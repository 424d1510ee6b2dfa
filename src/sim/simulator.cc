#include "armcal/sim/simulator.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "armcal/data/observations.h"
#include "armcal/io/artifacts.h"
#include "armcal/io/number_format.h"
#include "armcal/io/text_table.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/sim/inverse_kinematics.h"

namespace armcal::sim {
namespace {

// The value a reader gets back from the text written with `decimals`.
// Throws std::overflow_error for a value no reader takes (a model with
// lengths near 1e308 mm overflows the forward kinematics).
double AsWritten(double value, int decimals) {
  const auto written = io::ParseFiniteDouble(io::FormatFixed(value, decimals));
  if (!written) {
    throw std::overflow_error(
        "the simulated values are not finite numbers: are the model's lengths far too large?");
  }
  return *written;
}

// A joint reading (deg) as written; std::overflow_error beyond the bound
// the readers take.
double JointAsWritten(double value_deg, int decimals) {
  const double written = AsWritten(value_deg, decimals);
  if (!IsAngleDeg(written)) {
    throw std::overflow_error(std::string("a simulated joint reading is not ") + kAngleDegRange +
                              ": is the encoder noise far too large?");
  }
  return written;
}

// A coordinate (mm) as written; std::overflow_error beyond the bound the
// readers take.
double CoordinateAsWritten(double value_mm, int decimals) {
  const double written = AsWritten(value_mm, decimals);
  if (!IsLengthMm(written)) {
    throw std::overflow_error(std::string("a simulated coordinate is not ") + kLengthMmRange +
                              ": the model's lengths (or the instrument frame's translation) "
                              "reach beyond what the readers take");
  }
  return written;
}

}  // namespace

std::string LengthsYaml(const std::map<std::string, Eigen::Vector3d>& seats,
                        const std::vector<std::pair<std::string, std::string>>& pairs,
                        double sigma_mm) {
  std::ostringstream out;
  out << "lengths:\n";
  for (const auto& [a, b] : pairs) {
    const double length_mm = (seats.at(a) - seats.at(b)).norm();
    if (!IsLengthMm(length_mm)) {
      throw std::invalid_argument("the length " + a + "–" + b + " is " +
                                  io::FormatPrintf("%.0f", length_mm) + " mm, not " +
                                  kLengthMmRange + " as an artifact file takes");
    }
    out << "  - {from: " << io::YamlScalar(a) << ", to: " << io::YamlScalar(b)
        << ", length_mm: " << io::FormatFixed(length_mm, 10)
        << ", sigma_mm: " << io::FormatShortest(sigma_mm) << "}\n";
  }
  return out.str();
}

bool SimulationOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  // Each message names the field and ends with the value it got.
  if (num_poses < (seats.empty() ? 1 : 0)) {
    return fail("num_poses must be at least 1" + io::GotValue(num_poses));
  }
  if (!seats.empty() && touches_per_seat < 1) {
    return fail("touches_per_seat must be at least 1" + io::GotValue(touches_per_seat));
  }
  const double rows =
      static_cast<double>(num_poses) + static_cast<double>(seats.size()) * touches_per_seat;
  if (rows > kMaxSimulatedRows) {
    return fail(
        std::string(seats.empty() ? "num_poses asks" : "num_poses and touches_per_seat ask") +
        " for " + std::to_string(static_cast<long long>(rows)) + " rows, more than the " +
        std::to_string(kMaxSimulatedRows) + " a simulation writes");
  }
  for (const auto& [name, position] : seats) {
    if (name.empty()) return fail("a seat needs a name");
    if (!IsPositionMm(position)) {
      return fail("seat " + name + ": its position must lie " + kLengthMmRange);
    }
  }
  // 0 (none) up to the largest σ the readers take.
  auto noise = [](double sigma) { return sigma == 0.0 || IsSigmaMm(sigma); };
  if (!noise(touch_noise_mm)) {
    return fail(std::string("touch_noise_mm must be 0 or a σ of ") + kSigmaMmRange +
                io::GotValue(touch_noise_mm));
  }
  if (!noise(noise_mm)) {
    return fail(std::string("noise_mm must be 0 or a σ of ") + kSigmaMmRange +
                io::GotValue(noise_mm));
  }
  if (!noise(joint_noise_deg)) {
    return fail("joint_noise_deg must be 0 or a σ of 1e-6 to 1e6 deg" +
                io::GotValue(joint_noise_deg));
  }
  for (int k = 0; k < 3; ++k) {
    if (!IsAngleDeg(frame_rotation_deg[k])) {
      return fail(std::string("frame_rotation_deg must lie ") + kAngleDegRange +
                  io::GotValue(frame_rotation_deg[k]));
    }
    if (!IsLengthMm(frame_translation_mm[k])) {
      return fail(std::string("frame_translation_mm must lie ") + kLengthMmRange +
                  io::GotValue(frame_translation_mm[k]));
    }
  }
  if (joint_decimals < 0 || joint_decimals > 15) {
    return fail("joint_decimals must be between 0 and 15" + io::GotValue(joint_decimals));
  }
  if (position_decimals < 0 || position_decimals > 15) {
    return fail("position_decimals must be between 0 and 15" + io::GotValue(position_decimals));
  }
  return true;
}

std::vector<SimulatedPose> SimulatePoses(const ArmModel& truth, const SimulationOptions& options) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("simulation options: " + why);
  if (!truth.IsValid(&why)) throw std::invalid_argument("model: " + why);
  Rng rng(options.seed);
  const int n = truth.num_joints();
  std::vector<SimulatedPose> poses(options.num_poses);
  std::vector<double> true_rad(n);
  for (SimulatedPose& pose : poses) {
    pose.joints_deg.resize(n);
    const Eigen::VectorXd drawn = RandomJointReadings(truth, &rng);
    for (int j = 0; j < n; ++j) {
      const double true_deg = JointAsWritten(RadToDeg(drawn[j]), options.joint_decimals);
      true_rad[j] = DegToRad(true_deg);
      pose.joints_deg[j] = true_deg;
    }
    // Noise is drawn even when its σ is 0, so that one seed gives the same
    // joint angles whatever the noise levels.
    for (int j = 0; j < n; ++j) {
      const double noise = rng.Normal();
      if (options.joint_noise_deg > 0.0) {
        pose.joints_deg[j] = JointAsWritten(pose.joints_deg[j] + options.joint_noise_deg * noise,
                                            options.joint_decimals);
      }
    }
    Eigen::Vector3d p = ProbePosition(truth, true_rad.data());
    if (options.instrument_frame) {
      const Eigen::Vector3d rv = options.frame_rotation_deg * (kPi / 180.0);
      const Eigen::Matrix3d r =
          rv.norm() > 0 ? Eigen::AngleAxisd(rv.norm(), rv.normalized()).toRotationMatrix()
                        : Eigen::Matrix3d::Identity();
      p = r * p + options.frame_translation_mm;
    }
    for (int k = 0; k < 3; ++k) {
      const double noise = options.noise_mm * rng.Normal();
      pose.position_mm[k] = CoordinateAsWritten(p[k] + noise, options.position_decimals);
    }
  }
  // Seat touches: the touched point (seat + touch noise) reached by inverse
  // kinematics, then encoder noise on the written reading. (The limits bound
  // the first 50 solves, as they always have here: the shipped seat data
  // regenerate. Narrow joint limits can miss them all; then 200 free and 200
  // bounded starts.)
  Rng seat_rng(options.seed ^ 0x5ea75ea75ea7ULL);
  for (const auto& [name, centre] : options.seats) {
    for (int t = 0; t < options.touches_per_seat; ++t) {
      Eigen::Vector3d target = centre;
      for (int k = 0; k < 3; ++k) target[k] += options.touch_noise_mm * seat_rng.Normal();
      auto q = ReachPoint(truth, target, &seat_rng, 50, JointLimitHandling::kBounds);
      if (!q) q = ReachPoint(truth, target, &seat_rng, 200);
      if (!q) {
        // With touch noise the target is off the seat: an arm whose reach
        // there is a surface (two joints, say) reaches the seat, not it.
        const bool noisy = options.touch_noise_mm > 0.0;
        throw UnreachableSeat(
            name,
            io::DescribeSeat(name, centre) + ", touch " + std::to_string(t + 1) +
                ": no articulation of the arm within its joint limits reaches " +
                (noisy ? "its touched point " + io::FormatPrintf("%.3g", (target - centre).norm()) +
                             " mm from the seat"
                       : std::string("it")) +
                " (inverse kinematics from 450 random starts" +
                (noisy ? "; --touch_noise_mm moves the touched point off the seat, and an "
                         "arm whose reach near the seat is a surface, or a seat at the edge "
                         "of the reach, misses points off it)"
                       : ")"));
      }
      SimulatedPose pose;
      pose.seat = name;
      pose.joints_deg.resize(n);
      std::fill(std::begin(pose.position_mm), std::end(pose.position_mm), 0.0);
      for (int j = 0; j < n; ++j) {
        pose.joints_deg[j] =
            JointAsWritten(RadToDeg((*q)[j]) + options.joint_noise_deg * seat_rng.Normal(),
                           options.joint_decimals);
      }
      poses.push_back(pose);
    }
  }
  return poses;
}

std::string PosesToCsv(const std::vector<SimulatedPose>& poses, int num_joints,
                       const SimulationOptions& options, const std::string& comment) {
  std::ostringstream out;
  if (!comment.empty()) {
    std::istringstream lines(comment);
    std::string line;
    while (std::getline(lines, line)) out << "# " << line << "\n";
  }
  bool seats = false;
  for (const SimulatedPose& p : poses) seats |= !p.seat.empty();
  out << "id";
  for (int j = 1; j <= num_joints; ++j) out << ",q" << j;
  out << (seats ? ",x,y,z,seat\n" : ",x,y,z\n");
  for (size_t i = 0; i < poses.size(); ++i) {
    out << (poses[i].seat.empty() ? "p" : "s") << (i + 1);
    for (double q : poses[i].joints_deg) {
      out << "," << io::FormatFixed(q, options.joint_decimals);
    }
    if (poses[i].seat.empty()) {
      for (double x : poses[i].position_mm) {
        out << "," << io::FormatFixed(x, options.position_decimals);
      }
      if (seats) out << ",";
    } else {
      out << ",,,," << io::CsvField(poses[i].seat);
    }
    out << "\n";
  }
  return out.str();
}

std::string SimulatePosesCsv(const ArmModel& truth, const SimulationOptions& options,
                             const std::string& comment) {
  return PosesToCsv(SimulatePoses(truth, options), truth.num_joints(), options, comment);
}

ArmModel PerturbModel(const ArmModel& nominal, double length_sigma_mm, double angle_sigma_deg,
                      Rng* rng) {
  for (const auto& [name, sigma] : {std::pair{"length_sigma_mm", length_sigma_mm},
                                    std::pair{"angle_sigma_deg", angle_sigma_deg}}) {
    if (sigma != 0.0 && !IsSigmaMm(sigma)) {  // the same numbers in deg for an angle
      throw std::invalid_argument(std::string(name) + " must be 0 or a σ of 1e-6 to 1e6, got " +
                                  io::FormatShortest(sigma));
    }
  }
  ArmModel truth = nominal;
  const double angle_sigma = DegToRad(angle_sigma_deg);
  for (const ParameterId& id : KinematicParameters(nominal, false)) {
    const double sigma = IsAngle(id.kind) ? angle_sigma : length_sigma_mm;
    SetParameter(&truth, id, GetParameter(truth, id) + sigma * rng->Normal());
  }
  return truth;
}

}  // namespace armcal::sim
