#include "armcal/report/plan_report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <sstream>

#include "armcal/kinematics/parameters.h"
#include "armcal/version.h"

namespace armcal::report {
namespace {

using json = nlohmann::json;

json Num(double value) { return std::isfinite(value) ? json(value) : json(nullptr); }

std::string F(const char* fmt, double value) {
  if (!std::isfinite(value)) return "–";
  char text[64];
  std::snprintf(text, sizeof(text), fmt, value);
  return text;
}

json PredictionJson(const PlanPrediction& p) {
  return {{"num_poses", p.num_poses},
          {"determined", p.determined},
          {"point_rms_mm", Num(p.point_rms_mm)},
          {"condition_number", Num(p.condition_number)},
          {"criterion", Num(p.criterion)}};
}

// The prediction's standard error of parameter k, or NaN.
double Stddev(const PlanPrediction& p, size_t k) { return k < p.stddev.size() ? p.stddev[k] : NAN; }

// The prior σ of parameter k (file units), 0 for none.
double PriorSigma(const PlanResult& r, size_t k) {
  return k < r.prior_sigma.size() ? r.prior_sigma[k] : 0.0;
}

}  // namespace

std::string PlanJson(const PlanReport& report) {
  const PlanResult& r = *report.result;
  json root;
  root["armcal_version"] = kVersion;
  root["inputs"] = {
      {"model", report.model_path},
      {"candidates", report.candidates},
      {"existing", report.existing_path.empty() ? json(nullptr) : json(report.existing_path)},
      {"artifacts", report.artifacts_path.empty() ? json(nullptr) : json(report.artifacts_path)}};
  root["convention"] = DhConventionName(report.convention);
  root["criterion"] = PlanCriterionName(r.criterion);
  root["noise_mm"] = Num(report.noise_mm);
  root["num_candidates"] = report.num_candidates;
  root["num_poses"] = r.poses.size();
  json parameters = json::array();
  for (size_t k = 0; k < r.parameters.size(); ++k) {
    parameters.push_back(
        {{"name", r.parameters[k]},
         {"unit", r.units[k]},
         {"planned_stddev", Num(Stddev(r.plan, k))},
         {"planned_sigma_inflation",
          k < r.plan.sigma_inflation.size() ? Num(r.plan.sigma_inflation[k]) : json(nullptr)},
         {"random_stddev", Num(Stddev(r.random, k))},
         {"existing_stddev", r.existing ? Num(Stddev(*r.existing, k)) : json(nullptr)},
         {"prior_sigma", PriorSigma(r, k) > 0.0 ? json(PriorSigma(r, k)) : json(nullptr)}});
  }
  root["parameters"] = parameters;
  root["held"] = r.held;
  root["plan"] = PredictionJson(r.plan);
  json prefix = json::array();
  for (double rms : r.prefix_point_rms_mm) prefix.push_back(Num(rms));
  root["prefix_point_rms_mm"] = prefix;
  root["random"] = PredictionJson(r.random);
  root["existing"] = r.existing ? PredictionJson(*r.existing) : json(nullptr);
  json poses = json::array();
  for (size_t i = 0; i < report.ids.size(); ++i) {
    json q = json::array();
    for (Eigen::Index j = 0; j < report.joints_rad[i].size(); ++j) {
      q.push_back(Num(RadToDeg(report.joints_rad[i][j])));
    }
    json pose = {{"id", report.ids[i]}, {"q_deg", q}};
    if (i < report.seats.size() && !report.seats[i].empty()) pose["seat"] = report.seats[i];
    poses.push_back(pose);
  }
  root["poses"] = poses;
  root["summary"] = {{"greedy_steps", r.summary.greedy_steps},
                     {"exchange_passes", r.summary.exchange_passes},
                     {"swaps", r.summary.swaps},
                     {"time_s", Num(r.summary.time_s)}};
  root["warnings"] = report.warnings;
  // Paths are bytes on Linux: one that is not UTF-8 becomes U+FFFD, as in
  // report.json.
  return root.dump(2, ' ', false, json::error_handler_t::replace) + "\n";
}

std::string PlanConsole(const PlanReport& report) {
  const PlanResult& r = *report.result;
  std::ostringstream out;
  const std::string n = std::to_string(r.poses.size());
  const auto touches = std::count_if(report.seats.begin(), report.seats.end(),
                                     [](const std::string& seat) { return !seat.empty(); });
  out << "Pose plan: " << n << " poses ("
      << (touches > 0 ? std::to_string(touches) + " of them seat touches, " : std::string())
      << PlanCriterionName(r.criterion) << "-optimal) from " << report.num_candidates
      << " candidates, σ = " << F("%g", report.noise_mm) << " mm (convention "
      << DhConventionName(report.convention) << ")\n";
  out << "Predicted standard errors (deg, mm)\n";
  bool any_prior = false;
  for (size_t k = 0; k < r.parameters.size(); ++k) any_prior |= PriorSigma(r, k) > 0.0;
  char line[160];
  std::snprintf(line, sizeof(line), "  %-10s %12s %12s%s%s\n", "parameter", ("plan " + n).c_str(),
                ("random " + n).c_str(), r.existing ? "     existing" : "",
                any_prior ? "      prior σ" : "");
  out << line;
  for (size_t k = 0; k < r.parameters.size(); ++k) {
    std::snprintf(line, sizeof(line), "  %-10s %12s %12s", r.parameters[k].c_str(),
                  F("%.4g", Stddev(r.plan, k)).c_str(), F("%.4g", Stddev(r.random, k)).c_str());
    out << line;
    if (r.existing) {
      std::snprintf(line, sizeof(line), " %12s", F("%.4g", Stddev(*r.existing, k)).c_str());
      out << line;
    }
    if (any_prior) {
      const double sigma = PriorSigma(r, k);
      std::snprintf(line, sizeof(line), " %12s", sigma > 0.0 ? F("%.4g", sigma).c_str() : "–");
      out << line;
    }
    out << "\n";
  }
  auto summary = [&](const char* label, const PlanPrediction& p) {
    out << "  " << label << ": point uncertainty (RMS over the workspace) "
        << F("%.4f", p.point_rms_mm) << " mm, condition number " << F("%.3g", p.condition_number)
        << (p.determined ? "" : " (not every parameter determined)") << "\n";
  };
  summary(("plan of " + n).c_str(), r.plan);
  // Stopping early: the first k rows, from the first k that determines
  // every parameter, at about a quarter, a half and three quarters.
  const int count = static_cast<int>(r.prefix_point_rms_mm.size());
  int first = 0;
  while (first < count && !std::isfinite(r.prefix_point_rms_mm[first])) ++first;
  std::vector<int> shown;
  for (int k : {first + 1, (count + 2) / 4, (count + 1) / 2, (3 * count + 2) / 4}) {
    if (k > first && k < count && (shown.empty() || k > shown.back())) shown.push_back(k);
  }
  if (!shown.empty()) {
    out << "  stopping early, the first";
    for (size_t i = 0; i < shown.size(); ++i) {
      out << (i ? ", " : " ") << shown[i] << (shown[i] == 1 ? " row: " : " rows: ")
          << F("%.4f", r.prefix_point_rms_mm[shown[i] - 1]) << " mm";
    }
    out << "\n";
  }
  summary(("random " + n).c_str(), r.random);
  if (r.existing) summary("existing poses", *r.existing);
  if (!r.held.empty()) {
    out << "  held (as armcal_calibrate will):";
    for (const std::string& h : r.held) out << " " << h;
    out << "\n";
  }
  out << r.summary.BriefReport() << "\n";
  return out.str();
}

}  // namespace armcal::report
