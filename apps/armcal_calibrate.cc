// armcal_calibrate: identify an arm's structural parameters from poses.
#include <gflags/gflags.h>

#include <iostream>

#include "app_common.h"
#include "armcal/calib/calibrator.h"
#include "armcal/eval/error_statistics.h"
#include "armcal/eval/point_uncertainty.h"
#include "armcal/eval/seat_statistics.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/io/artifacts.h"
#include "armcal/io/atomic_file.h"

#include <set>
#include "armcal/io/input_error.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_csv.h"
#include "armcal/report/report.h"
#include "armcal/version.h"

DEFINE_string(model, "", "Nominal model YAML; also the starting point of the solve.");
DEFINE_string(poses, "", "Identification poses CSV: q1..qN in deg, and x,y,z in mm "
              "(reference points) or seat (seat touches), optional id, sigma or sx,sy,sz.");
DEFINE_string(validation, "", "Optional held-out poses CSV, evaluated before and after.");
DEFINE_string(artifacts, "", "Optional artifact YAML: calibrated lengths between seats "
              "(lengths: [{from, to, length_mm, sigma_mm}]).");
DEFINE_bool(estimate_base_frame, false, "The reference points are in an instrument's own frame "
            "(laser tracker): estimate the rigid transform base_* from the arm's base frame, "
            "starting from a closed-form fit.");
DEFINE_string(out_dir, "", "Output directory (created): calibrated_model.yaml, "
              "report.json, report.html.");
DEFINE_string(fix, "", "Comma-separated parameters to hold at their model value, on top "
              "of the model's fixed: list (overrides the automatic choice).");
DEFINE_string(free, "", "Comma-separated parameters to keep free: preferred when one of "
              "a coupled set must be held; probe_x, probe_y become parameters.");
DEFINE_double(rank_threshold, 1e-8, "Relative singular-value threshold of the rank "
              "decision on the column-scaled Jacobian (σ_i ≤ t·σ_1 counts as zero).");
DEFINE_bool(hold_unexcited, false, "Hold the parameters the poses do not excite (and say "
            "so in the report) instead of refusing the data.");
DEFINE_double(noise_mm, 0.0, "Known measurement σ (mm) for rows without sigma columns; "
              "0 = unknown, estimated from the residuals.");
DEFINE_int32(max_iterations, 200, "Levenberg–Marquardt iterations per solve pass.");
DEFINE_int32(num_threads, 1, "Threads for the Jacobian evaluations of the identifiability "
             "analyses and the covariance; the solve runs on one thread, so results are the "
             "same for every thread count.");
DEFINE_bool(quiet, false, "Do not print the console summary.");
DEFINE_string(loss, "none", "Robust loss per pose: none (least squares), huber or cauchy.");
DEFINE_double(loss_scale_mm, 0.0, "Scale a of the loss (mm); 0 = automatic: 2 × the robust σ "
              "of the pose residual norms, re-estimated after each solve.");
DEFINE_double(outlier_sigma, 4.0, "A pose whose residual norm exceeds this many robust σ is "
              "listed as an outlier.");
DEFINE_bool(reject_outliers, false, "Drop the outliers and solve again (one pose per round "
            "without a loss, all at once with one).");
DEFINE_string(covariance, "dense_qr", "Covariance method: dense_qr (QR of the scaled "
              "Jacobian) or ceres_dense_svd (ceres::Covariance, DENSE_SVD).");
DEFINE_bool(auto_mask, true, "Hold one parameter of each structural coupling. "
            "--noauto_mask solves the rank-deficient problem as it is; the covariance then "
            "fails and the report says why.");

