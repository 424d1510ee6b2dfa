#include "calibrate_job.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <map>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>

#include "app_common.h"
#include "armcal/eval/evaluation.h"
#include "armcal/io/artifacts.h"
#include "armcal/io/atomic_file.h"
#include "armcal/io/input_error.h"
#include "armcal/io/model_io.h"
#include "armcal/io/number_format.h"
#include "armcal/io/pose_csv.h"
#include "armcal/io/text_table.h"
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

std::vector<std::string> ArmJobInputs(const ArmJob& job) {
  return {job.model, job.poses, job.validation, job.artifacts, job.validation_artifacts};
}

std::vector<std::string> ArmJobOutputs(const ArmJob& job) {
  return {job.out_dir + "/calibrated_model.yaml", job.out_dir + "/report.json",
          job.out_dir + "/report.html"};
}

namespace {

// An out_dir that cannot take the files (a file, a report.json that is a
// folder, a new one where no folder can be made) fails before the
// calibration, not after it; a new one is created only once the files are
// ready.
void CheckOutDir(const ArmJob& job, const std::vector<std::string>& output_files) {
  io::RefuseToOverwriteInputs(output_files, ArmJobInputs(job));
  std::error_code exists_error;
  if (std::filesystem::exists(job.out_dir, exists_error)) {
    io::CreateDirectories(job.out_dir);
    io::CheckOutputsCanBeWritten(output_files);
  } else {
    io::CheckDirectoryCanBeCreated(job.out_dir);
  }
}

struct JobInputs {
  ArmModel nominal;
  Observations data, validation;
  std::vector<std::string> warnings;  // the readers'
};

JobInputs LoadJobInputs(const ArmJob& job) {
  JobInputs in;
  in.nominal = io::LoadModel(job.model, &in.warnings);
  const int num_joints = in.nominal.num_joints();
  in.data = io::LoadPoses(job.poses, num_joints, &in.warnings);
  if (!job.artifacts.empty()) {
    const std::set<std::string> seats = TouchedSeats(in.data.seat_touches);
    in.data.lengths = io::LoadArtifacts(job.artifacts, &seats, &in.warnings);
  }
  if (!job.validation.empty()) {
    in.validation = io::LoadPoses(job.validation, num_joints, &in.warnings);
    WarnIfValidationSharesPoses(job, in.data, in.validation, &in.warnings);
  }
  if (!job.validation_artifacts.empty()) {
    if (in.validation.seat_touches.empty()) {
      throw InputError(job.validation_artifacts,
                       "validation lengths are between validation seats: --validation needs "
                       "seat touches");
    }
    const std::set<std::string> seats = TouchedSeats(in.validation.seat_touches);
    in.validation.lengths = io::LoadArtifacts(job.validation_artifacts, &seats, &in.warnings);
  }
  return in;
}

// The batch summary's figures of a finished job (all but its times).
void SummarizeJob(const JobInputs& in, const report::CalibrationReport& report,
                  ArmJobResult* outcome) {
  const CalibrationResult& result = *report.result;
  const Evaluation& evaluation = report.evaluation;
  outcome->ok = true;
  outcome->num_poses = in.data.num_poses();
  outcome->rank = result.identifiability.rank;
  outcome->num_parameters = result.identifiability.num_parameters;
  outcome->num_free = result.identifiability.num_free;
  outcome->fit_rms_mm = result.fit.rms_mm;
  if (!in.validation.points.empty()) {
    outcome->validation_rms_mm = Rms(evaluation.validation_errors_after);
    if (!evaluation.validation_errors_aligned_after.empty()) {
      outcome->validation_aligned_rms_mm = Rms(evaluation.validation_errors_aligned_after);
    }
    // Seat touches alone do not fix the arm's base placement: only the
    // aligned error says how good the calibration is.
    outcome->base_observable = !in.data.points.empty();
    if (evaluation.validation_prediction) {
      outcome->prediction_ratio = evaluation.validation_prediction->ratio;
    }
  }
  // Validation by seat touches alone: their spread's ratio.
  if (in.validation.points.empty() && evaluation.validation_spat_prediction) {
    outcome->prediction_ratio = evaluation.validation_spat_prediction->ratio;
  }
  if (result.fit.start_tested) outcome->start_p_value = result.fit.start_p_value;
  outcome->num_weakly_determined =
      static_cast<int>(result.identifiability.weakly_determined.size());
  outcome->num_warnings = static_cast<int>(report::AllWarnings(report).size());
}

// The job's stages with the calibration's own in place of its single entry.
std::vector<StageTime> WithCalibrationStages(const std::vector<StageTime>& job_stages,
                                             const std::vector<StageTime>& calibration_stages) {
  std::vector<StageTime> stages;
  for (const StageTime& s : job_stages) {
    if (s.stage != "calibrate") {
      stages.push_back(s);
      continue;
    }
    for (const StageTime& c : calibration_stages) stages.push_back({"  " + c.stage, c.time_s});
  }
  return stages;
}

}  // namespace

