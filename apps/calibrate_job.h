// One arm's calibration as the armcal_calibrate program runs it: read the
// model, poses, validation and artifacts, calibrate, evaluate, and write
// calibrated_model.yaml, report.json and report.html (all or none). Shared by
// the single-arm command line and --batch, whose arms are independent jobs.
#pragma once

#include <iosfwd>
#include <string>
#include <vector>

#include "armcal/calib/calibrator.h"

namespace armcal::app {

struct ArmJob {
  std::string name;                  // shown in the batch summary
  std::string model;                 // nominal model YAML
  std::string poses;                 // identification poses CSV
  std::string validation;            // optional
  std::string artifacts;             // optional
  std::string validation_artifacts;  // optional: lengths between validation seats
  std::string out_dir;
  int manifest_line = 0;  // 0 outside a batch
};

/// The files a job reads (its empty optional names included) and the three
/// it writes in out_dir.
std::vector<std::string> ArmJobInputs(const ArmJob& job);
std::vector<std::string> ArmJobOutputs(const ArmJob& job);

/// What a job did, for the batch summary.
struct ArmJobResult {
  bool ok = false;
  std::string error;  // when !ok: one line, file:line:column where known
  int num_poses = 0;
  int rank = 0, num_parameters = 0, num_free = 0;
  double fit_rms_mm = 0.0;
  double validation_rms_mm = -1.0;          // < 0: no validation
  double validation_aligned_rms_mm = -1.0;  // after a best-fit rigid alignment
  bool base_observable = true;              // false: seat touches only (compare aligned)
  int num_weakly_determined = 0;            // identifiability.weakly_determined
  double prediction_ratio = -1.0;           // validation.prediction.ratio; < 0: none
  double start_p_value = -1.0;              // fit.start_test.p_value; < 0: not tested (priors)
  int num_warnings = 0;
  double time_s = 0.0;
  std::vector<StageTime> stages;  // reading, calibration stages, reports, writing
};

/// Runs one job; throws InputError (or another std::exception) on failure,
/// leaving no output. With `console`, the summary table and warnings are
/// printed there (warnings only when `quiet`).
ArmJobResult RunArmJob(const ArmJob& job, const CalibrationOptions& options, std::ostream* console,
                       bool quiet);

/// Reads a batch manifest: CSV with a header naming model, poses, out_dir
/// and optionally name, validation, artifacts, validation_artifacts; relative
/// paths are taken from
/// the manifest's folder. Throws InputError naming file:line:column.
std::vector<ArmJob> LoadBatchManifest(const std::string& path);

/// Runs the jobs on `jobs` threads (each calibration on
/// options.solver.num_threads threads); a failing job is recorded and does not stop the others.
/// Results are in manifest order.
std::vector<ArmJobResult> RunBatch(const std::vector<ArmJob>& arms,
                                   const CalibrationOptions& options, int jobs);

/// The summary table of a batch (one row per arm, then the totals).
std::string BatchSummaryTable(const std::vector<ArmJob>& arms,
                              const std::vector<ArmJobResult>& results, double wall_s);

/// The same as CSV (name,status,poses,rank,free,fit_rms_mm,validation_rms_mm,
/// validation_aligned_rms_mm,warnings,time_s,out_dir,error,weakly_determined,
/// prediction_ratio,start_p_value; the last three came later and are
/// appended, so that the earlier columns keep their places).
std::string BatchSummaryCsv(const std::vector<ArmJob>& arms,
                            const std::vector<ArmJobResult>& results);

}  // namespace armcal::app
