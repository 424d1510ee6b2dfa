#include <ceres/solver.h>
#include <ceres/types.h>
#include <ceres/version.h>

#include <Eigen/Geometry>
#include <cmath>
#include <nlohmann/json.hpp>

#include "armcal/io/number_format.h"
#include "armcal/report/report.h"
#include "armcal/version.h"
#include "report/require_complete.h"

namespace armcal::report {
namespace {

using nlohmann::json;

json Num(double value) { return std::isfinite(value) ? json(value) : json(nullptr); }

json AxisJson(const AxisStatistics& a) {
  return {
      {"max", Num(a.max)}, {"sd", Num(a.sd)}, {"mean", Num(a.mean)}, {"mean_abs", Num(a.mean_abs)}};
}

json StatsJson(const ErrorStatistics& s) {
  return {{"num_poses", s.count},
          {"x", AxisJson(s.axis[0])},
          {"y", AxisJson(s.axis[1])},
          {"z", AxisJson(s.axis[2])},
          {"mean_abs_avg", Num(s.MeanAbsAveraged())},
          {"3d", {{"rms", Num(s.rms_3d)}, {"max", Num(s.max_3d)}, {"p95", Num(s.p95_3d)}}}};
}

}  // namespace

std::vector<CorrelatedPair> HighCorrelations(const CovarianceReport& cov, double threshold) {
  std::vector<CorrelatedPair> pairs;
  if (!cov.ok) return pairs;
  const int q = static_cast<int>(cov.names.size());
  for (int i = 0; i < q; ++i) {
    for (int j = i + 1; j < q; ++j) {
      const double rho = cov.matrix(i, j) / std::sqrt(cov.matrix(i, i) * cov.matrix(j, j));
      if (std::abs(rho) > threshold) pairs.push_back({cov.names[i], cov.names[j], rho});
    }
  }
  return pairs;
}

std::vector<std::string> AllWarnings(const CalibrationReport& report) {
  internal::RequireComplete(report, "AllWarnings");
  std::vector<std::string> all = report.input_warnings;
  all.insert(all.end(), report.result->warnings.begin(), report.result->warnings.end());
  all.insert(all.end(), report.evaluation.warnings.begin(), report.evaluation.warnings.end());
  return all;
}

std::string DescribeBaseFrame(const BaseFrame& frame) {
  const Eigen::AngleAxisd aa(frame.rotation);
  const Eigen::Vector3d big_t = frame.rotation * frame.translation;
  auto f = [](const char* fmt, double v) {
    return std::isfinite(v) ? io::FormatForDisplay(fmt, v) : std::string("-");
  };
  return "R a rotation of " + f("%.4f", aa.angle() * 180 / M_PI) + "° about (" +
         f("%.4f", aa.axis()[0]) + ", " + f("%.4f", aa.axis()[1]) + ", " + f("%.4f", aa.axis()[2]) +
         "), T = (" + f("%.3f", big_t[0]) + ", " + f("%.3f", big_t[1]) + ", " +
         f("%.3f", big_t[2]) + ") mm";
}

std::string DescribeRank(const IdentifiabilityReport& id) {
  std::string text = "rank " + std::to_string(id.rank) + " of " +
                     std::to_string(id.num_parameters) + " (structural " +
                     std::to_string(id.structural_rank);
  const int extra = id.rank - id.structural_rank;
  if (extra > 0 && id.structural_rank < static_cast<int>(id.singular_values.size()) &&
      id.singular_values[0] > 0.0) {
    const std::string largest =
        io::FormatPrintf("%.2g", id.singular_values[id.structural_rank] / id.singular_values[0]) +
        "·σ₁";
    text += extra == 1 ? "; the data's one singular value above it, " + largest +
                             ", is a null direction of noise-free data that the residuals make "
                             "non-zero"
                       : "; the data's " + std::to_string(extra) +
                             " singular values above it, the largest " + largest +
                             ", are null directions of noise-free data that the residuals make "
                             "non-zero";
  } else if (extra < 0) {
    text += "; these poses leave " + std::to_string(-extra) + " direction" +
            (extra == -1 ? "" : "s") + " open that other poses would fix";
  }
  // Held as couplings of the starting model, counted at the solution.
  int coupled = 0;
  std::string freed;  // each that the structure at the solution determines, alone
  for (const CouplingReport& c : id.couplings) {
    coupled += c.kind != HoldReason::kUnexcited;
    if (c.freed_singular_value && *c.freed_singular_value > id.threshold) {
      freed += (freed.empty() ? "" : ", ") + c.coupling.held + " " +
               io::FormatPrintf("%.2g", *c.freed_singular_value) + "·σ₁";
    }
  }
  const int counted = coupled - (id.num_parameters - id.structural_rank);
  if (counted > 0 && !freed.empty()) {
    text += std::string(extra == 0 ? ", which" : "; the structural rank") + " counts " +
            (counted == 1 ? "one direction" : std::to_string(counted) + " directions") +
            " that the mask holds: " + (counted == 1 ? "a coupling" : "couplings") +
            " of the starting model that the values at the solution break only slightly "
            "(freed alone: " +
            freed + ")";
  }
  return text + ")";
}

namespace {

json ParametersJson(const std::vector<ParameterEstimate>& estimates) {
  json parameters = json::array();
  for (const ParameterEstimate& p : estimates) {
    json entry = {{"name", p.name},
                  {"unit", p.unit},
                  {"nominal", Num(p.nominal)},
                  {"initial", Num(p.initial)},
                  {"estimate", Num(p.estimate)},
                  {"stddev", p.stddev ? Num(*p.stddev) : json(nullptr)},
                  {"status", StatusName(p.status)}};
    if (p.hold_reason != HoldReason::kNone) entry["hold_reason"] = HoldReasonName(p.hold_reason);
    entry["prior_sigma"] = p.prior_sigma ? Num(*p.prior_sigma) : json(nullptr);
    entry["data_fraction"] = p.data_fraction ? Num(*p.data_fraction) : json(nullptr);
    entry["sigma_inflation"] = p.sigma_inflation ? Num(*p.sigma_inflation) : json(nullptr);
    entry["ci95"] = p.ci95_low ? json::array({Num(*p.ci95_low), Num(*p.ci95_high)}) : json(nullptr);
    parameters.push_back(entry);
  }
  return parameters;
}

json NumbersJson(const std::vector<double>& values) {
  json a = json::array();
  for (double v : values) a.push_back(Num(v));
  return a;
}

json NearParallelJson(const CalibrationResult& r) {
  json near_parallel = json::array();
  for (const NearParallelAxes& axes : r.identifiability.near_parallel) {
    json offsets = json::array();
    for (const std::string& name : axes.offsets) {
      for (const ParameterEstimate& p : r.parameters) {
        if (p.name != name) continue;
        offsets.push_back({{"name", name},
                           {"estimate", Num(p.estimate)},
                           {"stddev", p.stddev ? Num(*p.stddev) : json()},
                           {"status", StatusName(p.status)}});
      }
    }
    json with_beta;  // null when that calibration failed
    if (const auto& t = axes.with_beta) {
      with_beta = {{"beta_deg", Num(t->beta_deg)},
                   {"beta_stddev_deg", t->beta_stddev_deg ? Num(*t->beta_stddev_deg) : json()},
                   {"fit_rms_mm", Num(t->fit_rms_mm)},
                   {"test", t->test == NearParallelAxes::BetaTrial::Test::kWald
                                ? (std::isinf(t->dof_residual) ? "wald_chi2" : "wald_f")
                                : "nested_f"},
                   {"f_statistic", Num(t->f_statistic)},
                   {"dof", {Num(t->dof_beta), Num(t->dof_residual)}},
                   {"p_value", Num(t->p_value)},
                   {"tilt_shown", t->tilt_shown},
                   {"beta_determined", t->beta_determined}};
    }
    near_parallel.push_back({{"axes", {axes.axis, axes.axis + 1}},
                             {"angle_deg", Num(axes.angle_deg)},
                             {"offsets", offsets},
                             {"suggestion", "add beta: 0 to link " + std::to_string(axes.link)},
                             {"with_beta", with_beta},
                             {"message", axes.message}});
  }
  return near_parallel;
}

// The trial of freeing the couplings of the starting model that the
// solution breaks; null when there were none.
json ReleasedJson(const IdentifiabilityReport& id) {
  if (!id.released) return nullptr;
  const ReleaseTrial& t = *id.released;
  const bool tested = t.dof_freed > 0.0;
  return {{"parameters", t.parameters},
          {"kept", t.kept()},
          {"outcome", ReleaseOutcomeName(t.outcome)},
          {"message", DescribeReleaseOutcome(t)},
          {"moved", t.moved},
          {"held_back", t.held_back},
          {"fit_rms_held_mm", Num(t.fit_rms_held_mm)},
          {"fit_rms_freed_mm", tested ? Num(t.fit_rms_freed_mm) : json(nullptr)},
          {"test", "nested_f"},
          {"num_outliers_left_out", t.num_outliers_left_out},
          {"f_statistic", tested ? Num(t.f_statistic) : json(nullptr)},
          {"dof", tested ? json{Num(t.dof_freed), Num(t.dof_residual)} : json(nullptr)},
          {"p_value", tested ? Num(t.p_value) : json(nullptr)},
          {"iterations", t.solve.iterations},
          {"termination", t.solve.termination}};
}

json IdentifiabilityJson(const CalibrationResult& r) {
  const IdentifiabilityReport& id = r.identifiability;
  json couplings = json::array();
  for (const CouplingReport& c : id.couplings) {
    json coefficients = json::object();
    for (size_t k = 0; k < c.coupling.partners.size(); ++k) {
      coefficients[c.coupling.partners[k]] = {{"value", Num(c.coupling.coefficients[k])},
                                              {"unit", c.coupling.units[k]}};
    }
    couplings.push_back({{"fixed", c.coupling.held},
                         {"partners", c.coupling.partners},
                         {"relation", c.coupling.relation},
                         {"coefficients", coefficients},
                         {"kind", HoldReasonName(c.kind)},
                         {"freed_singular_value",
                          c.freed_singular_value ? Num(*c.freed_singular_value) : json(nullptr)}});
  }
  return {
      {"num_parameters", id.num_parameters},
      {"rank", id.rank},
      {"structural_rank", id.structural_rank},
      {"num_free", id.num_free},
      {"threshold", id.threshold},
      {"singular_values", NumbersJson(id.singular_values)},
      {"condition_number", Num(id.condition_number)},
      {"free_condition_number", Num(id.free_condition_number)},
      {"scaling", id.scaling},
      {"couplings", couplings},
      {"unexcited", id.unexcited},
      {"weakly_determined", id.weakly_determined},
      {"free_singular_values", NumbersJson(id.free_singular_values)},
      {"observability",
       {{"O1", Num(id.o1)},
        {"O2", Num(id.o2)},
        {"O3", Num(id.o3)},
        {"O4", Num(id.o4)},
        {"O5", Num(id.o5)},
        {"computed_on", "singular values of the column-scaled Jacobian of the free parameters"}}},
      {"scale_observable", id.scale_observable},
      {"near_parallel", NearParallelJson(r)},
      {"released", ReleasedJson(id)}};
}

json FitJson(const CalibrationReport& report) {
  const FitReport& fit = report.result->fit;
  return {{"num_observations", fit.num_poses},
          {"num_residuals", fit.num_residuals},
          {"num_free", fit.num_free},
          {"degrees_of_freedom", fit.degrees_of_freedom},
          {"rms_mm", Num(fit.rms_mm)},
          {"sigma_mm", Num(fit.sigma_mm)},
          {"sigma_points_mm", fit.sigma_points_mm > 0.0 ? Num(fit.sigma_points_mm) : json(nullptr)},
          {"sigma_seat_touches_mm",
           fit.sigma_seat_touches_mm > 0.0 ? Num(fit.sigma_seat_touches_mm) : json(nullptr)},
          {"scatter_points_mm",
           fit.scatter_points_mm > 0.0 ? Num(fit.scatter_points_mm) : json(nullptr)},
          {"scatter_seat_touches_mm",
           fit.scatter_seat_touches_mm > 0.0 ? Num(fit.scatter_seat_touches_mm) : json(nullptr)},
          {"variance_factor", Num(fit.variance_factor)},
          {"trim_consistency", Num(fit.trim_consistency)},
          {"covariance_factor", Num(fit.covariance_factor)},
          {"noise_known", fit.noise_known},
          {"chi2", fit.chi2_tested ? json{{"value", Num(fit.chi2)},
                                          {"degrees_of_freedom", Num(fit.inlier_dof)},
                                          {"p_value", Num(fit.chi2_p_value)},
                                          {"passed", fit.chi2_passed},
                                          {"residual_ratio", Num(fit.residual_ratio)}}
                                   : json(nullptr)},
          {"start_test", fit.start_tested
                             ? json{{"test", fit.noise_known ? "wald_chi2" : "wald_f"},
                                    {"statistic", Num(fit.start_statistic)},
                                    {"dof_arm", fit.start_dof_arm},
                                    {"dof_residual",
                                     fit.noise_known ? json(nullptr) : Num(fit.start_dof_residual)},
                                    {"p_value", Num(fit.start_p_value)},
                                    {"start_contradicted", fit.start_contradicted}}
                             : json(nullptr)},
          {"effective_parameters", Num(fit.effective_parameters)},
          // Of the reference points; seat touches and lengths have none.
          {"before", report.evaluation.identification_before.count > 0
                         ? StatsJson(report.evaluation.identification_before)
                         : json(nullptr)},
          {"after", report.evaluation.identification_after.count > 0
                        ? StatsJson(report.evaluation.identification_after)
                        : json(nullptr)},
          {"num_inliers", fit.num_inliers},
          {"rms_inliers_mm", Num(fit.rms_inliers_mm)}};
}

json PriorJson(const CalibrationResult& r) {
  if (!r.prior) return nullptr;
  json parameters = json::object();
  for (const ParameterPrior::Entry& e : r.prior->parameters) {
    const auto kind = CalibrationParameterKind(e.name, r.model);
    parameters[e.name] = Num(kind ? ToFileUnits(*kind, e.sigma) : e.sigma);
  }
  return {{"length_mm", r.prior->length_mm ? Num(*r.prior->length_mm) : json(nullptr)},
          {"angle_deg", r.prior->angle_rad ? Num(RadToDeg(*r.prior->angle_rad)) : json(nullptr)},
          {"parameters", parameters}};
}

json SpatJson(const std::vector<SeatSpat>& spat) {
  json a = json::array();
  for (const SeatSpat& s : spat) {
    a.push_back({{"seat", s.seat},
                 {"touches", s.touches},
                 {"max_mm", Num(s.max_mm)},
                 {"two_rms_mm", Num(s.two_rms_mm)},
                 {"half_range_mm",
                  {{"x", Num(s.half_range_mm[0])},
                   {"y", Num(s.half_range_mm[1])},
                   {"z", Num(s.half_range_mm[2])}}}});
  }
  return a;
}

json LengthsJson(const LengthSummary& l) {
  json a = json::array();
  for (const LengthError& e : l.lengths) {
    a.push_back({{"from", e.from},
                 {"to", e.to},
                 {"measured_mm", Num(e.measured_mm)},
                 {"model_mm", Num(e.model_mm)},
                 {"error_mm", Num(e.error_mm)}});
  }
  return json{{"lengths", a}, {"max_abs_mm", Num(l.max_abs_mm)}, {"rms_mm", Num(l.rms_mm)}};
}

json PredictionJson(const std::optional<PredictionCheck>& check, double sigma_mm,
                    const std::string& from) {
  return check ? json{{"observed_rms_mm", Num(check->observed_rms_mm)},
                      {"predicted_rms_mm", Num(check->predicted_rms_mm)},
                      {"ratio", Num(check->ratio)},
                      {"aligned", check->aligned},
                      {"effective_dof", Num(check->effective_dof)},
                      {"sigma_dof", Num(check->sigma_dof)},
                      {"p_value", Num(check->p_value)},
                      {"measurement_sigma_mm", Num(sigma_mm)},
                      {"measurement_sigma_from", from}}
               : json(nullptr);
}

json ValidationJson(const Evaluation& e) {
  const bool points = e.validation_before && e.validation_after;
  if (!points && e.validation_spat_after.empty()) return nullptr;
  json validation = {{"num_poses", points ? e.validation_before->count : 0},
                     {"before", points ? StatsJson(*e.validation_before) : json(nullptr)},
                     {"after", points ? StatsJson(*e.validation_after) : json(nullptr)}};
  // null below three validation points, which an alignment fits (nearly) exactly.
  validation["before_aligned"] =
      e.validation_before_aligned ? StatsJson(*e.validation_before_aligned) : json(nullptr);
  validation["after_aligned"] =
      e.validation_after_aligned ? StatsJson(*e.validation_after_aligned) : json(nullptr);
  validation["prediction"] =
      PredictionJson(e.validation_prediction, e.measurement_sigma_mm, e.measurement_sigma_from);
  int touches = 0;
  for (const SeatSpat& s : e.validation_spat_after) touches += s.touches;
  validation["spat"] =
      e.validation_spat_after.empty()
          ? json(nullptr)
          : json{{"num_touches", touches},
                 {"before", SpatJson(e.validation_spat_before)},
                 {"after", SpatJson(e.validation_spat_after)},
                 {"two_rms_before_mm", Num(PooledTwoRms(e.validation_spat_before))},
                 {"two_rms_after_mm", Num(PooledTwoRms(e.validation_spat_after))},
                 {"prediction",
                  PredictionJson(e.validation_spat_prediction, e.validation_spat_sigma_mm,
                                 e.validation_spat_sigma_from)}};
  validation["lengths"] = e.validation_lengths_after
                              ? json{{"before", LengthsJson(*e.validation_lengths_before)},
                                     {"after", LengthsJson(*e.validation_lengths_after)},
                                     {"prediction", PredictionJson(e.validation_lengths_prediction,
                                                                   e.validation_spat_sigma_mm,
                                                                   e.validation_spat_sigma_from)}}
                              : json(nullptr);
  return validation;
}

json SolverJson(const CalibrationSummary& summary) {
  int iterations = 0;
  double time_s = 0.0;
  json passes = json::array();
  for (const SolvePass& p : summary.passes) {
    iterations += p.iterations;
    time_s += p.time_s;
    passes.push_back(
        {{"iterations", p.iterations},
         {"linear_solver_type", ceres::LinearSolverTypeToString(p.summary.linear_solver_type_used)},
         {"termination", p.termination},
         {"jacobian_evaluations", p.jacobian_evaluations},
         {"initial_cost", Num(p.initial_cost)},
         {"final_cost", Num(p.final_cost)},
         {"time_s", Num(p.time_s)},
         {"held", p.held},
         {"reason", p.reason}});
  }
  const SolvePass* last = summary.passes.empty() ? nullptr : &summary.passes.back();
  json solver = {
      {"iterations", iterations},
      {"termination", last ? last->termination : "NONE"},
      {"initial_cost", Num(summary.passes.empty() ? 0.0 : summary.passes[0].initial_cost)},
      {"final_cost", Num(last ? last->final_cost : 0.0)},
      {"time_s", Num(time_s)},
      {"total_time_s", Num(summary.total_time_s)},
      {"passes", passes},
      {"engine", std::string("Ceres Solver ") + CERES_VERSION_STRING}};
  if (last) {
    const ceres::Solver::Summary& s = last->summary;
    solver["minimizer"] = ceres::MinimizerTypeToString(s.minimizer_type);
    solver["trust_region_strategy"] =
        ceres::TrustRegionStrategyTypeToString(s.trust_region_strategy_type);
    solver["linear_solver_type"] = ceres::LinearSolverTypeToString(s.linear_solver_type_used);
    solver["num_residual_blocks"] = s.num_residual_blocks;
    solver["num_parameter_blocks"] = s.num_parameter_blocks;
    solver["num_threads"] = s.num_threads_used;
  }
  json stages = json::array();
  for (const StageTime& s : summary.stages) {
    stages.push_back({{"stage", s.stage}, {"time_s", Num(s.time_s)}});
  }
  solver["stages"] = stages;
  return solver;
}

json CorrelationJson(const CovarianceReport& cov) {
  if (!cov.ok) return nullptr;
  const int q = static_cast<int>(cov.names.size());
  json matrix = json::array();
  for (int i = 0; i < q; ++i) {
    json row = json::array();
    for (int j = 0; j < q; ++j) {
      row.push_back(Num(cov.matrix(i, j) / std::sqrt(cov.matrix(i, i) * cov.matrix(j, j))));
    }
    matrix.push_back(row);
  }
  json high = json::array();
  for (const CorrelatedPair& pair : HighCorrelations(cov)) {
    high.push_back({{"a", pair.a}, {"b", pair.b}, {"rho", Num(pair.rho)}});
  }
  return {{"names", cov.names}, {"matrix", matrix}, {"above_0_9", high}};
}

json CovarianceJson(const CovarianceReport& cov, bool noise_known) {
  return {
      {"ok", cov.ok},
      {"failure", cov.ok ? json(nullptr) : json(cov.failure)},
      {"scale", Num(cov.scale)},
      {"method", cov.method},
      {"scaled_by", noise_known ? "stated sigma (--noise_mm)" : "residual variance 2*cost/(m-p)"}};
}

json PointUncertaintyJson(const Evaluation& e) {
  const PointUncertainty& u = e.point_uncertainty;
  if (!u.ok) return nullptr;
  return {{"poses", e.validation_before ? "validation" : "identification"},
          {"num_poses", u.radius_mm.size()},
          {"mean_mm", Num(u.mean_radius_mm)},
          {"max_mm", Num(u.max_radius_mm)},
          {"mean_sigma_mm",
           {{"x", Num(u.mean_sigma_mm[0])},
            {"y", Num(u.mean_sigma_mm[1])},
            {"z", Num(u.mean_sigma_mm[2])}}},
          {"radius_mm", NumbersJson(u.radius_mm)}};
}

json OutliersJson(const RobustReport& robust) {
  json outliers = json::array();
  for (const OutlierReport& o : robust.outliers) {
    outliers.push_back({{"line", o.source.line},
                        {"file", o.source.file},
                        {"id", o.id},
                        {"normalized_residual", Num(o.normalized_residual)},
                        {"residual_mm", Num(o.residual_mm)},
                        {"rejected", o.rejected}});
  }
  return outliers;
}

json RobustJson(const RobustReport& robust) {
  return {
      {"loss", LossTypeName(robust.loss)},
      {"loss_scale_mm", robust.loss == LossType::kNone ? json(nullptr) : Num(robust.loss_scale_mm)},
      {"scale_iterations", robust.scale_iterations},
      {"scale_under_huber", robust.scale_under_huber},
      {"robust_sigma_mm", Num(robust.robust_sigma_mm)},
      // Each kind's own, when the outlier list judges them apart (else null).
      {"robust_sigma_points_mm",
       robust.robust_sigma_points_mm > 0.0 ? Num(robust.robust_sigma_points_mm) : json(nullptr)},
      {"robust_sigma_seat_touches_mm", robust.robust_sigma_seat_touches_mm > 0.0
                                           ? Num(robust.robust_sigma_seat_touches_mm)
                                           : json(nullptr)},
      {"num_outliers", robust.outliers.size()},
      {"num_rejected", robust.num_rejected},
      {"num_poses_judged", robust.num_poses_judged},
      {"outliers_expected_by_chance", Num(robust.outliers_expected_by_chance)}};
}

json BaseFrameJson(const BaseFrame& frame) {
  const Eigen::Quaterniond& q = frame.rotation;
  const Eigen::AngleAxisd a(q);
  const Eigen::Vector3d rv = a.angle() * a.axis() * 180.0 / M_PI;
  const Eigen::Vector3d big_t = q * frame.translation;
  return {{"convention", "x_instrument = R·(p_base + t) = R·p_base + T"},
          {"quaternion_wxyz", {Num(q.w()), Num(q.x()), Num(q.y()), Num(q.z())}},
          {"rotation_vector_deg", {Num(rv[0]), Num(rv[1]), Num(rv[2])}},
          {"t_base_mm",
           {Num(frame.translation[0]), Num(frame.translation[1]), Num(frame.translation[2])}},
          {"T_instrument_mm", {Num(big_t[0]), Num(big_t[1]), Num(big_t[2])}}};
}

}  // namespace

std::string JsonReport(const CalibrationReport& report) {
  internal::RequireComplete(report, "JsonReport");
  const CalibrationResult& r = *report.result;
  const Evaluation& e = report.evaluation;
  json root;
  root["armcal_version"] = kVersion;
  root["model_name"] = report.nominal->name;
  root["convention"] = DhConventionName(r.model.convention);
  root["inputs"] = {{"model", report.model_path},
                    {"poses", report.poses_path},
                    {"validation", report.validation_path.empty() ? json(nullptr)
                                                                  : json(report.validation_path)}};
  root["parameters"] = ParametersJson(r.parameters);
  root["identifiability"] = IdentifiabilityJson(r);
  // DESIGN.md §4 lists observability among the top-level keys.
  root["observability"] = root["identifiability"]["observability"];
  root["fit"] = FitJson(report);
  root["prior"] = PriorJson(r);
  root["validation"] = ValidationJson(e);
  root["solver"] = SolverJson(r.summary);
  root["correlation"] = CorrelationJson(r.covariance);
  root["covariance"] = CovarianceJson(r.covariance, r.fit.noise_known);
  root["point_uncertainty"] = PointUncertaintyJson(e);
  root["outliers"] = OutliersJson(r.robust);
  root["robust"] = RobustJson(r.robust);
  // null without seats (DESIGN.md §4 lists the key): programs need not test
  // for its presence.
  root["spat"] = e.spat_after.empty()
                     ? json(nullptr)
                     : json{{"before", SpatJson(e.spat_before)}, {"after", SpatJson(e.spat_after)}};
  root["lengths"] = e.lengths_after ? json{{"before", LengthsJson(*e.lengths_before)},
                                           {"after", LengthsJson(*e.lengths_after)}}
                                    : json(nullptr);
  if (!r.seats.empty()) {
    json seats = json::object();
    for (const auto& [name, c] : r.seats) seats[name] = {Num(c[0]), Num(c[1]), Num(c[2])};
    root["seats"] = seats;
  }
  if (r.base_frame) root["base_frame"] = BaseFrameJson(*r.base_frame);
  root["large_corrections"] = r.large_corrections;
  root["warnings"] = AllWarnings(report);
  // Paths are bytes on Linux; a byte that is not UTF-8 becomes U+FFFD rather
  // than an exception (everything else in the report is UTF-8 already).
  return root.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
}

}  // namespace armcal::report
