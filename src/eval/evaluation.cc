#include "armcal/eval/evaluation.h"

#include <cmath>
#include <optional>
#include <string>

#include "armcal/calib/calibration_problem.h"
#include "armcal/io/number_format.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"

namespace armcal {
namespace {

// What a model may miss that validation measurements show; first the tilt
// of nearly parallel axes that a calibration with beta found in the data.
std::string WhatTheModelMayMiss(const CalibrationResult& result, const std::string& poses) {
  std::string tilts = AxesWithShownTilt(result.identifiability);
  if (!tilts.empty()) {
    tilts = "the tilt of " + tilts + ", which no beta describes, as the warning on them shows; or ";
  }
  return "(" + tilts + poses + " beyond the identification's, temperature, load, elasticity)";
}

// Seats and an instrument frame are not the starting model's: only
// corrections to the arm can make a validation worse than the start's.
int FreeArmParameters(const CalibrationResult& result) {
  int free = 0;
  for (const ParameterEstimate& p : result.parameters) {
    free += p.status == ParameterStatus::kEstimated && IsArmParameter(p.id.kind);
  }
  return free;
}

// The validation measurements' σ per row: their own columns, else
// --noise_mm or the identification's σ̂; and where it came from, in words.
struct ValidationSigmas {
  std::vector<Eigen::Vector3d> per_row;
  double fallback_mm = 0.0;   // NaN where every row has its own
  double fallback_dof = NAN;  // its degrees of freedom where a kind's own σ; NaN: σ̂'s
  std::string from;           // "the validation's sigma columns", …
  std::string in_words;       // "0.0091 mm per axis, the identification's sigma_mm", …
};

// The identification's σ of rows like these: its estimate for their kind
// where it made one (FitReport::sigma_points_mm, sigma_seat_touches_mm);
// where rows of the kind stated σ, the kind's scatter (scatter_points_mm,
// scatter_seat_touches_mm: the pooled σ̂ in mm would give points the
// touches' scatter); else σ̂.
struct KindSigma {
  double mm = 0.0;
  std::string key;
  double dof = NAN;  // NaN: σ̂'s
};
KindSigma IdentificationSigma(const CalibrationResult& result, const ReferencePoint*) {
  const FitReport& fit = result.fit;
  if (fit.sigma_points_mm > 0.0) {
    return {fit.sigma_points_mm, "sigma_points_mm", fit.sigma_points_dof};
  }
  if (fit.scatter_points_mm > 0.0) {
    return {fit.scatter_points_mm, "reference points' scatter", fit.sigma_points_dof};
  }
  return {fit.sigma_mm, "sigma_mm"};
}
KindSigma IdentificationSigma(const CalibrationResult& result, const SeatTouch*) {
  const FitReport& fit = result.fit;
  if (fit.sigma_seat_touches_mm > 0.0) {
    return {fit.sigma_seat_touches_mm, "sigma_seat_touches_mm", fit.sigma_seat_touches_dof};
  }
  if (fit.scatter_seat_touches_mm > 0.0) {
    return {fit.scatter_seat_touches_mm, "seat touches' scatter", fit.sigma_seat_touches_dof};
  }
  return {fit.sigma_mm, "sigma_mm"};
}

template <typename Row>
ValidationSigmas SigmasOf(const EvaluationOptions& options, const CalibrationResult& result,
                          const std::vector<Row>& rows) {
  const bool stated = options.noise_mm > 0.0;
  const KindSigma identified = IdentificationSigma(result, static_cast<const Row*>(nullptr));
  const double sigma = stated ? options.noise_mm : identified.mm;
  ValidationSigmas out;
  size_t with_columns = 0;
  for (const Row& row : rows) {
    with_columns += row.has_sigma;
    out.per_row.push_back(row.has_sigma ? row.sigma_mm : Eigen::Vector3d::Constant(sigma));
  }
  const std::string fallback = stated ? "--noise_mm" : "the identification's " + identified.key;
  const bool all = with_columns == rows.size();
  out.fallback_mm = all ? NAN : sigma;
  out.fallback_dof = all || stated ? NAN : identified.dof;
  out.from = all                ? "the validation's sigma columns"
             : with_columns > 0 ? "the validation's sigma columns where given, else " + fallback
                                : fallback;
  out.in_words = all ? std::string("the validation's sigma columns")
                     : io::FormatPrintf("%.4f", sigma) + " mm per axis, " + fallback;
  return out;
}

PredictionCheckOptions CheckOptions(const EvaluationOptions& options,
                                    const CalibrationResult& result, bool aligned,
                                    const ValidationSigmas& sigmas) {
  PredictionCheckOptions check;
  check.aligned = aligned;
  check.sigma_dof = options.noise_mm > 0.0 ? INFINITY : result.fit.inlier_dof;
  check.noise_sigma_dof = sigmas.fallback_dof;
  check.num_threads = options.num_threads;
  return check;
}

// "2.6 times", "0.48 times": the ratio in a warning.
std::string Times(double ratio) {
  return io::FormatPrintf(ratio >= 1.0 ? "%.1f" : "%.2g", ratio) + " times";
}

// The end of a warning on a check whose ratio is beyond chance: "), and
// chance gives a ratio this large with p = …: " and `noisier` where the
// errors exceed the prediction (PredictionContradicted); where they fall
// short of it (PredictionOverstated), the chance of a ratio this small and
// what overstates the noise of `measurements`.
std::string BeyondChance(const PredictionCheck& check, const CalibrationResult& result,
                         const ValidationSigmas& sigmas, const std::string& measurements,
                         const std::string& noisier) {
  if (check.ratio > 1.0) {
    return "), and chance gives a ratio this large with " +
           io::FormatPValue("%.2g", check.p_value) + ": " + noisier;
  }
  const double p = PredictionLowerPValue(check.ratio, check.effective_dof, check.sigma_dof);
  std::string why =
      "), and chance gives a ratio this small with " + io::FormatPValue("%.2g", p) + ": " +
      (std::isnan(sigmas.fallback_mm)
           ? "the validation's sigma columns overstate the " + measurements + "' noise"
           : "the " + measurements +
                 " are less noisy than that σ (state theirs in a sigma column; "
                 "1e-6 for noise-free simulated ones)");
  if (result.fit.noise_known) {
    why += ", or --noise_mm overstates the identification's noise (its residuals give σ̂ = " +
           io::FormatPrintf("%.4f", result.fit.sigma_mm) + " mm)";
  }
  return why;
}

// The validation errors after calibration against what the calibration's
// own uncertainty and the measurements' noise predict at those poses; after
// a best-fit alignment when that is how the validation is judged.
void CheckValidationPrediction(const EvaluationOptions& options, const CalibrationResult& result,
                               const std::vector<ReferencePoint>& validation, bool aligned,
                               Evaluation* evaluation) {
  const ValidationSigmas sigmas = SigmasOf(options, result, validation);
  evaluation->measurement_sigma_mm = sigmas.fallback_mm;
  evaluation->measurement_sigma_from = sigmas.from;
  const PredictionCheck check = CheckPrediction(result, validation, sigmas.per_row,
                                                CheckOptions(options, result, aligned, sigmas));
  if (!(check.predicted_rms_mm > 0.0)) return;
  evaluation->validation_prediction = check;
  if (PredictionContradicted(check) || PredictionOverstated(check)) {
    evaluation->warnings.push_back(
        std::string("validation: the errors after calibration") +
        (aligned ? " and a best-fit alignment" : "") + " (3-D RMS " +
        io::FormatPrintf("%.4f", check.observed_rms_mm) + " mm) are " + Times(check.ratio) +
        " what the calibration predicts at those poses (" +
        io::FormatPrintf("%.4f", check.predicted_rms_mm) +
        " mm, from its own uncertainty and a measurement σ of " + sigmas.in_words +
        BeyondChance(check, result, sigmas, "validation measurements",
                     "the validation measurements are noisier than that, or the model misses "
                     "what they show " +
                         WhatTheModelMayMiss(result, "poses")));
  }
}

// Validation seat touches: each seat's spread (SPAT) with the starting and
// the calibrated model, and the calibrated spread against its prediction.
void CheckValidationSpat(const EvaluationOptions& options, const ArmModel& nominal,
                         const CalibrationResult& result, const std::vector<SeatTouch>& touches,
                         Evaluation* evaluation) {
  evaluation->validation_spat_before = ComputeSpat(nominal, touches);
  evaluation->validation_spat_after = ComputeSpat(result.model, touches);
  const ValidationSigmas sigmas = SigmasOf(options, result, touches);
  evaluation->validation_spat_sigma_mm = sigmas.fallback_mm;
  evaluation->validation_spat_sigma_from = sigmas.from;
  const PredictionCheck check = CheckSpatPrediction(result, touches, sigmas.per_row,
                                                    CheckOptions(options, result, false, sigmas));
  const double before = PooledTwoRms(evaluation->validation_spat_before);
  const double after = PooledTwoRms(evaluation->validation_spat_after);
  if (check.predicted_rms_mm > 0.0) {
    evaluation->validation_spat_prediction = check;
    if (PredictionContradicted(check) || PredictionOverstated(check)) {
      evaluation->warnings.push_back(
          "validation: the seat touches' spread after calibration (SPAT 2·RMS " +
          io::FormatPrintf("%.4f", after) + " mm over " + std::to_string(touches.size()) +
          " touches of " + std::to_string(evaluation->validation_spat_after.size()) +
          " seats) is " + Times(check.ratio) + " what the calibration predicts (" +
          io::FormatPrintf("%.4f", 2.0 * check.predicted_rms_mm) +
          " mm, from its own uncertainty and a touch σ of " + sigmas.in_words +
          BeyondChance(check, result, sigmas, "validation touches",
                       "the touches are noisier than that, or the model misses what they show " +
                           WhatTheModelMayMiss(result, "articulations")));
    }
  }
  const int arm_free = FreeArmParameters(result);
  if (arm_free > 0 && after >= before && before > 0.0) {
    evaluation->warnings.push_back(
        "validation: the calibrated model spreads the validation's seat touches no less than "
        "the starting model (SPAT 2·RMS " +
        io::FormatPrintf("%.4f", after) + " mm against " + io::FormatPrintf("%.4f", before) +
        " mm): the calibration did not improve the arm where these touches articulate it");
  }
}

// Calibrated lengths between validation seats (a ball bar the calibration
// did not see): each length's error with the starting and the calibrated
// model, and the calibrated errors against their prediction.
void CheckValidationLengths(const EvaluationOptions& options, const ArmModel& nominal,
                            const CalibrationResult& result, const Observations& validation,
                            Evaluation* evaluation) {
  evaluation->validation_lengths_before =
      ComputeLengthErrors(nominal, validation.seat_touches, validation.lengths);
  evaluation->validation_lengths_after =
      ComputeLengthErrors(result.model, validation.seat_touches, validation.lengths);
  const ValidationSigmas sigmas = SigmasOf(options, result, validation.seat_touches);
  const PredictionCheck check =
      CheckLengthPrediction(result, validation.seat_touches, sigmas.per_row, validation.lengths,
                            CheckOptions(options, result, false, sigmas));
  if (!(check.predicted_rms_mm > 0.0)) return;
  evaluation->validation_lengths_prediction = check;
  if (PredictionContradicted(check) || PredictionOverstated(check)) {
    evaluation->warnings.push_back(
        "validation: the calibrated lengths' errors (RMS " +
        io::FormatPrintf("%.4f", check.observed_rms_mm) + " mm over " +
        std::to_string(validation.lengths.size()) + " lengths) are " + Times(check.ratio) +
        " what the calibration predicts (" + io::FormatPrintf("%.4f", check.predicted_rms_mm) +
        " mm, from its own uncertainty, the lengths' sigma_mm and a touch σ of " + sigmas.in_words +
        BeyondChance(check, result, sigmas, "validation touches",
                     "the lengths or touches are less certain than stated, or the model misses "
                     "what they show (scale, temperature, articulations beyond the "
                     "identification's)"));
  }
}

// A calibration from too few poses for its free parameters can add more
// estimation error than the starting model had: say so where the validation
// shows it, with what would help.
void WarnIfNoCloserThanTheStart(const CalibrationResult& result, Evaluation* evaluation) {
  const bool aligned = evaluation->validation_judged_aligned;
  const std::optional<ErrorStatistics>& before =
      aligned ? evaluation->validation_before_aligned : evaluation->validation_before;
  const std::optional<ErrorStatistics>& after =
      aligned ? evaluation->validation_after_aligned : evaluation->validation_after;
  const int arm_free = FreeArmParameters(result);
  if (arm_free == 0 || !before || !after || !(after->rms_3d >= before->rms_3d)) return;
  evaluation->warnings.push_back(
      "validation: the calibrated model is no closer to the references than the starting "
      "model (3-D RMS" +
      std::string(aligned ? " after a best-fit alignment " : " ") +
      io::FormatPrintf("%.4f", after->rms_3d) + " mm against " +
      io::FormatPrintf("%.4f", before->rms_3d) + " mm): the " +
      std::to_string(result.fit.num_poses) + " poses determine the " + std::to_string(arm_free) +
      " free parameters of the arm less well than the starting model already knew them; "
      "measure more "
      "poses, spread over the joint ranges, " +
      (result.prior ? std::string("or tighten the priors")
                    : std::string("or give the starting model's tolerances as priors "
                                  "(--prior_length_mm, --prior_angle_deg, or prior: in the "
                                  "model), which keep what the data decide weakly near it")));
}

// Model − reference per pose; with `frame`, in the instrument's frame.
std::vector<Eigen::Vector3d> ErrorsOf(const ArmModel& model, const BaseFrame* frame,
                                      const std::vector<ReferencePoint>& points) {
  if (!frame) return PositionErrors(model, points);
  std::vector<Eigen::Vector3d> errors;
  errors.reserve(points.size());
  for (const ReferencePoint& p : points) {
    errors.push_back(frame->ToInstrument(ProbePosition(model, p.joints_rad.data())) -
                     p.position_mm);
  }
  return errors;
}

// The starting and the calibrated model (each through its own instrument
// frame, when there is one) on the identification data.
void CompareOnIdentification(const ArmModel& nominal, const CalibrationResult& result,
                             const Observations& data, const BaseFrame* frame_before,
                             Evaluation* evaluation) {
  const BaseFrame* frame_after = result.base_frame ? &*result.base_frame : nullptr;
  evaluation->identification_errors_before = ErrorsOf(nominal, frame_before, data.points);
  evaluation->identification_errors_after = ErrorsOf(result.model, frame_after, data.points);
  evaluation->identification_before =
      ComputeErrorStatistics(evaluation->identification_errors_before);
  evaluation->identification_after =
      ComputeErrorStatistics(evaluation->identification_errors_after);
  if (!data.seat_touches.empty()) {
    evaluation->spat_before = ComputeSpat(nominal, data.seat_touches);
    evaluation->spat_after = ComputeSpat(result.model, data.seat_touches);
  }
  if (!data.lengths.empty()) {
    evaluation->lengths_before = ComputeLengthErrors(nominal, data.seat_touches, data.lengths);
    evaluation->lengths_after = ComputeLengthErrors(result.model, data.seat_touches, data.lengths);
  }
}

// The starting and the calibrated model on the validation's reference
// points, as given and after a best-fit rigid alignment. True where the
// points as given are off the references as a whole, so that only the
// aligned figures judge the calibration.
bool CompareOnValidationPoints(const ArmModel& nominal, const CalibrationResult& result,
                               const Observations& data, const Observations& validation,
                               const BaseFrame* frame_before, Evaluation* evaluation) {
  const std::vector<ReferencePoint>& points = validation.points;
  if (points.empty()) return false;
  const BaseFrame* frame_after = result.base_frame ? &*result.base_frame : nullptr;
  evaluation->validation_errors_before = ErrorsOf(nominal, frame_before, points);
  evaluation->validation_errors_after = ErrorsOf(result.model, frame_after, points);
  evaluation->validation_before = ComputeErrorStatistics(evaluation->validation_errors_before);
  evaluation->validation_after = ComputeErrorStatistics(evaluation->validation_errors_after);
  if (points.size() < kMinAlignedPoints) {
    if (data.points.empty()) {
      evaluation->warnings.push_back(
          "validation: " + std::to_string(points.size()) + " point" +
          (points.size() == 1 ? " is" : "s are") +
          " too few for a best-fit rigid alignment (it needs " + std::to_string(kMinAlignedPoints) +
          "), and seat touches do not fix where the arm stands: the validation as given "
          "includes the arm's placement, and there are no aligned figures");
    }
    return false;
  }
  evaluation->validation_errors_aligned_before = AlignedPositionErrors(nominal, points);
  evaluation->validation_before_aligned =
      ComputeErrorStatistics(evaluation->validation_errors_aligned_before);
  evaluation->validation_errors_aligned_after = AlignedPositionErrors(result.model, points);
  evaluation->validation_after_aligned =
      ComputeErrorStatistics(evaluation->validation_errors_aligned_after);
  // Where the model's points are off the references as a whole, the
  // comparison as given says nothing of the calibration: references in
  // another frame (1.7 m for a CMM's own), or seat touches, which do not
  // fix where the arm stands (1.1 mm for the shipped seat data).
  const double as_given = evaluation->validation_after->rms_3d;
  const double aligned = evaluation->validation_after_aligned->rms_3d;
  if (!(as_given > 1.0 && as_given > 10.0 * aligned)) return false;
  const std::string why =
      data.points.empty()
          ? "seat touches do not fix where the arm stands (its base's rotation and height)"
          : std::string("the references are in another frame than ") +
                (result.base_frame ? "the identification data" : "the arm's base");
  evaluation->warnings.push_back(
      "validation: the calibrated model's points differ from the references by " +
      io::FormatPrintf("%.3f", as_given) + " mm (3-D RMS) as given, by " +
      io::FormatPrintf("%.4f", aligned) + " mm after a best-fit rigid alignment: " + why +
      "; judge the calibration by the aligned figures (validation.after_aligned)");
  return true;
}

// The calibration's point uncertainty at the validation poses, else at the
// identification poses: the reference points, or without them the seat
// touches' articulations.
PointUncertainty UncertaintyWhereMeasured(const CalibrationResult& result, const Observations& data,
                                          const Observations& validation, int num_threads) {
  if (!validation.points.empty()) {
    return PredictPointUncertainty(result, validation.points, num_threads);
  }
  if (!data.points.empty()) return PredictPointUncertainty(result, data.points, num_threads);
  std::vector<ReferencePoint> articulations;
  for (const SeatTouch& touch : data.seat_touches) {
    ReferencePoint articulation;
    articulation.joints_rad = touch.joints_rad;
    articulations.push_back(articulation);
  }
  return PredictPointUncertainty(result, articulations, num_threads);
}

}  // namespace

std::optional<Evaluation> Evaluate(const ArmModel& nominal, const CalibrationResult& result,
                                   const Observations& data, const Observations& validation,
                                   const EvaluationOptions& options, std::string* error) {
  auto fail = [error](const std::string& message) {
    if (error) *error = message;
    return std::nullopt;
  };
  std::string why;
  if (!nominal.IsValid(&why)) return fail("starting model: " + why);
  if (nominal.num_joints() != result.model.num_joints()) {
    return fail("the starting model has " + std::to_string(nominal.num_joints()) +
                " joints, the calibrated one " + std::to_string(result.model.num_joints()));
  }
  if (result.fit.noise_known != (options.noise_mm > 0.0)) {
    return fail(std::string("the calibration's noise was ") +
                (result.fit.noise_known ? "stated" : "estimated") +
                ": EvaluationOptions::noise_mm is its CalibrationOptions::noise_mm");
  }
  if (!ValidateObservations(result.model, data, &why)) return fail("identification data: " + why);
  if (!ValidateObservations(result.model, validation, &why)) return fail("validation: " + why);
  if (result.base_frame && data.points.size() < kMinAlignedPoints) {
    return fail(
        "the calibration has an instrument frame: the identification's reference points (at "
        "least 3) place the starting model in it");
  }
  Evaluation evaluation;
  // Reference points in an instrument's frame: the starting model is seen
  // through the closed-form frame that best fits it to the identification
  // data, the calibrated one through its own.
  std::optional<BaseFrame> frame_before;
  if (result.base_frame) frame_before = FitBaseFrame(nominal, data.points);
  const BaseFrame* before = frame_before ? &*frame_before : nullptr;
  CompareOnIdentification(nominal, result, data, before, &evaluation);
  const bool in_another_frame =
      CompareOnValidationPoints(nominal, result, data, validation, before, &evaluation);
  evaluation.point_uncertainty =
      UncertaintyWhereMeasured(result, data, validation, options.num_threads);
  // Seat touches leave the arm's placement open: judged after alignment.
  const bool judged_aligned = data.points.empty() || in_another_frame;
  evaluation.validation_judged_aligned = judged_aligned && evaluation.validation_after_aligned;
  if (!validation.points.empty() && result.covariance.ok) {
    CheckValidationPrediction(options, result, validation.points, judged_aligned, &evaluation);
  }
  if (!validation.seat_touches.empty()) {
    CheckValidationSpat(options, nominal, result, validation.seat_touches, &evaluation);
  }
  if (!validation.lengths.empty()) {
    CheckValidationLengths(options, nominal, result, validation, &evaluation);
  }
  WarnIfNoCloserThanTheStart(result, &evaluation);
  return evaluation;
}

}  // namespace armcal
