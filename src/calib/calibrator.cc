#include "armcal/calib/calibrator.h"

#include <Eigen/QR>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <set>
#include <sstream>

#include "armcal/calib/distributions.h"
#include "armcal/calib/problem_builder.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/sim/random.h"

namespace armcal {
namespace {

std::string Join(const std::vector<std::string>& items, const char* sep = ", ") {
  std::string out;
  for (const std::string& s : items) out += (out.empty() ? "" : sep) + s;
  return out;
}

std::string Format(const char* fmt, double value) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), fmt, value);
  return buffer;
}

// Random poses within the joint limits: generic data of the reference-point
// type, whose Jacobian shows the couplings of the model itself.
Observations GenericPoses(const ArmModel& model, int count, uint64_t seed) {
  sim::Rng rng(seed);
  Observations generic;
  generic.num_joints = model.num_joints();
  for (int i = 0; i < count; ++i) {
    ReferencePoint point;
    point.joints_rad.resize(model.num_joints());
    for (int j = 0; j < model.num_joints(); ++j) {
      const JointLimit limit = model.LimitOf(j);
      point.joints_rad[j] = rng.Uniform(limit.min, limit.max);
    }
    point.position_mm = ProbePosition(model, point.joints_rad.data());
    generic.points.push_back(point);
  }
  return generic;
}

// State shared by the analysis steps of one calibration.
class Session {
 public:
  Session(const ArmModel& initial, const Observations& data,
          const CalibrationOptions& options, std::string* error)
      : data_(data), options_(options), error_(error) {
    CalibrationProblem::Options problem_options;
    for (const std::string& name : options.free) {
      if (name == "probe_x" || name == "probe_y") problem_options.count_probe_xy = true;
    }
    problem_options.default_sigma_mm = options.noise_mm > 0.0 ? options.noise_mm : 1.0;
    problem_options_ = problem_options;
    problem_ = std::make_unique<CalibrationProblem>(initial, data, problem_options);
    for (int k : problem_->counted()) {
      names_.push_back(problem_->entries()[k].name);
      units_.push_back(problem_->entries()[k].unit);
    }
  }

  bool Fail(const std::string& message) {
    if (error_) *error_ = message;
    return false;
  }

  int Column(const std::string& name) const {
    for (size_t k = 0; k < names_.size(); ++k) {
      if (names_[k] == name) return static_cast<int>(k);
    }
    return -1;
  }

  IdentifiabilityOptions AnalysisOptions() const {
    IdentifiabilityOptions o;
    o.rank_threshold = options_.rank_threshold;
    return o;
  }

  IdentifiabilityAnalysis AnalyzeData() const {
    Eigen::MatrixXd jacobian;
    problem_->Evaluate(&jacobian, nullptr, options_.num_threads);
    return AnalyzeJacobian(jacobian, names_, units_, AnalysisOptions());
  }

  IdentifiabilityAnalysis AnalyzeGeneric() const {
    const ArmModel current = problem_->CurrentModel();
    const int count = std::max(options_.num_generic_poses,
                               4 * static_cast<int>(names_.size()));
    CalibrationProblem generic(current, GenericPoses(current, count, options_.generic_seed),
                               problem_options_);
    Eigen::MatrixXd jacobian;
    generic.Evaluate(&jacobian, nullptr, options_.num_threads);
    return AnalyzeJacobian(jacobian, names_, units_, AnalysisOptions());
  }

  // Resolves user holds and frees into column sets; false on a bad name.
  bool ResolveUserChoices(const ArmModel& initial) {
    std::set<std::string> seen_fix, seen_free;
    auto check = [&](const std::string& name, const char* flag,
                     std::set<std::string>* seen) {
      if (!ParseParameterName(name, initial.num_joints())) {
        return Fail(std::string(flag) + ": unknown parameter \"" + name +
                    "\" (names are theta<i>, d<i>, a<i>, alpha<i> for i = 1.." +
                    std::to_string(initial.num_joints()) + ", l, probe_x, probe_y)");
      }
      if (!seen->insert(name).second) {
        return Fail(std::string(flag) + ": \"" + name + "\" is named twice");
      }
      return true;
    };
    for (const std::string& name : options_.free) {
      if (!check(name, "--free", &seen_free)) return false;
    }
    for (const std::string& name : options_.fix) {
      if (!check(name, "--fix", &seen_fix)) return false;
      if (seen_free.count(name)) {
        return Fail("--fix and --free both name \"" + name + "\"");
      }
    }
    std::set<std::string> held_names(options_.fix.begin(), options_.fix.end());
    for (const std::string& name : initial.fixed) {
      if (!seen_free.count(name)) held_names.insert(name);
    }
    for (const std::string& name : held_names) {
      const int c = Column(name);
      if (c >= 0) user_held_.push_back(c);  // probe_x/y not freed: constant anyway
    }
    std::sort(user_held_.begin(), user_held_.end());
    for (const std::string& name : options_.free) free_first_.push_back(Column(name));
    return true;
  }

