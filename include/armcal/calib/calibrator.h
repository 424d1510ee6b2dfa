// Identification of an arm's structural parameters from measured poses: the
// seed's method (§3) on a ceres::Problem (calibration_problem.h).
//
//   1. Structural analysis: the Jacobian over many random poses within the
//      joint limits (generic data of the same types) shows the couplings the
//      model itself has (seed eq. 17); one parameter of each coupled set is
//      held (identifiability.h says which, deterministically).
//   2. Data analysis: the Jacobian of the given poses; parameters the poses do
//      not excite beyond that are an error (too few poses, a frozen joint)
//      unless Options::hold_unexcited holds them too, or a prior determines
//      them.
//   3. Mask and solve: the held parameters are constant coordinates of their
//      blocks (ceres::SubsetManifold, constant blocks), ceres::Solve by
//      Levenberg–Marquardt.
//   4. Re-analysis at the solution (one Jacobian, shared with step 7); if the
//      rank dropped the mask is tightened and the problem solved again.
//      Couplings of the starting model that the solution breaks (coaxial
//      or parallel axes in the model, a little apart in the arm) are freed
//      and solved again, kept when a nested F test says that the data show
//      them (IdentifiabilityReport::released).
//   5. With priors and an unknown σ, solves with the prior weighted by the
//      data's variance factor until it settles.
//   6. With a robust loss, solves with the loss scale re-estimated from the
//      residuals; the outliers, dropped on request. After either, the
//      couplings of step 4 are tried once more on the robust fit.
//   7. Covariance of the free parameters, Σ = s²·(JᵀJ + s²·W)⁻¹ with s² the
//      residual variance factor, or 1 when the noise is known, and W the
//      priors' weights (0 without; covariance.h). Without priors, a Wald
//      test of the starting model: are the corrections more than noise
//      (FitReport::start_p_value)?
//
// Jacobians come from ceres::Problem::Evaluate; rank, null space and
// covariance from Eigen's QR and SVD of the column-scaled Jacobian.
//
//   armcal::CalibrationOptions options;          // documented defaults
//   std::string error;
//   std::optional<armcal::CalibrationResult> result =
//       armcal::Calibrate(nominal, nominal, data, options, &error);
//   if (!result) { std::cerr << error; return 1; }
//   std::cout << result->summary.BriefReport();
//
// Cost: linear in the poses; the m×p Jacobian is never kept whole
// (docs/PERFORMANCE.md). CalibrationSummary::stages gives the wall time of
// each step.
//
// Thread safety: Calibrate keeps no global state; concurrent calls on different
// (or the same const) inputs are safe. Options and results are value types.
// options.solver.num_threads threads work inside one call. Ceres sums
// per-thread partial costs and gradients, so results for different thread
// counts agree to rounding (about 1e-12 relative), not bit for bit; the same
// count gives the same bits.
#pragma once

#include <ceres/solver.h>

#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "armcal/calib/covariance.h"
#include "armcal/calib/identifiability.h"
#include "armcal/data/observations.h"
#include "armcal/kinematics/arm_model.h"

namespace armcal {

struct CalibrationOptions {
  // Sets `solver` to armcal's defaults (the comment on `solver` lists them).
  CalibrationOptions();

