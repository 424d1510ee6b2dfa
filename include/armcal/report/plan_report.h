// The reports of a pose plan (armcal_plan): plan.json (keys documented in
// docs/REPORT.md) and the console table of what the plan buys against as
// many random poses and the poses already measured.
//
//   armcal::report::PlanReport report;
//   report.result = &*plan;  report.model_path = "arm.yaml";
//   std::string json = armcal::report::PlanJson(report);
//
// Thread safety: pure functions of their arguments; safe to call concurrently.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "armcal/plan/planner.h"

namespace armcal::report {

struct PlanReport {
  const PlanResult* result = nullptr;
  std::string model_path;
  DhConvention convention = DhConvention::kStandard;  // the model's
  std::string candidates;                             // the candidate file, or how they were drawn
  std::string existing_path;
  std::string artifacts_path;  // lengths between the existing poses' seats
  int num_candidates = 0;
  double noise_mm = 0.0;
  // The planned poses in the order to measure: ids, readings (rad) and
  // seats ("" for a reference point).
  std::vector<std::string> ids;
  std::vector<Eigen::VectorXd> joints_rad;
  std::vector<std::string> seats;
  std::vector<std::string> warnings;  // the readers' and the plan's
};

/// plan.json text (pretty-printed; non-finite numbers are null).
std::string PlanJson(const PlanReport& report);

/// The console summary: per parameter the predicted standard error of the
/// plan, of as many random poses and of the existing poses; the predicted
/// point uncertainty and condition number of each; the warnings.
std::string PlanConsole(const PlanReport& report);

}  // namespace armcal::report
