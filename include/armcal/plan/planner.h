// Which poses to measure: an optimal design of the calibration before anything
// is measured, and what it will achieve.
//
// With J_i the 3×q Jacobian of candidate pose i's probe point w.r.t. the q
// free parameters (the same structural analysis and mask as Calibrate, the
// nominal model, rows whitened by the planned σ: ceres::Problem::Evaluate of
// the calibration problem), a set S of poses has the information
//
//   M(S) = M₀ + W + Σ_{i∈S} J_iᵀ J_i      (M₀: the observations already
//                                          made; W = diag(1/σ_k²): the priors)
//
// M₀ counts what was measured as Calibrate will: reference points and seat
// touches whitened by their own σ (else the planned σ), and lengths between
// seats. A candidate is a reference point (an instrument measures the probe
// there) or a seat touch (the probe held in a cone, in that articulation).
// A seat's position is unknown: its three coordinates are columns of M too,
// shared by every touch of that seat, planned or existing, and the arm's
// predicted covariance is the arm's block of M⁻¹ (the inverse of the Schur
// complement), so that a seat's touches inform the arm only by how they
// differ.
//
// When M is invertible, M⁻¹ is the predicted covariance of the estimates.
// The criteria (each minimised):
//   D-optimal  −log det(D·M·D) of the arm's Schur complement, D =
//              diag(1/√m̄_kk) of the mean candidate information: the volume
//              of the confidence ellipsoid;
//   A-optimal  trace(D⁻¹·M⁻¹·D⁻¹): the sum of the scaled variances;
//   V-optimal  trace(M⁻¹·A), A = mean over a workspace sample of the
//              probe points' (unwhitened) Jᵀ J w.r.t. the arm's parameters:
//              the mean predicted variance (mm²) of a point measured with
//              the calibrated arm anywhere in its joint limits.
// Selection: greedy (each step adds the candidate that lowers the criterion
// most; a tiny ridge keeps M invertible before q/3 poses), then exchange
// passes (Fedorov: swap a chosen pose for a candidate while that lowers the
// criterion), then the chosen poses ordered backwards (the last is the one
// whose removal raises the criterion least, and so on), so that the first k
// of the plan are a good plan of k. Deterministic: ties go to the lower index;
// the seed drives only the workspace sample and the random comparison.
//
//   armcal::PlanOptions options;                   // 30 poses, V-optimal
//   auto candidates = armcal::RandomCandidates(model, 5000, /*seed=*/1);
//   std::string error;
//   std::optional<armcal::PlanResult> plan =
//       armcal::PlanPoses(model, candidates, options, &error);
//   for (int i : plan->poses) measure(candidates[i]);
//
// Thread safety: PlanPoses keeps no global state; concurrent calls are safe.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "armcal/data/observations.h"
#include "armcal/kinematics/arm_model.h"

namespace armcal {

enum class PlanCriterion { kD, kA, kV };
/// "d", "a", "v".
const char* PlanCriterionName(PlanCriterion criterion);

struct PlanOptions {
  // Poses to plan (after those already measured).
  int num_poses = 30;
  // V-optimal predicted the lowest workspace error in the tests
  // (docs/CALIBRATION.md), hence the default.
  PlanCriterion criterion = PlanCriterion::kV;
  // σ (mm) of the planned measurements: the predictions scale with it.
  double noise_mm = 0.05;
  // Points in an instrument's frame (laser tracker): the frame's six
  // parameters are estimated too, linearised at the frame fitted to the
  // existing measured points (at least 3), else at the arm's base frame.
  bool estimate_base_frame = false;
  // As for Calibrate (calibrator.h): held, and preferred free, parameters.
  std::vector<std::string> fix, free;
  // Priors, as CalibrationOptions (calibrator.h): the model's `prior:`
  // unless use_model_prior is false, with every length's and angle's σ
  // replaced by these when > 0 (mm, rad). The plan predicts the MAP
  // calibration's covariance, as armcal_calibrate will report it.
  bool use_model_prior = true;
  double prior_length_mm = 0.0;
  double prior_angle_rad = 0.0;
  // Observations already made (reference points, seat touches, lengths;
  // num_joints set when there are any): the plan adds to them. Only their
  // joint readings, σ, seats and lengths count, not the measured values.
  Observations existing;
  // Poses within the joint limits of the V-optimal criterion's workspace
  // sample and the point uncertainty reported.
  int num_workspace_poses = 1000;
  // Seeds the workspace sample and the random poses compared with the plan.
  uint64_t seed = 1;
  // Exchange passes at most; each tries every chosen pose once. Four passes
  // reach all but ~0.3 % of the criterion's fall that more passes reach
  // (seed arm, V-optimal), at half their time.
  int max_exchange_passes = 4;
  // A joint the candidates move less than this (deg, an arc of the circle as
  // in CalibrationOptions) is named in a warning.
  double min_joint_range_deg = 2.0;
  // A free parameter of the arm without a prior whose planned sigma_inflation exceeds
  // this is named in a warning, as CalibrationOptions::sigma_inflation_limit
  // will name it after the measurement; 0 turns the check off.
  double sigma_inflation_limit = 1000.0;
  // Consecutive joint axes of the model closer than this to parallel (deg)
  // where no beta describes their tilt are named in a warning, with the
  // advice to give their link beta before measuring, as
  // CalibrationOptions::near_parallel_deg; 0 turns the check off.
  double near_parallel_deg = 3.0;

