// armcal_calibrate: identify an arm's structural parameters from poses, or
// many arms at once (--batch).
#include <gflags/gflags.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>

#include "app_common.h"
#include "armcal/calib/calibrator.h"
#include "armcal/io/atomic_file.h"
#include "armcal/io/input_error.h"
#include "armcal/kinematics/parameters.h"
#include "calibrate_job.h"

DEFINE_string(model, "", "Nominal model YAML; also the starting point of the solve.");
DEFINE_string(poses, "",
              "Identification poses CSV: q1..qN in deg, and x,y,z in mm "
              "(reference points) or seat (seat touches), optional id, sigma "
              "or sx,sy,sz.");
DEFINE_string(validation, "",
              "Optional held-out poses in the --poses format: reference points (x,y,z), "
              "evaluated before and after, as given and after a best-fit rigid alignment, and "
              "checked against the calibration's predicted uncertainty (report.json "
              "validation.prediction); seat touches, each seat's SPAT before and after and their "
              "spread against its prediction (validation.spat).");
DEFINE_string(artifacts, "",
              "Optional artifact YAML: calibrated lengths between seats "
              "(lengths: [{from, to, length_mm, sigma_mm}]).");
DEFINE_string(validation_artifacts, "",
              "Optional artifact YAML of calibrated lengths between the --validation file's "
              "seats (a ball bar the calibration did not see): each length's error before and "
              "after, against its prediction (report.json validation.lengths).");
DEFINE_bool(estimate_base_frame, false,
            "The reference points are in an instrument's own frame "
            "(laser tracker): estimate the rigid transform base_* from the "
            "arm's base frame, "
            "starting from a closed-form fit.");
DEFINE_string(out_dir, "",
              "Output directory (created): calibrated_model.yaml, "
              "report.json, report.html.");
DEFINE_string(fix, "",
              "Comma-separated parameters to hold at their model value, on top "
              "of the model's fixed: list (overrides the automatic choice).");
DEFINE_string(free, "",
              "Comma-separated parameters to keep free: preferred when one of "
              "a coupled set must be held; probe_x, probe_y become parameters.");
DEFINE_double(near_parallel_deg, 3.0,
              "Consecutive joint axes closer than this to parallel (deg), where no beta "
              "describes their tilt, are named with the advice to add beta (Hayati) to the "
              "link of their twist (dh: link i, mdh: row i + 1), and calibrated again with it "
              "to say whether the data show the tilt (an F test); 0 turns it off.");
DEFINE_double(sigma_inflation_limit, 1000.0,
              "A free parameter of the arm without a prior whose σ is more than this many times "
              "the σ it would have if the other parameters were known is named as weakly "
              "determined (the data fix a combination of it with others, not its value); 0 turns "
              "it off.");
DEFINE_double(large_correction_mm, 10.0,
              "A length of the arm (d, a, l, probe offset) that the calibration moves further "
              "than this (mm) from the model given, and by more than 3σ, is named in a warning "
              "(large_corrections): the poses and the model then describe different arms more "
              "often than not; 0 turns it off.");
DEFINE_double(large_correction_deg, 5.0,
              "The same for an angle (theta, alpha, beta; deg); 0 turns it off.");
DEFINE_double(rank_threshold, 1e-8,
              "Relative singular-value threshold of the rank "
              "decision on the column-scaled Jacobian (σ_i ≤ t·σ_1 counts as zero).");
DEFINE_bool(hold_unexcited, false,
            "Hold the parameters the poses do not excite (and say "
            "so in the report) instead of refusing the data.");
DEFINE_double(prior_length_mm, 0.0,
              "Prior: 1-σ tolerance (mm) of every d, a and l (and probe_x, "
              "probe_y when freed) around the model's values; sets or "
              "replaces the model's prior.length_mm. 0 = the model's.");
DEFINE_double(prior_angle_deg, 0.0,
              "Prior: 1-σ tolerance (deg) of every theta, alpha and beta around the "
              "model's values; sets or replaces the model's prior.angle_deg. "
              "0 = the model's.");
DEFINE_bool(prior, true,
            "Use the model file's prior: block (maximum a posteriori "
            "calibration). --noprior ignores it (--prior_length_mm and "
            "--prior_angle_deg still apply).");
