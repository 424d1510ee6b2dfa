// The serial arm: Denavit–Hartenberg links plus a probe offset.
//
// Joint i (1-based) with encoder reading q_i contributes, in the standard
// convention (seed eq. 1; `convention: dh`),
//
//   T_i = Rz(q_i + theta_i) · Tz(d_i) · Tx(a_i) · Rx(alpha_i) [· Ry(beta_i)]
//
// and in Craig's modified convention (`convention: mdh`, row i holds
// alpha_{i-1}, a_{i-1}, theta_i, d_i under the names alpha<i>, a<i>, ...),
//
//   T_i = Rx(alpha_i) [· Ry(beta_i)] · Tx(a_i) · Rz(q_i + theta_i) · Tz(d_i).
//
// beta_i (Hayati) exists only on links that carry it (DhLink::has_beta): it
// keeps a small error of nearly parallel axes small where d_i would jump.
// The probe tip in the base frame is, seed eq. (2),
//
//   p = T_1 · … · T_N · [probe.x, probe.y, probe.l, 1]^T.
//
// Invariants: angles are radians, lengths millimetres (files use degrees and
// are converted by armcal::io only); 1 ≤ links.size() ≤ kMaxJoints;
// joint_limits is empty or has one entry per joint; in the standard
// convention the last link carries no beta (there is no next joint axis: a
// tilt of the probe is probe_x and l).
//
//   armcal::ArmModel arm = armcal::io::LoadModel("config/gao2016_nominal.yaml");
//   double q[6] = {0, 0.5, 0, -0.3, 0, 0.2};               // radians
//   Eigen::Vector3d tip = armcal::ProbePosition(arm, q);    // millimetres
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

namespace armcal {

/// Largest joint count a model may have (files with more are rejected).
inline constexpr int kMaxJoints = 12;

/// The largest length (d, a, probe) and coordinate armcal takes, in mm: a
/// kilometre. No arm or instrument measures beyond it, and within it the
/// kinematics cannot overflow (d = 1e308 mm made a probe position of inf).
inline constexpr double kMaxLengthMm = 1e6;
inline bool IsLengthMm(double value_mm) {
  return value_mm >= -kMaxLengthMm && value_mm <= kMaxLengthMm;
}
/// A point (mm) whose coordinates are all finite and IsLengthMm. (Eigen's
/// maxCoeff may pass over a NaN, hence allFinite first.)
inline bool IsPositionMm(const Eigen::Vector3d& point_mm) {
  return point_mm.allFinite() && IsLengthMm(point_mm.cwiseAbs().maxCoeff());
}
/// "within ±1e6 mm (a kilometre)", for messages.
inline constexpr char kLengthMmRange[] = "within ±1e6 mm (a kilometre)";

/// The link convention of a model file (`convention: dh | mdh`).
enum class DhConvention { kStandard, kModified };

/// "dh" or "mdh".
const char* DhConventionName(DhConvention convention);

/// Why a standard-DH model may not carry beta on its last link.
inline constexpr const char* kBetaOnLastLink =
    "beta is not allowed on the last link of a dh model: Hayati's beta aligns the next joint "
    "axis, and the last link has none (a tilt of the probe is probe_x and l)";

/// One DH link. theta is the zero offset added to the encoder reading. The
/// doubles are in the order of the forward kinematics' link block (theta, d,
/// a, alpha, beta).
struct DhLink {
  double theta = 0.0;  // rad
  double d = 0.0;      // mm
  double a = 0.0;      // mm
  double alpha = 0.0;  // rad
  double beta = 0.0;   // rad, Hayati's twist about y; 0 unless has_beta
  bool has_beta = false;
};

/// Probe tip in the last frame: (x, y, l). x and y are constants of the model
/// unless a calibration frees them.
struct ProbeOffset {
  double x = 0.0;  // mm
  double y = 0.0;  // mm
  double l = 0.0;  // mm
};

/// Range of an encoder reading, radians, min < max.
struct JointLimit {
  double min = 0.0;
  double max = 0.0;
};

/// Covariance of calibrated parameters (internal units: rad, mm), carried by
/// a calibrated model so that any consumer can propagate it to points.
/// Invariant: matrix is names.size() square and symmetric.
struct ParameterCovariance {
  std::vector<std::string> names;  // parameter names (DESIGN.md §1)
  Eigen::MatrixXd matrix;
};

/// What is known of the parameters before measuring: 1σ tolerances around
/// the nominal values (internal units: mm, rad), for a maximum a posteriori
/// calibration (calib/calibrator.h). A parameter no σ covers has no prior.
/// Invariant: every σ is finite and > 0.
struct ParameterPrior {
  std::optional<double> length_mm;  // every d, a, l (and probe_x, probe_y when freed)
  std::optional<double> angle_rad;  // every theta, alpha (and beta)
  /// One parameter's own σ, overriding the defaults: an arm parameter, or a
  /// seat (seat_<id>_x|y|z, mm) or the instrument frame (base_rx|ry|rz, rad;
  /// base_tx|ty|tz, mm) of a calibration. line and column place it in
  /// `source` for messages (0 when not from a file).
  struct Entry {
    std::string name;
    double sigma = 0.0;
    int line = 0, column = 0;
  };
  std::vector<Entry> parameters;
  std::string source;  // the file it was read from, or ""
};

/// Thread safety: a value type; concurrent reads of one ArmModel are safe.
struct ArmModel {
  std::string name;
  DhConvention convention = DhConvention::kStandard;
  std::vector<DhLink> links;  // base to probe
  ProbeOffset probe;
  std::vector<JointLimit> joint_limits;           // empty, or one per joint
  std::vector<std::string> fixed;                 // parameter names held at their value
  std::optional<ParameterCovariance> covariance;  // from a calibration
  std::optional<ParameterPrior> prior;            // tolerances of the design

  int num_joints() const { return static_cast<int>(links.size()); }

  /// True when some link carries beta.
  bool HasBeta() const;

  /// Limits of joint j (0-based): the model's, or [-pi, pi] when it has none.
  JointLimit LimitOf(int j) const;

  /// True when the invariants above hold and every value is finite; otherwise
  /// false with the reason in *why.
  bool IsValid(std::string* why) const;

  /// True when q (radians) has one reading per joint, each within
  /// ±kMaxAngleDeg (parameters.h), as the pose readers require.
  bool AreJointReadings(const Eigen::VectorXd& q) const;
};

/// Consecutive joint axes i, i + 1 within `max_deg` of parallel (their twist
/// near 0 or ±180°) where no beta describes their tilt. The twist is alpha
/// of link i in dh, of link i + 1 in mdh (Craig's row i + 1 places axis
/// i + 1 relative to frame i); that link is the one to give beta (Hayati),
/// since without it a small tilt of axis i + 1 moves the common normal, and
/// d_i with it, far.
struct ParallelAxes {
  int axis = 0;            // i: joint axes i and i + 1
  int link = 0;            // whose alpha is their twist: i (dh), i + 1 (mdh)
  double angle_deg = 0.0;  // between the axes, in [0, 90]
};
std::vector<ParallelAxes> NearlyParallelAxesWithoutBeta(const ArmModel& model, double max_deg);

}  // namespace armcal
