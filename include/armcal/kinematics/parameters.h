// Names of the kinematic parameters (DESIGN.md §1) and access by name.
//
// Names: theta<i>, d<i>, a<i>, alpha<i> (and beta<i> on links that carry
// it) for joint i = 1..N, then l, probe_x, probe_y. The canonical order is
// joint by joint {theta, d, a, alpha[, beta]}, then l, then (only where
// freed) probe_x, probe_y. Values are internal units (rad,
// mm); FileUnit/ToFileUnits convert for files and reports.
//
//   auto id = armcal::ParseParameterName("alpha6", model);  // {kAlpha, 6}
//   double v = armcal::GetParameter(model, *id);          // radians
//
// Thread safety: pure functions; SetParameter writes only the model passed.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "armcal/kinematics/arm_model.h"

namespace armcal {

enum class ParameterKind {
  kTheta,
  kD,
  kA,
  kAlpha,
  kBeta,  // Hayati's twist about y, only on links with DhLink::has_beta
  kProbeL,
  kProbeX,
  kProbeY,
  // Parameters of a calibration that are not part of the arm: seat positions
  // (mm) and the instrument frame's rotation (rad) and translation (mm).
  kSeat,
  kFrameRotation,
  kFrameTranslation
};

/// One kinematic parameter; joint is 1-based for link parameters, 0 for the
/// probe.
struct ParameterId {
  ParameterKind kind = ParameterKind::kTheta;
  int joint = 0;
  bool operator==(const ParameterId& o) const { return kind == o.kind && joint == o.joint; }
};

std::string ParameterName(const ParameterId& id);

/// The id named `name` for `model`, or nullopt: beta<i> only where link i
/// carries beta.
std::optional<ParameterId> ParseParameterName(const std::string& name, const ArmModel& model);

/// The kind of any parameter a calibration of `model` can have: the arm's
/// (ParseParameterName), seat_<id>_x|y|z (kSeat) or base_rx|ry|rz,
/// base_tx|ty|tz (kFrameRotation, kFrameTranslation); nullopt otherwise.
std::optional<ParameterKind> CalibrationParameterKind(const std::string& name,
                                                      const ArmModel& model);

/// "theta<i>, d<i>, a<i>, alpha<i> for i = 1..N[, beta<i> for i in {…}], l,
/// probe_x, probe_y": the names of `model`'s parameters, for messages.
std::string ParameterNamesHelp(const ArmModel& model);

bool IsAngle(ParameterKind kind);
/// A parameter of the arm (a link's or the probe's), which the model file
/// carries; false for a calibration's seats and instrument frame.
bool IsArmParameter(ParameterKind kind);

/// "deg" for angles, "mm" for lengths.
const char* FileUnit(ParameterKind kind);

/// Internal value (rad or mm) to file units (deg or mm), and back.
double ToFileUnits(ParameterKind kind, double internal_value);
double FromFileUnits(ParameterKind kind, double file_value);

/// `to` − `from` in file units; for an angle the shortest way round the
/// circle, in (-180°, 180°]: 180° to -179.95° is a change of 0.05°.
double FileUnitChange(ParameterKind kind, double from, double to);

/// The parameters of DESIGN.md §1 in canonical order (4N+1, one more per
/// link with beta); with include_probe_xy, probe_x and probe_y follow.
std::vector<ParameterId> KinematicParameters(const ArmModel& model, bool include_probe_xy);
/// The same for an arm of num_joints joints without beta.
std::vector<ParameterId> KinematicParameters(int num_joints, bool include_probe_xy);

/// The parameter's value; std::out_of_range for a joint outside the model,
/// std::invalid_argument for seat and frame parameters and for beta on a
/// link without it.
double GetParameter(const ArmModel& model, const ParameterId& id);
void SetParameter(ArmModel* model, const ParameterId& id, double value);

/// Degrees to radians and back.
inline constexpr double kPi = 3.14159265358979323846;
inline double DegToRad(double deg) { return deg * (kPi / 180.0); }
inline double RadToDeg(double rad) { return rad * (180.0 / kPi); }

/// The largest angle armcal takes, in degrees: a joint reading, a joint
/// limit, theta, alpha, beta (2,778 turns). Beyond it a double cannot
/// resolve a calibration's step (at theta = 1e300 deg the spacing of doubles
/// is 1e284 deg: calibration could not move it), and random poses within
/// limits of ±1e300 deg are as meaningless.
inline constexpr double kMaxAngleDeg = 1e6;
inline bool IsAngleDeg(double value_deg) {
  return value_deg >= -kMaxAngleDeg && value_deg <= kMaxAngleDeg;
}
/// The same bound in radians (the file's 1e6 deg converts to exactly it).
inline bool IsAngleRad(double value_rad) {
  return value_rad >= -DegToRad(kMaxAngleDeg) && value_rad <= DegToRad(kMaxAngleDeg);
}
/// "within ±1e6 deg", for messages.
inline constexpr char kAngleDegRange[] = "within ±1e6 deg";

/// How far a joint moved over its readings (rad): the shortest arc of the
/// circle that holds them all, so that readings of 179° and −179°, or 10°
/// and 370° (a multi-turn encoder), count as the 2° and 0° they are.
double JointTravelRad(std::vector<double> readings_rad);

}  // namespace armcal
