#include "calibrate_job.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>

#include "app_common.h"
#include "armcal/eval/error_statistics.h"
#include "armcal/eval/point_uncertainty.h"
#include "armcal/eval/seat_statistics.h"
#include "armcal/io/artifacts.h"
#include "armcal/io/atomic_file.h"
#include "armcal/io/input_error.h"
#include "armcal/io/model_io.h"
#include "armcal/io/number_format.h"
#include "armcal/io/pose_csv.h"
#include "armcal/io/text_table.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/report/report.h"
#include "armcal/version.h"

namespace armcal::app {
namespace {

using Clock = std::chrono::steady_clock;

// Adds the time since the previous call to a named stage.
class StageClock {
 public:
  explicit StageClock(std::vector<StageTime>* stages) : stages_(stages) {}
  void Mark(const std::string& stage) {
    const Clock::time_point now = Clock::now();
    stages_->push_back({stage, std::chrono::duration<double>(now - last_).count()});
    last_ = now;
  }

 private:
  std::vector<StageTime>* stages_;
  Clock::time_point last_ = Clock::now();
};

double Rms(const std::vector<Eigen::Vector3d>& errors) {
  double sum = 0.0;
  for (const Eigen::Vector3d& e : errors) sum += e.squaredNorm();
  return errors.empty() ? 0.0 : std::sqrt(sum / (3.0 * errors.size()));
}

std::string Fixed(double value, int digits) {
  char text[64];
  std::snprintf(text, sizeof(text), "%.*f", digits, value);
  return text;
}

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
  double fallback_mm = 0.0;  // NaN where every row has its own
  std::string from;          // "the validation's sigma columns", …
  std::string in_words;      // "0.0091 mm per axis, the identification's sigma_mm", …
};

template <typename Row>
ValidationSigmas SigmasOf(const CalibrationOptions& options, const CalibrationResult& result,
                          const std::vector<Row>& rows) {
  const bool stated = options.noise_mm > 0.0;
  const double sigma = stated ? options.noise_mm : result.fit.sigma_mm;
  ValidationSigmas out;
  size_t with_columns = 0;
  for (const Row& row : rows) {
    with_columns += row.has_sigma;
    out.per_row.push_back(row.has_sigma ? row.sigma_mm : Eigen::Vector3d::Constant(sigma));
  }
  const std::string fallback = stated ? "--noise_mm" : "the identification's sigma_mm";
  const bool all = with_columns == rows.size();
  out.fallback_mm = all ? NAN : sigma;
  out.from = all                ? "the validation's sigma columns"
             : with_columns > 0 ? "the validation's sigma columns where given, else " + fallback
                                : fallback;
  out.in_words = all ? std::string("the validation's sigma columns")
                     : Fixed(sigma, 4) + " mm per axis, " + fallback;
  return out;
}

PredictionCheckOptions CheckOptions(const CalibrationOptions& options,
                                    const CalibrationResult& result, bool aligned) {
  PredictionCheckOptions check;
  check.aligned = aligned;
  check.sigma_dof = options.noise_mm > 0.0 ? INFINITY : result.fit.inlier_dof;
  check.num_threads = options.solver.num_threads;
  return check;
}

// The validation errors after calibration against what the calibration's
// own uncertainty and the measurements' noise predict at those poses; after
// a best-fit alignment when that is how the validation is judged.
void CheckValidationPrediction(const CalibrationOptions& options, const CalibrationResult& result,
                               const std::vector<ReferencePoint>& validation, bool aligned,
                               report::CalibrationReport* report) {
  const ValidationSigmas sigmas = SigmasOf(options, result, validation);
  report->measurement_sigma_mm = sigmas.fallback_mm;
  report->measurement_sigma_from = sigmas.from;
  const PredictionCheck check =
      CheckPrediction(result, validation, sigmas.per_row, CheckOptions(options, result, aligned));
  if (!(check.predicted_rms_mm > 0.0)) return;
  report->validation_prediction = check;
  if (PredictionContradicted(check)) {
    report->evaluation_warnings.push_back(
        std::string("validation: the errors after calibration") +
        (aligned ? " and a best-fit alignment" : "") + " (3-D RMS " +
        Fixed(check.observed_rms_mm, 4) + " mm) are " + Fixed(check.ratio, 1) +
        " times what the calibration predicts at those poses (" + Fixed(check.predicted_rms_mm, 4) +
        " mm, from its own uncertainty and a measurement σ of " + sigmas.in_words +
        "), and chance gives a ratio this large with " + io::FormatPValue("%.2g", check.p_value) +
        ": the validation measurements are noisier than that, or the model misses what they "
        "show " +
        WhatTheModelMayMiss(result, "poses"));
  }
}

// Validation seat touches: each seat's spread (SPAT) with the starting and
// the calibrated model, and the calibrated spread against its prediction.
void CheckValidationSpat(const CalibrationOptions& options, const ArmModel& nominal,
                         const CalibrationResult& result, const std::vector<SeatTouch>& touches,
                         report::CalibrationReport* report) {
  report->validation_spat_before = ComputeSpat(nominal, touches);
  report->validation_spat_after = ComputeSpat(result.model, touches);
  const ValidationSigmas sigmas = SigmasOf(options, result, touches);
  report->validation_spat_sigma_mm = sigmas.fallback_mm;
  report->validation_spat_sigma_from = sigmas.from;
  const PredictionCheck check =
      CheckSpatPrediction(result, touches, sigmas.per_row, CheckOptions(options, result, false));
  const double before = PooledTwoRms(report->validation_spat_before);
  const double after = PooledTwoRms(report->validation_spat_after);
  if (check.predicted_rms_mm > 0.0) {
    report->validation_spat_prediction = check;
    if (PredictionContradicted(check)) {
      report->evaluation_warnings.push_back(
          "validation: the seat touches' spread after calibration (SPAT 2·RMS " + Fixed(after, 4) +
          " mm over " + std::to_string(touches.size()) + " touches of " +
          std::to_string(report->validation_spat_after.size()) + " seats) is " +
          Fixed(check.ratio, 1) + " times what the calibration predicts (" +
          Fixed(2.0 * check.predicted_rms_mm, 4) +
          " mm, from its own uncertainty and a touch σ of " + sigmas.in_words +
          "), and chance gives a ratio this large with " + io::FormatPValue("%.2g", check.p_value) +
          ": the touches are noisier than that, or the model misses what they show " +
          WhatTheModelMayMiss(result, "articulations"));
    }
  }
  const int arm_free = FreeArmParameters(result);
  if (arm_free > 0 && after >= before && before > 0.0) {
    report->evaluation_warnings.push_back(
        "validation: the calibrated model spreads the validation's seat touches no less than "
        "the starting model (SPAT 2·RMS " +
        Fixed(after, 4) + " mm against " + Fixed(before, 4) +
        " mm): the calibration did not improve the arm where these touches articulate it");
  }
}

// Calibrated lengths between validation seats (a ball bar the calibration
// did not see): each length's error with the starting and the calibrated
// model, and the calibrated errors against their prediction.
void CheckValidationLengths(const CalibrationOptions& options, const ArmModel& nominal,
                            const CalibrationResult& result, const Observations& validation,
                            report::CalibrationReport* report) {
  report->validation_lengths_before =
      ComputeLengthErrors(nominal, validation.seat_touches, validation.lengths);
  report->validation_lengths_after =
      ComputeLengthErrors(result.model, validation.seat_touches, validation.lengths);
  const ValidationSigmas sigmas = SigmasOf(options, result, validation.seat_touches);
  const PredictionCheck check =
      CheckLengthPrediction(result, validation.seat_touches, sigmas.per_row, validation.lengths,
                            CheckOptions(options, result, false));
  if (!(check.predicted_rms_mm > 0.0)) return;
  report->validation_lengths_prediction = check;
  if (PredictionContradicted(check)) {
    report->evaluation_warnings.push_back(
        "validation: the calibrated lengths' errors (RMS " + Fixed(check.observed_rms_mm, 4) +
        " mm over " + std::to_string(validation.lengths.size()) + " lengths) are " +
        Fixed(check.ratio, 1) + " times what the calibration predicts (" +
        Fixed(check.predicted_rms_mm, 4) +
        " mm, from its own uncertainty, the lengths' sigma_mm and a touch σ of " + sigmas.in_words +
        "), and chance gives a ratio this large with " + io::FormatPValue("%.2g", check.p_value) +
        ": the lengths or touches are less certain than stated, or the model misses what they "
        "show (scale, temperature, articulations beyond the identification's)");
  }
}

// A calibration from too few poses for its free parameters can add more
// estimation error than the starting model had: say so where the validation
// shows it, with what would help.
void WarnIfNoCloserThanTheStart(const CalibrationResult& result,
                                report::CalibrationReport* report) {
  const bool aligned = report->validation_judged_aligned;
  const std::optional<ErrorStatistics>& before =
      aligned ? report->validation_before_aligned : report->validation_before;
  const std::optional<ErrorStatistics>& after =
      aligned ? report->validation_after_aligned : report->validation_after;
  const int arm_free = FreeArmParameters(result);
  if (arm_free == 0 || !before || !after || !(after->rms_3d >= before->rms_3d)) return;
  report->evaluation_warnings.push_back(
      "validation: the calibrated model is no closer to the references than the starting "
      "model (3-D RMS" +
      std::string(aligned ? " after a best-fit alignment " : " ") + Fixed(after->rms_3d, 4) +
      " mm against " + Fixed(before->rms_3d, 4) + " mm): the " +
      std::to_string(result.fit.num_poses) + " poses determine the " + std::to_string(arm_free) +
      " free parameters of the arm less well than the starting model already knew them; "
      "measure more "
      "poses, spread over the joint ranges, " +
      (result.prior ? std::string("or tighten the priors")
                    : std::string("or give the starting model's tolerances as priors "
                                  "(--prior_length_mm, --prior_angle_deg, or prior: in the "
                                  "model), which keep what the data decide weakly near it")));
}

// A validation pose that is also an identification pose (the same file
// given twice, or a split that overlaps) measures the fit there, not the
// model, and flatters the calibration.
void WarnIfValidationSharesPoses(const ArmJob& job, const Observations& data,
                                 const Observations& validation,
                                 std::vector<std::string>* warnings) {
  std::vector<std::pair<int, int>> shared = io::FindSharedPoints(data.points, validation.points);
  const std::vector<std::pair<int, int>> touches =
      io::FindSharedPoints(data.seat_touches, validation.seat_touches);
  shared.insert(shared.end(), touches.begin(), touches.end());
  if (shared.empty()) return;
  std::sort(shared.begin(), shared.end());
  const size_t rows = validation.num_poses();
  const std::string same = std::string("the same joint readings and ") +
                           (touches.empty()                   ? "coordinates"
                            : touches.size() == shared.size() ? "seat"
                                                              : "coordinates or seat") +
                           " as in " + job.poses;
  std::string which;
  if (shared.size() == rows) {
    which = "every one of its " + std::to_string(shared.size()) +
            " poses is an identification pose, " + same;
  } else {
    which = std::to_string(shared.size()) + " of its " + std::to_string(rows) +
            (shared.size() == 1 ? " poses is an identification pose"
                                : " poses are identification poses") +
            ", " + same + " (";
    for (size_t k = 0; k < std::min<size_t>(3, shared.size()); ++k) {
      which += (k ? ", line " : "line ") + std::to_string(shared[k].first) + " as its line " +
               std::to_string(shared[k].second);
    }
    which += shared.size() > 3 ? ", …)" : ")";
  }
  warnings->push_back(job.validation + ": " + which +
                      ": there the validation measures the fit, not the model, and flatters "
                      "the calibration; validate on poses the calibration did not see");
}

}  // namespace