  // Columns in the order of preference for staying free: the user's --free,
  // then lengths joint by joint (d, a), l, probe_x, probe_y, then angles
  // (theta, alpha) joint by joint. User holds are left out.
  std::vector<int> PreferenceOrder() const {
    std::vector<int> order = free_first_;
    auto add = [&](int c) {
      if (c < 0) return;
      if (std::find(order.begin(), order.end(), c) != order.end()) return;
      if (std::binary_search(user_held_.begin(), user_held_.end(), c)) return;
      order.push_back(c);
    };
    const int n = problem_->CurrentModel().num_joints();
    for (int j = 1; j <= n; ++j) {
      add(Column("d" + std::to_string(j)));
      add(Column("a" + std::to_string(j)));
    }
    add(Column("l"));
    add(Column("probe_x"));
    add(Column("probe_y"));
    for (int j = 1; j <= n; ++j) {
      add(Column("theta" + std::to_string(j)));
      add(Column("alpha" + std::to_string(j)));
    }
    return order;
  }

  const Observations& data_;
  const CalibrationOptions& options_;
  std::string* error_;
  CalibrationProblem::Options problem_options_;
  std::unique_ptr<CalibrationProblem> problem_;
  std::vector<std::string> names_;
  std::vector<ParameterUnit> units_;
  std::vector<int> user_held_;
  std::vector<int> free_first_;
};

std::vector<int> Minus(const std::vector<int>& a, const std::vector<int>& b) {
  std::vector<int> out;
  for (int x : a) {
    if (std::find(b.begin(), b.end(), x) == b.end()) out.push_back(x);
  }
  return out;
}

std::string JointRangeWarnings(const Observations& data, double min_range_deg,
                               std::vector<std::string>* warnings) {
  std::string frozen;
  const int n = data.num_joints;
  for (int j = 0; j < n && !data.points.empty(); ++j) {
    double lo = INFINITY, hi = -INFINITY;
    for (const ReferencePoint& p : data.points) {
      lo = std::min(lo, p.joints_rad[j]);
      hi = std::max(hi, p.joints_rad[j]);
    }
    const double range_deg = (hi - lo) * 180.0 / kPi;
    if (range_deg < min_range_deg) {
      const std::string w = "joint " + std::to_string(j + 1) + " barely moved (range " +
                            Format("%.3g", range_deg) + " deg): theta" +
                            std::to_string(j + 1) + " and its neighbours are not observable";
      warnings->push_back(w);
      frozen += (frozen.empty() ? "" : "; ") + w;
    }
  }
  return frozen;
}

}  // namespace

bool CalibrationOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (!(rank_threshold > 0.0 && rank_threshold < 1.0)) {
    return fail("rank_threshold must be in (0, 1)");
  }
  if (!std::isfinite(noise_mm) || noise_mm < 0.0) {
    return fail("noise_mm must be a finite number ≥ 0 (0: estimate it)");
  }
  if (max_iterations < 1) return fail("max_iterations must be at least 1");
  if (num_threads < 1 || num_threads > 256) return fail("num_threads must be 1 to 256");
  if (max_passes < 1) return fail("max_passes must be at least 1");
  if (num_generic_poses < 1) return fail("num_generic_poses must be at least 1");
  return true;
}

const char* StatusName(ParameterStatus status) {
  switch (status) {
    case ParameterStatus::kEstimated: return "estimated";
    case ParameterStatus::kFixedCoupled: return "fixed_coupled";
    case ParameterStatus::kFixedUser: return "fixed_user";
  }
  return "?";
}

