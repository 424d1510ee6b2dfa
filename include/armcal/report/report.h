// The engineer's reports of one calibration: report.json (keys are a
// contract, DESIGN.md §4), the console summary in the layout of the seed's
// Tables 2–4, and a self-contained report.html.
//
//   armcal::report::CalibrationReport report;
//   report.nominal = &nominal;  report.result = &*result;
//   report.identification_before = ComputeErrorStatistics(...);
//   std::string json = armcal::report::JsonReport(report);
//
// Thread safety: pure functions of their arguments; safe to call concurrently.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "armcal/calib/calibrator.h"
#include "armcal/eval/error_statistics.h"
#include "armcal/eval/point_uncertainty.h"
#include "armcal/eval/seat_statistics.h"

namespace armcal::report {

struct CalibrationReport {
  const ArmModel* nominal = nullptr;
  const CalibrationResult* result = nullptr;
  std::string model_path, poses_path, validation_path;
  ErrorStatistics identification_before, identification_after;
  // Validation poses, when given: errors per pose before and after.
  std::optional<ErrorStatistics> validation_before, validation_after;
  std::vector<Eigen::Vector3d> validation_errors_before, validation_errors_after;
  std::vector<std::string> input_warnings;       // from the readers
  std::vector<std::string> evaluation_warnings;  // from the comparisons below
  // Identification errors per pose (for plots when there is no validation).
  std::vector<Eigen::Vector3d> identification_errors_before, identification_errors_after;
  // Predicted 1-σ uncertainty of the validation points (or, without
  // validation, of the identification points).
  PointUncertainty point_uncertainty;
  // With reference-point identification data, the validation errors after
  // calibration against point_uncertainty and the validation measurements'
  // σ: their sigma columns, else measurement_sigma_mm per axis (from
  // --noise_mm or the identification's σ̂, as measurement_sigma_from says).
  std::optional<PredictionCheck> validation_prediction;
  double measurement_sigma_mm = 0.0;  // NaN where every row has its own
  std::string measurement_sigma_from;
  // Seat and length data: SPAT per seat and length errors, nominal and
  // calibrated; validation after a best-fit rigid alignment.
  std::vector<SeatSpat> spat_before, spat_after;
  std::optional<LengthSummary> lengths_before, lengths_after;
  std::optional<ErrorStatistics> validation_before_aligned, validation_after_aligned;
  // Each pose's errors after aligning the nominal and the calibrated model
  // onto the references; the validation is judged so for seat data and
  // references in another frame than the identification's.
  bool validation_judged_aligned = false;
  std::vector<Eigen::Vector3d> validation_errors_aligned_before, validation_errors_aligned_after;
  // Validation seat touches, when given: each seat's SPAT with the starting
  // and the calibrated model, and the calibrated spread against its
  // prediction (CheckSpatPrediction) with the touches' σ as for the points.
  std::vector<SeatSpat> validation_spat_before, validation_spat_after;
  std::optional<PredictionCheck> validation_spat_prediction;
  double validation_spat_sigma_mm = 0.0;  // NaN where every touch has its own
  std::string validation_spat_sigma_from;
  // Calibrated lengths between validation seats (--validation_artifacts),
  // and their errors after calibration against their prediction.
  std::optional<LengthSummary> validation_lengths_before, validation_lengths_after;
  std::optional<PredictionCheck> validation_lengths_prediction;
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
/// these poses leave directions open that other poses would fix.
std::string DescribeRank(const IdentifiabilityReport& id);

}  // namespace armcal::report