namespace {

constexpr char kUsage[] =
    "armcal_calibrate: identify the DH parameters of an arm from measured poses.\n\n"
    "  armcal_calibrate --model=config/gao2016_nominal.yaml \\\n"
    "      --poses=datasets/gao2016_sim/ident_50.csv \\\n"
    "      --validation=datasets/gao2016_sim/valid_200.csv --out_dir=out\n\n"
    "Finds which parameters the data cannot determine (couplings such as\n"
    "Δa6 = ±l·Δθ6), holds one of each coupled set, solves by Levenberg–Marquardt,\n"
    "and writes calibrated_model.yaml, report.json and report.html to --out_dir.\n"
    "On any error nothing is written and the exit status is 1.";

constexpr char kProgram[] = "armcal_calibrate";

int Run() {
  armcal::app::RequireFlag("model", FLAGS_model);
  armcal::app::RequireFlag("poses", FLAGS_poses);
  armcal::app::RequireFlag("out_dir", FLAGS_out_dir);
  const std::string model_out = FLAGS_out_dir + "/calibrated_model.yaml";
  const std::string json_out = FLAGS_out_dir + "/report.json";
  const std::string html_out = FLAGS_out_dir + "/report.html";
  for (const std::string& input : {FLAGS_model, FLAGS_poses, FLAGS_validation, FLAGS_artifacts}) {
    for (const std::string& output : {model_out, json_out, html_out}) {
      if (!input.empty() && armcal::io::SameFile(input, output)) {
        throw armcal::InputError(output, "refusing to overwrite the input file " + input);
      }
    }
  }

  std::vector<std::string> input_warnings;
  const armcal::ArmModel nominal = armcal::io::LoadModel(FLAGS_model, &input_warnings);
  armcal::Observations data =
      armcal::io::LoadPoses(FLAGS_poses, nominal.num_joints(), &input_warnings);
  if (!FLAGS_artifacts.empty()) {
    std::set<std::string> seats;
    for (const armcal::SeatTouch& t : data.seat_touches) seats.insert(t.seat);
    data.lengths = armcal::io::LoadArtifacts(FLAGS_artifacts, &seats, &input_warnings);
  }
  armcal::Observations validation;
  if (!FLAGS_validation.empty()) {
    validation = armcal::io::LoadPoses(FLAGS_validation, nominal.num_joints(), &input_warnings);
    if (validation.points.empty()) {
      throw armcal::InputError(FLAGS_validation, "validation needs reference points (x,y,z)");
    }
  }

  armcal::CalibrationOptions options;
  options.fix = armcal::app::SplitList(FLAGS_fix);
  options.free = armcal::app::SplitList(FLAGS_free);
  options.rank_threshold = FLAGS_rank_threshold;
  options.hold_unexcited = FLAGS_hold_unexcited;
  options.noise_mm = FLAGS_noise_mm;
  options.max_iterations = FLAGS_max_iterations;
  options.num_threads = FLAGS_num_threads;
  options.auto_mask = FLAGS_auto_mask;
  options.estimate_base_frame = FLAGS_estimate_base_frame;
  if (FLAGS_loss == "none") {
    options.loss = armcal::LossType::kNone;
  } else if (FLAGS_loss == "huber") {
    options.loss = armcal::LossType::kHuber;
  } else if (FLAGS_loss == "cauchy") {
    options.loss = armcal::LossType::kCauchy;
  } else {
    throw armcal::InputError("", "--loss must be none, huber or cauchy, got \"" + FLAGS_loss + "\"");
  }
  options.loss_scale_mm = FLAGS_loss_scale_mm;
  options.outlier_sigma = FLAGS_outlier_sigma;
  options.reject_outliers = FLAGS_reject_outliers;
  if (FLAGS_covariance == "dense_qr") {
    options.covariance_method = armcal::CovarianceMethod::kDenseQr;
  } else if (FLAGS_covariance == "ceres_dense_svd") {
    options.covariance_method = armcal::CovarianceMethod::kCeresDenseSvd;
  } else {
    throw armcal::InputError("", "--covariance must be dense_qr or ceres_dense_svd, got \"" +
                                     FLAGS_covariance + "\"");
  }
  std::string error;
  const std::optional<armcal::CalibrationResult> result =
      armcal::Calibrate(nominal, nominal, data, options, &error);
  if (!result) throw armcal::InputError(FLAGS_poses, error);

  armcal::report::CalibrationReport report;
  report.nominal = &nominal;
  report.result = &*result;
  report.model_path = FLAGS_model;
  report.poses_path = FLAGS_poses;
  report.validation_path = FLAGS_validation;
  report.input_warnings = input_warnings;
  report.identification_errors_before = armcal::PositionErrors(nominal, data.points);
  report.identification_errors_after = armcal::PositionErrors(result->model, data.points);
  report.identification_before =
      armcal::ComputeErrorStatistics(report.identification_errors_before);
  report.identification_after =
      armcal::ComputeErrorStatistics(report.identification_errors_after);
  if (!data.seat_touches.empty()) {
    report.spat_before = armcal::ComputeSpat(nominal, data.seat_touches);
    report.spat_after = armcal::ComputeSpat(result->model, data.seat_touches);
  }
  if (!data.lengths.empty()) {
    report.lengths_before = armcal::ComputeLengthErrors(nominal, data.seat_touches, data.lengths);
    report.lengths_after =
        armcal::ComputeLengthErrors(result->model, data.seat_touches, data.lengths);
  }
  if (result->base_frame) {
    // Reference points are in the instrument's frame: before uses the
    // closed-form frame of the nominal model, after the calibrated one.
    const armcal::BaseFrame start = armcal::FitBaseFrame(nominal, data.points);
    auto framed = [](const armcal::ArmModel& model, const armcal::BaseFrame& frame,
                     const std::vector<armcal::ReferencePoint>& points) {
      std::vector<Eigen::Vector3d> errors;
      for (const armcal::ReferencePoint& p : points) {
        errors.push_back(frame.ToInstrument(armcal::ProbePosition(model, p.joints_rad.data())) -
                         p.position_mm);
      }
      return errors;
    };
    report.identification_errors_before = framed(nominal, start, data.points);
    report.identification_errors_after = framed(result->model, *result->base_frame, data.points);
    report.identification_before =
        armcal::ComputeErrorStatistics(report.identification_errors_before);
    report.identification_after = armcal::ComputeErrorStatistics(report.identification_errors_after);
    if (!FLAGS_validation.empty()) {
      report.validation_errors_before = framed(nominal, start, validation.points);
      report.validation_errors_after = framed(result->model, *result->base_frame, validation.points);
    }
  } else if (!FLAGS_validation.empty()) {
    report.validation_errors_before = armcal::PositionErrors(nominal, validation.points);
    report.validation_errors_after = armcal::PositionErrors(result->model, validation.points);
  }
  if (!FLAGS_validation.empty()) {
    report.validation_after_aligned = armcal::ComputeErrorStatistics(
        armcal::AlignedPositionErrors(result->model, validation.points));
    report.validation_before = armcal::ComputeErrorStatistics(report.validation_errors_before);
    report.validation_after = armcal::ComputeErrorStatistics(report.validation_errors_after);
  }
  if (!data.points.empty() || !FLAGS_validation.empty()) {
    report.point_uncertainty = armcal::PredictPointUncertainty(
        *result, FLAGS_validation.empty() ? data.points : validation.points);
  }

  armcal::io::CreateDirectories(FLAGS_out_dir);
  armcal::io::AtomicOutputSet outputs;
  outputs.Add(model_out, armcal::io::ModelToYaml(
                             result->model, std::string("calibrated by armcal_calibrate ") +
                                                armcal::kVersion + " from " + FLAGS_poses));
  outputs.Add(json_out, armcal::report::JsonReport(report));
  outputs.Add(html_out, armcal::report::HtmlReport(report));
  outputs.Commit();
  if (!FLAGS_quiet) std::cout << armcal::report::ConsoleReport(report);
  else armcal::app::PrintWarnings(kProgram, armcal::report::AllWarnings(report));
  std::cout << "wrote " << model_out << ", " << json_out << ", " << html_out << "\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return armcal::app::RunMain(kProgram, kUsage, __FILE__, argc, argv, Run);
}