ArmJobResult RunArmJob(const ArmJob& job, const CalibrationOptions& options, std::ostream* console,
                       bool quiet) {
  const Clock::time_point start = Clock::now();
  ArmJobResult outcome;
  StageClock clock(&outcome.stages);
  const std::string model_out = job.out_dir + "/calibrated_model.yaml";
  const std::string json_out = job.out_dir + "/report.json";
  const std::string html_out = job.out_dir + "/report.html";
  for (const std::string& input :
       {job.model, job.poses, job.validation, job.artifacts, job.validation_artifacts}) {
    for (const std::string& output : {model_out, json_out, html_out}) {
      if (!input.empty() && io::SameFile(input, output)) {
        throw InputError(output, "refusing to overwrite the input file " + input);
      }
    }
  }

  std::vector<std::string> input_warnings;
  const ArmModel nominal = io::LoadModel(job.model, &input_warnings);
  Observations data = io::LoadPoses(job.poses, nominal.num_joints(), &input_warnings);
  if (!job.artifacts.empty()) {
    std::set<std::string> seats;
    for (const SeatTouch& t : data.seat_touches) seats.insert(t.seat);
    data.lengths = io::LoadArtifacts(job.artifacts, &seats, &input_warnings);
  }
  Observations validation;
  if (!job.validation.empty()) {
    validation = io::LoadPoses(job.validation, nominal.num_joints(), &input_warnings);
    WarnIfValidationSharesPoses(job, data, validation, &input_warnings);
  }
  if (!job.validation_artifacts.empty()) {
    if (validation.seat_touches.empty()) {
      throw InputError(job.validation_artifacts,
                       "validation lengths are between validation seats: --validation needs "
                       "seat touches");
    }
    std::set<std::string> seats;
    for (const SeatTouch& t : validation.seat_touches) seats.insert(t.seat);
    validation.lengths = io::LoadArtifacts(job.validation_artifacts, &seats, &input_warnings);
  }
  clock.Mark("read inputs");

  std::string error;
  const std::optional<CalibrationResult> result =
      Calibrate(nominal, nominal, data, options, &error);
  // A flag's mistake (--fix naming no parameter) is not the poses file's.
  if (!result) throw InputError(error.rfind("--", 0) == 0 ? "" : job.poses, error);
  clock.Mark("calibrate");

  report::CalibrationReport report;
  report.nominal = &nominal;
  report.result = &*result;
  report.model_path = job.model;
  report.poses_path = job.poses;
  report.validation_path = job.validation;
  report.input_warnings = input_warnings;
  report.identification_errors_before = PositionErrors(nominal, data.points);
  report.identification_errors_after = PositionErrors(result->model, data.points);
  report.identification_before = ComputeErrorStatistics(report.identification_errors_before);
  report.identification_after = ComputeErrorStatistics(report.identification_errors_after);
  if (!data.seat_touches.empty()) {
    report.spat_before = ComputeSpat(nominal, data.seat_touches);
    report.spat_after = ComputeSpat(result->model, data.seat_touches);
  }
  if (!data.lengths.empty()) {
    report.lengths_before = ComputeLengthErrors(nominal, data.seat_touches, data.lengths);
    report.lengths_after = ComputeLengthErrors(result->model, data.seat_touches, data.lengths);
  }
  if (result->base_frame) {
    // Reference points are in the instrument's frame: before uses the
    // closed-form frame of the nominal model, after the calibrated one.
    const BaseFrame initial_frame = FitBaseFrame(nominal, data.points);
    auto framed = [](const ArmModel& model, const BaseFrame& frame,
                     const std::vector<ReferencePoint>& points) {
      std::vector<Eigen::Vector3d> errors;
      errors.reserve(points.size());
      for (const ReferencePoint& p : points) {
        errors.push_back(frame.ToInstrument(ProbePosition(model, p.joints_rad.data())) -
                         p.position_mm);
      }
      return errors;
    };
    report.identification_errors_before = framed(nominal, initial_frame, data.points);
    report.identification_errors_after = framed(result->model, *result->base_frame, data.points);
    report.identification_before = ComputeErrorStatistics(report.identification_errors_before);
    report.identification_after = ComputeErrorStatistics(report.identification_errors_after);
    if (!validation.points.empty()) {
      report.validation_errors_before = framed(nominal, initial_frame, validation.points);
      report.validation_errors_after =
          framed(result->model, *result->base_frame, validation.points);
    }
  } else if (!validation.points.empty()) {
    report.validation_errors_before = PositionErrors(nominal, validation.points);
    report.validation_errors_after = PositionErrors(result->model, validation.points);
  }
  double aligned_rms = -1.0;
  bool validation_in_another_frame = false;
  if (!validation.points.empty()) {
    report.validation_before = ComputeErrorStatistics(report.validation_errors_before);
    report.validation_after = ComputeErrorStatistics(report.validation_errors_after);
  }
  if (!validation.points.empty() && validation.points.size() < kMinAlignedPoints &&
      data.points.empty()) {
    report.evaluation_warnings.push_back(
        "validation: " + std::to_string(validation.points.size()) + " point" +
        (validation.points.size() == 1 ? " is" : "s are") +
        " too few for a best-fit rigid alignment (it needs " + std::to_string(kMinAlignedPoints) +
        "), and seat touches do not fix where the arm stands: the validation as given "
        "includes the arm's placement, and there are no aligned figures");
  }
  if (validation.points.size() >= kMinAlignedPoints) {
    report.validation_errors_aligned_before = AlignedPositionErrors(nominal, validation.points);
    report.validation_before_aligned =
        ComputeErrorStatistics(report.validation_errors_aligned_before);
    report.validation_errors_aligned_after =
        AlignedPositionErrors(result->model, validation.points);
    aligned_rms = Rms(report.validation_errors_aligned_after);
    report.validation_after_aligned =
        ComputeErrorStatistics(report.validation_errors_aligned_after);
    // Where the model's points are off the references as a whole, the
    // comparison as given says nothing of the calibration: references in
    // another frame (1.7 m for a CMM's own), or seat touches, which do not
    // fix where the arm stands (1.1 mm for the shipped seat data).
    const double as_given = report.validation_after->rms_3d;
    const double aligned_3d = report.validation_after_aligned->rms_3d;
    if (as_given > 1.0 && as_given > 10.0 * aligned_3d) {
      validation_in_another_frame = true;
      const std::string why =
          data.points.empty()
              ? "seat touches do not fix where the arm stands (its base's rotation and height)"
              : std::string("the references are in another frame than ") +
                    (result->base_frame ? "the identification data" : "the arm's base");
      report.evaluation_warnings.push_back(
          "validation: the calibrated model's points differ from the references by " +
          Fixed(as_given, 3) + " mm (3-D RMS) as given, by " + Fixed(aligned_3d, 4) +
          " mm after a best-fit rigid alignment: " + why +
          "; judge the calibration by the aligned figures (validation.after_aligned)");
    }
  }
  // At the validation poses, else at the identification poses: the reference
  // points, or without them the seat touches' articulations.
  const std::vector<ReferencePoint>* predicted_at =
      validation.points.empty() ? &data.points : &validation.points;
  std::vector<ReferencePoint> articulations;
  if (predicted_at->empty()) {
    for (const SeatTouch& touch : data.seat_touches) {
      ReferencePoint articulation;
      articulation.joints_rad = touch.joints_rad;
      articulations.push_back(articulation);
    }
    predicted_at = &articulations;
  }
  report.point_uncertainty =
      PredictPointUncertainty(*result, *predicted_at, options.solver.num_threads);
  // Seat touches leave the arm's placement open: judged after alignment.
  const bool judged_aligned = data.points.empty() || validation_in_another_frame;
  report.validation_judged_aligned = judged_aligned && report.validation_after_aligned;
  if (!validation.points.empty() && result->covariance.ok) {
    CheckValidationPrediction(options, *result, validation.points, judged_aligned, &report);
  }
  if (!validation.seat_touches.empty()) {
    CheckValidationSpat(options, nominal, *result, validation.seat_touches, &report);
  }
  if (!validation.lengths.empty()) {
    CheckValidationLengths(options, nominal, *result, validation, &report);
  }
  WarnIfNoCloserThanTheStart(*result, &report);
  clock.Mark("evaluate");

  // Each file is written as soon as it is rendered: the disk works on the
  // model and report.json while the HTML page is rendered.
  io::CreateDirectories(job.out_dir);
  io::AtomicOutputSet outputs;
  outputs.Add(model_out,
              io::ModelToYaml(result->model, std::string("calibrated by armcal_calibrate ") +
                                                 kVersion + " from " + job.poses));
  outputs.Add(json_out, report::JsonReport(report));
  outputs.Add(html_out, report::HtmlReport(report));
  clock.Mark("render reports");
  outputs.Commit();
  clock.Mark("write files");
  if (console) {
    if (!quiet) *console << report::ConsoleReport(report);
    if (quiet) PrintWarnings("armcal_calibrate", report::AllWarnings(report));
    *console << "wrote " << model_out << ", " << json_out << ", " << html_out << "\n";
  }
  outcome.ok = true;
  outcome.num_poses = data.num_poses();
  outcome.rank = result->identifiability.rank;
  outcome.num_parameters = result->identifiability.num_parameters;
  outcome.num_free = result->identifiability.num_free;
  outcome.fit_rms_mm = result->fit.rms_mm;
  if (!validation.points.empty()) {
    outcome.validation_rms_mm = Rms(report.validation_errors_after);
    outcome.validation_aligned_rms_mm = aligned_rms;
    // Seat touches alone do not fix the arm's base placement: only the
    // aligned error says how good the calibration is.
    outcome.base_observable = !data.points.empty();
    if (report.validation_prediction) {
      outcome.prediction_ratio = report.validation_prediction->ratio;
    }
  }
  // Validation by seat touches alone: their spread's ratio.
  if (validation.points.empty() && report.validation_spat_prediction) {
    outcome.prediction_ratio = report.validation_spat_prediction->ratio;
  }
  if (result->fit.start_tested) outcome.start_p_value = result->fit.start_p_value;
  outcome.num_weakly_determined =
      static_cast<int>(result->identifiability.weakly_determined.size());
  outcome.num_warnings = static_cast<int>(report::AllWarnings(report).size());
  // The calibration's own stages replace its single entry.
  std::vector<StageTime> stages;
  for (const StageTime& s : outcome.stages) {
    if (s.stage != "calibrate") {
      stages.push_back(s);
      continue;
    }
    for (const StageTime& c : result->summary.stages) stages.push_back({"  " + c.stage, c.time_s});
  }
  outcome.stages = stages;
  outcome.time_s = std::chrono::duration<double>(Clock::now() - start).count();
  return outcome;
}

