// Observation types a calibration consumes (knows no file formats).
//
// A reference point is a pose whose probe position was measured by an
// instrument: residual FK(q) − x, divided per axis by its standard deviation.
// A seat touch is a pose in which the probe sat in a fixed physical seat
// (cone, nest) whose position is unknown. Joint readings are radians.
//
// Thread safety: value types; concurrent reads are safe.
#pragma once

#include <Eigen/Core>
#include <set>
#include <string>
#include <vector>

namespace armcal {

/// Where an observation came from, for messages and reports.
struct SourceLocation {
  std::string file;
  int line = 0;  // 1-based; 0 when not from a file
};

struct ReferencePoint {
  Eigen::VectorXd joints_rad;               // N encoder readings
  Eigen::Vector3d position_mm;              // measured probe position
  Eigen::Vector3d sigma_mm{1.0, 1.0, 1.0};  // per-axis standard deviation
  bool has_sigma = false;                   // sigma came from the file
  std::string id;
  SourceLocation source;
};

struct SeatTouch {
  Eigen::VectorXd joints_rad;
  std::string seat;  // seat identifier
  Eigen::Vector3d sigma_mm{1.0, 1.0, 1.0};
  bool has_sigma = false;
  std::string id;
  SourceLocation source;
};

/// A calibrated length between two seats (ball bar, length artifact).
struct ArtifactLength {
  std::string from, to;  // seat identifiers
  double length_mm = 0.0;
  double sigma_mm = 0.0;  // > 0
  SourceLocation source;
};

/// The measurement standard deviations armcal takes (mm): a nanometre to a
/// kilometre. Beyond them the whitened residuals and their squares overflow
/// or lose every digit (σ = 1e-200 mm left every parameter "not excited"),
/// and no instrument measures so.
inline constexpr double kMinSigmaMm = 1e-6;
inline constexpr double kMaxSigmaMm = 1e6;
inline bool IsSigmaMm(double sigma_mm) {
  return sigma_mm >= kMinSigmaMm && sigma_mm <= kMaxSigmaMm;
}
/// "1e-6 to 1e6 mm (a nanometre to a kilometre)", for messages.
inline constexpr char kSigmaMmRange[] = "1e-6 to 1e6 mm (a nanometre to a kilometre)";

/// The seats one calibration takes. Each seat adds three unknowns, and the
/// analyses factor the Jacobian densely (cubic in the unknowns): 200 seats
/// of 5 touches each take 5 s to calibrate, 500 a minute, 2,000 hours.
/// Physical seat plates carry a few to a few dozen cones.
inline constexpr int kMaxSeats = 200;

struct Observations {
  std::vector<ReferencePoint> points;
  std::vector<SeatTouch> seat_touches;
  std::vector<ArtifactLength> lengths;
  int num_joints = 0;

  int num_poses() const { return static_cast<int>(points.size() + seat_touches.size()); }
};

/// The names of the seats `touches` touch.
inline std::set<std::string> TouchedSeats(const std::vector<SeatTouch>& touches) {
  std::set<std::string> seats;
  for (const SeatTouch& t : touches) seats.insert(t.seat);
  return seats;
}

}  // namespace armcal
