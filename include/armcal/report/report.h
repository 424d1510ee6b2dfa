// The engineer's reports of one calibration: report.json (keys are a
// contract, DESIGN.md §4), the console summary in the layout of the seed's
// Tables 2–4, and a self-contained report.html.
//
//   armcal::report::CalibrationReport report;
//   report.nominal = &nominal;  report.result = &*result;
//   report.evaluation = *armcal::Evaluate(nominal, *result, data, validation);
//   std::string json = armcal::report::JsonReport(report);
//
// Thread safety: pure functions of their arguments; safe to call concurrently.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "armcal/calib/calibrator.h"
#include "armcal/eval/evaluation.h"

namespace armcal::report {

/// The writers below throw std::invalid_argument when `nominal` or `result`
/// is not set.
struct CalibrationReport {
  const ArmModel* nominal = nullptr;          // required
  const CalibrationResult* result = nullptr;  // required
  std::string model_path, poses_path, validation_path;
  std::vector<std::string> input_warnings;  // from the readers
  Evaluation evaluation;                    // Evaluate(*nominal, *result, …)
};

/// Pairs of free parameters with |correlation| above `threshold`.
struct CorrelatedPair {
  std::string a, b;
  double rho = 0.0;
};
std::vector<CorrelatedPair> HighCorrelations(const CovarianceReport& covariance,
                                             double threshold = 0.9);

/// report.json text (pretty-printed, no NaN or Inf: non-finite → null).
std::string JsonReport(const CalibrationReport& report);

/// The console summary: parameter table, error tables, couplings, warnings.
std::string ConsoleReport(const CalibrationReport& report);

/// report.html: one file, inline CSS and SVG, nothing fetched.
std::string HtmlReport(const CalibrationReport& report);

/// Every warning of the run (readers', calibration's, evaluation's) in order.
std::vector<std::string> AllWarnings(const CalibrationReport& report);

/// An instrument frame in words, for the console and report.html: "R a
/// rotation of 126.6724° about (0.1577, -0.2765, 0.9480), T = (2500.008,
/// -1800.276, 3000.423) mm" (x_instrument = R·p_base + T).
std::string DescribeBaseFrame(const BaseFrame& frame);

/// The rank in words, for the console and report.html: "rank 23 of 25
/// (structural 23)". Where the data's rank differs from the structural one,
/// why: above it, the extra singular values are null directions of
/// noise-free data that the residuals make non-zero (a rotation of the arm
/// with its seats rotates the residuals), not information; below it,
/// these poses leave directions open that other poses would fix. Where the
/// ranks count directions the mask holds (CouplingReport::
/// freed_singular_value), it says how many, and what each held parameter
/// would add freed alone: "rank 15 of 17 (structural 15, which counts 2
/// directions that the mask holds: couplings of the starting model that the
/// values at the solution break only slightly (freed alone: theta3
/// 0.00018·σ₁, d3 0.00019·σ₁))".
std::string DescribeRank(const IdentifiabilityReport& id);

}  // namespace armcal::report