std::vector<ArmJob> LoadBatchManifest(const std::string& path) {
  io::CsvReader reader(path);
  io::CsvRecord header;
  if (!reader.Next(&header)) {
    throw InputError(path, "empty manifest: expected a header naming model, poses, out_dir");
  }
  std::map<std::string, int> column;
  const std::set<std::string> known = {
      "name", "model", "poses", "validation", "artifacts", "validation_artifacts", "out_dir"};
  for (size_t k = 0; k < header.fields.size(); ++k) {
    const std::string& field = header.fields[k];
    if (!known.count(field)) {
      throw InputError(path, header.line, header.columns[k],
                       "unknown manifest column \"" + field +
                           "\" (columns: name, model, poses, validation, "
                           "artifacts, validation_artifacts, out_dir)");
    }
    if (!column.emplace(field, static_cast<int>(k)).second) {
      throw InputError(path, header.line, header.columns[k],
                       "column \"" + field + "\" is named twice");
    }
  }
  for (const char* required : {"model", "poses", "out_dir"}) {
    if (!column.count(required)) {
      throw InputError(path, header.line, 1,
                       std::string("the manifest header has no \"") + required + "\" column");
    }
  }
  const size_t slash = path.find_last_of('/');
  const std::string folder = slash == std::string::npos ? "" : path.substr(0, slash + 1);
  auto resolve = [&](const std::string& p) { return p.empty() || p[0] == '/' ? p : folder + p; };
  std::vector<ArmJob> jobs;
  std::set<std::string> out_dirs, names;
  io::CsvRecord row;
  while (reader.Next(&row)) {
    if (row.fields.size() != header.fields.size()) {
      throw InputError(path, row.line, row.columns.empty() ? 1 : row.columns.back(),
                       "expected " + std::to_string(header.fields.size()) + " fields, found " +
                           std::to_string(row.fields.size()));
    }
    auto field = [&](const char* name) -> std::string {
      const auto it = column.find(name);
      return it == column.end() ? "" : row.fields[it->second];
    };
    for (const char* required : {"model", "poses", "out_dir"}) {
      if (field(required).empty()) {
        throw InputError(path, row.line, row.columns[column.at(required)],
                         std::string("column ") + required + ": empty");
      }
    }
    ArmJob job;
    job.manifest_line = row.line;
    job.model = resolve(field("model"));
    job.poses = resolve(field("poses"));
    job.validation = resolve(field("validation"));
    job.artifacts = resolve(field("artifacts"));
    job.validation_artifacts = resolve(field("validation_artifacts"));
    job.out_dir = resolve(field("out_dir"));
    job.name = field("name").empty() ? "line " + std::to_string(row.line) : field("name");
    if (io::HasControlBytes(job.name)) {
      throw InputError(
          path, row.line, row.columns[column.at("name")],
          "column name: " + io::QuoteForMessage(job.name) + " holds a control character");
    }
    if (!field("name").empty() && !names.insert(job.name).second) {
      throw InputError(path, row.line, row.columns[column.at("name")],
                       "column name: \"" + job.name +
                           "\" is used by an earlier arm; the names tell the arms apart in the "
                           "summary");
    }
    // One folder however it is spelt ("out", "./out/", a symlink to it).
    std::error_code error;
    std::filesystem::path folder_path =
        std::filesystem::weakly_canonical(std::filesystem::absolute(job.out_dir, error), error);
    if (error) folder_path = job.out_dir;
    std::string folder_key = folder_path.lexically_normal().string();
    while (folder_key.size() > 1 && folder_key.back() == '/') folder_key.pop_back();
    if (!out_dirs.insert(folder_key).second) {
      throw InputError(path, row.line, row.columns[column.at("out_dir")],
                       "column out_dir: \"" + field("out_dir") +
                           "\" is used by an earlier arm; every arm needs its own folder");
    }
    jobs.push_back(job);
  }
  if (jobs.empty()) throw InputError(path, "the manifest lists no arms");
  return jobs;
}