  // Parameters to hold at their initial value, on top of the model's `fixed:`
  // list. A user's hold replaces the automatic choice where they overlap.
  std::vector<std::string> fix;
  // Parameters to keep free: preferred when one of a coupled set must be
  // held; naming probe_x or probe_y makes them parameters. Freeing two
  // parameters of one coupled set is refused, unless a prior covers them or
  // auto_mask is off (nothing is held then).
  std::vector<std::string> free;
  // Relative singular-value threshold of the rank decision (identifiability.h).
  double rank_threshold = 1e-8;
  // Hold the parameters the poses do not excite instead of refusing the data.
  bool hold_unexcited = false;
  // Known measurement σ (mm) for rows without one; <= 0: unknown, estimated
  // from the residuals. When known, the covariance is not rescaled.
  double noise_mm = 0.0;
  // With the noise unknown, rows that state no σ take their kind's own,
  // estimated from its residuals (from the studentised norms of the poses
  // the outlier list would keep, re-estimated after each solve until it
  // settles to 2 %, and again after a loss or a rejection): the reference
  // points' and the seat touches' each when both kinds have 10 poses or more,
  // else one for all such poses. It runs where weights must be balanced:
  // both kinds of 10 poses or more, or lengths (whose σ_L is in mm) or rows
  // with a stated σ beside them. The solution and its covariance then weigh
  // each kind, and the lengths, by what they scatter
  // (FitReport::sigma_points_mm, sigma_seat_touches_mm; docs/CALIBRATION.md,
  // "Weights"). false: every such row at one σ, 1 mm before σ̂ scales them.
  bool sigma_by_kind = true;
  // Priors (maximum a posteriori; docs/CALIBRATION.md): the nominal model's
  // `prior:` unless use_model_prior is false, with its default σ of every
  // length (d, a, l, and probe_x, probe_y when freed; mm) and every angle
  // (theta, alpha, beta; rad) set or replaced by these when > 0.
  bool use_model_prior = true;
  double prior_length_mm = 0.0;
  double prior_angle_rad = 0.0;
  // With priors and an unknown σ: the prior's weight follows the variance
  // factor ŝ² of the data, re-estimated after each solve until it settles
  // (1 %), this many solves at most.
  int max_prior_weight_iterations = 10;
  // Every solve pass: ceres::Solve with these options. armcal's defaults
  // (set by the constructor; Ceres's own where not listed):
  //   minimizer TRUST_REGION with LEVENBERG_MARQUARDT (Ceres's defaults);
  //   max_num_iterations 200;
  //   function_tolerance 1e-13, gradient_tolerance 1e-15,
  //   parameter_tolerance 1e-13: solved to the last digits, since the
  //   report's standard errors and couplings are taken at the solution.
  //   A cost moves by about 1e-13 of itself from rounding alone (each
  //   residual carries the rounding of coordinates of hundreds of mm, at a
  //   σ of hundredths): judged on that, steps are rejected until the trust
  //   region shrinks below parameter_tolerance (1e-15 took 4 to 6 such
  //   steps when σ by kind re-solved at new weights);
  //   num_threads 1 (also the threads of every other evaluation);
  //   logging_type SILENT;
  //   linear_solver_type chosen by size (dense_qr_max_residuals).
  // IsValid takes what solver.IsValid takes, except what Ceres 2.1 then
  // aborts on: CGNR with a preconditioner other than IDENTITY or JACOBI,
  // use_mixed_precision_solves with a sparse factorisation by SuiteSparse or
  // CXSparse, any linear_solver_ordering or inner_iteration_ordering (the
  // parameter blocks are the calibration's own), and a null callback.
  ceres::Solver::Options solver;
  // DENSE_QR up to this many residuals, DENSE_NORMAL_CHOLESKY above. QR
  // works on J itself (its conditioning, not JᵀJ's squared one) and costs
  // 2–3× the normal equations' linear-solver time, which stays under 1 ms
  // per solve up to about 1,000 residuals (docs/PERFORMANCE.md); beyond, the
  // normal equations save 10–15 % of a solve. 0: use
  // solver.linear_solver_type as set.
  int dense_qr_max_residuals = 1000;
  // Random poses within the joint limits used for the structural analysis
  // (4 per parameter when that is more): 3 rows each, so at least 12 rows per
  // unknown, ample for the generic rank; more only cost time.
  int num_generic_poses = 100;
  uint64_t generic_seed = 20160101;
  // Solve passes at most (the first plus re-solves after a rank drop).
  int max_passes = 3;
  // A joint whose readings span less than this (deg) is named in a warning
  // (the span is an arc of the circle: 179° and −179° are 2° apart, 10° and
  // 370° one articulation); so is a seat whose touches all lie within it of
  // its first touch in every joint (one articulation).
  double min_joint_range_deg = 1.0;
  // Hold one parameter of each structural coupling automatically. false
  // solves the rank-deficient problem as it is (the covariance then fails
  // and says why); for experts comparing with unmasked solvers.
  bool auto_mask = true;
  // How the covariance is computed (covariance.h).
  CovarianceMethod covariance_method = CovarianceMethod::kDenseQr;
  // Significance level of the two-sided χ² test when the noise is known.
  double chi2_alpha = 0.05;
  // The data "do not show the starting model to be wrong" (a warning) when
  // the Wald test of the starting model (FitReport::start_p_value) gives
  // more than this.
  double start_test_alpha = 0.05;
  // Couplings of the starting model that the structure at the solution
  // breaks (a nominal with exactly parallel or coaxial axes, an arm whose
  // axes are not) are freed and solved again; the freed calibration is kept
  // when the nested F test of the two gives a p value below this
  // (IdentifiabilityReport::released). 0: no such trial.
  double release_test_alpha = 1e-3;
  // Robust loss per pose (calibration_problem.h). With kNone, plain least squares.
  LossType loss = LossType::kNone;
  // Loss scale a (mm); 0: automatic, factor × the robust σ of the per-pose
  // studentised residual norms, re-estimated after each solve until it
  // settles (1 %).
  // Under Cauchy with fewer than 4 residuals per free parameter the scale
  // settles under Huber's loss (huber_factor), then Cauchy solves once at
  // cauchy_factor × that σ: there its redescending loss, iterated with its
  // own scale, can close in on a subset of the poses.
  double loss_scale_mm = 0.0;
  double huber_factor = 2.0;
  double cauchy_factor = 2.0;
  int max_scale_iterations = 10;
  // A pose is an outlier when its residual norm, studentised by its own
  // leverage (docs/ROBUSTNESS.md), exceeds this many robust σ.
  double outlier_sigma = 4.0;
  // Drop the outliers and solve again.
  bool reject_outliers = false;
  // Reference points are in an instrument's frame (laser tracker): estimate
  // the rigid transform base_* from the arm's base frame, starting from the
  // closed-form (Kabsch/Horn) fit on the initial model.
  bool estimate_base_frame = false;
  // Consecutive joint axes closer than this to parallel (deg), where no beta
  // describes their tilt, are named with a suggestion to add beta
  // (identifiability.near_parallel), and the calibration is run again with
  // beta on their link to say whether the data show the tilt. 0 turns the
  // check off.
  double near_parallel_deg = 3.0;
  // A free parameter of the arm without a prior whose σ is more than this many times
  // the σ it would have if the other parameters were known
  // (ParameterEstimate::sigma_inflation) is named as weakly determined
  // (identifiability.weakly_determined): the data fix a combination of it
  // with others, not its value. Well-spread poses stay below 100 (docs/
  // CALIBRATION.md); 0 turns the check off.
  double sigma_inflation_limit = 1000.0;
  // A parameter of the arm that the calibration moved further than this
  // from its initial value, by more than 3 times its standard error (mm for
  // d, a, l and the probe offset; deg for theta, alpha, beta), is named in
  // CalibrationResult::large_corrections with a warning, unless a held
  // partner's error within these limits explains the move through their
  // coupling. Calibration corrects the small deviations of a close model
  // (the seed's largest are 0.8 mm and 0.09°); corrections beyond these mean
  // wrong data or a wrong model more often than a bad arm. 0 turns either
  // check off.
  double large_correction_mm = 10.0;
  double large_correction_deg = 5.0;