DEFINE_double(noise_mm, 0.0,
              "Known measurement σ (mm, 1e-6 to 1e6) for rows without sigma columns; "
              "0 = unknown, estimated from the residuals.");
DEFINE_bool(sigma_by_kind, true,
            "With the noise unknown and no sigma columns: estimate the σ of the reference "
            "points and that of the seat touches each from its own residuals, and weigh each "
            "kind, against the other and against the lengths' sigma_mm, by it "
            "(fit.sigma_points_mm, fit.sigma_seat_touches_mm). --nosigma_by_kind: one σ for "
            "every row.");
DEFINE_int32(max_iterations, 200,
             "Levenberg–Marquardt iterations per solve pass (ceres::Solve's "
             "max_num_iterations).");
DEFINE_int32(num_threads, 0,
             "Threads of each calibration (Ceres's solve and every evaluation "
             "of the analyses and covariance); 0 = one per core (with --batch: "
             "the cores shared among the --jobs). The same count gives the "
             "same results bit for bit; different counts agree to rounding "
             "(Ceres sums per-thread partial sums), about 1e-12 relative.");
DEFINE_string(batch, "",
              "Calibrate many arms: a CSV manifest with a header naming model, "
              "poses, out_dir and optionally name, validation, artifacts, "
              "validation_artifacts (one arm per row; relative paths from the manifest's "
              "folder). Replaces --model, --poses, --validation, --artifacts, "
              "--validation_artifacts and --out_dir; every other flag applies to each arm.");
DEFINE_int32(jobs, 1,
             "With --batch: arms calibrated in parallel (independent jobs; each "
             "uses --num_threads threads).");
DEFINE_string(batch_summary, "",
              "With --batch: also write the summary table as CSV to this "
              "file.");
DEFINE_bool(timings, false,
            "Print the wall time of each stage (reading, the calibration's "
            "analyses, solve and covariance, evaluation, reports, writing) to stderr.");
DEFINE_bool(quiet, false, "Do not print the console summary.");
DEFINE_string(loss, "none", "Robust loss per pose: none (least squares), huber or cauchy.");
DEFINE_double(loss_scale_mm, 0.0,
              "Scale a of the loss (mm); 0 = automatic: 2 × the robust σ "
              "of the pose residual norms, re-estimated after each solve (cauchy with "
              "fewer than 4 residuals per free parameter: under huber first; "
              "docs/ROBUSTNESS.md).");
DEFINE_double(outlier_sigma, 4.0,
              "A pose whose residual norm, studentised by its own leverage, exceeds this many "
              "robust σ is listed as an outlier (clean Gaussian data: 0.1 % of poses at 4); "
              "σ̂ and the χ² test leave the listed poses out, corrected for the clean ones "
              "they take (fit.trim_consistency).");
DEFINE_bool(reject_outliers, false,
            "Drop the outliers and solve again (without a loss in rounds, "
            "the worst first: those above half the largest normalised "
            "residual; with a loss all at once).");
DEFINE_string(covariance, "dense_qr",
              "Covariance method: dense_qr (QR of the scaled "
              "Jacobian) or ceres_dense_svd (ceres::Covariance, DENSE_SVD).");
DEFINE_bool(auto_mask, true,
            "Hold one parameter of each structural coupling. "
            "--noauto_mask solves the rank-deficient problem as it is; the "
            "covariance then "
            "fails and the report says why.");