std::vector<ArmJobResult> RunBatch(const std::vector<ArmJob>& arms,
                                   const CalibrationOptions& options, int jobs) {
  std::vector<ArmJobResult> results(arms.size());
  std::atomic<size_t> next{0};
  std::mutex progress;
  auto worker = [&]() {
    for (size_t k = next++; k < arms.size(); k = next++) {
      const Clock::time_point start = Clock::now();
      try {
        results[k] = RunArmJob(arms[k], options, nullptr, true);
      } catch (const std::exception& e) {
        results[k].ok = false;
        results[k].error = e.what();
        results[k].time_s = std::chrono::duration<double>(Clock::now() - start).count();
      }
      const std::lock_guard<std::mutex> lock(progress);
      std::cerr << "armcal_calibrate: " << arms[k].name << ": "
                << (results[k].ok ? "done" : "FAILED: " + results[k].error) << "\n";
    }
  };
  const int threads = std::max(1, std::min<int>(jobs, static_cast<int>(arms.size())));
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(worker);
  worker();
  for (std::thread& t : pool) t.join();
  return results;
}

std::string BatchSummaryTable(const std::vector<ArmJob>& arms,
                              const std::vector<ArmJobResult>& results, double wall_s) {
  std::vector<std::vector<std::string>> rows = {
      {"arm", "status", "poses", "rank", "free", "weak", "fit RMS mm", "valid. RMS mm",
       "valid./pred.", "start p", "warnings", "time s", "output / error"}};
  int failed = 0;
  double cpu = 0.0;
  for (size_t k = 0; k < arms.size(); ++k) {
    const ArmJobResult& r = results[k];
    cpu += r.time_s;
    if (!r.ok) {
      ++failed;
      rows.push_back({arms[k].name, "FAILED", "", "", "", "", "", "", "", "", "",
                      Fixed(r.time_s, 3), r.error});
      continue;
    }
    rows.push_back({arms[k].name, "ok", std::to_string(r.num_poses),
                    std::to_string(r.rank) + "/" + std::to_string(r.num_parameters),
                    std::to_string(r.num_free), std::to_string(r.num_weakly_determined),
                    Fixed(r.fit_rms_mm, 4),
                    r.validation_rms_mm < 0 ? "-"
                    : r.base_observable || r.validation_aligned_rms_mm < 0
                        ? Fixed(r.validation_rms_mm, 4)
                        : Fixed(r.validation_aligned_rms_mm, 4) + " aligned",
                    r.prediction_ratio < 0 ? "-" : Fixed(r.prediction_ratio, 2) + "x",
                    r.start_p_value < 0        ? "-"
                    : r.start_p_value < 1e-300 ? "<1e-300"
                                               : io::FormatPrintf("%.2g", r.start_p_value),
                    std::to_string(r.num_warnings), Fixed(r.time_s, 3), arms[k].out_dir});
  }
  std::vector<size_t> width(rows[0].size(), 0);
  for (const auto& row : rows) {
    for (size_t c = 0; c + 1 < row.size(); ++c) width[c] = std::max(width[c], row[c].size());
  }
  std::ostringstream out;
  for (const auto& row : rows) {
    for (size_t c = 0; c < row.size(); ++c) {
      out << row[c];
      if (c + 1 < row.size()) out << std::string(width[c] - row[c].size() + 2, ' ');
    }
    out << "\n";
  }
  out << arms.size() << (arms.size() == 1 ? " arm: " : " arms: ") << arms.size() - failed << " ok, "
      << failed << " failed; " << Fixed(wall_s, 2) << " s wall, " << Fixed(cpu, 2)
      << " s summed over the jobs\n";
  return out.str();
}