  bool IsValid(std::string* why) const;
};

enum class ParameterStatus { kEstimated, kFixedCoupled, kFixedUser };
/// "estimated", "fixed_coupled", "fixed_user" (DESIGN.md §4).
const char* StatusName(ParameterStatus status);

/// Why a parameter is held.
enum class HoldReason {
  kNone,
  kUser,         // --fix or the model's fixed: list
  kStructural,   // coupled with others for any data of these types
  kUnexcited,    // the poses do not excite it (--hold_unexcited)
  kRankDropped,  // the rank dropped at the solution
};
/// "", "user", "structural", "unexcited", "rank dropped at the solution".
const char* HoldReasonName(HoldReason reason);

/// One counted parameter, in file units (deg, mm).
struct ParameterEstimate {
  std::string name;
  ParameterId id;
  std::string unit;
  double nominal = 0.0;
  double initial = 0.0;
  double estimate = 0.0;
  std::optional<double> stddev;  // 0 for held parameters
  // 95 % interval estimate ± t·stddev (Student t with σ̂'s degrees of
  // freedom, FitReport::inlier_dof, when σ is estimated; normal when it is
  // known).
  std::optional<double> ci95_low, ci95_high;
  ParameterStatus status = ParameterStatus::kEstimated;
  HoldReason hold_reason = HoldReason::kNone;
  // The prior's σ (file units), when the parameter has one; and, for a free
  // one, how much the data decide it: 1 − posterior variance / prior
  // variance (1: the data alone; 0: the prior alone).
  std::optional<double> prior_sigma;
  std::optional<double> data_fraction;
  // A free parameter's σ over the σ it would have if the other free
  // parameters were known (CovarianceReport::sigma_inflation), when the
  // covariance is known.
  std::optional<double> sigma_inflation;
};

struct CouplingReport {
  Coupling coupling;
  HoldReason kind = HoldReason::kStructural;  // kStructural, kUnexcited or kUser
  // Where the mask holds more than the structure's nullity at the solution,
  // for each structural hold: the smallest singular value (relative to σ₁)
  // of the free columns with this one freed, for generic data at the
  // solution. Above the rank threshold, the values at the solution break
  // this coupling of the starting model slightly (joints coaxial in the
  // model, a little apart in the estimate), and the ranks count it.
  std::optional<double> freed_singular_value;
};

/// Consecutive joint axes within CalibrationOptions::near_parallel_deg of
/// parallel where no beta describes their tilt: the common normal is
/// ill-defined there, so a small error of the axes' directions moves d far
/// (Hayati). The remedy: beta on the link of their twist.
struct NearParallelAxes : ParallelAxes {  // axis, link, angle_deg at the solution
  std::vector<std::string> offsets;       // d_i, d_{i+1}: the offsets along them
  // The remedy tried: the same calibration with beta: 0 on `link`, of the
  // same data (without the rejected outliers; absent when it fails). Nested
  // models, so F = ((S₀ − S₁)/Δν)/(S₁/ν₁) of the whitened squares S and
  // their degrees of freedom ν (FitReport::sum_squares, residual_dof)
  // without (0) and with (1) beta, against F(Δν, ν₁); a small p value says
  // the data show the tilt. Under a robust loss the solve does not minimise
  // S (S₁ may even exceed S₀), so the test is Wald's on beta alone:
  // F = (β/σ_β)² against F(1, FitReport::inlier_dof), or χ² = (β/σ_β)²
  // against χ²(1) when the noise is stated.
  struct BetaTrial {
    enum class Test { kNestedF, kWald };
    double beta_deg = 0.0;  // its estimate
    std::optional<double> beta_stddev_deg;
    double fit_rms_mm = 0.0;  // FitReport::rms_mm with beta
    Test test = Test::kNestedF;
    double f_statistic = 0.0;   // F, or the Wald χ² when dof_residual is infinite
    double dof_beta = 0.0;      // Δν = ν₀ − ν₁; 1 for Wald's
    double dof_residual = 0.0;  // ν₁; Wald's: inlier_dof, or ∞ (χ²) when the noise is stated
    double p_value = 0.0;       // NaN when there is nothing to test
    bool tilt_shown = false;    // p_value < 0.05
    // beta is estimated, and the data decide more than 1 % of it (ν₀ − ν₁
    // > 0.01): where not, the data cannot tell the tilt, and the axes are
    // named in near_parallel but not in the warnings.
    bool beta_determined = false;
  };
  std::optional<BetaTrial> with_beta;
  std::string message;  // in words, with the offsets' estimates and errors and the trial
};

struct SolvePass {
  ceres::Solver::Summary summary;  // of this pass's ceres::Solve
  int iterations = 0;              // steps tried, accepted or not
  int jacobian_evaluations = 0;
  std::string termination;  // ceres::TerminationTypeToString
  double initial_cost = 0.0;
  double final_cost = 0.0;
  double time_s = 0.0;
  std::vector<std::string> held;  // every held counted parameter
  std::string reason;             // why this pass ran
};

/// The trial of freeing the structural holds that the values at the solution
/// no longer couple: the calibration with them freed against the one with
/// them held, nested models, so F = ((S₀ − S₁)/k)/(S₁/ν₁) of the whitened
/// squares S held (0) and freed (1), k the parameters freed and ν₁ the
/// residual degrees of freedom freed, against F(k, ν₁). S and ν₁ leave out
/// the poses that are outliers at the fit with them held (outlier_sigma;
/// docs/ROBUSTNESS.md): a gross error's square would swamp what the
/// coupling changes.
struct ReleaseTrial {
  std::vector<std::string> parameters;  // freed together
  double fit_rms_held_mm = 0.0;         // FitReport::rms_mm with them held
  double fit_rms_freed_mm = 0.0;        // and freed
  int num_outliers_left_out = 0;        // of S and ν₁
  double f_statistic = 0.0;
  double dof_freed = 0.0;     // k
  double dof_residual = 0.0;  // ν₁
  double p_value = 0.0;       // f_statistic etc. are set when dof_freed > 0
  enum class Outcome {
    kKept,          // the data show them (p_value < release_test_alpha): the result
    kWithinNoise,   // held again: freeing them buys nothing the noise could not
    kMovedFar,      // held again: the data show them, but the solve with them
                    // freed moved a parameter of the arm beyond the
                    // large-correction limits by more than 3σ (the offsets
                    // along nearly parallel axes running away)
    kNotConverged,  // held again: the data show them, but that solve did not converge
    kFailed,        // held again: that solve failed, or its data no longer
                    // determine them (untested)
  };
  Outcome outcome = Outcome::kWithinNoise;
  bool kept() const { return outcome == Outcome::kKept; }
  // In words, for kMovedFar ("d3 by 456282 mm") and kFailed; else empty.
  std::string detail;
  std::vector<std::string> moved;  // kMovedFar: the parameters that moved so far
  // Those of a first trial's parameters that moved far there: held in this
  // second one, which frees the others (empty for a first trial).
  std::vector<std::string> held_back;
  // The solve with them freed: the last of CalibrationSummary::passes when
  // kept, and only here otherwise.
  SolvePass solve;
};

/// "kept", "within_noise", "moved_far", "not_converged", "failed" (report.json).
const char* ReleaseOutcomeName(ReleaseTrial::Outcome outcome);
/// What became of the trial, in words: "kept", "held again, within the
/// noise", "held again: the solve with them freed did not converge in 201
/// iterations", ….
std::string DescribeReleaseOutcome(const ReleaseTrial& trial);

struct IdentifiabilityReport {
  int num_parameters = 0;   // counted parameters
  int rank = 0;             // of the data Jacobian at the solution
  int structural_rank = 0;  // of the generic Jacobian at the solution
  int num_free = 0;
  double threshold = 0.0;
  std::vector<double> singular_values;  // column-scaled data Jacobian
  double condition_number = 0.0;        // σ_1/σ_rank of all counted columns
  double free_condition_number = 0.0;   // of the free columns alone
  std::string scaling = "columns scaled to unit Euclidean norm";
  std::vector<CouplingReport> couplings;
  std::vector<std::string> unexcited;  // held because the poses miss them
  // False when a uniform change of every length, seat and translation leaves
  // the residuals unchanged (seat data without a calibrated length).
  bool scale_observable = true;
  // Singular values of the column-scaled Jacobian of the free parameters and
  // the observability indices computed from them (docs/REPORT.md):
  // O1 = (σ1⋯σp)^(1/p)/√m, O2 = σmin/σmax, O3 = σmin, O4 = σmin²/σmax,
  // O5 = 1/Σ(1/σi).
  std::vector<double> free_singular_values;
  double o1 = 0.0, o2 = 0.0, o3 = 0.0, o4 = 0.0, o5 = 0.0;
  std::vector<NearParallelAxes> near_parallel;
  std::optional<ReleaseTrial> released;  // absent when nothing was tried
  // The arm's free parameters (not seats or the instrument frame) without
  // a prior above CalibrationOptions::sigma_inflation_limit, the most
  // inflated first.
  std::vector<std::string> weakly_determined;
};

/// The nearly parallel axes whose tilt the calibration with beta found in the
/// data, in words ("axes 2 and 3", "axes 2 and 3 and of axes 4 and 5", after
/// "the tilt of"); empty when none.
std::string AxesWithShownTilt(const IdentifiabilityReport& identifiability);

/// Wall time of one stage of Calibrate (summed over passes).
struct StageTime {
  std::string stage;
  double time_s = 0.0;
};

struct CalibrationSummary {
  std::vector<SolvePass> passes;
  // setup, structural analysis, data analysis, solve, analysis at the
  // solution, robust loss and outliers, fit statistics, covariance.
  std::vector<StageTime> stages;
  double total_time_s = 0.0;
  /// One line per pass: its reason and Ceres's BriefReport().
  std::string BriefReport() const;
  /// Every pass with its mask and Ceres's FullReport().
  std::string FullReport() const;
};

struct FitReport {
  int num_poses = 0;
  int num_residuals = 0;       // m (data only)
  int num_free = 0;            // p
  int degrees_of_freedom = 0;  // m − p
  // p_eff = trace(H), the data's share of the free parameters (p without
  // priors; docs/CALIBRATION.md); σ̂, the variance factor and the χ² test use
  // m − p_eff degrees of freedom.
  double effective_parameters = 0.0;
  double rms_mm = 0.0;  // RMS over all residual components, unweighted
  // Σ r² of every whitened data residual (outliers included; no priors, no
  // loss), and m − p_eff, its degrees of freedom: what nested models compare.
  double sum_squares = 0.0;
  double residual_dof = 0.0;
  int num_inliers = 0;  // poses that are not outliers
  double rms_inliers_mm = 0.0;
  // 3·inliers + lengths − p_eff, the degrees of freedom of σ̂, the variance
  // factor, the χ² test and the start test's F (m − p without outliers or
  // priors; not always an integer).
  double inlier_dof = 0.0;
  // Leaving out the poses beyond outlier_sigma leaves out the largest clean
  // ones too: a clean pose's whitened squares are χ²₃, whose mean below k²
  // (k = outlier_sigma) is 3·trim_consistency, trim_consistency =
  // P(χ²₅ < k²)/P(χ²₃ < k²) (0.99428 for k = 4). The inliers' squares are
  // divided by it, so that σ̂, the variance factor and χ² are not biased low
  // (by 0.57 % for k = 4, which the χ² test of 20,000 poses detects).
  double trim_consistency = 1.0;
  double sigma_mm = 0.0;  // √(Σ e² / (trim_consistency · inlier_dof)), unweighted, inliers
  // The σ (mm) the solve gave the reference points and the seat touches that
  // state none, estimated from their own residuals
  // (CalibrationOptions::sigma_by_kind); 0 for a kind absent, stated or not
  // so estimated. Both alike when the two were estimated together.
  double sigma_points_mm = 0.0;
  double sigma_seat_touches_mm = 0.0;
  // How much the reference points and the seat touches scatter (mm per
  // axis) where rows of the kind state σ: the mean square of their
  // studentised residual norms within outlier_sigma of their robust σ (in σ
  // units), each in its pose's σ in mm (trim-corrected, as σ̂). What a
  // validation row of the kind without σ takes (Evaluate): the stated σ ×
  // √variance_factor would be as wrong as the stated σ are unlike each
  // other. 0 for a kind of fewer than 10 poses or none stated.
  double scatter_points_mm = 0.0;
  double scatter_seat_touches_mm = 0.0;
  // The degrees of freedom of each kind's own σ (sigma_points_mm or
  // scatter_points_mm, …): its inlier poses' share of inlier_dof, 3·(the
  // kind's inliers)·inlier_dof/(3·inliers + lengths); both kinds' where the
  // two were estimated together; 0 where the kind has neither. A validation
  // prediction from that σ is only as certain as they make it: 12 points
  // beside 60 touches give about 35, not σ̂'s 190.
  double sigma_points_dof = 0.0;
  double sigma_seat_touches_dof = 0.0;
  // Σ r² / trim_consistency / inlier_dof of the whitened residuals (lengths
  // not divided: they are never left out).
  double variance_factor = 0.0;
  // What scales the covariance (the stated σ sets it to 1 without a loss):
  // variance_factor, or under a robust loss the M-estimator's factor
  // K²·κ₂·w̄/κ₁² of every pose's whitened residuals (docs/ROBUSTNESS.md), and
  // with the noise stated that over variance_factor, the loss's efficiency.
  double covariance_factor = 0.0;
  bool noise_known = false;
  // χ² goodness of fit, when the noise is known: χ² = the whitened squared
  // residuals of the inliers (over trim_consistency) and lengths on
  // inlier_dof degrees of freedom; p_value = P(χ² ≥ observed).
  bool chi2_tested = false;
  double chi2 = 0.0;
  double chi2_p_value = 0.0;
  bool chi2_passed = true;
  double residual_ratio = 0.0;  // √(variance factor): residuals / stated σ
  // Wald test of the starting model (without priors, which pull the
  // estimates towards it): W = Δᵀ·Σ_arm⁻¹·Δ, with Δ the calibration's
  // corrections to the free parameters of the arm (p_arm of them; seats and
  // frame are not the question) and Σ_arm their covariance. With σ estimated,
  // F = W/p_arm against F(p_arm, m − p_eff); with the noise known, W against
  // χ²(p_arm). start_p_value = P(≥ observed): a large p value means the
  // data do not show the starting model to be wrong, and the corrections are
  // within their noise.
  bool start_tested = false;
  double start_statistic = 0.0;     // F, or χ² when noise_known
  int start_dof_arm = 0;            // p_arm
  double start_dof_residual = 0.0;  // m − p_eff for F; 0 for χ²
  double start_p_value = 0.0;
  // start_p_value ≤ CalibrationOptions::start_test_alpha: the data show the
  // starting model to be wrong, and the calibration is worth its noise.
  bool start_contradicted = true;
};

/// The start test in words, for warnings and reports: "Wald test, F = 1.02
/// on 23 and 127 degrees of freedom, p = 0.44" (χ² with the noise known).
std::string DescribeStartTest(const FitReport& fit);

/// The σ that CalibrationOptions::sigma_by_kind gave each kind, in words:
/// "weighted by the σ of their own residuals: reference points 0.0201 mm,
/// seat touches 0.0794 mm"; "" when neither is > 0.
std::string DescribeSigmaByKind(double points_mm, double seat_touches_mm);

/// How much the kinds whose rows state σ scatter (FitReport::
/// scatter_points_mm, scatter_seat_touches_mm), in words: "reference points
/// 0.0095 mm, seat touches 0.0498 mm per axis, from the residuals of rows
/// that state σ"; "" when neither is > 0.
std::string DescribeScatterByKind(const FitReport& fit);

/// A pose whose studentised residual norm exceeds outlier_sigma robust
/// standard deviations.
struct OutlierReport {
  int index = 0;  // into the poses given to Calibrate
  std::string id;
  SourceLocation source;
  double normalized_residual = 0.0;  // √(rᵀV⁻¹r) / robust σ, V its residual's covariance / σ²
  double residual_mm = 0.0;          // |FK(q) − x| at the solution
  bool rejected = false;
};

struct RobustReport {
  LossType loss = LossType::kNone;
  double loss_scale_mm = 0.0;      // the final scale a
  int scale_iterations = 0;        // solves while the scale settled
  bool scale_under_huber = false;  // Cauchy's scale settled under Huber's loss (loss_scale_mm)
  double robust_sigma_mm = 0.0;    // median studentised residual norm / 1.538
  // The same of the reference points and of the seat touches alone, when
  // each kind has at least 10 poses (0 otherwise): the outlier list then
  // judges each pose by its own kind's, since different instruments measure
  // them and the stated σ need not weigh them alike (docs/ROBUSTNESS.md).
  double robust_sigma_points_mm = 0.0;
  double robust_sigma_seat_touches_mm = 0.0;
  std::vector<OutlierReport> outliers;
  int num_rejected = 0;
  // How many of the num_poses_judged poses clean Gaussian data would list:
  // num_poses_judged · P(χ²₃ > outlier_sigma²), 5.7 of 5,000 at 4σ. A list
  // no longer than that need hold no gross error.
  int num_poses_judged = 0;
  double outliers_expected_by_chance = 0.0;
};

struct CalibrationResult {
  ArmModel model;  // calibrated
  std::vector<ParameterEstimate> parameters;
  IdentifiabilityReport identifiability;
  CalibrationSummary summary;
  FitReport fit;
  CovarianceReport covariance;
  RobustReport robust;
  std::map<std::string, Eigen::Vector3d> seats;  // calibrated seat positions (mm, base)
  std::optional<BaseFrame> base_frame;           // with estimate_base_frame
  std::vector<std::string> held;                 // every held counted parameter
  // The prior the calibration used (the model's with the options'
  // overrides), or none.
  std::optional<ParameterPrior> prior;
  // The arm's parameters moved beyond CalibrationOptions::large_correction_mm
  // or large_correction_deg, the largest (relative to its limit) first.
  std::vector<std::string> large_corrections;
  std::vector<std::string> warnings;
};

/// Step 1 of Calibrate alone: for data of the types in `data` (reference
/// points, in an instrument's frame with options.estimate_base_frame; seat
/// touches; lengths; their values are not used beyond that) and the choices
/// of `options` (fix, free, auto_mask), the counted parameters and those
/// Calibrate holds from the start (the user's and the structural couplings).
/// nullopt with the reason where Calibrate would refuse them.
struct StructuralMask {
  std::vector<std::string> parameters;  // counted, in order
  std::vector<std::string> held;        // of those, in the same order
  // Per parameter, the σ of the prior Calibrate would give it (internal
  // units: mm, rad; the model's prior with the options'), 0 for none.
  std::vector<double> prior_sigma;
  // Warnings of the choices (a prior entry naming no parameter, …).
  std::vector<std::string> warnings;
};
std::optional<StructuralMask> AnalyzeStructure(const ArmModel& model, const Observations& data,
                                               const CalibrationOptions& options,
                                               std::string* error);

/// options.solver with the linear solver chosen for a problem of
/// `num_residuals` residuals (CalibrationOptions::dense_qr_max_residuals):
/// what every solve pass of Calibrate uses.
ceres::Solver::Options SolverOptionsFor(const CalibrationOptions& options, int num_residuals);

/// Whether `data` are observations of `model`'s arm that a calibration or an
/// evaluation can take: joint readings of its joint count, finite and within
/// ±1e6°; coordinates within ±1e6 mm; σ of 1e-6 to 1e6 mm; seat touches with
/// a seat name; lengths between two different touched seats, positive, with
/// a σ in that range. False with the first fault in *error, where it is
/// ("poses.csv:17: …", or "observation: …" for data not read from a file).
/// No observations at all are valid here. Calibrate and Evaluate check their
/// data so.
bool ValidateObservations(const ArmModel& model, const Observations& data, std::string* error);

/// Calibrates from `initial` (usually the nominal model); `nominal` is the
/// priors' centre and the reports' "nominal". Returns nullopt with the reason
/// in *error for models, data or options that cannot be calibrated (a model
/// that is not ArmModel::IsValid, no observations, unknown names, poses that
/// do not determine the parameters).
std::optional<CalibrationResult> Calibrate(const ArmModel& nominal, const ArmModel& initial,
                                           const Observations& data,
                                           const CalibrationOptions& options, std::string* error);

}  // namespace armcal