std::string CalibrationSummary::BriefReport() const {
  std::ostringstream out;
  int iterations = 0;
  for (const SolvePass& p : passes) iterations += p.iterations;
  out << "armcal: " << passes.size() << (passes.size() == 1 ? " pass, " : " passes, ")
      << iterations << " iterations";
  if (!passes.empty()) {
    out << ", cost " << Format("%.6g", passes.front().initial_cost) << " -> "
        << Format("%.6g", passes.back().final_cost) << ", "
        << passes.back().termination;
  }
  out << ", " << Format("%.3f", total_time_s) << " s";
  return out.str();
}

std::string CalibrationSummary::FullReport() const {
  std::ostringstream out;
  out << BriefReport() << "\n";
  for (size_t i = 0; i < passes.size(); ++i) {
    const SolvePass& p = passes[i];
    out << "pass " << i + 1 << " (" << p.reason << "): " << p.iterations
        << " iterations, cost " << Format("%.6g", p.initial_cost) << " -> "
        << Format("%.6g", p.final_cost) << ", " << p.termination << ", "
        << Format("%.4f", p.time_s) << " s\n  held: "
        << (p.held.empty() ? "none" : Join(p.held)) << "\n";
  }
  return out.str();
}

std::optional<CalibrationResult> Calibrate(const ArmModel& nominal,
                                           const ArmModel& initial,
                                           const Observations& data,
                                           const CalibrationOptions& options,
                                           std::string* error) {
  const auto start = std::chrono::steady_clock::now();
  auto fail = [error](const std::string& message) -> std::optional<CalibrationResult> {
    if (error) *error = message;
    return std::nullopt;
  };
  std::string why;
  if (!options.IsValid(&why)) return fail(why);
  if (!initial.IsValid(&why)) return fail("initial model: " + why);
  if (nominal.num_joints() != initial.num_joints()) {
    return fail("the nominal and initial models have different joint counts");
  }
  if (data.num_joints != initial.num_joints()) {
    return fail("the poses have " + std::to_string(data.num_joints) +
                " joints, the model " + std::to_string(initial.num_joints()));
  }
  if (!data.seat_touches.empty()) {
    return fail("seat rows are not supported by this version of armcal_calibrate; "
                "use reference points (x,y,z)");
  }
  if (data.points.empty()) return fail("no reference points to calibrate from");
  for (const ReferencePoint& p : data.points) {
    if (p.joints_rad.size() != initial.num_joints() || !p.joints_rad.allFinite() ||
        !p.position_mm.allFinite() || !(p.sigma_mm.minCoeff() > 0.0)) {
      return fail(p.source.file + ":" + std::to_string(p.source.line) +
                  ": a pose with a non-finite value or σ ≤ 0");
    }
  }

  CalibrationResult result;
  Session session(initial, data, options, error);
  if (!session.ResolveUserChoices(initial)) return std::nullopt;
  const std::vector<std::string>& names = session.names_;
  const int p = static_cast<int>(names.size());
  const std::vector<int> order = session.PreferenceOrder();

  const std::string frozen =
      JointRangeWarnings(data, options.min_joint_range_deg, &result.warnings);

  // 1–2. Structural and data analysis at the start.
  std::vector<int> held = session.user_held_;
  std::vector<std::string> hold_reason(p);
  for (int c : held) hold_reason[c] = "user";
  std::vector<int> structural_free;
  {
    const IdentifiabilityAnalysis generic = session.AnalyzeGeneric();
    structural_free = SelectIndependent(generic, order);
    for (int c : session.free_first_) {
      if (std::find(structural_free.begin(), structural_free.end(), c) ==
          structural_free.end()) {
        std::vector<int> others = structural_free;
        const Coupling coupling =
            DescribeCoupling(generic, c, others, session.AnalysisOptions());
        return fail("--free: " + names[c] +
                    " cannot be free together with the other free parameters; "
                    "the poses cannot tell them apart: " + coupling.relation +
                    ". Free only one of each coupled set.");
      }
    }
    if (options.auto_mask) {
      for (int c : Minus(order, structural_free)) {
        held.push_back(c);
        hold_reason[c] = "structural";
      }
    } else if (structural_free.size() < order.size()) {
      std::vector<std::string> list;
      for (int c : Minus(order, structural_free)) list.push_back(names[c]);
      result.warnings.push_back(
          "automatic masking is off: the problem is rank deficient (" +
          std::to_string(structural_free.size()) + " of " + std::to_string(order.size()) +
          " free parameters identifiable); " + Join(list) +
          " and their partners are not determined by the data");
    }
  }
  {
    const IdentifiabilityAnalysis actual = session.AnalyzeData();
    const std::vector<int> data_free = SelectIndependent(actual, structural_free);
    const std::vector<int> unexcited = Minus(structural_free, data_free);
    if (!unexcited.empty()) {
      std::vector<std::string> list;
      for (int c : unexcited) list.push_back(names[c]);
      const int m = session.problem_->num_residuals();
      std::string message =
          "the poses do not determine the parameters: rank " +
          std::to_string(static_cast<int>(data_free.size())) + " of the " +
          std::to_string(static_cast<int>(structural_free.size())) +
          " identifiable ones (" + std::to_string(data.num_poses()) + " poses give " +
          std::to_string(m) + " equations for " +
          std::to_string(static_cast<int>(structural_free.size())) +
          " free parameters); not excited: " + Join(list);
      if (!frozen.empty()) message += "; " + frozen;
      if (!options.hold_unexcited) {
        return fail(message + ". Add poses that move every joint, or pass "
                              "--hold_unexcited to hold these parameters.");
      }
      result.warnings.push_back(message + "; held at their initial values (--hold_unexcited)");
      for (int c : unexcited) {
        held.push_back(c);
        hold_reason[c] = "unexcited";
        result.identifiability.unexcited.push_back(names[c]);
      }
    }
  }

  // 3–4. Solve, re-analyse at the solution, tighten if the rank dropped.
  ceres::Solver::Options solver_options;
  solver_options.minimizer_type = ceres::TRUST_REGION;
  solver_options.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  solver_options.linear_solver_type = ceres::DENSE_QR;
  solver_options.max_num_iterations = options.max_iterations;
  solver_options.function_tolerance = options.function_tolerance;
  solver_options.gradient_tolerance = options.gradient_tolerance;
  solver_options.parameter_tolerance = options.parameter_tolerance;
  solver_options.num_threads = options.num_threads;
  solver_options.logging_type = ceres::SILENT;
  std::string reason = "initial mask";
  IdentifiabilityAnalysis final_data, final_generic;
  std::vector<int> free_columns;
  for (int pass = 0; pass < options.max_passes; ++pass) {
    std::vector<bool> mask(p, false);
    for (int c : held) mask[c] = true;
    ceres::Solver::Summary summary;
    session.problem_->Solve(mask, solver_options, &summary);
    SolvePass solve_pass;
    solve_pass.iterations = static_cast<int>(summary.iterations.size()) - 1;
    solve_pass.termination = ceres::TerminationTypeToString(summary.termination_type);
    solve_pass.initial_cost = summary.initial_cost;
    solve_pass.final_cost = summary.final_cost;
    solve_pass.time_s = summary.total_time_in_seconds;
    solve_pass.reason = reason;
    std::vector<int> sorted_held = held;
    std::sort(sorted_held.begin(), sorted_held.end());
    for (int c : sorted_held) solve_pass.held.push_back(names[c]);
    result.summary.passes.push_back(solve_pass);
    if (summary.termination_type == ceres::FAILURE ||
        !session.problem_->CountedValues().allFinite()) {
      return fail("the solver failed: " + summary.message);
    }

    final_generic = session.AnalyzeGeneric();
    final_data = session.AnalyzeData();
    free_columns = Minus(order, held);
    const std::vector<int> still_free = SelectIndependent(final_data, free_columns);
    const std::vector<int> dropped = Minus(free_columns, still_free);
    if (dropped.empty() || !options.auto_mask) break;
    if (pass + 1 == options.max_passes) {
      result.warnings.push_back("the rank dropped again at the solution after " +
                                std::to_string(options.max_passes) +
                                " passes; estimates of the weakest parameters are unreliable");
      break;
    }
    std::vector<std::string> list;
    for (int c : dropped) {
      held.push_back(c);
      hold_reason[c] = "rank dropped at the solution";
      list.push_back(names[c]);
    }
    reason = "rank dropped at the solution; also holding " + Join(list);
    result.warnings.push_back("the rank dropped at the solution: holding " + Join(list) +
                              " and solving again");
  }
  free_columns = Minus(order, held);
  std::sort(free_columns.begin(), free_columns.end());
  {
    std::vector<int> sorted_held = held;
    std::sort(sorted_held.begin(), sorted_held.end());
    for (int c : sorted_held) result.held.push_back(names[c]);
  }

  // Identifiability report at the solution.
  IdentifiabilityReport& ident = result.identifiability;
  ident.num_parameters = p;
  ident.rank = final_data.rank;
  ident.structural_rank = final_generic.rank;
  ident.num_free = static_cast<int>(free_columns.size());
  ident.threshold = options.rank_threshold;
  ident.singular_values = final_data.singular_values;
  ident.condition_number = final_data.condition_number;
  {
    const double smin = RelativeMinSingularValue(final_data, free_columns);
    ident.free_condition_number = smin > 0.0 ? 1.0 / smin : INFINITY;
  }
  for (int c : held) {
    CouplingReport report;
    if (hold_reason[c] == "structural") {
      report.kind = "structural";
      report.coupling = DescribeCoupling(final_generic, c, free_columns,
                                         session.AnalysisOptions());
    } else if (hold_reason[c] == "user") {
      // A user's hold is reported as a coupling when it resolves one.
      std::vector<int> with = free_columns;
      with.push_back(c);
      if (RelativeMinSingularValue(final_generic, with) > options.rank_threshold) continue;
      report.kind = "user";
      report.coupling = DescribeCoupling(final_generic, c, free_columns,
                                         session.AnalysisOptions());
    } else {
      report.kind = "unexcited";
      report.coupling = DescribeCoupling(final_data, c, free_columns,
                                         session.AnalysisOptions());
    }
    ident.couplings.push_back(report);
  }
  std::sort(ident.couplings.begin(), ident.couplings.end(),
            [&](const CouplingReport& a, const CouplingReport& b) {
              return session.Column(a.coupling.held) < session.Column(b.coupling.held);
            });
  for (const CouplingReport& c : ident.couplings) {
    if (c.kind == "structural") {
      result.warnings.push_back("coupled parameters: " + c.coupling.relation + "; " +
                                c.coupling.held + " is held at its initial value");
    }
  }
  if (ident.free_condition_number > 1e6) {
    result.warnings.push_back("the free parameters are nearly dependent (condition number " +
                              Format("%.3g", ident.free_condition_number) +
                              " of the scaled Jacobian): their estimates are fragile");
  }

  // Fit statistics (whitened cost and unweighted errors).
  Eigen::MatrixXd jacobian;
  Eigen::VectorXd whitened;
  session.problem_->Evaluate(&jacobian, &whitened, options.num_threads);
  result.model = session.problem_->CurrentModel();
  FitReport& fit = result.fit;
  fit.num_poses = static_cast<int>(data.points.size());
  fit.num_residuals = static_cast<int>(whitened.size());
  fit.num_free = static_cast<int>(free_columns.size());
  fit.degrees_of_freedom = fit.num_residuals - fit.num_free;
  fit.noise_known = options.noise_mm > 0.0;
  double sum_sq = 0.0;
  for (const ReferencePoint& point : data.points) {
    sum_sq += (ProbePosition(result.model, point.joints_rad.data()) - point.position_mm)
                  .squaredNorm();
  }
  fit.rms_mm = std::sqrt(sum_sq / fit.num_residuals);
  if (fit.degrees_of_freedom > 0) {
    fit.sigma_mm = std::sqrt(sum_sq / fit.degrees_of_freedom);
    fit.variance_factor = whitened.squaredNorm() / fit.degrees_of_freedom;
  }

  // χ² test when the stated σ is trusted.
  if (fit.noise_known && fit.degrees_of_freedom > 0) {
    fit.chi2_tested = true;
    fit.chi2 = whitened.squaredNorm();
    fit.chi2_p_value = ChiSquareUpperTail(fit.chi2, fit.degrees_of_freedom);
    fit.residual_ratio = std::sqrt(fit.variance_factor);
    const double half = 0.5 * options.chi2_alpha;
    if (fit.chi2_p_value < half) {
      fit.chi2_passed = false;
      result.warnings.push_back(
          "χ² test failed (p = " + Format("%.2g", fit.chi2_p_value) + "): residuals are " +
          Format("%.3g", fit.residual_ratio) +
          "× larger than the stated instrument σ: unmodelled errors or a wrong σ");
    } else if (fit.chi2_p_value > 1.0 - half) {
      fit.chi2_passed = false;
      result.warnings.push_back(
          "χ² test failed (p = " + Format("%.4g", fit.chi2_p_value) + "): residuals are only " +
          Format("%.3g", fit.residual_ratio) +
          "× the stated instrument σ: the stated σ is too pessimistic");
    }
  }

  // Observability indices of the free set (Borm & Menq and successors).
  {
    Eigen::MatrixXd jf(jacobian.rows(), free_columns.size());
    for (size_t k = 0; k < free_columns.size(); ++k) jf.col(k) = jacobian.col(free_columns[k]);
    const IdentifiabilityAnalysis fa =
        AnalyzeJacobian(jf, {}, {}, session.AnalysisOptions());
    ident.free_singular_values = fa.singular_values;
    const int q = static_cast<int>(fa.singular_values.size());
    if (q > 0 && fa.singular_values.back() > 0.0) {
      double log_sum = 0.0, inverse_sum = 0.0;
      for (double sv : fa.singular_values) {
        log_sum += std::log(sv);
        inverse_sum += 1.0 / sv;
      }
      const double smax = fa.singular_values.front(), smin = fa.singular_values.back();
      ident.o1 = std::exp(log_sum / q) / std::sqrt(static_cast<double>(jf.rows()));
      ident.o2 = smin / smax;
      ident.o3 = smin;
      ident.o4 = smin * smin / smax;
      ident.o5 = 1.0 / inverse_sum;
    }
  }

  // 5. Covariance of the free parameters.
  std::vector<bool> held_mask(p, false);
  for (int c : held) held_mask[c] = true;
  CovarianceOptions covariance_options;
  covariance_options.method = options.covariance_method;
  covariance_options.rank_threshold = options.rank_threshold;
  covariance_options.num_threads = options.num_threads;
  covariance_options.scale = fit.noise_known ? 1.0 : fit.variance_factor;
  if (fit.degrees_of_freedom <= 0 && !fit.noise_known) {
    result.covariance.failure = "no residual degrees of freedom to estimate the noise from (" +
                                std::to_string(fit.num_residuals) + " residuals for " +
                                std::to_string(fit.num_free) + " free parameters)";
    for (int c : free_columns) result.covariance.names.push_back(names[c]);
  } else {
    result.covariance = EstimateCovariance(*session.problem_, held_mask, covariance_options);
  }
  const CovarianceReport& cov = result.covariance;
  if (!cov.ok) result.warnings.push_back("no covariance: " + cov.failure);
  result.model.covariance.reset();
  if (cov.ok) result.model.covariance = ParameterCovariance{cov.names, cov.matrix};
  const double t95 = fit.noise_known || fit.degrees_of_freedom <= 0
                         ? NormalQuantile(0.975)
                         : StudentTQuantile(0.975, fit.degrees_of_freedom);

  // Parameter table in file units.
  for (int c = 0; c < p; ++c) {
    const ParameterEntry& e = session.problem_->entries()[session.problem_->counted()[c]];
    ParameterEstimate est;
    est.name = e.name;
    est.id = e.id;
    est.unit = FileUnit(e.id.kind);
    est.nominal = ToFileUnits(e.id.kind, GetParameter(nominal, e.id));
    est.initial = ToFileUnits(e.id.kind, GetParameter(initial, e.id));
    est.estimate = ToFileUnits(e.id.kind, GetParameter(result.model, e.id));
    const auto held_it = std::find(held.begin(), held.end(), c);
    if (held_it != held.end()) {
      est.status = hold_reason[c] == "user" ? ParameterStatus::kFixedUser
                                            : ParameterStatus::kFixedCoupled;
      est.hold_reason = hold_reason[c];
      est.stddev = 0.0;
    } else if (cov.ok) {
      const auto k = std::find(free_columns.begin(), free_columns.end(), c) -
                     free_columns.begin();
      est.stddev = ToFileUnits(e.id.kind, std::sqrt(cov.matrix(k, k)));
      est.ci95_low = est.estimate - t95 * *est.stddev;
      est.ci95_high = est.estimate + t95 * *est.stddev;
    }
    result.parameters.push_back(est);
  }
  result.summary.total_time_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace armcal