std::string BatchSummaryCsv(const std::vector<ArmJob>& arms,
                            const std::vector<ArmJobResult>& results) {
  std::string csv =
      "name,status,poses,rank,free,fit_rms_mm,validation_rms_mm,"
      "validation_aligned_rms_mm,warnings,time_s,out_dir,error,weakly_determined,"
      "prediction_ratio,start_p_value\n";
  for (size_t k = 0; k < arms.size(); ++k) {
    const ArmJobResult& r = results[k];
    std::vector<std::string> f = {io::CsvField(arms[k].name), r.ok ? "ok" : "failed"};
    if (r.ok) {
      f.insert(
          f.end(),
          {std::to_string(r.num_poses), std::to_string(r.rank), std::to_string(r.num_free),
           Fixed(r.fit_rms_mm, 6), r.validation_rms_mm < 0 ? "" : Fixed(r.validation_rms_mm, 6),
           r.validation_aligned_rms_mm < 0 ? "" : Fixed(r.validation_aligned_rms_mm, 6),
           std::to_string(r.num_warnings)});
    } else {
      f.insert(f.end(), 7, "");
    }
    f.insert(f.end(), {Fixed(r.time_s, 4), io::CsvField(arms[k].out_dir), io::CsvField(r.error)});
    if (r.ok) {
      f.insert(f.end(), {std::to_string(r.num_weakly_determined),
                         r.prediction_ratio < 0 ? "" : Fixed(r.prediction_ratio, 4),
                         r.start_p_value < 0 ? "" : io::FormatPrintf("%.4g", r.start_p_value)});
    } else {
      f.insert(f.end(), 3, "");
    }
    for (size_t c = 0; c < f.size(); ++c) csv += (c ? "," : "") + f[c];
    csv += "\n";
  }
  return csv;
}

}  // namespace armcal::app
