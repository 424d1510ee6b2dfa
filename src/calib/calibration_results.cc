// What the solution reports: identifiability, fit, the start test,
// covariance, near-parallel axes, weak and large corrections, the
// parameters (see calibration.h).
#include <algorithm>
#include <cmath>

#include "armcal/calib/distributions.h"
#include "armcal/io/number_format.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "calib/calibration.h"

namespace armcal::internal {
namespace {

// A calibration with beta on nearly parallel axes whose F test has a p value
// below this says that the data show their tilt.
constexpr double kBetaTrialAlpha = 0.05;
// Below this share of beta (its p_eff) the data leave it to the prior.
constexpr double kBetaTrialMinDataShare = 0.01;

// What would let the data decide a parameter its prior now sets.
std::string PriorAdvice(const ParameterEntry& e, int num_joints) {
  switch (e.id.kind) {
    case ParameterKind::kSeat:
      return "touch that seat in more varied articulations";
    case ParameterKind::kFrameRotation:
    case ParameterKind::kFrameTranslation:
      return "measure points spread over more of the instrument's volume";
    case ParameterKind::kProbeL:
    case ParameterKind::kProbeX:
    case ParameterKind::kProbeY:
      return "measure poses that move joint " + std::to_string(num_joints) + " more";
    default:  // link i: its axes move with joint i − 1
      return "measure poses that move joint " + std::to_string(std::max(1, e.id.joint - 1)) +
             " more";
  }
}

}  // namespace

void WrapAngles(ArmModel* model) {
  auto wrap = [](double angle) {
    const double wrapped = std::remainder(angle, 2.0 * kPi);  // [−π, π]
    return wrapped <= -kPi ? wrapped + 2.0 * kPi : wrapped;
  };
  for (DhLink& link : model->links) {
    link.theta = wrap(link.theta);
    link.alpha = wrap(link.alpha);
    link.beta = wrap(link.beta);
  }
}

// "fit RMS 0.6372 → 0.0181 mm, F = 4.36e+04 on 6 and 210 degrees of
// freedom, p < 1e-300": what freeing the couplings the solution breaks bought.
std::string DescribeReleaseTest(const ReleaseTrial& t) {
  return "fit RMS " + io::FormatPrintf("%.4f", t.fit_rms_held_mm) + " → " +
         io::FormatPrintf("%.4f", t.fit_rms_freed_mm) +
         " mm, F = " + io::FormatPrintf("%.3g", t.f_statistic) + " on " +
         io::FormatPrintf("%.3g", t.dof_freed) + " and " +
         io::FormatPrintf("%.4g", t.dof_residual) + " degrees of freedom, " +
         io::FormatPValue("%.2g", t.p_value);
}

void Calibration::ReportIdentifiability() {
  const std::vector<int> free_columns = [&] {
    std::vector<int> f = Minus(order_, held_);
    std::sort(f.begin(), f.end());
    return f;
  }();
  result_.held = HeldNames();
  IdentifiabilityReport& ident = result_.identifiability;
  ident.num_parameters = static_cast<int>(names_.size());
  ident.rank = final_data_.rank;
  ident.structural_rank = final_generic_.rank;
  ident.num_free = static_cast<int>(free_columns.size());
  ident.threshold = options_.rank_threshold;
  ident.singular_values = final_data_.singular_values;
  ident.condition_number = final_data_.condition_number;
  const double smin = RelativeMinSingularValue(final_data_, free_columns);
  ident.free_condition_number = smin > 0.0 ? 1.0 / smin : INFINITY;
  for (int c : held_) {
    CouplingReport report;
    const IdentifiabilityAnalysis* analysis = &final_generic_;
    if (hold_reason_[c] == HoldReason::kStructural) {
      report.kind = HoldReason::kStructural;
    } else if (hold_reason_[c] == HoldReason::kUser) {
      // A user's hold is reported as a coupling when it resolves one.
      std::vector<int> with = free_columns;
      with.push_back(c);
      if (RelativeMinSingularValue(final_generic_, with) > options_.rank_threshold) continue;
      report.kind = HoldReason::kUser;
    } else {
      report.kind = HoldReason::kUnexcited;
      analysis = &final_data_;
    }
    report.coupling = DescribeCoupling(*analysis, c, free_columns, AnalysisOptions());
    ident.couplings.push_back(report);
  }
  // More held than the structure's nullity at the solution: couplings of the
  // starting model that the values at the solution break slightly. How
  // slightly, for each: the smallest singular value with it freed.
  const int nullity = static_cast<int>(names_.size()) - final_generic_.rank;
  const int coupled = static_cast<int>(
      std::count_if(ident.couplings.begin(), ident.couplings.end(),
                    [](const CouplingReport& r) { return r.kind != HoldReason::kUnexcited; }));
  for (CouplingReport& r : ident.couplings) {
    if (coupled <= nullity || r.kind != HoldReason::kStructural) continue;
    std::vector<int> with = free_columns;
    with.push_back(Column(r.coupling.held));
    r.freed_singular_value = RelativeMinSingularValue(final_generic_, with);
  }
  std::sort(ident.couplings.begin(), ident.couplings.end(),
            [&](const CouplingReport& a, const CouplingReport& b) {
              return Column(a.coupling.held) < Column(b.coupling.held);
            });
  // The trial of freeing what the solution no longer couples, when the data
  // showed the difference but the freed calibration did not stand.
  const std::optional<ReleaseTrial>& trial = ident.released;
  const bool shown_but_held = trial && (trial->outcome == ReleaseTrial::Outcome::kMovedFar ||
                                        trial->outcome == ReleaseTrial::Outcome::kNotConverged);
  for (const CouplingReport& c : ident.couplings) {
    if (c.kind == HoldReason::kStructural) {
      std::string why;
      const auto id = ParseParameterName(c.coupling.held, initial_);
      if (c.coupling.partners.empty() && id && id->kind == ParameterKind::kTheta &&
          JointMovesNothing(problem_->CurrentModel(), id->joint)) {
        why = ": joint " + std::to_string(id->joint) +
              " does not move the probe (its axis passes through the probe tip), so its "
              "readings tell nothing";
      }
      const bool slightly =
          c.freed_singular_value && *c.freed_singular_value > options_.rank_threshold;
      const std::string freed_alone =
          slightly ? "freed alone, it would add a singular value of " +
                         io::FormatPrintf("%.2g", *c.freed_singular_value) + "·σ₁"
                   : "";
      result_.warnings.push_back(
          "coupled parameters: " + ReadableRelation(c.coupling) + why + "; " + c.coupling.held +
          " is held at its initial value" +
          (Contains(held_for_priors_, Column(c.coupling.held))
               ? " (of the set, its prior is the tightest for its share of the coupling)"
               : "") +
          (!slightly ? ""
           : shown_but_held && std::find(trial->parameters.begin(), trial->parameters.end(),
                                         c.coupling.held) != trial->parameters.end()
               ? " (exactly coupled in the starting model, not at the solution: " + freed_alone +
                     "; see the warning on the couplings the solution breaks)"
               : " (exactly coupled in the starting model; the values at the solution break "
                 "the coupling only slightly: " +
                     freed_alone + ")"));
    }
  }
  if (trial && trial->kept()) {
    result_.warnings.push_back(
        "couplings of the starting model that the solution breaks: " + Join(trial->parameters) +
        (trial->parameters.size() == 1 ? " is" : " are") +
        " free (the starting model couples them exactly, the data show that the arm does not: " +
        DescribeReleaseTest(*trial) + ")" +
        (trial->held_back.empty()
             ? ""
             : "; " + Join(trial->held_back) + ", which" + " ran away when freed with them, " +
                   (trial->held_back.size() == 1 ? "stays" : "stay") + " held") +
        "; such parameters are often weakly determined: see their standard errors");
  } else if (shown_but_held) {
    result_.warnings.push_back(
        "couplings of the starting model that the solution breaks: freeing " +
        Join(trial->parameters) + " lowers the fit (" + DescribeReleaseTest(*trial) + "), but " +
        WhyHeldAgain(*trial) +
        (trial->parameters.size() == 1 ? ", so it stays held" : ", so they stay held") +
        " and the model misses what the data show" +
        (trial->outcome == ReleaseTrial::Outcome::kNotConverged
             ? "; raise --max_iterations"
             : "; give the model beta: 0 on the links between nearly parallel axes (Hayati), or "
               "start from a model closer to the arm"));
  }
  // Fragile: nearly dependent in the data, and no prior to steady them.
  // Dependent outright (--noauto_mask), the covariance's failure says so.
  const std::vector<int> unsupported = WithoutPrior(free_columns);
  const double smin_unsupported = RelativeMinSingularValue(final_data_, unsupported);
  if (!unsupported.empty() && smin_unsupported > final_data_.threshold &&
      smin_unsupported <= 1e-6) {
    const double condition = 1.0 / smin_unsupported;
    result_.warnings.push_back(
        std::string("the free parameters") +
        (unsupported.size() < free_columns.size() ? " without a prior" : "") +
        " are nearly dependent (condition number " + io::FormatPrintf("%.3g", condition) +
        " of the scaled Jacobian): their estimates are fragile");
  }
}

// The M-estimator's variance factor under the loss (Huber, Robust
// Statistics, 1981, §7.6, as R's MASS::rlm states it; here for blocks of kᵢ
// residuals with sᵢ their squared whitened norm), over every pose: unlike
// r², the loss's gradient ρ′ᵢ²sᵢ is bounded, so outliers count as much as
// they move the estimate and no more. The covariance inverts the
// loss-corrected information Σ ρ′ᵢ·JᵢᵀJᵢ ≈ w̄·JᵀJ (Ceres's corrector for
// ρ″ ≤ 0), while the estimate scatters as K²·κ₂/κ₁²·(JᵀJ)⁻¹: w̄ = Σ kᵢρ′ᵢ/m;
// κ₁ = Σ kᵢcᵢ/m, the objective's curvature, with cᵢ = ρ′ᵢ + 2ρ″ᵢsᵢ/kᵢ;
// κ₂ = Σ ρ′ᵢ²sᵢ/ν, its gradient's variance, ν = m − p; and K = 1 + (p/m)·
// var(c)/κ₁², Huber's correction for p parameters among m residuals. The
// factor is K²·κ₂·w̄/κ₁²; without a loss, Σ r²/ν.
double Calibration::RobustVarianceFactor(const Eigen::VectorXd& whitened, int num_lengths,
                                         double dof) const {
  struct Block {
    double k, s, rho1, rho2;
    double c() const { return rho1 + 2.0 * rho2 * s / k; }
  };
  std::vector<Block> blocks;
  const Eigen::Index num_poses = (whitened.size() - num_lengths) / 3;
  for (Eigen::Index k = 0; k < num_poses; ++k) {
    const double s = whitened.segment<3>(3 * k).squaredNorm();
    const Eigen::Vector3d rho = problem_->PoseLoss(k, s);
    blocks.push_back({3.0, s, rho[1], rho[2]});
  }
  for (int i = 0; i < num_lengths; ++i) {  // lengths have no loss
    blocks.push_back({1.0, std::pow(whitened[whitened.size() - num_lengths + i], 2), 1.0, 0.0});
  }
  double m = 0.0, weight = 0.0, curvature = 0.0, gradient = 0.0;
  for (const Block& b : blocks) {
    m += b.k;
    weight += b.k * b.rho1;
    curvature += b.k * b.c();
    gradient += b.rho1 * b.rho1 * b.s;
  }
  const double kappa1 = curvature / m;
  if (!(kappa1 > 0.0)) return NAN;
  double spread = 0.0;
  for (const Block& b : blocks) spread += b.k * std::pow(b.c() - kappa1, 2);
  const double correction = 1.0 + (m - dof) / m * (spread / m) / (kappa1 * kappa1);
  return correction * correction * (gradient / dof) * (weight / m) / (kappa1 * kappa1);
}

double Calibration::RmsMm(const Eigen::VectorXd& whitened) const {
  double sum = 0.0;
  const std::vector<Eigen::Vector3d> errors = problem_->PoseErrors(whitened);
  for (const Eigen::Vector3d& e : errors) sum += e.squaredNorm();
  return std::sqrt(sum / std::max<size_t>(1, 3 * errors.size()));
}

void Calibration::ReportFit() {
  const std::vector<int> free_columns = Minus(order_, held_);
  result_.model = problem_->CurrentModel();
  WrapAngles(&result_.model);
  result_.seats = problem_->CurrentSeats();
  if (options_.estimate_base_frame) result_.base_frame = problem_->CurrentFrame();
  const Eigen::VectorXd& whitened = final_residuals_;
  FitReport& fit = result_.fit;
  fit.num_poses = active_->num_poses();
  fit.num_residuals = static_cast<int>(whitened.size());
  fit.num_free = static_cast<int>(free_columns.size());
  fit.degrees_of_freedom = fit.num_residuals - fit.num_free;
  fit.effective_parameters = EffectiveParameters(FinalFactor());
  fit.sum_squares = whitened.squaredNorm();
  fit.residual_dof = fit.num_residuals - fit.effective_parameters;
  fit.noise_known = options_.noise_mm > 0.0;
  // σ̂ and the variance factor come from the inliers (every pose when none
  // is an outlier), so that gross errors do not inflate the covariance.
  double inlier_sq = 0.0, inlier_whitened = 0.0;
  int inliers = 0;
  const std::vector<Eigen::Vector3d> pose_errors = problem_->PoseErrors(whitened);
  for (size_t k = 0; k < pose_errors.size(); ++k) {
    const double e2 = pose_errors[k].squaredNorm();
    if (is_outlier_[k]) continue;
    inlier_sq += e2;
    inlier_whitened += whitened.segment<3>(3 * k).squaredNorm();
    ++inliers;
  }
  // Length residuals (already whitened) count as inlier observations.
  const int num_lengths = static_cast<int>(active_->lengths.size());
  const Eigen::VectorXd lengths = whitened.tail(num_lengths);
  fit.rms_mm = RmsMm(whitened);
  fit.num_inliers = inliers;
  fit.rms_inliers_mm = inliers ? std::sqrt(inlier_sq / (3.0 * inliers)) : 0.0;
  fit.inlier_dof = 3 * inliers + num_lengths - fit.effective_parameters;
  // Each kind's share of them, for the σ estimated from its residuals alone.
  int inlier_points = 0;
  for (size_t k = 0; k < active_->points.size(); ++k) inlier_points += !is_outlier_[k];
  const double dof_per_residual = fit.inlier_dof / std::max(1, 3 * inliers + num_lengths);
  const double points_dof = 3.0 * inlier_points * dof_per_residual;
  const double touches_dof = 3.0 * (inliers - inlier_points) * dof_per_residual;
  const bool pooled = kind_weights_.points && kind_weights_.touches && !kind_weights_.apart;
  if (fit.sigma_points_mm > 0.0 || fit.scatter_points_mm > 0.0) {
    fit.sigma_points_dof = points_dof + (pooled && fit.sigma_points_mm > 0.0 ? touches_dof : 0.0);
  }
  if (fit.sigma_seat_touches_mm > 0.0 || fit.scatter_seat_touches_mm > 0.0) {
    fit.sigma_seat_touches_dof =
        touches_dof + (pooled && fit.sigma_seat_touches_mm > 0.0 ? points_dof : 0.0);
  }
  const double trim = TrimConsistency(options_.outlier_sigma);
  fit.trim_consistency = trim > 0.0 ? trim : 1.0;
  inlier_sq /= fit.trim_consistency;
  inlier_whitened = inlier_whitened / fit.trim_consistency + lengths.squaredNorm();
  if (fit.inlier_dof > 0) {
    fit.sigma_mm = std::sqrt(inlier_sq / fit.inlier_dof);
    fit.variance_factor = inlier_whitened / fit.inlier_dof;
  }
  fit.covariance_factor = fit.noise_known ? 1.0 : fit.variance_factor;
  if (problem_->loss_type() != LossType::kNone && fit.inlier_dof > 0 && fit.residual_dof > 0) {
    const double factor = RobustVarianceFactor(whitened, num_lengths, fit.residual_dof) /
                          (fit.noise_known ? fit.variance_factor : 1.0);
    if (factor > 0.0 && std::isfinite(factor)) fit.covariance_factor = factor;
  }
  // Ceres's NO_CONVERGENCE is easy to miss in solver.termination; the
  // estimates then need not be the least-squares solution.
  const SolvePass& last = result_.summary.passes.back();
  if (last.summary.termination_type == ceres::NO_CONVERGENCE) {
    // Ceres stops at max_num_iterations or at max_solver_time_in_seconds;
    // its iterations count the start too.
    const bool at_iterations =
        static_cast<int>(last.summary.iterations.size()) > options_.solver.max_num_iterations;
    const std::string limit =
        at_iterations ? "--max_iterations=" + std::to_string(options_.solver.max_num_iterations)
                      : "its time limit (solver.max_solver_time_in_seconds = " +
                            io::FormatShortest(options_.solver.max_solver_time_in_seconds) + " s)";
    result_.warnings.push_back(
        "the solver stopped at " + limit +
        " before converging: the estimates need not minimise the residuals (fit RMS " +
        io::FormatPrintf("%.4g", fit.rms_mm) + " mm); check the data, or raise " +
        (at_iterations ? "--max_iterations" : "the time limit"));
  }
  // χ² test when the stated σ is trusted.
  if (fit.noise_known && fit.inlier_dof > 0) {
    fit.chi2_tested = true;
    fit.chi2 = inlier_whitened;
    fit.chi2_p_value = ChiSquareUpperTail(fit.chi2, fit.inlier_dof);
    fit.residual_ratio = std::sqrt(fit.variance_factor);
    const double half = 0.5 * options_.chi2_alpha;
    if (fit.chi2_p_value < half) {
      fit.chi2_passed = false;
      chi2_warning_ = static_cast<int>(result_.warnings.size());
      result_.warnings.push_back(
          "χ² test failed (" + io::FormatPValue("%.2g", fit.chi2_p_value) + "): residuals are " +
          io::FormatPrintf("%.3g", fit.residual_ratio) +
          "× larger than the stated instrument σ: unmodelled errors or a wrong σ");
    } else if (fit.chi2_p_value > 1.0 - half) {
      // The chance of a χ² this small, which 1 − p would round to 0 or 1.
      fit.chi2_passed = false;
      result_.warnings.push_back(
          "χ² test failed (a χ² this small by chance: " +
          io::FormatPValue("%.2g", ChiSquareLowerTail(fit.chi2, fit.inlier_dof)) +
          "): residuals are only " + io::FormatPrintf("%.3g", fit.residual_ratio) +
          "× the stated instrument σ: the stated σ is too pessimistic, and the standard "
          "errors, which assume it, up to " +
          io::FormatPrintf("%.3g", 1.0 / fit.residual_ratio) + "× too large");
    }
  }
  Mark("fit statistics");
}

// Are the corrections more than noise? Periodic re-calibration of an arm
// already in calibration: a starting model the data do not contradict may be
// better kept than replaced by noisier estimates.
void Calibration::TestTheStart() {
  FitReport& fit = result_.fit;
  // The arm's block of the covariance, which EstimateCovariance gave the
  // model (seats and frame are not the question).
  const std::optional<ParameterCovariance>& arm = result_.model.covariance;
  if (!arm || problem_->has_priors()) return;
  std::vector<double> change;
  for (const std::string& name : arm->names) {
    const ParameterId id = *ParseParameterName(name, initial_);
    const double delta = GetParameter(result_.model, id) - GetParameter(initial_, id);
    change.push_back(IsAngle(id.kind) ? std::remainder(delta, 2.0 * kPi) : delta);
  }
  const int p = static_cast<int>(change.size());
  if (p == 0 || (!fit.noise_known && !(fit.inlier_dof > 0.0))) return;
  const Eigen::MatrixXd& sigma = arm->matrix;
  const Eigen::VectorXd delta = Eigen::Map<const Eigen::VectorXd>(change.data(), p);
  const double wald = delta.dot(sigma.ldlt().solve(delta));
  if (!std::isfinite(wald)) return;
  fit.start_tested = true;
  fit.start_dof_arm = p;
  if (fit.noise_known) {
    fit.start_statistic = wald;
    fit.start_p_value = ChiSquareUpperTail(wald, p);
  } else {
    fit.start_statistic = wald / p;
    fit.start_dof_residual = fit.inlier_dof;
    fit.start_p_value = FUpperTail(fit.start_statistic, p, fit.inlier_dof);
  }
  fit.start_contradicted = !(fit.start_p_value > options_.start_test_alpha);
  if (fit.start_contradicted) return;
  result_.warnings.push_back(
      "the data do not show the starting model to be wrong: the corrections to its " +
      std::to_string(p) + " free parameters are, together, no larger than their uncertainty " +
      "explains (" + DescribeStartTest(fit) +
      "); the starting model may be as good as the calibrated one: keep it, or compare both " +
      "on validation data");
}

// 6. The covariance of the free parameters, and the observability indices
// of the free set (Borm & Menq and successors), from the Jacobian at the
// final values: the one of the analysis at the solution unless a loss or a
// rejection moved the values since.
void Calibration::EstimateCovariance() {
  std::vector<int> free_columns = Minus(order_, held_);
  std::sort(free_columns.begin(), free_columns.end());
  const JacobianFactor& final_factor = FinalFactor();
  IdentifiabilityReport& ident = result_.identifiability;
  {
    Eigen::MatrixXd rf(final_factor.r.rows(), free_columns.size());
    for (size_t k = 0; k < free_columns.size(); ++k) {
      rf.col(k) = final_factor.r.col(free_columns[k]);
    }
    const IdentifiabilityAnalysis fa =
        AnalyzeFactor({rf, final_factor.num_rows}, {}, {}, AnalysisOptions());
    ident.free_singular_values = fa.singular_values;
    const int q = static_cast<int>(fa.singular_values.size());
    if (q > 0 && fa.singular_values.back() > 0.0) {
      double log_sum = 0.0, inverse_sum = 0.0;
      for (double sv : fa.singular_values) {
        log_sum += std::log(sv);
        inverse_sum += 1.0 / sv;
      }
      const double smax = fa.singular_values.front(), smin = fa.singular_values.back();
      ident.o1 = std::exp(log_sum / q) / std::sqrt(static_cast<double>(final_factor.num_rows));
      ident.o2 = smin / smax;
      ident.o3 = smin;
      ident.o4 = smin * smin / smax;
      ident.o5 = 1.0 / inverse_sum;
    }
  }
  const FitReport& fit = result_.fit;
  CovarianceOptions covariance_options;
  covariance_options.method = options_.covariance_method;
  covariance_options.rank_threshold = options_.rank_threshold;
  covariance_options.num_threads = num_threads();
  covariance_options.scale = fit.covariance_factor;
  // Σ = c·(A + c·W)⁻¹ = (A/c + W)⁻¹: the data's information is A/c, the
  // priors' W. Without a loss the prior rows already carry √c (WeighPriors'
  // σ̂, or 1 with the noise stated); under one c is the M-estimator's factor,
  // so the prior rows take √c here, for the covariance only.
  const double prior_scale = problem_->prior_scale();
  if (problem_->loss_type() != LossType::kNone) {
    problem_->SetPriorScale(std::sqrt(fit.covariance_factor));
  }
  covariance_options.prior_jacobian = problem_->PriorJacobian();
  if (fit.inlier_dof <= 0 && !fit.noise_known) {
    result_.covariance.failure = "no residual degrees of freedom to estimate the noise from (" +
                                 std::to_string(fit.num_residuals) + " residuals for " +
                                 std::to_string(fit.num_free) + " free parameters)";
    for (int c : free_columns) result_.covariance.names.push_back(names_[c]);
  } else {
    // With a loss, the loss-corrected Jacobian (as in the solve).
    result_.covariance = armcal::EstimateCovariance(
        *problem_, HeldMask(), covariance_options,
        problem_->loss_type() == LossType::kNone ? &final_factor : nullptr);
  }
  problem_->SetPriorScale(prior_scale);
  const CovarianceReport& cov = result_.covariance;
  if (!cov.ok) result_.warnings.push_back("no covariance: " + cov.failure);
  result_.model.covariance.reset();
  if (cov.ok) {
    // The model carries the covariance of its own parameters only (seats and
    // the instrument frame belong to this calibration, not to the arm).
    std::vector<int> arm;
    ParameterCovariance pc;
    for (size_t k = 0; k < cov.names.size(); ++k) {
      if (ParseParameterName(cov.names[k], initial_)) {
        arm.push_back(static_cast<int>(k));
        pc.names.push_back(cov.names[k]);
      }
    }
    pc.matrix.resize(arm.size(), arm.size());
    for (size_t i = 0; i < arm.size(); ++i) {
      for (size_t j = 0; j < arm.size(); ++j) pc.matrix(i, j) = cov.matrix(arm[i], arm[j]);
    }
    if (!arm.empty()) {
      result_.model.covariance = pc;
    } else {
      result_.warnings.push_back(
          "no parameter of the arm is estimated (every one is held), so calibrated_model.yaml "
          "carries no covariance and armcal_apply --with_sigma cannot use it");
    }
  }
  Mark("covariance");
}

// Nearly parallel axes at the solution where no beta describes their tilt
// (NearlyParallelAxesWithoutBeta), and what a calibration with beta finds.
void Calibration::ReportNearParallel() {
  if (!(options_.near_parallel_deg > 0.0)) return;
  for (const ParallelAxes& parallel :
       NearlyParallelAxesWithoutBeta(result_.model, options_.near_parallel_deg)) {
    const auto [i, link, angle_deg] = parallel;
    NearParallelAxes axes;
    axes.axis = i;
    axes.link = link;
    axes.angle_deg = angle_deg;
    std::string offsets;
    for (int j : {i, i + 1}) {
      const std::string name = "d" + std::to_string(j);
      axes.offsets.push_back(name);
      for (const ParameterEstimate& p : result_.parameters) {
        if (p.name != name) continue;
        offsets += offsets.empty() ? "" : ", ";
        if (p.status != ParameterStatus::kEstimated) {
          offsets += name + " " + io::FormatPrintf("%.4f", p.estimate) + " mm held (" +
                     (p.status == ParameterStatus::kFixedUser ? "by you" : "coupled") + ")";
        } else if (p.stddev) {
          offsets += name + " " + io::FormatPrintf("%.4f", p.estimate) + " ± " +
                     io::FormatPrintf("%.3g", *p.stddev) + " mm";
        } else {
          offsets += name + " " + io::FormatPrintf("%.4f", p.estimate) + " mm";
        }
      }
    }
    const std::string axis = std::to_string(i);
    axes.with_beta = TryBeta(link);
    if (axes.with_beta && !axes.with_beta->beta_determined) {
      // Not a warning: beta would add nothing that the data can see.
      axes.message = "axes " + axis + " and " + std::to_string(i + 1) + " are " +
                     io::FormatPrintf("%.2f", angle_deg) +
                     "° from parallel, but the data cannot tell the tilt of axis " +
                     std::to_string(i + 1) + " that beta would describe (a calibration with " +
                     "beta: 0 on link " + std::to_string(link) +
                     " holds it, coupled with others, or leaves it to its prior): the model " +
                     "loses nothing without it";
      result_.identifiability.near_parallel.push_back(axes);
      continue;
    }
    axes.message = "axes " + axis + " and " + std::to_string(i + 1) + " are " +
                   io::FormatPrintf("%.2f", angle_deg) + "° from parallel: d" + axis +
                   " is ill-conditioned (" + offsets + "); add beta: 0 to link " +
                   std::to_string(link) + " (Hayati), which describes a small tilt of axis " +
                   std::to_string(i + 1) + " where the common normal, and with it d" + axis +
                   ", would move far";
    if (axes.with_beta) axes.message += DescribeBetaTrial(link, *axes.with_beta);
    result_.warnings.push_back(axes.message);
    result_.identifiability.near_parallel.push_back(axes);
  }
  const std::string tilts = AxesWithShownTilt(result_.identifiability);
  if (chi2_warning_ >= 0 && !tilts.empty()) {
    result_.warnings[chi2_warning_] +=
        " (among them the tilt of " + tilts + ", which no beta describes: see the warning on them)";
  }
  if (!result_.identifiability.near_parallel.empty()) Mark("calibrations with beta");
}

// The calibration again with beta: 0 on `link` (no trial within it), and
// what beta buys: nested models, so an F test of the whitened squares, or,
// under a robust loss, which does not minimise them, Wald's test of beta.
std::optional<NearParallelAxes::BetaTrial> Calibration::TryBeta(int link) const {
  ArmModel nominal = nominal_, initial = initial_;
  for (ArmModel* model : {&nominal, &initial}) {
    model->links[link - 1].has_beta = true;
    model->links[link - 1].beta = 0.0;
  }
  CalibrationOptions options = options_;
  options.near_parallel_deg = 0.0;
  options.reject_outliers = false;  // the same poses: *active_ is without those rejected
  // The same weights too: the F test compares the two fits' whitened sums
  // of squares, which a trial weighing the kinds again would rescale.
  Observations weighed;  // *active_ with the kinds' σ stated, when they were weighed
  if (kind_weights_.on) {
    weighed = *active_;
    options.sigma_by_kind = false;
    auto state = [](auto* rows, double sigma_mm) {
      for (auto& row : *rows) {
        row.sigma_mm.setConstant(sigma_mm);
        row.has_sigma = true;
      }
    };
    if (kind_weights_.points) state(&weighed.points, problem_options_.default_sigma_mm);
    if (kind_weights_.touches) {
      state(&weighed.seat_touches, problem_options_.default_seat_touch_sigma_mm);
    }
  }
  const std::optional<CalibrationResult> trial =
      Calibrate(nominal, initial, kind_weights_.on ? weighed : *active_, options, nullptr);
  if (!trial) return std::nullopt;
  NearParallelAxes::BetaTrial t;
  const std::string name = "beta" + std::to_string(link);
  bool estimated = false;
  for (const ParameterEstimate& p : trial->parameters) {
    if (p.name != name) continue;
    t.beta_deg = p.estimate;
    estimated = p.status == ParameterStatus::kEstimated;
    if (estimated) t.beta_stddev_deg = p.stddev;
  }
  const FitReport& without = result_.fit;
  const FitReport& with = trial->fit;
  t.fit_rms_mm = with.rms_mm;
  const double data_share = without.residual_dof - with.residual_dof;
  t.beta_determined = estimated && data_share > kBetaTrialMinDataShare;
  if (options_.loss == LossType::kNone) {
    t.dof_residual = with.residual_dof;
    t.dof_beta = data_share;
    t.f_statistic = std::max(0.0, without.sum_squares - with.sum_squares) / t.dof_beta /
                    (with.sum_squares / t.dof_residual);
  } else {
    t.test = NearParallelAxes::BetaTrial::Test::kWald;
    t.dof_beta = 1.0;
    t.dof_residual = with.noise_known ? INFINITY : with.inlier_dof;
    t.f_statistic = t.beta_stddev_deg ? std::pow(t.beta_deg / *t.beta_stddev_deg, 2) : NAN;
  }
  const bool testable = t.dof_beta > 1e-9 && t.dof_residual > 0.0 && std::isfinite(t.f_statistic);
  t.p_value = !testable                    ? NAN
              : std::isinf(t.dof_residual) ? ChiSquareUpperTail(t.f_statistic, 1.0)
                                           : FUpperTail(t.f_statistic, t.dof_beta, t.dof_residual);
  t.tilt_shown = t.p_value < kBetaTrialAlpha;
  return t;
}

std::string Calibration::DescribeBetaTrial(int link, const NearParallelAxes::BetaTrial& t) const {
  std::string beta = "beta" + std::to_string(link) + " " + io::FormatPrintf("%.4g", t.beta_deg);
  if (t.beta_stddev_deg) beta += " ± " + io::FormatPrintf("%.2g", *t.beta_stddev_deg);
  std::string out = ". Calibrated with it: " + beta + "°, fit RMS " +
                    io::FormatPrintf("%.4f", t.fit_rms_mm) + " mm against " +
                    io::FormatPrintf("%.4f", result_.fit.rms_mm) + " mm without";
  if (std::isnan(t.p_value)) return out;
  const std::string wald =
      t.test == NearParallelAxes::BetaTrial::Test::kWald
          ? "Wald test of beta under the " + std::string(LossTypeName(options_.loss)) + " loss, "
          : "";
  out += std::isinf(t.dof_residual)
             ? " (" + wald + "χ² = " + io::FormatPrintf("%.3g", t.f_statistic) +
                   " on 1 degree of freedom, " + io::FormatPValue("%.2g", t.p_value) + ")"
             : " (" + wald + "F = " + io::FormatPrintf("%.3g", t.f_statistic) + " on " +
                   io::FormatPrintf("%.3g", t.dof_beta) + " and " +
                   io::FormatPrintf("%.4g", t.dof_residual) + " degrees of freedom, " +
                   io::FormatPValue("%.2g", t.p_value) + ")";
  return out + (t.tilt_shown ? ": the data show the tilt, and the model without beta misses it"
                             : ": within the noise, the data show no tilt");
}

// The arm's free parameters (without a prior, which bounds them and has its
// own warning) whose σ the correlation with others inflates beyond the
// limit. Seats and the instrument frame are left out: they share the base's
// placement by nature, and the model does not carry them.
void Calibration::ReportWeaklyDetermined() {
  if (!(options_.sigma_inflation_limit > 0.0)) return;
  std::vector<const ParameterEstimate*> weak;
  for (const ParameterEstimate& p : result_.parameters) {
    if (IsArmParameter(p.id.kind) && p.sigma_inflation && !p.prior_sigma &&
        *p.sigma_inflation > options_.sigma_inflation_limit) {
      weak.push_back(&p);
    }
  }
  if (weak.empty()) return;
  std::stable_sort(weak.begin(), weak.end(),
                   [](const ParameterEstimate* a, const ParameterEstimate* b) {
                     return *a->sigma_inflation > *b->sigma_inflation;
                   });
  constexpr size_t kListed = 6;
  std::string list;
  for (size_t k = 0; k < weak.size(); ++k) {
    result_.identifiability.weakly_determined.push_back(weak[k]->name);
    if (k >= kListed) continue;
    list += (k ? ", " : "") + weak[k]->name + " ± " + io::FormatPrintf("%.3g", *weak[k]->stddev) +
            " " + weak[k]->unit;
  }
  if (weak.size() > kListed) list += " and " + std::to_string(weak.size() - kListed) + " more";
  const std::string most = io::FormatPrintf("%.3g", *weak.front()->sigma_inflation);
  const std::string least = io::FormatPrintf("%.3g", *weak.back()->sigma_inflation);
  result_.warnings.push_back(
      "weakly determined: " + list + ": " + (weak.size() == 1 ? "its σ is " : "each σ is ") +
      (most == least ? most : least + " to " + most) +
      " times the σ it would have if the other parameters were known; the data fix combinations "
      "of parameters, not these values, and the model can err away from the measured poses. "
      "Measure poses spread over more of the joints' ranges, hold one of them (--fix), or give "
      "them priors (prior: in the model)");
}

// Corrections far beyond manufacturing tolerances: the data and the model
// disagree about what arm this is (seat names mixed up, joints in another
// order, sign or unit, another arm's file), or the model was a rough guess.
// A fit can be perfect and still wrong: inconsistent seat touches shrink
// the arm towards a point.
void Calibration::ReportLargeCorrections() {
  auto limit_of = [&](ParameterKind kind) {  // file units
    return IsAngle(kind) ? options_.large_correction_deg : options_.large_correction_mm;
  };
  auto kind_of = [&](const std::string& name) {
    for (const ParameterEstimate& p : result_.parameters) {
      if (p.name == name) return p.id.kind;
    }
    return ParameterKind::kSeat;  // not an arm parameter: no limit
  };
  // A partner of a held parameter absorbs the held one's error through the
  // coupling: with a steep one (Δd3 = 9118 mm/rad · Δalpha3 where axis 3
  // nearly meets the probe's line) a held error of 0.09° moves d3 by 14 mm.
  // Such a correction says nothing about the arm.
  auto explained_by_coupling = [&](const ParameterEstimate& p, double change) {
    for (const CouplingReport& report : result_.identifiability.couplings) {
      const Coupling& c = report.coupling;
      const ParameterKind held = kind_of(c.held);
      if (!IsArmParameter(held) || !(limit_of(held) > 0.0)) continue;
      for (size_t k = 0; k < c.partners.size(); ++k) {
        if (c.partners[k] != p.name || c.coefficients[k] == 0.0) continue;
        const double held_error = FromFileUnits(p.id.kind, change) / std::abs(c.coefficients[k]);
        if (held_error <= FromFileUnits(held, limit_of(held))) return true;
      }
    }
    return false;
  };
  std::vector<std::pair<double, const ParameterEstimate*>> large;  // |Δ| / limit
  for (const ParameterEstimate& p : result_.parameters) {
    if (!IsArmParameter(p.id.kind)) continue;
    const double limit = limit_of(p.id.kind);
    const double change = std::abs(FileUnitChange(p.id.kind, p.initial, p.estimate));
    // Beyond the limit by more than its own 3σ: a weakly determined
    // parameter wanders within its σ (and has its own warning).
    const double beyond_doubt = change - 3.0 * p.stddev.value_or(0.0);
    if (limit > 0.0 && beyond_doubt > limit && !explained_by_coupling(p, change)) {
      large.push_back({change / limit, &p});
    }
  }
  if (large.empty()) return;
  std::stable_sort(large.begin(), large.end(),
                   [](const auto& a, const auto& b) { return a.first > b.first; });
  constexpr size_t kListed = 6;
  std::string list;
  for (size_t k = 0; k < large.size(); ++k) {
    const ParameterEstimate& p = *large[k].second;
    result_.large_corrections.push_back(p.name);
    if (k >= kListed) continue;
    list += (k ? ", " : "") + p.name + " " + io::FormatPrintf("%.3f", p.initial) + " → " +
            io::FormatPrintf("%.3f", p.estimate) + " " + p.unit;
  }
  if (large.size() > kListed) list += " and " + std::to_string(large.size() - kListed) + " more";
  result_.warnings.push_back(
      "large corrections: " + list + " (beyond " +
      io::FormatPrintf("%g", options_.large_correction_mm) + " mm or " +
      io::FormatPrintf("%g", options_.large_correction_deg) +
      " deg from the model given, and by more than 3σ): calibration corrects small deviations "
      "of a close model; "
      "corrections this large mean that the poses and the model describe different arms "
      "(joints in another order, sign or unit, seat names mixed up, another arm's file) or "
      "that the model was a rough guess. Check the data and the fit before using this model "
      "(--large_correction_mm, --large_correction_deg set the limits)");
}

// The parameter table in file units, with standard errors and 95 % intervals.
void Calibration::ReportParameters() {
  const FitReport& fit = result_.fit;
  const CovarianceReport& cov = result_.covariance;
  std::vector<int> free_columns = Minus(order_, held_);
  std::sort(free_columns.begin(), free_columns.end());
  // σ̂'s degrees of freedom.
  const double t95 = fit.noise_known || fit.inlier_dof <= 0.0
                         ? NormalQuantile(0.975)
                         : StudentTQuantile(0.975, fit.inlier_dof);
  for (int c = 0; c < static_cast<int>(names_.size()); ++c) {
    const ParameterEntry& e = Entry(c);
    ParameterEstimate est;
    est.name = e.name;
    est.id = e.id;
    est.unit = FileUnit(e.id.kind);
    if (e.id.kind == ParameterKind::kSeat) {
      // Seats start (and are "nominal") at the mean FK of their touches.
      const std::string seat = e.name.substr(5, e.name.size() - 7);
      est.nominal = est.initial = initial_seats_.at(seat)[e.index];
      est.estimate = result_.seats.at(seat)[e.index];
    } else if (e.id.kind == ParameterKind::kFrameRotation) {
      // Reported as the rotation vector of R (deg); the start is the
      // closed-form (Kabsch) frame.
      const Eigen::AngleAxisd a0(initial_frame_.rotation), a(result_.base_frame->rotation);
      est.nominal = est.initial = RadToDeg((a0.angle() * a0.axis())[e.index]);
      est.estimate = RadToDeg((a.angle() * a.axis())[e.index]);
    } else if (e.id.kind == ParameterKind::kFrameTranslation) {
      est.nominal = est.initial = initial_frame_.translation[e.index];
      est.estimate = result_.base_frame->translation[e.index];
    } else {
      est.nominal = ToFileUnits(e.id.kind, GetParameter(nominal_, e.id));
      est.initial = ToFileUnits(e.id.kind, GetParameter(initial_, e.id));
      est.estimate = ToFileUnits(e.id.kind, GetParameter(result_.model, e.id));
    }
    if (HasPrior(c)) est.prior_sigma = ToFileUnits(e.id.kind, prior_sigma_[c]);
    if (Contains(held_, c)) {
      est.status = hold_reason_[c] == HoldReason::kUser ? ParameterStatus::kFixedUser
                                                        : ParameterStatus::kFixedCoupled;
      est.hold_reason = hold_reason_[c];
      est.stddev = 0.0;
    } else if (cov.ok) {
      const auto k = std::find(free_columns.begin(), free_columns.end(), c) - free_columns.begin();
      est.stddev = ToFileUnits(e.id.kind, std::sqrt(cov.matrix(k, k)));
      est.ci95_low = est.estimate - t95 * *est.stddev;
      est.ci95_high = est.estimate + t95 * *est.stddev;
      est.sigma_inflation = cov.sigma_inflation[k];
      if (HasPrior(c)) {
        est.data_fraction =
            std::max(0.0, 1.0 - cov.matrix(k, k) / (prior_sigma_[c] * prior_sigma_[c]));
        if (*est.data_fraction < 0.5) {
          result_.warnings.push_back(est.name + " is set by its prior (data " +
                                     io::FormatPrintf("%.0f", 100.0 * *est.data_fraction) +
                                     " %): " + PriorAdvice(e, initial_.num_joints()));
        }
      }
    }
    result_.parameters.push_back(est);
  }
}

}  // namespace armcal::internal