  bool IsValid(std::string* why) const;
};

/// What a set of poses will achieve, from its information alone.
struct PlanPrediction {
  int num_poses = 0;
  // Every free parameter determined: M with unit diagonal has no
  // eigenvalue below 1e-12 (each σ at most 10⁶ times its σ were the others
  // known), and the poses' kinds and seats determine them structurally.
  bool determined = false;
  std::vector<double> stddev;  // per free parameter (file units: deg, mm)
  // Per free parameter, √((M⁻¹)_kk·M_kk): its σ over the σ it would have if
  // the other parameters were known (CovarianceReport::sigma_inflation).
  std::vector<double> sigma_inflation;
  double point_rms_mm = 0.0;      // √(mean trace Σ_p) over the workspace sample
  double condition_number = 0.0;  // √(λmax/λmin) of the self-scaled M
  double criterion = 0.0;         // of PlanOptions::criterion (lower is better)
};

struct PlanSummary {
  int greedy_steps = 0;
  int exchange_passes = 0;
  int swaps = 0;
  double time_s = 0.0;
  /// One line: criterion, poses, swaps, time.
  std::string BriefReport() const;
};

struct PlanResult {
  std::vector<int> poses;               // into the candidates, in the order to measure
  std::vector<std::string> parameters;  // the free ones, in order
  std::vector<std::string> units;       // of each: "deg" or "mm" (PlanPrediction::stddev)
  std::vector<std::string> held;        // held by the mask (couplings, --fix)
  std::vector<double> prior_sigma;      // of each parameter (file units), 0: no prior
  PlanPrediction plan;                  // the plan, with the existing poses
  // point_rms_mm of the first k poses of the plan (with the existing ones),
  // k = 1…num_poses: what stopping early buys; ∞ where they do not
  // determine every free parameter.
  std::vector<double> prefix_point_rms_mm;
  PlanPrediction random;                   // as many random candidates, with the existing poses
  std::optional<PlanPrediction> existing;  // the existing poses alone
  PlanCriterion criterion = PlanCriterion::kV;
  PlanSummary summary;
  std::vector<std::string> warnings;
};

/// A pose the plan may choose: joint readings (rad), and for a seat touch
/// the seat the probe is held in (empty: a reference point, measured there
/// by an instrument).
struct PlanCandidate {
  Eigen::VectorXd joints_rad;
  std::string seat;
};

/// The seats one plan takes (candidates and existing poses together). The
/// criterion is dense in every seat's three coordinates and is updated for
/// each candidate at each step: 50 seats take seconds, 100 up to a minute
/// and a half (5,000 candidates). Fewer than Calibrate's kMaxSeats.
inline constexpr int kMaxPlanSeats = 50;

/// `count` poses uniform within the model's joint limits (rad). Throws
/// std::invalid_argument for a count below 0.
std::vector<Eigen::VectorXd> RandomCandidates(const ArmModel& model, int count, uint64_t seed);

/// `count` seat touches, taking the seats in turn (name order): for each, an
/// articulation of the nominal model that puts the probe on the seat
/// (sim::ReachPoint: inverse kinematics from random starts within the joint
/// limits). nullopt with the reason in *error for a count below 0, a model
/// that is not ArmModel::IsValid or a seat position not within ±1e6 mm, and
/// (with the seat's name in *unreachable_seat) when a seat cannot be
/// reached: its first touch finds no articulation, with ten times the
/// starts of the others. A later touch that finds none (narrow joint
/// limits) is left out, so there may be fewer.
/// Touch k draws its starts from a random stream of its own (seed, k), on
/// `num_threads` threads (0: one per core): the same touches on any number.
std::optional<std::vector<PlanCandidate>> SeatCandidates(
    const ArmModel& model, const std::map<std::string, Eigen::Vector3d>& seats_mm, int count,
    uint64_t seed, std::string* error, int num_threads = 0,
    std::string* unreachable_seat = nullptr);

/// Plans options.num_poses poses from `candidates` (joint readings, rad).
/// nullopt with the reason in *error for options or inputs that cannot be
/// planned (fewer candidates than poses, readings of the wrong size, …).
std::optional<PlanResult> PlanPoses(const ArmModel& model,
                                    const std::vector<PlanCandidate>& candidates,
                                    const PlanOptions& options, std::string* error);
/// The same for reference-point candidates only.
std::optional<PlanResult> PlanPoses(const ArmModel& model,
                                    const std::vector<Eigen::VectorXd>& candidates,
                                    const PlanOptions& options, std::string* error);

}  // namespace armcal
