// What a calibration achieved, judged on its own data and on validation
// measurements it did not see: everything armcal_calibrate reports besides
// the calibration itself, for metrology code that calibrates through the
// library and wants the same judgement.
//
//   Identification and validation errors, model − reference per pose, with
//   the starting and the calibrated model (seed Tables 2 and 4); in an
//   instrument's frame each model's own frame; after a best-fit rigid
//   alignment where at least kMinAlignedPoints references allow one. Seat
//   touches: SPAT per seat and length errors (seat_statistics.h).
//
//   The validation against the calibration's own prediction: at each
//   validation pose e = J·δ + ε, δ ~ N(0, Σ) the parameters' error, ε the
//   measurement's noise (its sigma columns, else the stated σ, else the
//   identification's σ of that kind), so Σ|e|² is compared with its
//   predicted mean and distribution (CheckPrediction, CheckSpatPrediction,
//   CheckLengthPrediction in point_uncertainty.h; docs/CALIBRATION.md).
//
//   std::optional<armcal::CalibrationResult> result =
//       armcal::Calibrate(nominal, nominal, data, options, &error);
//   std::optional<armcal::Evaluation> evaluation = armcal::Evaluate(
//       nominal, *result, data, validation, {options.noise_mm, options.solver.num_threads},
//       &error);
//   if (evaluation && evaluation->validation_prediction) ... ->ratio, ->p_value
//   for (const std::string& w : evaluation->warnings) ...
//
// Thread safety: a pure function of its arguments; safe to call concurrently.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "armcal/calib/calibrator.h"
#include "armcal/data/observations.h"
#include "armcal/eval/error_statistics.h"
#include "armcal/eval/point_uncertainty.h"
#include "armcal/eval/seat_statistics.h"
#include "armcal/kinematics/arm_model.h"

namespace armcal {

struct EvaluationOptions {
  // The measurement σ (mm) stated for the calibration (CalibrationOptions::
  // noise_mm: Evaluate refuses another choice), which also holds for
  // validation rows without sigma columns; 0: the identification's σ of
  // that kind holds instead (its estimate for the kind, FitReport::
  // sigma_points_mm or sigma_seat_touches_mm; where rows of the kind stated
  // σ, its scatter, scatter_points_mm or scatter_seat_touches_mm; else
  // sigma_mm).
  double noise_mm = 0.0;
  // Threads of the point uncertainties and the predictions (at least 1):
  // the same values for a given count; different counts agree to rounding
  // (the predictions' shares are summed).
  int num_threads = 1;
};

struct Evaluation {
  // Identification errors, model − reference per pose (reference points;
  // in an instrument's frame through each model's frame).
  ErrorStatistics identification_before, identification_after;
  std::vector<Eigen::Vector3d> identification_errors_before, identification_errors_after;
  // Validation reference points, when given: errors per pose as given.
  std::optional<ErrorStatistics> validation_before, validation_after;
  std::vector<Eigen::Vector3d> validation_errors_before, validation_errors_after;
  // And after aligning each model onto the references (≥ kMinAlignedPoints).
  // The validation is judged so for seat data, which do not fix where the
  // arm stands, and for references in another frame than the
  // identification's.
  std::optional<ErrorStatistics> validation_before_aligned, validation_after_aligned;
  std::vector<Eigen::Vector3d> validation_errors_aligned_before, validation_errors_aligned_after;
  bool validation_judged_aligned = false;
  // Predicted 1-σ uncertainty of the validation points (or, without them,
  // of the identification points, or of the seat touches' articulations).
  PointUncertainty point_uncertainty;
  // The validation errors after calibration (as judged) against
  // point_uncertainty and the validation measurements' σ: their sigma
  // columns, else measurement_sigma_mm per axis, as measurement_sigma_from
  // says ("--noise_mm", "the identification's sigma_mm", …).
  std::optional<PredictionCheck> validation_prediction;
  double measurement_sigma_mm = 0.0;  // NaN where every row has its own
  std::string measurement_sigma_from;
  // Identification seat touches and lengths: SPAT per seat and length
  // errors, starting and calibrated model.
  std::vector<SeatSpat> spat_before, spat_after;
  std::optional<LengthSummary> lengths_before, lengths_after;
  // Validation seat touches: each seat's SPAT with the starting and the
  // calibrated model, and the calibrated spread against its prediction,
  // with the touches' σ as for the points.
  std::vector<SeatSpat> validation_spat_before, validation_spat_after;
  std::optional<PredictionCheck> validation_spat_prediction;
  double validation_spat_sigma_mm = 0.0;  // NaN where every touch has its own
  std::string validation_spat_sigma_from;
  // Lengths between validation seats (validation.lengths), and their errors
  // after calibration against their prediction.
  std::optional<LengthSummary> validation_lengths_before, validation_lengths_after;
  std::optional<PredictionCheck> validation_lengths_prediction;
  // What the comparisons show in words: a validation beyond its prediction,
  // no closer than the starting model, in another frame, too few points to
  // align.
  std::vector<std::string> warnings;
};

/// Judges `result`, a calibration of `nominal` from `data`, on those data
/// and on `validation` (reference points, seat touches and lengths between
/// them; may be empty). `nominal` is the starting model the "before"
/// figures use. nullopt with the reason in *error for inputs that do not
/// belong together or are not valid observations (ValidateObservations;
/// the readers' data always are).
std::optional<Evaluation> Evaluate(const ArmModel& nominal, const CalibrationResult& result,
                                   const Observations& data, const Observations& validation,
                                   const EvaluationOptions& options = {},
                                   std::string* error = nullptr);

}  // namespace armcal
