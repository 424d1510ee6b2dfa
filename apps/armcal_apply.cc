// armcal_apply: joint readings to compensated probe coordinates, streamed.
#include <gflags/gflags.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>

#include "app_common.h"
#include "armcal/io/atomic_file.h"
#include "armcal/io/input_error.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_stream.h"

DEFINE_string(model, "", "Model YAML (usually a calibrated_model.yaml).");
DEFINE_string(in, "-",
              "CSV with columns q1..qN in deg ('-' = stdin); other columns are "
              "kept.");
DEFINE_string(out, "-",
              "CSV to write ('-' = stdout): the input columns, then x,y,z in mm "
              "(and sx,sy,sz with --with_sigma).");
DEFINE_int32(decimals, 6,
             "Decimals of the written coordinates (mm), trailing zeros "
             "dropped.");
DEFINE_bool(with_sigma, false,
            "Append sx,sy,sz: the 1-σ uncertainty (mm) of each point "
            "propagated from the covariance that armcal_calibrate writes into "
            "calibrated_model.yaml.");
DEFINE_int32(num_threads, 0,
             "Threads of the --with_sigma uncertainties; 0 = one per core. The "
             "same file on any number.");
DEFINE_bool(skip_bad_rows, false,
            "Skip rows that cannot be read (counted and reported at "
            "the end) instead of stopping at the first.");
DEFINE_string(progress, "auto",
              "Progress on stderr: on, off, or auto (on when stderr is a "
              "terminal).");

namespace {

constexpr char kUsage[] =
    "armcal_apply: convert joint readings into probe coordinates with a model.\n\n"
    "  armcal_apply --model=out/calibrated_model.yaml --in=joints.csv --out=points.csv\n"
    "  reader | armcal_apply --model=m.yaml --with_sigma > points.csv\n\n"
    "Streams the input in chunks (constant memory, any file size). Columns other\n"
    "than q1..qN are copied; existing x,y,z (and sx,sy,sz) columns are replaced.\n"
    "A file --out is written to a temporary name and renamed when complete (a\n"
    "device or pipe such as /dev/stdout is written in place); a bad row stops\n"
    "the run (exit 1, no --out file) unless --skip_bad_rows.";
constexpr char kProgram[] = "armcal_apply";

int Run() {
  armcal::app::RequireFlag("model", FLAGS_model);
  armcal::io::RefuseToOverwriteInputs({FLAGS_out}, {FLAGS_in, FLAGS_model});
  if (FLAGS_decimals < 0 || FLAGS_decimals > 15) {
    throw armcal::InputError("",
                             "--decimals must be 0 to 15, got " + std::to_string(FLAGS_decimals));
  }
  if (FLAGS_progress != "on" && FLAGS_progress != "off" && FLAGS_progress != "auto") {
    throw armcal::InputError("",
                             "--progress must be on, off or auto, got \"" + FLAGS_progress + "\"");
  }
  std::vector<std::string> warnings;
  const armcal::ArmModel model = armcal::io::LoadModel(FLAGS_model, &warnings);
  armcal::app::PrintWarnings(kProgram, warnings);
  if (FLAGS_with_sigma && !model.covariance) {
    throw armcal::InputError(FLAGS_model,
                             "--with_sigma needs a model with a covariance, and this one has "
                             "none: use the calibrated_model.yaml written by armcal_calibrate "
                             "(which has one unless the calibration held every parameter of "
                             "the arm)");
  }
  armcal::io::PoseStreamOptions options;
  options.decimals = FLAGS_decimals;
  options.with_sigma = FLAGS_with_sigma;
  options.skip_bad_rows = FLAGS_skip_bad_rows;
  options.num_threads = armcal::app::ThreadsFlag(FLAGS_num_threads);
  const auto start = std::chrono::steady_clock::now();
  const bool progress = FLAGS_progress == "on" || (FLAGS_progress == "auto" && isatty(2));
  if (progress) {
    // The callback outlives this block: it keeps its own copy of `last`.
    options.progress = [last = start](size_t rows) mutable {
      const auto now = std::chrono::steady_clock::now();
      if (now - last < std::chrono::milliseconds(500)) return;
      last = now;
      std::fprintf(stderr, "\r%s: %zu rows", kProgram, rows);
    };
  }
  const armcal::io::PoseStreamSummary summary =
      armcal::io::ConvertPoseStream(model, FLAGS_in, FLAGS_out, options);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (progress) std::fprintf(stderr, "\r%s: %zu rows in %.2f s\n", kProgram, summary.rows, seconds);
  armcal::app::PrintWarnings(kProgram, summary.warnings);
  if (summary.bad_rows) {
    std::fprintf(stderr, "%s: warning: skipped %zu bad row%s (first: %s)\n", kProgram,
                 summary.bad_rows, summary.bad_rows == 1 ? "" : "s", summary.first_bad_row.c_str());
  }
  if (FLAGS_out != "-") {
    std::fprintf(stderr, "%s: wrote %zu rows to %s\n", kProgram, summary.rows, FLAGS_out.c_str());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return armcal::app::RunMain(kProgram, kUsage, __FILE__, argc, argv, Run);
}