ArmJobResult RunArmJob(const ArmJob& job, const CalibrationOptions& options, std::ostream* console,
                       bool quiet) {
  const Clock::time_point start = Clock::now();
  ArmJobResult outcome;
  StageClock clock(&outcome.stages);
  const std::vector<std::string> output_files = ArmJobOutputs(job);
  const std::string& model_out = output_files[0];
  const std::string& json_out = output_files[1];
  const std::string& html_out = output_files[2];
  CheckOutDir(job, output_files);
  const JobInputs in = LoadJobInputs(job);
  clock.Mark("read inputs");

  std::string error;
  const std::optional<CalibrationResult> result =
      Calibrate(in.nominal, in.nominal, in.data, options, &error);
  // A flag's mistake (--fix naming no parameter) is not the poses file's.
  if (!result) throw InputError(error.rfind("--", 0) == 0 ? "" : job.poses, error);
  clock.Mark("calibrate");

  report::CalibrationReport report;
  report.nominal = &in.nominal;
  report.result = &*result;
  report.model_path = job.model;
  report.poses_path = job.poses;
  report.validation_path = job.validation;
  report.input_warnings = in.warnings;
  // The readers' data are valid observations: a failure here is the
  // validation's (a model whose joints differ is refused when read).
  std::optional<Evaluation> evaluation =
      Evaluate(in.nominal, *result, in.data, in.validation,
               {options.noise_mm, options.solver.num_threads}, &error);
  if (!evaluation) throw InputError(job.validation, error);
  report.evaluation = std::move(*evaluation);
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
  SummarizeJob(in, report, &outcome);
  outcome.stages = WithCalibrationStages(outcome.stages, result->summary.stages);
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
                      io::FormatPrintf("%.3f", r.time_s), r.error});
      continue;
    }
    rows.push_back(
        {arms[k].name, "ok", std::to_string(r.num_poses),
         std::to_string(r.rank) + "/" + std::to_string(r.num_parameters),
         std::to_string(r.num_free), std::to_string(r.num_weakly_determined),
         io::FormatPrintf("%.4f", r.fit_rms_mm),
         r.validation_rms_mm < 0 ? "-"
         : r.base_observable || r.validation_aligned_rms_mm < 0
             ? io::FormatPrintf("%.4f", r.validation_rms_mm)
             : io::FormatPrintf("%.4f", r.validation_aligned_rms_mm) + " aligned",
         r.prediction_ratio < 0 ? "-" : io::FormatPrintf("%.2f", r.prediction_ratio) + "x",
         r.start_p_value < 0        ? "-"
         : r.start_p_value < 1e-300 ? "<1e-300"
                                    : io::FormatPrintf("%.2g", r.start_p_value),
         std::to_string(r.num_warnings), io::FormatPrintf("%.3f", r.time_s), arms[k].out_dir});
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
      << failed << " failed; " << io::FormatPrintf("%.2f", wall_s) << " s wall, "
      << io::FormatPrintf("%.2f", cpu) << " s summed over the jobs\n";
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
           io::FormatPrintf("%.6f", r.fit_rms_mm),
           r.validation_rms_mm < 0 ? "" : io::FormatPrintf("%.6f", r.validation_rms_mm),
           r.validation_aligned_rms_mm < 0 ? ""
                                           : io::FormatPrintf("%.6f", r.validation_aligned_rms_mm),
           std::to_string(r.num_warnings)});
    } else {
      f.insert(f.end(), 7, "");
    }
    f.insert(f.end(), {io::FormatPrintf("%.4f", r.time_s), io::CsvField(arms[k].out_dir),
                       io::CsvField(r.error)});
    if (r.ok) {
      f.insert(f.end(), {std::to_string(r.num_weakly_determined),
                         r.prediction_ratio < 0 ? "" : io::FormatPrintf("%.4f", r.prediction_ratio),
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