namespace {

constexpr char kUsage[] =
    "armcal_calibrate: identify the DH parameters of an arm from measured "
    "poses.\n\n"
    "  armcal_calibrate --model=config/gao2016_nominal.yaml \\\n"
    "      --poses=datasets/gao2016_sim/ident_50.csv \\\n"
    "      --validation=datasets/gao2016_sim/valid_200.csv --out_dir=out\n"
    "  armcal_calibrate --batch=arms.csv --jobs=2      # many arms, one row "
    "each\n\n"
    "Finds which parameters the data cannot determine (couplings such as\n"
    "Δa6 = ±l·Δθ6), holds one of each coupled set, solves by "
    "Levenberg–Marquardt\n(Ceres Solver), "
    "and writes calibrated_model.yaml, report.json and report.html to "
    "--out_dir.\n"
    "On any error nothing is written and the exit status is 1 (in a batch: "
    "the\n"
    "failing arm writes nothing, the others complete, the exit status is 1).";

constexpr char kProgram[] = "armcal_calibrate";

armcal::CalibrationOptions OptionsFromFlags() {
  armcal::CalibrationOptions options;
  options.fix = armcal::app::SplitList(FLAGS_fix);
  options.free = armcal::app::SplitList(FLAGS_free);
  options.rank_threshold = FLAGS_rank_threshold;
  options.near_parallel_deg = FLAGS_near_parallel_deg;
  options.sigma_inflation_limit = FLAGS_sigma_inflation_limit;
  options.large_correction_mm = FLAGS_large_correction_mm;
  options.large_correction_deg = FLAGS_large_correction_deg;
  options.hold_unexcited = FLAGS_hold_unexcited;
  options.noise_mm = FLAGS_noise_mm;
  options.sigma_by_kind = FLAGS_sigma_by_kind;
  options.use_model_prior = FLAGS_prior;
  options.prior_length_mm =
      armcal::app::PriorSigmaFlag("prior_length_mm", FLAGS_prior_length_mm, "mm");
  options.prior_angle_rad = armcal::DegToRad(
      armcal::app::PriorSigmaFlag("prior_angle_deg", FLAGS_prior_angle_deg, "deg"));
  options.solver.max_num_iterations = FLAGS_max_iterations;
  options.solver.num_threads =
      armcal::app::ThreadsFlag(FLAGS_num_threads, FLAGS_batch.empty() ? 1 : FLAGS_jobs);
  options.auto_mask = FLAGS_auto_mask;
  options.estimate_base_frame = FLAGS_estimate_base_frame;
  if (FLAGS_loss == "none") {
    options.loss = armcal::LossType::kNone;
  } else if (FLAGS_loss == "huber") {
    options.loss = armcal::LossType::kHuber;
  } else if (FLAGS_loss == "cauchy") {
    options.loss = armcal::LossType::kCauchy;
  } else {
    throw armcal::InputError("",
                             "--loss must be none, huber or cauchy, got \"" + FLAGS_loss + "\"");
  }
  options.loss_scale_mm = FLAGS_loss_scale_mm;
  options.outlier_sigma = FLAGS_outlier_sigma;
  options.reject_outliers = FLAGS_reject_outliers;
  if (FLAGS_covariance == "dense_qr") {
    options.covariance_method = armcal::CovarianceMethod::kDenseQr;
  } else if (FLAGS_covariance == "ceres_dense_svd") {
    options.covariance_method = armcal::CovarianceMethod::kCeresDenseSvd;
  } else {
    throw armcal::InputError(
        "", "--covariance must be dense_qr or ceres_dense_svd, got \"" + FLAGS_covariance + "\"");
  }
  std::string why;
  if (!options.IsValid(&why)) armcal::app::ThrowInvalidOptions(why);
  return options;
}

void PrintTimings(const std::vector<armcal::StageTime>& stages, double total_s) {
  for (const armcal::StageTime& s : stages) {
    std::fprintf(stderr, "armcal_calibrate: timing: %-34s %9.4f s\n", s.stage.c_str(), s.time_s);
  }
  std::fprintf(stderr, "armcal_calibrate: timing: %-34s %9.4f s\n", "total", total_s);
}

int RunBatchMode(const armcal::CalibrationOptions& options) {
  for (const auto& [name, value] :
       {std::pair<const char*, const std::string&>{"model", FLAGS_model},
        {"poses", FLAGS_poses},
        {"validation", FLAGS_validation},
        {"artifacts", FLAGS_artifacts},
        {"validation_artifacts", FLAGS_validation_artifacts},
        {"out_dir", FLAGS_out_dir}}) {
    if (!value.empty()) {
      throw armcal::InputError("", std::string("--") + name +
                                       " cannot be combined with --batch (the manifest names "
                                       "each arm's files)");
    }
  }
  if (FLAGS_jobs < 1 || FLAGS_jobs > 256) {
    throw armcal::InputError("", "--jobs must be 1 to 256, got " + std::to_string(FLAGS_jobs));
  }
  const std::vector<armcal::app::ArmJob> arms = armcal::app::LoadBatchManifest(FLAGS_batch);
  // Before any arm runs: no arm's files, and not the summary, may be a file
  // that the batch reads (one arm's report.json another's poses, say). An
  // arm that would write over its own input fails alone, as any failing arm
  // (RunArmJob refuses it), and writes nothing.
  std::vector<std::string> inputs = {FLAGS_batch};
  std::vector<std::string> outputs = {FLAGS_batch_summary};
  for (const armcal::app::ArmJob& arm : arms) {
    const std::vector<std::string> arm_inputs = armcal::app::ArmJobInputs(arm);
    const std::vector<std::string> arm_outputs = armcal::app::ArmJobOutputs(arm);
    inputs.insert(inputs.end(), arm_inputs.begin(), arm_inputs.end());
    if (!armcal::io::FindOutputThatIsAnInput(arm_outputs, arm_inputs)) {
      outputs.insert(outputs.end(), arm_outputs.begin(), arm_outputs.end());
    }
  }
  armcal::io::RefuseToOverwriteInputs(outputs, inputs);
  // The summary is written after the arms, over whatever is there: not
  // over a file an arm writes (it need not exist yet).
  for (const armcal::app::ArmJob& arm : arms) {
    for (const std::string& output : armcal::app::ArmJobOutputs(arm)) {
      if (!FLAGS_batch_summary.empty() && armcal::io::SameOutputPath(FLAGS_batch_summary, output)) {
        throw armcal::InputError(FLAGS_batch_summary,
                                 "named for two outputs (also as " + output + ", which arm " +
                                     arm.name + " writes): give the summary its own file");
      }
    }
  }
  // A summary that cannot be written (its folder missing, say) fails at
  // once rather than after the batch.
  armcal::io::CheckOutputsCanBeWritten({FLAGS_batch_summary});
  const auto start = std::chrono::steady_clock::now();
  const std::vector<armcal::app::ArmJobResult> results =
      armcal::app::RunBatch(arms, options, FLAGS_jobs);
  const double wall =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  // Flushed first: a summary at /dev/stdout follows the table.
  std::cout << armcal::app::BatchSummaryTable(arms, results, wall) << std::flush;
  if (!FLAGS_batch_summary.empty()) {
    armcal::io::WriteFileAtomically(FLAGS_batch_summary,
                                    armcal::app::BatchSummaryCsv(arms, results));
  }
  if (FLAGS_timings) {
    for (size_t k = 0; k < arms.size(); ++k) {
      std::fprintf(stderr, "armcal_calibrate: timing: arm %s\n", arms[k].name.c_str());
      PrintTimings(results[k].stages, results[k].time_s);
    }
  }
  for (const armcal::app::ArmJobResult& r : results) {
    if (!r.ok) return 1;
  }
  return 0;
}

int Run() {
  const armcal::CalibrationOptions options = OptionsFromFlags();
  if (!FLAGS_batch.empty()) return RunBatchMode(options);
  if (!FLAGS_batch_summary.empty() || FLAGS_jobs != 1) {
    throw armcal::InputError("", "--jobs and --batch_summary need --batch");
  }
  armcal::app::RequireFlag("model", FLAGS_model);
  armcal::app::RequireFlag("poses", FLAGS_poses);
  armcal::app::RequireFlag("out_dir", FLAGS_out_dir);
  armcal::app::ArmJob job;
  job.model = FLAGS_model;
  job.poses = FLAGS_poses;
  job.validation = FLAGS_validation;
  job.artifacts = FLAGS_artifacts;
  job.validation_artifacts = FLAGS_validation_artifacts;
  job.out_dir = FLAGS_out_dir;
  const armcal::app::ArmJobResult result =
      armcal::app::RunArmJob(job, options, &std::cout, FLAGS_quiet);
  if (FLAGS_timings) PrintTimings(result.stages, result.time_s);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return armcal::app::RunMain(kProgram, kUsage, __FILE__, argc, argv, Run);
}
