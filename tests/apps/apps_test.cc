// The programs through their command lines (DESIGN.md §3).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <tuple>

#include "../testing/temp_files.h"
#include "../testing/test_arms.h"
#include "armcal/eval/point_uncertainty.h"
#include "armcal/io/artifacts.h"
#include "armcal/io/model_io.h"
#include "armcal/io/number_format.h"
#include "armcal/io/pose_csv.h"
#include "armcal/io/text_table.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/kinematics/probe_covariance.h"
#include "armcal/sim/random.h"

namespace armcal {
namespace {

using testing::BinaryPath;
using testing::CountOccurrences;
using testing::ReadFile;
using testing::SourcePath;

struct RunResult {
  int status = -1;
  std::string out, err;
};

RunResult RunCommand(const std::string& args) {
  static testing::TempDir dir;
  const std::string err_file = dir.File("stderr.txt");
  const std::string cmd = "cd " + std::string(ARMCAL_SOURCE_DIR) + " && " + args + " 2>" + err_file;
  RunResult r;
  FILE* pipe = popen(cmd.c_str(), "r");
  char buffer[4096];
  size_t n;
  while ((n = fread(buffer, 1, sizeof(buffer), pipe)) > 0) r.out.append(buffer, n);
  const int status = pclose(pipe);
  r.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.err = ReadFile(err_file);
  return r;
}

std::string Bin(const std::string& name) { return BinaryPath(name); }

const std::string kNominal = "config/gao2016_nominal.yaml";
const std::string kIdent = "datasets/gao2016_sim/ident_50.csv";
const std::string kValid = "datasets/gao2016_sim/valid_200.csv";
const std::string kSeats = "datasets/gao2016_seats/seats_60.csv";
const std::string kLengths = "datasets/gao2016_seats/lengths.yaml";

// A pose CSV's rows with a sigma column of `sigma` (comments dropped).
std::string WithSigmaColumn(const std::string& csv, const std::string& sigma) {
  std::istringstream rows(csv);
  std::string line, out;
  bool header = true;
  while (std::getline(rows, line)) {
    if (line.empty() || line[0] == '#') continue;
    out += line + (header ? ",sigma\n" : "," + sigma + "\n");
    header = false;
  }
  return out;
}

// One line on stderr, "<program>: error: ...", exit status 1.
void ExpectCleanError(const RunResult& r, const std::string& program, const std::string& fragment) {
  EXPECT_EQ(r.status, 1) << r.err;
  EXPECT_EQ(r.err.rfind(program + ": error: ", 0), 0u) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_NE(r.err.find(fragment), std::string::npos) << r.err;
}

TEST(Apps, HelpExplainsEveryFlag) {
  const std::map<std::string, std::vector<std::string>> flags = {
      {"armcal_calibrate",
       {"--model", "--poses", "--validation", "--out_dir", "--fix", "--free", "--rank_threshold",
        "--hold_unexcited", "--noise_mm", "--max_iterations", "--num_threads", "--batch", "--jobs",
        "--batch_summary", "--timings", "--prior_length_mm", "--prior_angle_deg", "--prior"}},
      {"armcal_simulate",
       {"--model", "--num_poses", "--noise_mm", "--joint_noise_deg", "--seed", "--out",
        "--perturb_length_mm", "--perturb_angle_deg", "--out_model"}},
      {"armcal_apply", {"--model", "--in", "--out"}},
      {"armcal_plan",
       {"--model", "--num_poses", "--out", "--candidates", "--num_candidates", "--seed",
        "--existing", "--artifacts", "--criterion", "--estimate_base_frame", "--report",
        "--noise_mm"}}};
  for (const auto& [program, names] : flags) {
    const RunResult r = RunCommand(Bin(program) + " --help");
    EXPECT_EQ(r.status, 0) << program;
    for (const std::string& flag : names) {
      EXPECT_NE(r.out.find(flag), std::string::npos) << program << " " << flag;
    }
    EXPECT_NE(r.out.find("(default: "), std::string::npos);
    // Defaults as written in the source, not gflags' 0.050000000000000003.
    EXPECT_EQ(r.out.find("00000000"), std::string::npos) << program;
  }
  EXPECT_NE(RunCommand(Bin("armcal_plan") + " --help").out.find("(default: 0.05)"),
            std::string::npos);
}

// gflags' own reports ("ERROR: unknown command line flag 'x'") are replaced
// by the programs' one line, and every form gflags accepts still works.
TEST(Apps, FlagMistakesAreOneLineInTheProgramsWords) {
  testing::TempDir dir;
  const std::string out = dir.File("out");
  const std::string calibrate =
      Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + kIdent + " --out_dir=" + out;
  const std::vector<std::pair<std::string, std::string>> mistakes = {
      {" --bogus", "unknown flag --bogus (see --help)"},
      {" -bogus=3", "unknown flag -bogus (see --help)"},
      {" --nobogus", "unknown flag --nobogus"},
      {" --num_threads=abc",
       "--num_threads: expected an integer from -2147483648 to "
       "2147483647, got \"abc\""},
      {" --max_iterations=99999999999", "--max_iterations: expected an integer"},
      {" --quiet=maybe", "--quiet: expected true or false, got \"maybe\""},
      {" --noise-mm=x", "--noise_mm: expected a number, got \"x\""},
      {" --nofix", "--fix takes a value (--fix=<string>)"},
      {" --num_threads", "--num_threads needs a value (--num_threads=<int32>)"}};
  for (const auto& [flag, message] : mistakes) {
    SCOPED_TRACE(flag);
    ExpectCleanError(RunCommand(calibrate + flag), "armcal_calibrate", message);
    EXPECT_FALSE(std::filesystem::exists(out));
  }
  ExpectCleanError(RunCommand(Bin("armcal_simulate") + " --seed=-"), "armcal_simulate",
                   "--seed: expected an integer");
  ExpectCleanError(RunCommand(Bin("armcal_apply") + " --model"), "armcal_apply",
                   "--model needs a value");

  // A value as the next argument, --nox and -x for bools, dashes for
  // underscores, glog's flags.
  const RunResult ok =
      RunCommand(calibrate + " --num_threads 2 --noquiet -quiet --max-iterations=50 --v=0");
  EXPECT_EQ(ok.status, 0) << ok.err;
  EXPECT_TRUE(std::filesystem::exists(out + "/report.json"));
  // -quiet, after --noquiet, wins: no summary table.
  EXPECT_EQ(ok.out.find("Identified structural parameters"), std::string::npos) << ok.out;
}
TEST(Apps, CalibrateWritesModelAndReportsThatLoadBack) {
  testing::TempDir dir;
  const std::string out = dir.File("out");
  const RunResult r =
      RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + kIdent +
                 " --validation=" + kValid + " --out_dir=" + out);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.out.find("Validation after calibration (seed Table 4)"), std::string::npos);
  // The console gives each estimate's σ in the same layout, the held ones
  // as such.
  const size_t sigmas = r.out.find("Standard deviations (1σ, from the covariance");
  ASSERT_NE(sigmas, std::string::npos) << r.out;
  const size_t row6 = r.out.find("\n   6 ", sigmas);
  ASSERT_NE(row6, std::string::npos) << r.out;
  const std::string sixth = r.out.substr(row6 + 1, r.out.find('\n', row6 + 1) - row6 - 1);
  std::istringstream cells(sixth);
  std::string joint, a6, d6, theta6, alpha6;
  cells >> joint >> a6 >> d6 >> theta6 >> alpha6;
  EXPECT_EQ(theta6, "held") << sixth;
  EXPECT_EQ(alpha6, "held") << sixth;
  const ArmModel calibrated = io::LoadModel(out + "/calibrated_model.yaml");
  EXPECT_NEAR(calibrated.probe.l, 97.866, 0.05);
  const auto json = nlohmann::json::parse(ReadFile(out + "/report.json"));
  EXPECT_EQ(json["identifiability"]["rank"], 23);
  EXPECT_EQ(json["identifiability"]["num_parameters"], 25);
  EXPECT_EQ(json["parameters"].size(), 25u);
  EXPECT_EQ(json["fit"]["num_observations"], 50);
  EXPECT_EQ(json["validation"]["num_poses"], 200);
  for (const char* axis : {"x", "y", "z"}) {
    for (const char* key : {"max", "sd", "mean", "mean_abs"}) {
      EXPECT_TRUE(json["validation"]["after"][axis][key].is_number()) << axis << key;
    }
  }
  EXPECT_EQ(json["identifiability"]["couplings"][0]["fixed"], "theta6");
  for (const auto& p : json["parameters"]) {
    if (p["name"] == "a6") {
      EXPECT_NEAR(std::stod(a6), p["stddev"].get<double>(), 0.0051 * std::stod(a6));
    }
  }
  EXPECT_EQ(json["solver"]["termination"], "CONVERGENCE");
  // Every top-level key of DESIGN.md §4, null where it does not apply (no
  // seats here): a program need not test for a key's presence.
  for (const char* key :
       {"armcal_version", "model_name", "parameters", "identifiability", "fit", "validation",
        "solver", "correlation", "warnings", "observability", "point_uncertainty", "outliers",
        "spat", "lengths", "prior", "convention"}) {
    EXPECT_TRUE(json.contains(key)) << key;
  }
  EXPECT_TRUE(json["spat"].is_null());
  EXPECT_TRUE(json["lengths"].is_null());
  EXPECT_EQ(json["observability"], json["identifiability"]["observability"]);
  EXPECT_GT(json["observability"]["O1"].get<double>(), 0.0);
  const std::string html = ReadFile(out + "/report.html");
  EXPECT_NE(html.find("Errors per validation pose (seed Figures 6–8)"), std::string::npos);
  // From the nominal, the corrections are far beyond noise.
  EXPECT_NE(r.out.find("Corrections against noise: Wald test, F = 2488 on 23 and 127 degrees of "
                       "freedom, p = 4.6e-157 (the data contradict the starting model)"),
            std::string::npos)
      << r.out;
  EXPECT_NE(html.find("corrections against noise</td><td><span>Wald test, F = 2488"),
            std::string::npos);
  EXPECT_LT(json["fit"]["start_test"]["p_value"].get<double>(), 1e-100);
  // The calibrated model is a valid --model: calibrating again from it works.
  const RunResult again = RunCommand(Bin("armcal_calibrate") + " --model=" + out +
                                     "/calibrated_model.yaml --poses=" + kIdent +
                                     " --out_dir=" + dir.File("again") + " --quiet");
  EXPECT_EQ(again.status, 0) << again.err;
}

TEST(Apps, BadInputIsOneLineExitOneAndNoOutput) {
  testing::TempDir dir;
  const std::string out = dir.File("out");
  const std::string bad = dir.Write("bad.csv", "q1,q2,q3,q4,q5,q6,x,y,z\n1,2,abc,4,5,6,7,8,9\n");
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + bad +
                              " --out_dir=" + out),
                   "armcal_calibrate",
                   "bad.csv:2:5: column q3: expected a finite number, got \"abc\"");
  EXPECT_FALSE(std::filesystem::exists(out));

  // Five poses cannot determine 23 parameters.
  std::string five = "q1,q2,q3,q4,q5,q6,x,y,z\n";
  const std::string ident = ReadFile(SourcePath(kIdent));
  size_t pos = ident.find("\np1,");
  for (int i = 0; i < 5; ++i) {
    const size_t end = ident.find('\n', pos + 1);
    const std::string row = ident.substr(pos + 1, end - pos - 1);
    five += row.substr(row.find(',') + 1) + "\n";
    pos = end;
  }
  const std::string few = dir.Write("five.csv", five);
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + few +
                              " --out_dir=" + out),
                   "armcal_calibrate", "rank 15 of the 23");
  EXPECT_FALSE(std::filesystem::exists(out));

  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                              " --poses=" + kIdent + " --out_dir=" + out + " --fix=theta9"),
                   "armcal_calibrate", "error: --fix: unknown parameter \"theta9\"");
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                              " --poses=" + kIdent + " --out_dir=" + out + " --fix=l,l"),
                   "armcal_calibrate", "named twice");
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --poses=" + kIdent + " --out_dir=" + out),
                   "armcal_calibrate", "--model is required");
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") +
                              " --model=/nonexistent.yaml --poses=" + kIdent + " --out_dir=" + out),
                   "armcal_calibrate", "/nonexistent.yaml: cannot open");
  EXPECT_FALSE(std::filesystem::exists(out));
  ExpectCleanError(RunCommand(Bin("armcal_simulate") + " --model=" + kNominal +
                              " --out=" + dir.File("s.csv") + " --num_poses=0"),
                   "armcal_simulate", "error: --num_poses must be at least 1");
  // An infinite perturbation made a model of inf, and positions of 0.
  ExpectCleanError(
      RunCommand(Bin("armcal_simulate") + " --model=" + kNominal + " --out=" + dir.File("s.csv") +
                 " --out_model=" + dir.File("t.yaml") + " --perturb_length_mm=inf"),
      "armcal_simulate", "--perturb_length_mm must be 0 or a σ of 1e-6 to 1e6");
  EXPECT_FALSE(std::filesystem::exists(dir.File("s.csv")));
  EXPECT_FALSE(std::filesystem::exists(dir.File("t.yaml")));
  // A truth that --out_model could not load again.
  ExpectCleanError(
      RunCommand(Bin("armcal_simulate") + " --model=" + kNominal + " --out=" + dir.File("s.csv") +
                 " --out_model=" + dir.File("t.yaml") + " --perturb_length_mm=1e6"),
      "armcal_simulate", "is too large: in the perturbed truth, link");
  EXPECT_FALSE(std::filesystem::exists(dir.File("t.yaml")));
  ExpectCleanError(
      RunCommand(Bin("armcal_simulate") + " --model=" + kNominal + " --out=" + dir.File("s.csv") +
                 " --out_model=" + dir.File("t.yaml") + " --perturb_angle_deg=1e6"),
      "armcal_simulate", "--perturb_angle_deg=1e+06 is too large: in the perturbed truth, link");
  // Encoder noise that takes the readings beyond what the readers take.
  ExpectCleanError(RunCommand(Bin("armcal_simulate") + " --model=" + kNominal +
                              " --out=" + dir.File("s.csv") + " --joint_noise_deg=1e6"),
                   "armcal_simulate", "a simulated joint reading is not within ±1e6 deg");
  EXPECT_FALSE(std::filesystem::exists(dir.File("s.csv")));
  EXPECT_FALSE(std::filesystem::exists(dir.File("t.yaml")));
  // A seat out of the arm's reach: its line and column in the seat file.
  const std::string seats =
      dir.Write("seats.yaml", "seats:\n  A: [600, 300, 100]\n  Z: [9000, 0, 0]\n");
  ExpectCleanError(RunCommand(Bin("armcal_simulate") + " --model=" + kNominal +
                              " --out=" + dir.File("s.csv") + " --num_poses=0 --seats=" + seats),
                   "armcal_simulate",
                   seats + ":3:3: seat Z at (9000, 0, 0) mm, touch 1: no articulation");
  ExpectCleanError(RunCommand(Bin("armcal_plan") + " --model=" + kNominal +
                              " --out=" + dir.File("s.csv") + " --num_poses=5 --seats=" + seats),
                   "armcal_plan", seats + ":3:3: seat Z at (9000, 0, 0) mm: no articulation");
  EXPECT_FALSE(std::filesystem::exists(dir.File("s.csv")));
  // Pairs of --lengths that are not two of the seats fail before the
  // simulation: here before seat Z is found out of reach.
  for (const char* lengths : {"A-Q", "A-A", "AZ"}) {
    ExpectCleanError(
        RunCommand(Bin("armcal_simulate") + " --model=" + kNominal + " --out=" + dir.File("s.csv") +
                   " --num_poses=0 --seats=" + seats + " --artifacts_out=" + dir.File("l.yaml") +
                   " --lengths=" + lengths),
        "armcal_simulate",
        "--lengths: \"" + std::string(lengths) + "\" is not a pair of two seats of " + seats);
  }
  ExpectCleanError(RunCommand(Bin("armcal_simulate") + " --model=" + kNominal +
                              " --out=" + dir.File("s.csv") + " --num_poses=0 --seats=" +
                              dir.Write("one.yaml", "seats:\n  A: [600, 300, 100]\n") +
                              " --artifacts_out=" + dir.File("l.yaml")),
                   "armcal_simulate", "--artifacts_out needs at least two seats");
  EXPECT_FALSE(std::filesystem::exists(dir.File("s.csv")));
  EXPECT_FALSE(std::filesystem::exists(dir.File("l.yaml")));
}

TEST(Apps, RefusesToWriteOverAnInput) {
  testing::TempDir dir;
  const std::string poses = dir.File("report.json");
  std::filesystem::copy_file(SourcePath(kIdent), poses);
  const std::string before = ReadFile(poses);
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                              " --poses=" + poses + " --out_dir=" + dir.path()),
                   "armcal_calibrate", "refusing to overwrite the input file");
  EXPECT_EQ(ReadFile(poses), before);
  ExpectCleanError(
      RunCommand(Bin("armcal_simulate") + " --model=" + kNominal + " --out=" + kNominal),
      "armcal_simulate", "refusing to overwrite");
  // Every output against every input, however the names are spelt: the
  // seat file of armcal_simulate, a model written over by armcal_apply, a
  // batch summary over its manifest or over an arm's poses.
  const std::string seats = dir.Write("seats.yaml", "seats:\n  A: [600, 300, 100]\n");
  const std::string seats_text = ReadFile(seats);
  for (const char* output : {"--out=", "--out_model=", "--artifacts_out="}) {
    const std::string out = output == std::string("--out=") ? "" : " --out=" + dir.File("s.csv");
    ExpectCleanError(
        RunCommand(Bin("armcal_simulate") + " --model=" + kNominal + out + " --seats=" + seats +
                   " --lengths=A-A " + output + dir.path() + "/./seats.yaml"),
        "armcal_simulate", "refusing to overwrite the input file " + seats);
    EXPECT_EQ(ReadFile(seats), seats_text) << output;
  }
  const std::string model = dir.File("model.yaml");
  std::filesystem::copy_file(SourcePath(kNominal), model);
  ExpectCleanError(RunCommand(Bin("armcal_apply") + " --model=" + model +
                              " --in=" + SourcePath(kIdent) + " --out=" + model),
                   "armcal_apply", "refusing to overwrite the input file " + model);
  EXPECT_EQ(ReadFile(model), ReadFile(SourcePath(kNominal)));
  const std::string manifest =
      dir.Write("arms.csv", "name,model,poses,out_dir\narm," + model + ",report.json,arm\n");
  const std::string manifest_text = ReadFile(manifest);
  for (const std::string& summary : {manifest, poses}) {
    ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --batch=" + manifest +
                                " --batch_summary=" + summary),
                     "armcal_calibrate", "refusing to overwrite the input file " + summary);
  }
  // A summary that cannot be written fails before any arm runs.
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --batch=" + manifest +
                              " --batch_summary=" + dir.File("no/such/folder.csv")),
                   "armcal_calibrate", "no/such/folder.csv: cannot create the output file");
  EXPECT_FALSE(std::filesystem::exists(dir.File("arm")));
  // Nor may the summary replace a file an arm writes, existing or not.
  ExpectCleanError(
      RunCommand(Bin("armcal_calibrate") + " --batch=" + manifest +
                 " --batch_summary=" + dir.path() + "/arm/../arm/report.json"),
      "armcal_calibrate",
      "named for two outputs (also as " + dir.path() + "/arm/report.json, which arm arm writes)");
  EXPECT_EQ(ReadFile(manifest), manifest_text);
  EXPECT_EQ(ReadFile(poses), before);
  EXPECT_FALSE(std::filesystem::exists(dir.File("arm")));
  // An arm that would write over its own poses fails alone; one that would
  // write over another arm's poses stops the batch before it starts.
  std::filesystem::create_directory(dir.File("own"));
  std::filesystem::copy_file(SourcePath(kIdent), dir.File("own/report.json"));
  const std::string mixed = dir.Write("mixed.csv", "name,model,poses,out_dir\nself," + model +
                                                       ",own/report.json,own\nok," + model + "," +
                                                       SourcePath(kIdent) + ",ok\n");
  const RunResult alone = RunCommand(Bin("armcal_calibrate") + " --batch=" + mixed);
  EXPECT_EQ(alone.status, 1) << alone.err;
  EXPECT_NE(alone.out.find("2 arms: 1 ok, 1 failed"), std::string::npos) << alone.out;
  EXPECT_NE(alone.out.find("refusing to overwrite the input file"), std::string::npos) << alone.out;
  EXPECT_TRUE(std::filesystem::exists(dir.File("ok/report.json")));
  EXPECT_EQ(ReadFile(dir.File("own/report.json")), before);
  const std::string crossed =
      dir.Write("crossed.csv", "name,model,poses,out_dir\nfirst," + model +
                                   ",own/report.json,first\nsecond," + model + "," +
                                   SourcePath(kIdent) + ",own\n");
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --batch=" + crossed), "armcal_calibrate",
                   "refusing to overwrite the input file " + dir.path() + "/own/report.json");
  EXPECT_FALSE(std::filesystem::exists(dir.File("first")));
  EXPECT_EQ(ReadFile(dir.File("own/report.json")), before);
}

// An output that cannot be written fails before the work that makes it,
// with the error its writing would give, and nothing is written: here the
// work itself would fail later (a seat out of reach, poses that determine
// nothing), so the error said is the one found first.
TEST(Apps, OutputsThatCannotBeWrittenFailBeforeTheWork) {
  testing::TempDir dir;
  const std::string missing = dir.File("no/such/folder/out.csv");
  const std::string far_seat = dir.Write("seats.yaml", "seats:\n  Z: [9000, 0, 0]\n");
  ExpectCleanError(RunCommand(Bin("armcal_plan") + " --model=" + kNominal +
                              " --num_poses=5 --seats=" + far_seat + " --out=" + missing),
                   "armcal_plan", missing + ": cannot create the output file");
  ExpectCleanError(RunCommand(Bin("armcal_simulate") + " --model=" + kNominal +
                              " --num_poses=0 --seats=" + far_seat + " --out=" + dir.File("s.csv") +
                              " --out_model=" + missing),
                   "armcal_simulate", missing + ": cannot create the output file");
  EXPECT_FALSE(std::filesystem::exists(dir.File("s.csv")));
  // An existing out_dir that is a file, or holds a folder named report.json.
  const std::string one_pose = dir.Write("one.csv", "q1,q2,q3,q4,q5,q6,x,y,z\n0,0,0,0,0,0,1,2,3\n");
  const std::string file = dir.Write("a_file", "mine");
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                              " --poses=" + one_pose + " --out_dir=" + file),
                   "armcal_calibrate", file + ": cannot create the output directory");
  EXPECT_EQ(ReadFile(file), "mine");
  // A new out_dir where no folder can be made: under a file, in /proc.
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                              " --poses=" + one_pose + " --out_dir=" + file + "/sub"),
                   "armcal_calibrate",
                   file + "/sub: cannot create the output directory: Not a directory");
  if (std::filesystem::exists("/proc/self")) {
    ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                                " --poses=" + one_pose + " --out_dir=/proc/armcal_out/x"),
                     "armcal_calibrate", "/proc/armcal_out/x: cannot create the output directory");
  }
  std::filesystem::create_directories(dir.File("out/report.json"));
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                              " --poses=" + one_pose + " --out_dir=" + dir.File("out")),
                   "armcal_calibrate", dir.File("out/report.json") + ": is a directory");
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(dir.File("out")),
                          std::filesystem::directory_iterator()),
            1);
}

// Outputs at a device or pipe are written there, never replaced by a
// regular file; a device that is full, and a standard output that cannot be
// written, fail with one line and exit status 1.
TEST(Apps, OutputsAtDevicesArePassedThroughAndWriteErrorsFail) {
  struct stat status;
  if (stat("/dev/full", &status) != 0 || !S_ISCHR(status.st_mode)) {
    GTEST_SKIP() << "no /dev/full character device here";
  }
  testing::TempDir dir;
  const std::string simulate = Bin("armcal_simulate") + " --model=" + kNominal;
  ExpectCleanError(RunCommand(simulate + " --num_poses=5 --out=/dev/full"), "armcal_simulate",
                   "/dev/full: cannot write the output file: No space left on device");
  ExpectCleanError(RunCommand(Bin("armcal_plan") + " --model=" + kNominal +
                              " --num_poses=3 --num_candidates=50 --out=/dev/full --report=" +
                              dir.File("plan.json")),
                   "armcal_plan", "/dev/full: cannot write the output file");
  EXPECT_FALSE(std::filesystem::exists(dir.File("plan.json")));  // nothing of the set
  const RunResult plan = RunCommand(Bin("armcal_plan") + " --model=" + kNominal +
                                    " --num_poses=3 --num_candidates=50 --out=/dev/stdout");
  EXPECT_EQ(plan.status, 0) << plan.err;
  EXPECT_NE(plan.out.find("id,q1,q2,q3,q4,q5,q6\n"), std::string::npos) << plan.out;
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" +
                              kIdent + " --out_dir=" + dir.File("cal") + " >/dev/full"),
                   "armcal_calibrate", "cannot write to standard output");
  EXPECT_TRUE(std::filesystem::exists(dir.File("cal/report.json")));  // complete files stay
  ExpectCleanError(RunCommand(Bin("armcal_apply") + " --model=" + kNominal + " --in=" + kIdent +
                              " --out=- >/dev/full"),
                   "armcal_apply", "No space left on device");
  ExpectCleanError(RunCommand(Bin("armcal_simulate") + " --help >/dev/full"), "armcal_simulate",
                   "cannot write to standard output");
  // /dev/stdout appended to a file (>>): the link is written through, and the
  // file keeps what it had.
  const std::string appended = dir.Write("appended.csv", "kept\n");
  const RunResult apply = RunCommand(Bin("armcal_apply") + " --model=" + kNominal +
                                     " --in=" + kIdent + " --out=/dev/stdout >>" + appended);
  EXPECT_EQ(apply.status, 0) << apply.err;
  const std::string text = ReadFile(appended);
  EXPECT_EQ(text.rfind("kept\nid,q1,", 0), 0u) << text.substr(0, 80);
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 52);
  EXPECT_TRUE(std::filesystem::is_symlink("/dev/stdout") ||
              !std::filesystem::is_regular_file("/dev/stdout"));
  ASSERT_EQ(stat("/dev/full", &status), 0);
  EXPECT_TRUE(S_ISCHR(status.st_mode)) << "/dev/full was replaced by a file";
  ASSERT_EQ(stat("/dev/null", &status), 0);
  EXPECT_TRUE(S_ISCHR(status.st_mode)) << "/dev/null was replaced by a file";
}

// Linux paths are bytes: a poses file whose name is not UTF-8 (or holds a
// line break) still calibrates, and every output is UTF-8 that loads again.
TEST(Apps, InputPathsThatAreNotUtf8GiveUtf8Outputs) {
  testing::TempDir dir;
  const std::string poses = dir.File("p\xff\nq.csv");
  std::filesystem::copy_file(SourcePath(kIdent), poses);
  const std::string out = dir.File("out");
  const RunResult r = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses='" +
                                 poses + "' --out_dir=" + out + " --quiet");
  ASSERT_EQ(r.status, 0) << r.err;
  const std::string json_text = ReadFile(out + "/report.json");
  const auto json = nlohmann::json::parse(json_text);  // throws on bytes that are not UTF-8
  EXPECT_EQ(json["inputs"]["poses"], dir.File("p\xef\xbf\xbd\nq.csv"));
  EXPECT_EQ(io::FindInvalidUtf8(ReadFile(out + "/report.html")), 0u);
  EXPECT_EQ(io::FindInvalidUtf8(ReadFile(out + "/calibrated_model.yaml")), 0u);
  EXPECT_NEAR(io::LoadModel(out + "/calibrated_model.yaml").probe.l, 97.866, 0.05);

  // The same for armcal_plan's plan.json (its existing poses' path).
  const RunResult plan =
      RunCommand(Bin("armcal_plan") + " --model=" + kNominal + " --existing='" + poses +
                 "' --num_poses=5 --num_candidates=200 --quiet --out=" + dir.File("plan.csv") +
                 " --report=" + dir.File("plan.json"));
  ASSERT_EQ(plan.status, 0) << plan.err;
  EXPECT_EQ(nlohmann::json::parse(ReadFile(dir.File("plan.json")))["inputs"]["existing"],
            dir.File("p\xef\xbf\xbd\nq.csv"));
}

// datasets/README.md gives these commands; they regenerate the shipped files
// byte for byte.
TEST(Apps, ShippedDatasetRegeneratesByteForByte) {
  testing::TempDir dir;
  const RunResult a =
      RunCommand(Bin("armcal_simulate") +
                 " --model=config/gao2016_table3.yaml --num_poses=50 --noise_mm=0.05"
                 " --seed=1 --out=" +
                 dir.File("ident_50.csv"));
  const RunResult b =
      RunCommand(Bin("armcal_simulate") +
                 " --model=config/gao2016_table3.yaml --num_poses=200 --noise_mm=0.05"
                 " --seed=2 --out=" +
                 dir.File("valid_200.csv"));
  ASSERT_EQ(a.status, 0) << a.err;
  ASSERT_EQ(b.status, 0) << b.err;
  EXPECT_EQ(ReadFile(dir.File("ident_50.csv")), ReadFile(SourcePath(kIdent)));
  EXPECT_EQ(ReadFile(dir.File("valid_200.csv")), ReadFile(SourcePath(kValid)));
  const std::string sim = Bin("armcal_simulate") + " --model=config/gao2016_table3.yaml";
  const std::string frame =
      " --frame_rotation_deg=20,-35,120 --frame_translation_mm=2500,-1800,3000";
  const std::vector<std::pair<std::string, std::string>> runs = {
      {" --num_poses=0 --seats=datasets/gao2016_seats/seats.yaml --touches_per_seat=20"
       " --touch_noise_mm=0.01 --joint_noise_deg=0.000277778 --seed=21 --lengths=A-B,B-C"
       " --length_sigma_mm=0.001 --artifacts_out=" +
           dir.File("lengths.yaml") + " --out=",
       "gao2016_seats/seats_60.csv"},
      {" --num_poses=200 --seed=22 --out=", "gao2016_seats/valid_200.csv"},
      {" --num_poses=50 --noise_mm=0.02 --seed=31" + frame + " --out=",
       "gao2016_tracker/ident_50.csv"},
      {" --num_poses=200 --noise_mm=0.02 --seed=32" + frame + " --out=",
       "gao2016_tracker/valid_200.csv"}};
  const std::string industrial =
      Bin("armcal_simulate") + " --model=datasets/industrial6_tracker/truth.yaml" +
      " --frame_rotation_deg=5,-3,150 --frame_translation_mm=3000,1500,-800 --noise_mm=0.05";
  const std::vector<std::pair<std::string, std::string>> industrial_runs = {
      {" --num_poses=60 --seed=42 --out=", "industrial6_tracker/ident_60.csv"},
      {" --num_poses=200 --seed=43 --out=", "industrial6_tracker/valid_200.csv"}};
  for (const auto& [args, file] : industrial_runs) {
    const std::string out = dir.File("regenerated.csv");
    const RunResult r = RunCommand(industrial + args + out);
    ASSERT_EQ(r.status, 0) << r.err;
    EXPECT_EQ(ReadFile(out), ReadFile(SourcePath("datasets/" + file))) << file;
  }
  for (const auto& [args, file] : runs) {
    const std::string out = dir.File("regenerated.csv");
    const RunResult r = RunCommand(sim + args + out);
    ASSERT_EQ(r.status, 0) << r.err;
    EXPECT_EQ(ReadFile(out), ReadFile(SourcePath("datasets/" + file))) << file;
  }
  EXPECT_EQ(ReadFile(dir.File("lengths.yaml")),
            ReadFile(SourcePath("datasets/gao2016_seats/lengths.yaml")));
}

// The answers on every shipped dataset are those recorded from the release
// before the core moved onto Ceres (tests/apps/reference/; the standard
// errors since σ̂ was corrected for the poses the outlier list leaves out, and
// the seats' since that list was studentised, as the files say): estimates to
// 1e-6 mm / 1e-6 deg, standard errors to 1e-6 relative, validation tables to
// 1e-6 mm; statuses, ranks, couplings and held parameters identical.
TEST(Apps, ShippedDatasetsGiveTheRecordedAnswers) {
  testing::TempDir dir;
  const std::vector<std::pair<std::string, std::string>> datasets = {
      {"gao2016_sim",
       " --poses=datasets/gao2016_sim/ident_50.csv"
       " --validation=datasets/gao2016_sim/valid_200.csv"},
      {"gao2016_tracker",
       " --estimate_base_frame --poses=datasets/gao2016_tracker/ident_50.csv"
       " --validation=datasets/gao2016_tracker/valid_200.csv"},
      {"gao2016_seats",
       " --poses=datasets/gao2016_seats/seats_60.csv"
       " --artifacts=datasets/gao2016_seats/lengths.yaml"
       " --validation=datasets/gao2016_seats/valid_200.csv"}};
  for (const auto& [name, args] : datasets) {
    SCOPED_TRACE(name);
    const RunResult r = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + args +
                                   " --quiet --out_dir=" + dir.File(name));
    ASSERT_EQ(r.status, 0) << r.err;
    const auto got = nlohmann::json::parse(ReadFile(dir.File(name + "/report.json")));
    const auto want =
        nlohmann::json::parse(ReadFile(SourcePath("tests/apps/reference/" + name + ".json")));
    ASSERT_EQ(got["parameters"].size(), want["parameters"].size());
    for (size_t k = 0; k < want["parameters"].size(); ++k) {
      const auto& g = got["parameters"][k];
      const auto& w = want["parameters"][k];
      ASSERT_EQ(g["name"], w["name"]);
      EXPECT_EQ(g["status"], w["status"]) << w["name"];
      EXPECT_NEAR(g["estimate"].get<double>(), w["estimate"].get<double>(), 1e-6) << w["name"];
      const double sd = w["stddev"].get<double>();
      EXPECT_NEAR(g["stddev"].get<double>(), sd, 1e-6 * sd) << w["name"];
    }
    for (const char* key : {"rank", "structural_rank", "num_free", "num_parameters"}) {
      EXPECT_EQ(got["identifiability"][key], want["identifiability"][key]) << key;
    }
    ASSERT_EQ(got["identifiability"]["couplings"].size(), want["couplings"].size());
    for (size_t k = 0; k < want["couplings"].size(); ++k) {
      for (const char* key : {"fixed", "partners", "kind"}) {
        EXPECT_EQ(got["identifiability"]["couplings"][k][key], want["couplings"][k][key]) << key;
      }
    }
    int compared = 0;
    for (const char* table : {"before", "after", "after_aligned"}) {
      for (const char* axis : {"x", "y", "z"}) {
        for (const char* stat : {"max", "sd", "mean", "mean_abs"}) {
          EXPECT_NEAR(got["validation"][table][axis][stat].get<double>(),
                      want["validation"][table][axis][stat].get<double>(), 1e-6)
              << table << " " << axis << " " << stat;
          ++compared;
        }
      }
    }
    EXPECT_EQ(compared, 36);
  }
}

// Validation errors against the calibration's prediction at those poses:
// the shipped data agree with it; validation measured with 4× the noise is
// named, unless its sigma column says so.
TEST(Apps, ValidationErrorsAgainstTheirPrediction) {
  testing::TempDir dir;
  auto calibrate = [&](const std::string& validation, const std::string& out) {
    const RunResult r =
        RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + kIdent +
                   " --validation=" + validation + " --quiet --out_dir=" + dir.File(out));
    EXPECT_EQ(r.status, 0) << r.err;
    const auto json = nlohmann::json::parse(ReadFile(dir.File(out + "/report.json")));
    return std::make_pair(json["validation"]["prediction"], r.err);
  };
  const auto [shipped, shipped_err] = calibrate(kValid, "shipped");
  EXPECT_NEAR(shipped["ratio"].get<double>(), 1.0, 0.2);
  EXPECT_EQ(shipped["measurement_sigma_from"], "the identification's sigma_mm");
  EXPECT_EQ(shipped_err.find("times what the calibration predicts"), std::string::npos);
  ASSERT_EQ(RunCommand(Bin("armcal_simulate") + " --model=config/gao2016_table3.yaml" +
                       " --num_poses=200 --noise_mm=0.2 --seed=9 --out=" + dir.File("noisy.csv"))
                .status,
            0);
  const auto [noisy, noisy_err] = calibrate(dir.File("noisy.csv"), "noisy");
  EXPECT_GT(noisy["ratio"].get<double>(), 3.0);
  EXPECT_NE(noisy_err.find("times what the calibration predicts at those poses"), std::string::npos)
      << noisy_err;
  EXPECT_NE(ReadFile(dir.File("noisy/report.html")).find("validation against prediction"),
            std::string::npos);
  // Noise at 200 poses: chance does not give 3 times the prediction.
  EXPECT_LT(noisy["p_value"].get<double>(), 1e-20);
  EXPECT_GT(noisy["effective_dof"].get<double>(), 100.0);
  EXPECT_NEAR(noisy["sigma_dof"].get<double>(), 127.0, 1e-6);  // every σ is σ̂'s
  EXPECT_NE(noisy_err.find("and chance gives a ratio this large with p = "), std::string::npos)
      << noisy_err;
  // From 12 poses (13 residual degrees of freedom), σ̂ is itself uncertain,
  // and the prediction is mostly the parameters' error: the test allows for
  // both.
  {
    std::istringstream ident(ReadFile(SourcePath(kIdent)));
    std::string row, first12;
    int kept = 0;
    while (std::getline(ident, row) && kept < 13) {  // the header and 12 rows
      if (row.empty() || row[0] == '#') continue;
      first12 += row + "\n";
      ++kept;
    }
    const RunResult r = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                                   " --poses=" + dir.Write("first12.csv", first12) +
                                   " --validation=" + dir.File("noisy.csv") +
                                   " --quiet --out_dir=" + dir.File("few"));
    ASSERT_EQ(r.status, 0) << r.err;
    EXPECT_NE(r.err.find("times what the calibration predicts at those poses"), std::string::npos)
        << r.err;
    const auto few =
        nlohmann::json::parse(ReadFile(dir.File("few/report.json")))["validation"]["prediction"];
    EXPECT_NEAR(few["sigma_dof"].get<double>(), 13.0, 1e-6);
    EXPECT_LT(few["effective_dof"].get<double>(), 100.0);
    EXPECT_GT(few["p_value"].get<double>(), 1e-5);
    EXPECT_LT(few["p_value"].get<double>(), kPredictionAlpha);
    EXPECT_NE(r.err.find("and chance gives a ratio this large with p = "), std::string::npos)
        << r.err;
  }
  // The same rows with their σ.
  const auto [stated, stated_err] = calibrate(
      dir.Write("stated.csv", WithSigmaColumn(ReadFile(dir.File("noisy.csv")), "0.2")), "stated");
  EXPECT_NEAR(stated["ratio"].get<double>(), 1.0, 0.2);
  EXPECT_EQ(stated["measurement_sigma_from"], "the validation's sigma columns");
  EXPECT_TRUE(stated["measurement_sigma_mm"].is_null());
  // The identification's rows with their σ, the validation's without: the
  // points' scatter, which for one kind is σ̂ by another estimator.
  const RunResult by_scatter = RunCommand(
      Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" +
      dir.Write("ident_sigma.csv", WithSigmaColumn(ReadFile(SourcePath(kIdent)), "0.02")) +
      " --validation=" + kValid + " --out_dir=" + dir.File("scatter"));
  ASSERT_EQ(by_scatter.status, 0) << by_scatter.err;
  EXPECT_NE(by_scatter.out.find("\nScatter: reference points 0.05"), std::string::npos)
      << by_scatter.out;
  EXPECT_NE(ReadFile(dir.File("scatter/report.html"))
                .find("<tr><td>scatter</td><td>reference points 0.05"),
            std::string::npos);
  const auto scatter = nlohmann::json::parse(ReadFile(dir.File("scatter/report.json")));
  const auto& check = scatter["validation"]["prediction"];
  EXPECT_EQ(check["measurement_sigma_from"], "the identification's reference points' scatter");
  EXPECT_EQ(check["measurement_sigma_mm"], scatter["fit"]["scatter_points_mm"]);
  EXPECT_NEAR(scatter["fit"]["scatter_points_mm"].get<double>(),
              scatter["fit"]["sigma_mm"].get<double>(),
              0.1 * scatter["fit"]["sigma_mm"].get<double>());
  EXPECT_TRUE(scatter["fit"]["scatter_seat_touches_mm"].is_null());
  EXPECT_NEAR(check["ratio"].get<double>(), shipped["ratio"].get<double>(), 0.1);
  // In an instrument's frame: the frame's uncertainty, and its correlation
  // with the arm's parameters, count.
  const RunResult tracker =
      RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                 " --poses=datasets/gao2016_tracker/ident_50.csv --estimate_base_frame" +
                 " --validation=datasets/gao2016_tracker/valid_200.csv --quiet --out_dir=" +
                 dir.File("tracker"));
  ASSERT_EQ(tracker.status, 0) << tracker.err;
  const auto framed =
      nlohmann::json::parse(ReadFile(dir.File("tracker/report.json")))["validation"]["prediction"];
  EXPECT_NEAR(framed["ratio"].get<double>(), 1.0, 0.2);
  EXPECT_EQ(stated_err.find("times what the calibration predicts"), std::string::npos);
  EXPECT_FALSE(shipped["aligned"].get<bool>());
  EXPECT_FALSE(framed["aligned"].get<bool>());
  // Seat touches leave the arm's placement open, and references in another
  // frame than the identification's are judged after alignment: so is the
  // prediction (validation with each data set's own noise: touches 0.01 mm,
  // reference points 0.05 mm).
  for (const char* noise : {"0.01", "0.05"}) {
    ASSERT_EQ(RunCommand(Bin("armcal_simulate") + " --model=config/gao2016_table3.yaml" +
                         " --num_poses=200 --seed=10 --noise_mm=" + noise +
                         " --out=" + dir.File(std::string("v") + noise + ".csv") +
                         " --frame_rotation_deg=10,20,30 --frame_translation_mm=100,200,300")
                  .status,
              0);
  }
  for (const std::string& poses :
       {kSeats + " --artifacts=" + kLengths + " --validation=" + dir.File("v0.01.csv"),
        kIdent + " --validation=" + dir.File("v0.05.csv")}) {
    SCOPED_TRACE(poses);
    const RunResult run = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                                     " --poses=" + poses + " --out_dir=" + dir.File("aligned"));
    ASSERT_EQ(run.status, 0) << run.err;
    const auto check = nlohmann::json::parse(
        ReadFile(dir.File("aligned/report.json")))["validation"]["prediction"];
    ASSERT_TRUE(check.is_object());
    EXPECT_TRUE(check["aligned"].get<bool>());
    EXPECT_NEAR(check["ratio"].get<double>(), 1.0, 0.2);
    EXPECT_NE(run.out.find("Validation against prediction (after the alignment)"),
              std::string::npos);
    EXPECT_NE(run.out.find("Validation after calibration, as given (seed Table 4)"),
              std::string::npos);
    EXPECT_NE(ReadFile(dir.File("aligned/report.html"))
                  .find("validation against prediction (after best-fit alignment)"),
              std::string::npos);
  }
}

// The other side of the check: validation errors well below their
// prediction. The shipped seat data's validation points are noise-free but
// state no σ, so they are taken to scatter as the touches (0.48×); a sigma
// column of 1e-6 says what they are (0.98×). --noise_mm four times the
// identification's noise is named too.
TEST(Apps, ValidationErrorsFarBelowTheirPrediction) {
  testing::TempDir dir;
  const std::string seats = " --poses=" + kSeats + " --artifacts=" + kLengths;
  auto calibrate = [&](const std::string& args, const std::string& out) {
    const RunResult r = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + args +
                                   " --quiet --out_dir=" + dir.File(out));
    EXPECT_EQ(r.status, 0) << r.err;
    const auto json = nlohmann::json::parse(ReadFile(dir.File(out + "/report.json")));
    return std::make_pair(json["validation"]["prediction"], r.err);
  };
  const auto [shipped, shipped_err] =
      calibrate(seats + " --validation=datasets/gao2016_seats/valid_200.csv", "seats");
  EXPECT_LT(shipped["ratio"].get<double>(), 0.5);
  EXPECT_NE(shipped_err.find("validation: the errors after calibration and a best-fit alignment "
                             "(3-D RMS 0.0101 mm) are 0.48 times what the calibration predicts"),
            std::string::npos)
      << shipped_err;
  EXPECT_NE(shipped_err.find("and chance gives a ratio this small with p = 1.1e-10: the "
                             "validation measurements are less noisy than that σ (state theirs "
                             "in a sigma column; 1e-6 for noise-free simulated ones)"),
            std::string::npos)
      << shipped_err;
  EXPECT_EQ(shipped_err.find("--noise_mm overstates"), std::string::npos);
  // Below 1 the report gives the chance of a ratio this small (that of one
  // this large, report.json's p_value, is 1 and says nothing).
  EXPECT_NEAR(shipped["p_value"].get<double>(), 1.0, 1e-6);
  EXPECT_NE(ReadFile(dir.File("seats/report.html"))
                .find("<span class=\"warn\">3-D RMS 0.0101 mm observed, 0.0211 mm predicted "
                      "(0.48×; a ratio this small by chance: p = 1.1e-10, on 68.1 effective "
                      "degrees of freedom)"),
            std::string::npos);

  const std::string with_sigma =
      WithSigmaColumn(ReadFile(SourcePath("datasets/gao2016_seats/valid_200.csv")), "1e-6");
  const auto [stated, stated_err] =
      calibrate(seats + " --validation=" + dir.Write("v.csv", with_sigma), "stated");
  EXPECT_NEAR(stated["ratio"].get<double>(), 1.0, 0.1);
  EXPECT_EQ(stated_err.find("times what the calibration predicts"), std::string::npos)
      << stated_err;

  // Data at 0.05 mm calibrated as if at 0.2 mm.
  const auto [overstated, overstated_err] =
      calibrate(" --poses=" + kIdent + " --validation=" + kValid + " --noise_mm=0.2", "noise");
  EXPECT_LT(overstated["ratio"].get<double>(), 0.5);
  // The identification's own χ² test says so too, with the chance of a χ²
  // that small (P(χ² ≥ value) rounds to 1).
  EXPECT_NE(overstated_err.find("χ² test failed (a χ² this small by chance: p = 5.6e-51): "
                                "residuals are only 0.258× the stated instrument σ: the stated "
                                "σ is too pessimistic, and the standard errors, which assume it, "
                                "up to 3.88× too large"),
            std::string::npos)
      << overstated_err;
  EXPECT_NE(overstated_err.find("less noisy than that σ (state theirs in a sigma column; 1e-6 "
                                "for noise-free simulated ones), or --noise_mm overstates the "
                                "identification's noise (its residuals give σ̂ = 0.05"),
            std::string::npos)
      << overstated_err;
}

// Every pass stops where the cost's changes become its rounding, not after
// steps judged on that rounding: with a function tolerance of 1e-15 the
// shipped seat data's first pass rejected 4 of its 13 steps, each a wasted
// evaluation (60,000 touches: 6 of the σ-by-kind pass's 10).
TEST(Apps, SolvesStopAtTheCostsRounding) {
  testing::TempDir dir;
  const RunResult r =
      RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + kSeats +
                 " --artifacts=" + kLengths + " --quiet --out_dir=" + dir.File("out"));
  ASSERT_EQ(r.status, 0) << r.err;
  const auto passes =
      nlohmann::json::parse(ReadFile(dir.File("out/report.json")))["solver"]["passes"];
  ASSERT_EQ(passes.size(), 2u);  // the initial mask, then the touches weighed by their σ
  for (const auto& pass : passes) {
    EXPECT_EQ(pass["termination"], "CONVERGENCE");
    EXPECT_LE(pass["iterations"].get<int>() - pass["jacobian_evaluations"].get<int>(), 2)
        << pass.dump();
  }
}

// Seat touches as validation (the single-point articulation test of a
// calibration from seats, which has no reference points): each seat's SPAT
// before and after, pooled, against its prediction; with reference points
// in the same file both are judged; the identification's own touches are
// named as such.
TEST(Apps, ValidationBySeatTouches) {
  testing::TempDir dir;
  const std::string seats = dir.Write("v.yaml",
                                      "seats:\n  V1: [550, 250, 150]\n  V2: [350, -450, 250]\n"
                                      "  V3: [-250, 550, -50]\n  V4: [500, 0, 400]\n");
  ASSERT_EQ(RunCommand(Bin("armcal_simulate") + " --model=config/gao2016_table3.yaml" +
                       " --num_poses=0 --seats=" + seats + " --touches_per_seat=20" +
                       " --touch_noise_mm=0.01 --joint_noise_deg=0.000277778 --seed=77 --out=" +
                       dir.File("touches.csv") + " --lengths=V1-V2,V2-V3,V3-V4,V1-V4,V1-V3" +
                       " --length_sigma_mm=0.001 --artifacts_out=" + dir.File("lengths.yaml"))
                .status,
            0);
  auto calibrate = [&](const std::string& validation, const std::string& out,
                       const std::string& flags = "") {
    const RunResult r =
        RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + kSeats +
                   " --artifacts=" + kLengths + " --validation=" + validation +
                   " --out_dir=" + dir.File(out) + flags);
    EXPECT_EQ(r.status, 0) << r.err;
    return std::make_pair(nlohmann::json::parse(ReadFile(dir.File(out + "/report.json"))), r);
  };
  const auto [json, run] = calibrate(dir.File("touches.csv"), "seats");
  const auto& validation = json["validation"];
  EXPECT_EQ(validation["num_poses"], 0);
  EXPECT_TRUE(validation["after"].is_null());
  EXPECT_TRUE(validation["prediction"].is_null());
  const auto& spat = validation["spat"];
  ASSERT_TRUE(spat.is_object());
  EXPECT_EQ(spat["num_touches"], 80);
  ASSERT_EQ(spat["after"].size(), 4u);
  EXPECT_EQ(spat["after"][3]["seat"], "V4");
  EXPECT_GT(spat["two_rms_before_mm"].get<double>(), 1.0);  // the nominal: 1.9 mm
  EXPECT_LT(spat["two_rms_after_mm"].get<double>(), 0.05);  // the touch noise: 0.035 mm
  const auto& check = spat["prediction"];
  EXPECT_NEAR(check["ratio"].get<double>(), 1.0, 0.25);
  EXPECT_NEAR(2.0 * check["observed_rms_mm"].get<double>(), spat["two_rms_after_mm"].get<double>(),
              1e-12);
  EXPECT_GT(check["effective_dof"].get<double>(), 50.0);
  EXPECT_GT(check["p_value"].get<double>(), 0.01);
  // The touches' own σ, weighed against the lengths' (sigma_by_kind).
  EXPECT_EQ(check["measurement_sigma_from"], "the identification's sigma_seat_touches_mm");
  EXPECT_GT(json["fit"]["sigma_seat_touches_mm"].get<double>(), 0.0);
  EXPECT_TRUE(json["fit"]["sigma_points_mm"].is_null());
  EXPECT_NE(run.out.find("Weights: weighted by the σ of their own residuals: seat touches "),
            std::string::npos)
      << run.out;
  EXPECT_NE(run.out.find("Validation SPAT (deviation from each seat's mean point, mm)"),
            std::string::npos);
  EXPECT_NE(run.out.find("Validation SPAT against prediction: 2·RMS "), std::string::npos)
      << run.out;
  EXPECT_EQ(run.out.find("No reference points and no --validation"), std::string::npos);
  const std::string html = ReadFile(dir.File("seats/report.html"));
  EXPECT_NE(html.find("id=\"validation-spat-table\""), std::string::npos);
  EXPECT_NE(html.find("4 seats' touches from"), std::string::npos);
  EXPECT_EQ((run.out + run.err).find("identification pose"), std::string::npos) << run.out;
  EXPECT_TRUE(validation["lengths"].is_null());
  // Lengths between the validation's seats (a ball bar it did not see).
  const auto [ball_bar, ball_bar_run] = calibrate(
      dir.File("touches.csv"), "lengths", " --validation_artifacts=" + dir.File("lengths.yaml"));
  const auto& lengths = ball_bar["validation"]["lengths"];
  ASSERT_TRUE(lengths.is_object());
  ASSERT_EQ(lengths["after"]["lengths"].size(), 5u);
  EXPECT_EQ(lengths["after"]["lengths"][3]["to"], "V4");
  EXPECT_GT(lengths["before"]["rms_mm"].get<double>(), 0.3);  // the nominal: 0.55 mm
  EXPECT_LT(lengths["after"]["rms_mm"].get<double>(), 0.02);  // 0.0087 mm
  EXPECT_NEAR(lengths["prediction"]["observed_rms_mm"].get<double>(),
              lengths["after"]["rms_mm"].get<double>(), 1e-12);
  EXPECT_LT(lengths["prediction"]["ratio"].get<double>(), 2.5);
  EXPECT_NE(ball_bar_run.out.find("Validation lengths (measured − model, mm): max |e| "),
            std::string::npos);
  EXPECT_NE(ball_bar_run.out.find("Validation lengths against prediction: RMS "),
            std::string::npos);
  EXPECT_NE(ReadFile(dir.File("lengths/report.html")).find("id=\"validation-length-table\""),
            std::string::npos);
  // Validation lengths need validation seats, and name only theirs.
  for (const auto& [validation, artifacts, message] :
       std::vector<std::tuple<std::string, std::string, std::string>>{
           {kValid, dir.File("lengths.yaml"),
            "lengths.yaml: validation lengths are between validation seats: --validation needs "
            "seat touches"},
           {dir.File("touches.csv"), kLengths, "lengths.yaml:2:"}}) {
    const RunResult r =
        RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + kSeats +
                   " --validation=" + validation + " --validation_artifacts=" + artifacts +
                   " --out_dir=" + dir.File("refused"));
    EXPECT_EQ(r.status, 1) << r.err;
    EXPECT_NE(r.err.find(message), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir.File("refused")));
  }
  // Touches and reference points in one validation file: both are judged.
  ASSERT_EQ(RunCommand(Bin("armcal_simulate") + " --model=config/gao2016_table3.yaml" +
                       " --num_poses=50 --seed=78 --noise_mm=0.01 --out=" + dir.File("p.csv"))
                .status,
            0);
  std::string mixed = "id,q1,q2,q3,q4,q5,q6,x,y,z,seat\n";
  for (const std::string& file : {dir.File("p.csv"), dir.File("touches.csv")}) {
    std::istringstream rows(ReadFile(file));
    std::string line, header;
    while (std::getline(rows, line)) {
      if (line.empty() || line[0] == '#') continue;
      if (header.empty()) {
        header = line;
        continue;
      }
      mixed += line + (header.find("seat") == std::string::npos ? ",\n" : "\n");
    }
  }
  ASSERT_NE(ReadFile(dir.File("touches.csv")).find("id,q1,q2,q3,q4,q5,q6,x,y,z,seat"),
            std::string::npos)
      << "the simulated touches' header changed";
  const auto [both, both_run] = calibrate(dir.Write("mixed.csv", mixed), "mixed");
  EXPECT_EQ(both["validation"]["num_poses"], 50);
  EXPECT_TRUE(both["validation"]["prediction"].is_object());
  EXPECT_EQ(both["validation"]["spat"]["num_touches"], 80);
  // Touches of another arm (the nominal itself): the calibrated model
  // spreads them more than the starting model, beyond chance.
  ASSERT_EQ(RunCommand(Bin("armcal_simulate") + " --model=" + kNominal +
                       " --num_poses=0 --seats=" + seats + " --touches_per_seat=20" +
                       " --touch_noise_mm=0.01 --seed=79 --out=" + dir.File("other.csv"))
                .status,
            0);
  const auto [other, other_run] = calibrate(dir.File("other.csv"), "other");
  const std::string said = other_run.out + other_run.err;
  EXPECT_NE(said.find("validation: the calibrated model spreads the validation's seat touches no "
                      "less than the starting model (SPAT 2·RMS "),
            std::string::npos)
      << said;
  EXPECT_NE(said.find("validation: the seat touches' spread after calibration (SPAT 2·RMS "),
            std::string::npos)
      << said;
  // The identification's own touches measure the fit.
  const auto [same, same_run] = calibrate(kSeats, "same");
  EXPECT_NE((same_run.out + same_run.err)
                .find("every one of its 60 poses is an identification pose, the same "
                      "joint readings and seat as in " +
                      kSeats),
            std::string::npos)
      << same_run.out;
}

// σ inflation in report.json for every estimated parameter; above
// --sigma_inflation_limit (5 here: the seed arm's 50 poses reach 9.3 for
// joint 4's parameters) the parameters are named in the JSON, the console,
// the warnings and report.html.
TEST(Apps, WeaklyDeterminedParametersInEveryOutput) {
  testing::TempDir dir;
  const std::string calibrate =
      Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + kIdent + " --out_dir=";
  RunResult r = RunCommand(calibrate + dir.File("default") + " --quiet");
  ASSERT_EQ(r.status, 0) << r.err;
  auto json = nlohmann::json::parse(ReadFile(dir.File("default/report.json")));
  EXPECT_TRUE(json["identifiability"]["weakly_determined"].empty());
  for (const auto& p : json["parameters"]) {
    EXPECT_EQ(p["sigma_inflation"].is_null(), p["status"] != "estimated") << p["name"];
  }
  r = RunCommand(calibrate + dir.File("strict") + " --sigma_inflation_limit=5");
  ASSERT_EQ(r.status, 0) << r.err;
  json = nlohmann::json::parse(ReadFile(dir.File("strict/report.json")));
  const auto& weak = json["identifiability"]["weakly_determined"];
  EXPECT_EQ(std::set<std::string>(weak.begin(), weak.end()),
            (std::set<std::string>{"theta4", "d4", "a4", "alpha4"}));
  for (const auto& p : json["parameters"]) {
    if (std::find(weak.begin(), weak.end(), p["name"]) != weak.end()) {
      EXPECT_GT(p["sigma_inflation"].get<double>(), 5.0) << p["name"];
    } else if (!p["sigma_inflation"].is_null()) {
      EXPECT_LE(p["sigma_inflation"].get<double>(), 5.0) << p["name"];
    }
  }
  EXPECT_NE(r.out.find("weakly determined (see the warnings): "), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("warning: weakly determined: a4 ± "), std::string::npos) << r.out;
  const std::string html = ReadFile(dir.File("strict/report.html"));
  EXPECT_NE(html.find("4 weakly determined</span>"), std::string::npos);
  EXPECT_EQ(CountOccurrences(html, "weak: σ ×"), 4u);
}

// Poses of joints 2 and 3 in swapped columns converge to a fit of 248 mm
// RMS with the arm rebuilt: the corrections are named in report.json, the
// console, the warnings and report.html; the flags set the limits.
TEST(Apps, LargeCorrectionsInEveryOutput) {
  testing::TempDir dir;
  std::string poses = ReadFile(SourcePath(kIdent));
  const size_t header = poses.find("id,q1,q2,q3,");
  ASSERT_NE(header, std::string::npos);
  poses.replace(header, 12, "id,q1,q3,q2,");
  const std::string swapped = dir.Write("swapped.csv", poses);
  const std::string calibrate = Bin("armcal_calibrate") + " --model=" + kNominal + " --out_dir=";
  RunResult r = RunCommand(calibrate + dir.File("shipped") + " --quiet --poses=" + kIdent);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(nlohmann::json::parse(ReadFile(dir.File("shipped/report.json")))["large_corrections"]
                  .empty());
  r = RunCommand(calibrate + dir.File("swapped") + " --poses=" + swapped);
  ASSERT_EQ(r.status, 0) << r.err;
  const auto json = nlohmann::json::parse(ReadFile(dir.File("swapped/report.json")));
  EXPECT_GE(json["large_corrections"].size(), 3u);
  bool warned = false;
  for (const auto& w : json["warnings"]) {
    warned |= w.get<std::string>().rfind("large corrections: ", 0) == 0;
  }
  EXPECT_TRUE(warned);
  EXPECT_NE(r.out.find("warning: large corrections: "), std::string::npos) << r.out;
  const std::string html = ReadFile(dir.File("swapped/report.html"));
  EXPECT_NE(html.find("large corrections: "), std::string::npos);  // the warning
  EXPECT_NE(html.find(std::to_string(json["large_corrections"].size()) +
                      " large corrections</span> (see Warnings)"),
            std::string::npos);
  EXPECT_EQ(CountOccurrences(html, ">large correction</span>"), json["large_corrections"].size());
  r = RunCommand(calibrate + dir.File("off") +
                 " --quiet --large_correction_mm=0 --large_correction_deg=0 --poses=" + swapped);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(
      nlohmann::json::parse(ReadFile(dir.File("off/report.json")))["large_corrections"].empty());
  ExpectCleanError(
      RunCommand(calibrate + dir.File("bad") + " --large_correction_deg=-1 --poses=" + kIdent),
      "armcal_calibrate", "--large_correction_deg must be ≥ 0 (0: no check), got -1");
  EXPECT_FALSE(std::filesystem::exists(dir.File("bad")));
}

// A model with a prior: the report says what it used and how much the data
// decide each parameter; the calibrated model keeps the prior and loads
// again; the flags set, replace or drop it; a bad σ is one line, status 1.
TEST(Apps, PriorsFromTheModelAndTheFlags) {
  testing::TempDir dir;
  std::string model = ReadFile(SourcePath(kNominal));
  model += "prior:\n  length_mm: 0.5\n  angle_deg: 0.1\n  parameters: {d3: 0.2}\n";
  const std::string path = dir.Write("prior.yaml", model);
  RunResult r = RunCommand(Bin("armcal_calibrate") + " --model=" + path + " --poses=" + kIdent +
                           " --quiet --out_dir=" + dir.File("a"));
  ASSERT_EQ(r.status, 0) << r.err;
  auto json = nlohmann::json::parse(ReadFile(dir.File("a/report.json")));
  EXPECT_DOUBLE_EQ(json["prior"]["length_mm"].get<double>(), 0.5);
  EXPECT_NEAR(json["prior"]["angle_deg"].get<double>(), 0.1, 1e-12);
  EXPECT_NEAR(json["prior"]["parameters"]["d3"].get<double>(), 0.2, 1e-12);
  int with_fraction = 0;
  for (const auto& p : json["parameters"]) {
    if (p["status"] != "estimated") continue;
    ASSERT_FALSE(p["prior_sigma"].is_null()) << p["name"];
    const double f = p["data_fraction"].get<double>();
    EXPECT_GE(f, 0.0);
    EXPECT_LE(f, 1.0);
    ++with_fraction;
  }
  EXPECT_EQ(with_fraction, 23);
  EXPECT_LT(json["fit"]["effective_parameters"].get<double>(), 23.0);
  const ArmModel calibrated = io::LoadModel(dir.File("a/calibrated_model.yaml"));
  ASSERT_TRUE(calibrated.prior.has_value());
  EXPECT_DOUBLE_EQ(*calibrated.prior->length_mm, 0.5);
  ASSERT_EQ(calibrated.prior->parameters.size(), 1u);
  EXPECT_EQ(calibrated.prior->parameters[0].name, "d3");
  EXPECT_NE(ReadFile(dir.File("a/report.html")).find("id=\"prior-note\""), std::string::npos);
  // The flag replaces the file's default; --noprior drops the file's block.
  r = RunCommand(Bin("armcal_calibrate") + " --model=" + path + " --poses=" + kIdent +
                 " --prior_length_mm=2 --quiet --out_dir=" + dir.File("b"));
  ASSERT_EQ(r.status, 0) << r.err;
  json = nlohmann::json::parse(ReadFile(dir.File("b/report.json")));
  EXPECT_DOUBLE_EQ(json["prior"]["length_mm"].get<double>(), 2.0);
  r = RunCommand(Bin("armcal_calibrate") + " --model=" + path + " --poses=" + kIdent +
                 " --noprior --quiet --out_dir=" + dir.File("c"));
  ASSERT_EQ(r.status, 0) << r.err;
  json = nlohmann::json::parse(ReadFile(dir.File("c/report.json")));
  EXPECT_TRUE(json["prior"].is_null());
  EXPECT_TRUE(json["parameters"][0]["data_fraction"].is_null());
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" +
                              kIdent + " --prior_angle_deg=-0.1 --out_dir=" + dir.File("d")),
                   "armcal_calibrate",
                   "--prior_angle_deg must be a σ of 1e-6 to 1e6 deg (0: the model's), got -0.1");
  EXPECT_FALSE(std::filesystem::exists(dir.File("d")));
  const std::string zero =
      dir.Write("zero.yaml", ReadFile(SourcePath(kNominal)) + "prior: {length_mm: 0}\n");
  const RunResult bad = RunCommand(Bin("armcal_calibrate") + " --model=" + zero +
                                   " --poses=" + kIdent + " --out_dir=" + dir.File("e"));
  EXPECT_EQ(bad.status, 1);
  EXPECT_NE(bad.err.find("zero.yaml:"), std::string::npos) << bad.err;
  EXPECT_NE(bad.err.find("prior.length_mm: expected a standard deviation > 0 mm"),
            std::string::npos)
      << bad.err;
}

// Seat names are the user's text: markup, separators and YAML indicators
// pass through every program and file. (armcal_simulate wrote them bare in
// its CSV and YAML, which then did not read back, and report.html put
// parameter names such as seat_<b>x</b>_x into the page as markup.)
TEST(Apps, SeatNamesPassThroughEveryFile) {
  testing::TempDir dir;
  const std::string seats =
      dir.Write("seats.yaml",
                "seats:\n  \"<b>x</b>\": [600, 300, 100]\n  \"A,B: #c [d]\": [400, -500, 300]\n"
                "  \"D&*e\": [-300, 600, -100]\n");
  RunResult r = RunCommand(
      Bin("armcal_simulate") + " --model=config/gao2016_table3.yaml" + " --seats=" + seats +
      " --num_poses=0 --touches_per_seat=15 --touch_noise_mm=0.01 --out=" + dir.File("t.csv") +
      " --artifacts_out=" + dir.File("l.yaml"));
  ASSERT_EQ(r.status, 0) << r.err;
  r = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                 " --poses=" + dir.File("t.csv") + " --artifacts=" + dir.File("l.yaml") +
                 " --quiet --out_dir=" + dir.File("out"));
  ASSERT_EQ(r.status, 0) << r.err;
  const std::string html = ReadFile(dir.File("out/report.html"));
  EXPECT_EQ(html.find("<b>x</b>"), std::string::npos);
  EXPECT_NE(html.find("seat_&lt;b&gt;x&lt;/b&gt;_x"), std::string::npos);
  const auto json = nlohmann::json::parse(ReadFile(dir.File("out/report.json")));
  EXPECT_EQ(json["spat"]["after"].size(), 3u);
  EXPECT_EQ(json["lengths"]["after"]["lengths"].size(), 2u) << json["lengths"].dump();
  r = RunCommand(Bin("armcal_plan") + " --model=" + kNominal + " --seats=" + seats +
                 " --artifacts=" + dir.File("l.yaml") +
                 " --num_poses=12 --num_candidates=300 --out=" + dir.File("plan.csv"));
  ASSERT_EQ(r.status, 0) << r.err;
  const Observations plan = io::LoadExistingPoses(dir.File("plan.csv"), 6);
  std::set<std::string> touched;
  for (const SeatTouch& t : plan.seat_touches) touched.insert(t.seat);
  EXPECT_EQ(touched, (std::set<std::string>{"<b>x</b>", "A,B: #c [d]", "D&*e"}));
}

// Validation references in another frame than the arm's base (the
// tracker's): the comparison as given is metres off, the aligned one is not,
// and a warning says which to believe; in the base frame, no warning.
TEST(Apps, ValidationInAnotherFrameIsNamed) {
  testing::TempDir dir;
  RunResult r = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + kIdent +
                           " --validation=datasets/gao2016_tracker/valid_200.csv" +
                           " --quiet --out_dir=" + dir.File("other"));
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.err.find("mm after a best-fit rigid alignment: the references are in another "
                       "frame than the arm's base; judge the calibration by the aligned figures"),
            std::string::npos)
      << r.err;
  const auto json = nlohmann::json::parse(ReadFile(dir.File("other/report.json")));
  EXPECT_GT(json["validation"]["after"]["3d"]["rms"].get<double>(), 100.0);
  EXPECT_LT(json["validation"]["after_aligned"]["3d"]["rms"].get<double>(), 0.2);
  bool listed = false;
  for (const auto& w : json["warnings"])
    listed |= w.get<std::string>().rfind("validation:", 0) == 0;
  EXPECT_TRUE(listed);
  r = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + kIdent +
                 " --validation=" + kValid + " --quiet --out_dir=" + dir.File("same"));
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(r.err.find("validation:"), std::string::npos) << r.err;
}

// Calibrating from the truth can only add estimation error: the validation
// shows it, and a warning says so with what would help (from the nominal,
// ValidationInAnotherFrameIsNamed finds no validation warning).
TEST(Apps, ValidationNoCloserThanTheStartIsNamed) {
  testing::TempDir dir;
  const std::string truth = " --model=config/gao2016_table3.yaml";
  for (const std::string& poses : {kIdent + " --validation=" + kValid,
                                   kIdent + " --validation=" + kValid + " --prior_length_mm=0.3",
                                   kSeats + " --artifacts=" + kLengths +
                                       " --validation=datasets/gao2016_seats/valid_200.csv"}) {
    SCOPED_TRACE(poses);
    const RunResult r = RunCommand(Bin("armcal_calibrate") + truth + " --poses=" + poses +
                                   " --quiet --out_dir=" + dir.File("out"));
    ASSERT_EQ(r.status, 0) << r.err;
    const auto json = nlohmann::json::parse(ReadFile(dir.File("out/report.json")));
    const bool seats = poses.find("seats") != std::string::npos;
    const auto& v = json["validation"];
    const double before = v[seats ? "before_aligned" : "before"]["3d"]["rms"].get<double>();
    const double after = v[seats ? "after_aligned" : "after"]["3d"]["rms"].get<double>();
    EXPECT_GT(after, before);
    const std::string expected =
        std::string(
            "validation: the calibrated model is no closer to the references than the "
            "starting model (3-D RMS ") +
        (seats ? "after a best-fit alignment " : "");
    EXPECT_NE(r.err.find(expected), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(seats ? "the 60 poses determine the 21 free parameters of the arm"
                               : "the 50 poses determine the 23 free parameters of the arm"),
              std::string::npos)
        << r.err;
    const bool priors = poses.find("prior") != std::string::npos;
    EXPECT_EQ(r.err.find("or tighten the priors") != std::string::npos, priors) << r.err;
    EXPECT_EQ(r.err.find("give the starting model's tolerances as priors") != std::string::npos,
              !priors)
        << r.err;
    bool listed = false;
    for (const auto& w : json["warnings"]) listed |= w.get<std::string>().rfind(expected, 0) == 0;
    EXPECT_TRUE(listed);
    // Without priors, the identification data alone say as much: the Wald
    // test does not contradict the start.
    const auto& test = json["fit"]["start_test"];
    if (priors) {
      EXPECT_TRUE(test.is_null());
      continue;
    }
    ASSERT_TRUE(test.is_object());
    EXPECT_EQ(test["test"], "wald_f");
    EXPECT_GT(test["p_value"].get<double>(), 0.05);
    EXPECT_FALSE(test["start_contradicted"].get<bool>());
    EXPECT_NE(r.err.find("the data do not show the starting model to be wrong"), std::string::npos)
        << r.err;
  }
}

// The correlation heatmap of report.html shows every free parameter up to
// 64; beyond, the seats' coordinates are left out and named in a note (200
// seats made a 50 MB page), while report.json keeps the whole matrix.
TEST(Apps, HeatmapLeavesOutTheSeatsOfLargeArtifacts) {
  testing::TempDir dir;
  std::string seats = "seats:\n";
  for (int k = 0; k < 22; ++k) {  // a ring of 22 seats, 700 mm out
    const double angle = 2.0 * M_PI * k / 22;
    seats += "  S" + std::to_string(k) + ": [" + std::to_string(700 * std::cos(angle)) + ", " +
             std::to_string(700 * std::sin(angle)) + ", " + std::to_string(200 * (k % 2)) + "]\n";
  }
  const RunResult sim = RunCommand(
      Bin("armcal_simulate") + " --model=config/gao2016_table3.yaml --num_poses=0 --seats=" +
      dir.Write("seats.yaml", seats) +
      " --touches_per_seat=6 --touch_noise_mm=0.01 --seed=5 --lengths=S0-S11"
      " --length_sigma_mm=0.001 --artifacts_out=" +
      dir.File("lengths.yaml") + " --out=" + dir.File("touches.csv"));
  ASSERT_EQ(sim.status, 0) << sim.err;
  const struct {
    std::string poses;
    size_t free, shown;
  } cases[] = {{dir.File("touches.csv") + " --artifacts=" + dir.File("lengths.yaml"), 87, 21},
               {kSeats + " --artifacts=" + kLengths, 30, 30}};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.poses);
    const RunResult r = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                                   " --poses=" + c.poses + " --quiet --out_dir=" + dir.File("out"));
    ASSERT_EQ(r.status, 0) << r.err;
    const auto json = nlohmann::json::parse(ReadFile(dir.File("out/report.json")));
    EXPECT_EQ(json["correlation"]["names"].size(), c.free);
    const std::string html = ReadFile(dir.File("out/report.html"));
    EXPECT_EQ(CountOccurrences(html, "class=\"cell\""), c.shown * c.shown);
    const size_t note = html.find("The map leaves out the ");
    if (c.shown == c.free) {
      EXPECT_EQ(note, std::string::npos);
      continue;
    }
    ASSERT_NE(note, std::string::npos);
    const std::string expected =
        "The map leaves out the 66 seat coordinates (of 87 free parameters";
    EXPECT_EQ(html.compare(note, expected.size(), expected), 0) << html.substr(note, 200);
    EXPECT_EQ(html.find("seat_S3_y / "), html.find("seat_S3_y / ", note)) << "a seat in the map";
  }
}

// Thousands of gross errors would flood the terminal: the console lists the
// first 20 outliers and counts the rest, which report.json and report.html
// list each.
TEST(Apps, ConsoleListsTheFirstOutliersAndCountsTheRest) {
  testing::TempDir dir;
  const RunResult sim = RunCommand(Bin("armcal_simulate") +
                                   " --model=config/gao2016_table3.yaml --num_poses=200"
                                   " --noise_mm=0.05 --seed=4 --out=" +
                                   dir.File("clean.csv"));
  ASSERT_EQ(sim.status, 0) << sim.err;
  // 30 rows, every sixth from the first, 5 mm off in z.
  std::istringstream clean(ReadFile(dir.File("clean.csv")));
  std::string text, line;
  int row = 0;
  while (std::getline(clean, line)) {
    if (!line.empty() && line[0] != '#' && line.rfind("id,", 0) != 0 && row++ % 6 == 0 &&
        row <= 180) {
      const size_t comma = line.rfind(',');
      line = line.substr(0, comma + 1) + std::to_string(std::stod(line.substr(comma + 1)) + 5.0);
    }
    text += line + "\n";
  }
  const RunResult r = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                                 " --poses=" + dir.Write("gross.csv", text) +
                                 " --loss=cauchy --out_dir=" + dir.File("out"));
  ASSERT_EQ(r.status, 0) << r.err;
  const auto json = nlohmann::json::parse(ReadFile(dir.File("out/report.json")));
  ASSERT_EQ(json["outliers"].size(), 30u);
  const size_t at = r.out.find("Outliers (normalised residual");
  ASSERT_NE(at, std::string::npos) << r.out;
  const std::string listed = r.out.substr(at, r.out.find("\npass 1") - at);
  EXPECT_EQ(CountOccurrences(listed, "\n  line "), 20u) << listed;
  const int judged = json["robust"]["num_poses_judged"].get<int>();
  EXPECT_EQ(judged, json["fit"]["num_observations"].get<int>());
  EXPECT_NEAR(json["robust"]["outliers_expected_by_chance"].get<double>(), judged * 1.1339e-3,
              1e-6 * judged);
  EXPECT_NE(listed.find("; clean data would list "), std::string::npos) << listed;
  EXPECT_NE(listed.find("\n  … and 10 more (report.json's outliers and report.html list each)"),
            std::string::npos)
      << listed;
  const std::string html = ReadFile(dir.File("out/report.html"));
  EXPECT_NE(html.find("Clean Gaussian data would list "), std::string::npos);
  const size_t table = html.find("<table id=\"outlier-table\">");
  ASSERT_NE(table, std::string::npos);
  EXPECT_EQ(CountOccurrences(html.substr(table, html.find("</table>", table) - table), "<tr><td>"),
            30u);
  for (const auto& o : json["outliers"]) {
    const std::string cell = "</td><td>" + o["id"].get<std::string>() + "</td>";
    EXPECT_NE(html.find(cell), std::string::npos) << o["id"];
  }
}

// Validation poses that are identification poses (the same file twice, or
// an overlapping split) are named: there the validation measures the fit.
TEST(Apps, ValidationPosesFromTheIdentificationAreNamed) {
  testing::TempDir dir;
  // The validation file with two identification rows (lines 4 and 9) pasted
  // after its own.
  const std::string ident = ReadFile(SourcePath(kIdent));
  auto line = [&ident](int number) {
    size_t at = 0;
    for (int k = 1; k < number; ++k) at = ident.find('\n', at) + 1;
    return ident.substr(at, ident.find('\n', at) + 1 - at);
  };
  const std::string text = ReadFile(SourcePath(kValid)) + line(4) + line(9);
  const std::string mixed = dir.Write("mixed.csv", text);
  const int mixed_lines = static_cast<int>(std::count(text.begin(), text.end(), '\n'));
  const struct {
    std::string validation, expected;
  } cases[] = {
      {kIdent, kIdent +
                   ": every one of its 50 poses is an identification pose, the same joint "
                   "readings and coordinates as in " +
                   kIdent +
                   ": there the validation "
                   "measures the fit, not the model"},
      {mixed, mixed +
                  ": 2 of its 202 poses are identification poses, the same joint readings "
                  "and coordinates as in " +
                  kIdent + " (line " + std::to_string(mixed_lines - 1) + " as its line 4, line " +
                  std::to_string(mixed_lines) + " as its line 9): there the validation"},
      {kValid, ""}};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.validation);
    const RunResult r =
        RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + kIdent +
                   " --validation=" + c.validation + " --quiet --out_dir=" + dir.File("out"));
    ASSERT_EQ(r.status, 0) << r.err;
    if (c.expected.empty()) {
      EXPECT_EQ(r.err.find("identification pose"), std::string::npos) << r.err;
      continue;
    }
    EXPECT_NE(r.err.find("warning: " + c.expected), std::string::npos) << r.err;
    const auto json = nlohmann::json::parse(ReadFile(dir.File("out/report.json")));
    bool listed = false;
    for (const auto& w : json["warnings"]) {
      listed |= w.get<std::string>().find(c.expected) != std::string::npos;
    }
    EXPECT_TRUE(listed);
  }
}

// A best-fit rigid alignment fits one or two points (nearly) exactly: below
// three validation points there are no aligned figures (they read 0.0000 mm),
// and with seat data, whose placement the validation as given includes, a
// warning says so.
TEST(Apps, AlignedValidationNeedsThreePoints) {
  testing::TempDir dir;
  const std::string lines = ReadFile(SourcePath(kValid));
  std::string two;
  size_t at = 0;
  for (int kept = 0; kept < 3;) {  // header and two rows, comments dropped
    const size_t end = lines.find('\n', at) + 1;
    if (lines[at] != '#') {
      two += lines.substr(at, end - at);
      ++kept;
    }
    at = end;
  }
  const std::string valid2 = dir.Write("valid2.csv", two);
  RunResult r = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + kSeats +
                           " --artifacts=" + kLengths + " --validation=" + valid2 +
                           " --quiet --out_dir=" + dir.File("seats"));
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.err.find("warning: validation: 2 points are too few for a best-fit rigid alignment "
                       "(it needs 3)"),
            std::string::npos)
      << r.err;
  auto json = nlohmann::json::parse(ReadFile(dir.File("seats/report.json")));
  EXPECT_EQ(json["validation"]["num_poses"], 2);
  EXPECT_TRUE(json["validation"]["after_aligned"].is_null());
  EXPECT_EQ(ReadFile(dir.File("seats/report.html")).find("best-fit rigid alignment, validation"),
            std::string::npos);
  r = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + kIdent +
                 " --validation=" + valid2 + " --out_dir=" + dir.File("points"));
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(r.err.find("validation:"), std::string::npos) << r.err;  // as given is the measure
  EXPECT_EQ(r.out.find("best-fit alignment"), std::string::npos) << r.out;
  json = nlohmann::json::parse(ReadFile(dir.File("points/report.json")));
  EXPECT_TRUE(json["validation"]["after_aligned"].is_null());
}

TEST(Apps, SeatAndTrackerDatasetsCalibrate) {
  testing::TempDir dir;
  RunResult r = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                           " --poses=datasets/gao2016_seats/seats_60.csv"
                           " --artifacts=datasets/gao2016_seats/lengths.yaml"
                           " --validation=datasets/gao2016_seats/valid_200.csv --quiet --out_dir=" +
                           dir.File("seats"));
  ASSERT_EQ(r.status, 0) << r.err;
  auto json = nlohmann::json::parse(ReadFile(dir.File("seats/report.json")));
  EXPECT_EQ(json["spat"]["after"].size(), 3u);
  EXPECT_LT(json["spat"]["after"][0]["max_mm"].get<double>(),
            json["spat"]["before"][0]["max_mm"].get<double>() / 20);
  EXPECT_LT(json["lengths"]["after"]["max_abs_mm"].get<double>(), 0.01);
  EXPECT_LT(json["validation"]["after_aligned"]["3d"]["rms"].get<double>(), 0.02);
  EXPECT_NEAR(json["validation"]["before_aligned"]["3d"]["rms"].get<double>(), 1.1851, 1e-4);
  // As given, the validation is off by where the arm stands (1.1 mm), which
  // seats do not fix: a warning says to judge by the aligned figures.
  EXPECT_NE(r.err.find("warning: validation: the calibrated model's points differ from the "
                       "references by 1.095 mm (3-D RMS) as given, by 0.0101 mm after a best-fit "
                       "rigid alignment: seat touches do not fix where the arm stands"),
            std::string::npos)
      << r.err;
  EXPECT_TRUE(json["identifiability"]["scale_observable"].get<bool>());
  // Couplings with the seats name the seats in words; report.json keeps
  // every coordinate's term.
  EXPECT_NE(r.err.find("warning: coupled parameters: Δtheta1 moves the positions of seats A, B, C "
                       "(report.json has each term); theta1 is held"),
            std::string::npos)
      << r.err;
  EXPECT_EQ(r.err.find("Δseat_"), std::string::npos) << r.err;
  EXPECT_NE(
      json["identifiability"]["couplings"][0]["relation"].get<std::string>().find("Δseat_A_x = "),
      std::string::npos);
  // No reference points: the fit has no reference-point statistics.
  EXPECT_TRUE(json["fit"]["before"].is_null());
  EXPECT_TRUE(json["fit"]["after"].is_null());
  EXPECT_TRUE(json["prior"].is_null());
  const std::string html = ReadFile(dir.File("seats/report.html"));
  EXPECT_NE(html.find("id=\"spat\""), std::string::npos);
  EXPECT_NE(html.find("<details><summary>every term</summary>Δseat_A_x = "), std::string::npos);
  EXPECT_NE(html.find("After calibration, validation poses, as given"), std::string::npos);
  // The per-pose plots show what the validation is judged by: the errors
  // after the alignment (0.01 mm), not the arm's placement (1.1 mm).
  EXPECT_NE(html.find("Errors per validation pose after a best-fit rigid alignment"),
            std::string::npos);
  // The summary gives the aligned validation error, SPAT and the lengths;
  // no table of the identification data's (no) reference points.
  EXPECT_NE(
      html.find("best-fit rigid alignment, validation poses</td><td>1.1851 mm before → 0.0101 mm "
                "after"),
      std::string::npos);
  EXPECT_NE(html.find("SPAT, largest max |d| of the 3 seats</td><td>2.0879 mm before → 0.0409"),
            std::string::npos);
  EXPECT_NE(html.find("lengths, max |measured − model|</td><td>0.3563 mm before → 0.0006"),
            std::string::npos);
  EXPECT_EQ(html.find("id=\"table-ident-after\""), std::string::npos);
  EXPECT_EQ(html.find("(0 poses"), std::string::npos);
  // Without validation poses, nothing has point errors: a sentence says what
  // shows the calibration instead of tables and plots of zeros.
  r = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                 " --poses=datasets/gao2016_seats/seats_60.csv"
                 " --artifacts=datasets/gao2016_seats/lengths.yaml --out_dir=" +
                 dir.File("seats_alone"));
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(r.out.find("(0 poses"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("No reference points and no --validation: the seats' SPAT below"),
            std::string::npos)
      << r.out;
  const std::string alone = ReadFile(dir.File("seats_alone/report.html"));
  EXPECT_EQ(alone.find("(0 poses"), std::string::npos);
  EXPECT_EQ(alone.find("id=\"error-plots\""), std::string::npos);
  EXPECT_EQ(alone.find("id=\"histogram\""), std::string::npos);
  EXPECT_NE(alone.find("No reference points among the identification data"), std::string::npos);
  EXPECT_NE(alone.find("id=\"spat\""), std::string::npos);
  // The point uncertainty at the touches' articulations (it said "Not available").
  const auto alone_json = nlohmann::json::parse(ReadFile(dir.File("seats_alone/report.json")));
  ASSERT_TRUE(alone_json["point_uncertainty"].is_object());
  EXPECT_EQ(alone_json["point_uncertainty"]["num_poses"].get<int>(), 60);
  EXPECT_GT(alone_json["point_uncertainty"]["mean_mm"].get<double>(), 0.0);
  EXPECT_EQ(alone.find("Not available"), std::string::npos);
  // An unknown seat in the artifacts is an error with file and line.
  const std::string bad =
      dir.Write("bad.yaml", "lengths:\n  - {from: A, to: Q, length_mm: 5, sigma_mm: 1}\n");
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                              " --poses=datasets/gao2016_seats/seats_60.csv --artifacts=" + bad +
                              " --out_dir=" + dir.File("x")),
                   "armcal_calibrate", "bad.yaml:2:19: lengths[1].to: unknown seat \"Q\"");
  r = RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                 " --poses=datasets/gao2016_tracker/ident_50.csv"
                 " --validation=datasets/gao2016_tracker/valid_200.csv --estimate_base_frame"
                 " --out_dir=" +
                 dir.File("tracker"));
  ASSERT_EQ(r.status, 0) << r.err;
  json = nlohmann::json::parse(ReadFile(dir.File("tracker/report.json")));
  EXPECT_EQ(json["identifiability"]["rank"], 27);
  EXPECT_EQ(json["identifiability"]["num_parameters"], 31);
  EXPECT_LT(json["validation"]["after"]["3d"]["rms"].get<double>(), 0.05);
  EXPECT_TRUE(json["base_frame"]["quaternion_wxyz"].is_array());
  // The console and report.html give the instrument's frame in words.
  const auto& big_t = json["base_frame"]["T_instrument_mm"];
  const std::string frame = "R a rotation of ";
  const std::string translation = "T = (" + io::FormatFixed(big_t[0].get<double>(), 3) + ", " +
                                  io::FormatFixed(big_t[1].get<double>(), 3) + ", " +
                                  io::FormatFixed(big_t[2].get<double>(), 3) + ") mm";
  EXPECT_NE(r.out.find("Instrument frame: x_instrument = R·p_base + T, " + frame),
            std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find(translation), std::string::npos) << r.out;
  EXPECT_NE(ReadFile(dir.File("tracker/report.html")).find(translation), std::string::npos);
  bool named = false;
  for (const auto& c : json["identifiability"]["couplings"]) {
    named |= c["fixed"] == "theta1" &&
             c["relation"].get<std::string>().find("base_rz") != std::string::npos;
  }
  EXPECT_TRUE(named);
}

// The CSV rows of `path` after the header, split at commas.
std::vector<std::vector<std::string>> CsvRows(const std::string& path) {
  std::vector<std::vector<std::string>> rows;
  std::stringstream text(ReadFile(path));
  std::string line;
  std::getline(text, line);
  while (std::getline(text, line)) {
    std::vector<std::string> fields;
    std::stringstream s(line);
    std::string f;
    while (std::getline(s, f, ',')) fields.push_back(f);
    rows.push_back(fields);
  }
  return rows;
}

// The industrial arm's tracker data: the dh model with beta and the mdh
// model (probe_x, probe_y freed: they carry dh's a6 and alpha6) reach the
// noise floor (σ√3 = 0.0866 mm 3-D RMS) and say their convention
// everywhere; the plain dh model (no beta) is told about axes 2 and 3.
TEST(Apps, IndustrialArmInDhWithBetaAndInMdh) {
  testing::TempDir dir;
  const std::string data =
      " --poses=datasets/industrial6_tracker/ident_60.csv"
      " --validation=datasets/industrial6_tracker/valid_200.csv --estimate_base_frame --quiet";
  std::string text = ReadFile(SourcePath("config/industrial6_nominal.yaml"));
  text.replace(text.find(", beta: 0}"), 10, "}");
  const std::string plain = dir.Write("plain.yaml", text);
  struct Run {
    std::string name, args, convention;
  };
  for (const Run& run : {Run{"dh", " --model=config/industrial6_nominal.yaml", "dh"},
                         Run{"mdh",
                             " --model=config/industrial6_nominal_mdh.yaml"
                             " --free=probe_x,probe_y",
                             "mdh"},
                         Run{"plain", " --model=" + plain, "dh"}}) {
    SCOPED_TRACE(run.name);
    const std::string out = dir.File(run.name);
    const RunResult r = RunCommand(Bin("armcal_calibrate") + run.args + data + " --out_dir=" + out);
    ASSERT_EQ(r.status, 0) << r.err;
    const auto report = nlohmann::json::parse(ReadFile(out + "/report.json"));
    EXPECT_EQ(report["convention"], run.convention);
    const std::string model = ReadFile(out + "/calibrated_model.yaml");
    EXPECT_NE(model.find("\nconvention: " + run.convention + "\n"), std::string::npos);
    EXPECT_NE(ReadFile(out + "/report.html").find("convention " + run.convention),
              std::string::npos);
    const double rms = report["validation"]["after"]["3d"]["rms"].get<double>();
    const auto& near_parallel = report["identifiability"]["near_parallel"];
    if (run.name == "plain") {
      EXPECT_GT(rms, 2.0 * 0.0866);
      ASSERT_EQ(near_parallel.size(), 1u);
      EXPECT_EQ(near_parallel[0]["axes"], nlohmann::json::array({2, 3}));
      EXPECT_EQ(near_parallel[0]["suggestion"], "add beta: 0 to link 2");
      EXPECT_EQ(near_parallel[0]["offsets"][0]["name"], "d2");
      EXPECT_TRUE(near_parallel[0]["offsets"][0]["stddev"].is_number());
      EXPECT_NE(report["warnings"].dump().find("axes 2 and 3 are"), std::string::npos);
      // Freeing d3, which the model couples with d2 exactly, lowers the fit,
      // but sends d2 and d3 hundreds of metres away: held again, and said.
      const auto& released = report["identifiability"]["released"];
      EXPECT_EQ(released["outcome"], "moved_far");
      EXPECT_EQ(released["kept"], false);
      EXPECT_EQ(released["parameters"], nlohmann::json::array({"d3"}));
      EXPECT_LT(released["p_value"].get<double>(), 1e-10);
      EXPECT_NE(report["warnings"].dump().find(
                    "couplings of the starting model that the solution breaks: freeing d3 lowers "
                    "the fit (fit RMS "),
                std::string::npos);
      EXPECT_EQ(report["solver"]["passes"].size(), 1u);
      // The calibration with beta says that the data show the tilt.
      const auto& trial = near_parallel[0]["with_beta"];
      EXPECT_TRUE(trial["tilt_shown"].get<bool>());
      EXPECT_EQ(trial["test"], "nested_f");
      EXPECT_LT(trial["p_value"].get<double>(), 1e-10);
      EXPECT_LT(trial["fit_rms_mm"].get<double>(), 0.5 * report["fit"]["rms_mm"].get<double>());
      EXPECT_NE(near_parallel[0]["message"].get<std::string>().find("the data show the tilt"),
                std::string::npos);
      // With the noise stated, the validation fails its prediction, and the
      // tilt comes first among what the model may miss.
      const RunResult stated = RunCommand(Bin("armcal_calibrate") + run.args + data +
                                          " --noise_mm=0.05 --out_dir=" + out + "_stated");
      ASSERT_EQ(stated.status, 0) << stated.err;
      EXPECT_NE(stated.err.find("or the model misses what they show (the tilt of axes 2 and 3, "
                                "which no beta describes"),
                std::string::npos)
          << stated.err;
      // Under a robust loss with the noise stated, Wald's test of beta, as χ².
      const RunResult robust =
          RunCommand(Bin("armcal_calibrate") + run.args + data +
                     " --loss=huber --noise_mm=0.05 --out_dir=" + out + "_huber");
      ASSERT_EQ(robust.status, 0) << robust.err;
      const auto huber = nlohmann::json::parse(ReadFile(out + "_huber/report.json"));
      const auto& wald = huber["identifiability"]["near_parallel"][0]["with_beta"];
      EXPECT_EQ(wald["test"], "wald_chi2");
      EXPECT_EQ(wald["dof"], nlohmann::json::parse("[1.0, null]"));
      EXPECT_TRUE(wald["tilt_shown"].get<bool>());
    } else {
      EXPECT_LT(rms, 1.25 * 0.0866);
      EXPECT_TRUE(near_parallel.empty());
      const std::string beta = run.name == "dh" ? "beta2" : "beta3";
      bool found = false;
      for (const auto& p : report["parameters"]) {
        if (p["name"] == beta) found = p["status"] == "estimated" && p["unit"] == "deg";
      }
      EXPECT_TRUE(found) << beta;
      EXPECT_NE(model.find("beta: "), std::string::npos);
      // The calibrated model converts joint readings (armcal_apply).
      const RunResult apply = RunCommand(Bin("armcal_apply") + " --model=" + out +
                                         "/calibrated_model.yaml --in=datasets/"
                                         "industrial6_tracker/valid_200.csv --out=" +
                                         out + "/xyz.csv");
      EXPECT_EQ(apply.status, 0) << apply.err;
    }
  }
  // A plan for the mdh model names its convention too.
  const RunResult plan = RunCommand(Bin("armcal_plan") +
                                    " --model=config/industrial6_nominal_mdh.yaml --num_poses=30 "
                                    "--num_candidates=500 --out=" +
                                    dir.File("plan.csv") + " --report=" + dir.File("plan.json"));
  ASSERT_EQ(plan.status, 0) << plan.err;
  EXPECT_EQ(nlohmann::json::parse(ReadFile(dir.File("plan.json")))["convention"], "mdh");
}

TEST(Apps, PlanWritesPosesWithinTheLimitsTheSameForTheSameSeed) {
  testing::TempDir dir;
  const std::string plan = Bin("armcal_plan") + " --model=" + kNominal + " --num_candidates=800";
  const RunResult r = RunCommand(plan + " --num_poses=12 --out=" + dir.File("a.csv") +
                                 " --report=" + dir.File("plan.json"));
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.out.find("point uncertainty (RMS over the workspace)"), std::string::npos) << r.out;
  EXPECT_EQ(ReadFile(dir.File("a.csv")).substr(0, 21), "id,q1,q2,q3,q4,q5,q6\n");
  const ArmModel nominal = io::LoadModel(SourcePath(kNominal));
  const auto rows = CsvRows(dir.File("a.csv"));
  ASSERT_EQ(rows.size(), 12u);
  for (const auto& row : rows) {
    ASSERT_EQ(row.size(), 7u);
    for (int j = 0; j < 6; ++j) {
      EXPECT_GE(std::stod(row[j + 1]), RadToDeg(nominal.joint_limits[j].min) - 1e-6);
      EXPECT_LE(std::stod(row[j + 1]), RadToDeg(nominal.joint_limits[j].max) + 1e-6);
    }
  }
  const auto report = nlohmann::json::parse(ReadFile(dir.File("plan.json")));
  EXPECT_EQ(report["num_poses"], 12);
  EXPECT_EQ(report["criterion"], "v");
  EXPECT_LT(report["plan"]["point_rms_mm"].get<double>(),
            report["random"]["point_rms_mm"].get<double>());
  EXPECT_EQ(report["parameters"].size(), 23u);
  EXPECT_TRUE(report["existing"].is_null());
  // Stopping early: null until the first rows determine the 23 parameters
  // (8 poses, 24 equations), then falling to the plan's.
  const auto& prefix = report["prefix_point_rms_mm"];
  ASSERT_EQ(prefix.size(), 12u);
  for (int k = 0; k < 7; ++k) EXPECT_TRUE(prefix[k].is_null()) << k;
  for (int k = 8; k < 12; ++k) {
    EXPECT_LE(prefix[k].get<double>(), prefix[k - 1].get<double>()) << k;
  }
  EXPECT_EQ(prefix[11], report["plan"]["point_rms_mm"]);
  EXPECT_NE(r.out.find("stopping early, the first 8 rows: "), std::string::npos) << r.out;

  // The same seed: the same bytes; another seed: other poses.
  ASSERT_EQ(RunCommand(plan + " --num_poses=12 --quiet --out=" + dir.File("b.csv")).status, 0);
  EXPECT_EQ(ReadFile(dir.File("a.csv")), ReadFile(dir.File("b.csv")));
  ASSERT_EQ(RunCommand(plan + " --num_poses=12 --quiet --seed=2 --out=" + dir.File("c.csv")).status,
            0);
  EXPECT_NE(ReadFile(dir.File("a.csv")), ReadFile(dir.File("c.csv")));

  // Adding to poses already measured: the report compares the two.
  const RunResult more =
      RunCommand(plan + " --num_poses=5 --existing=" + kIdent + " --out=" + dir.File("more.csv") +
                 " --report=" + dir.File("more.json"));
  ASSERT_EQ(more.status, 0) << more.err;
  const auto added = nlohmann::json::parse(ReadFile(dir.File("more.json")));
  EXPECT_LT(added["plan"]["point_rms_mm"].get<double>(),
            added["existing"]["point_rms_mm"].get<double>());
  EXPECT_NE(more.out.find("existing poses"), std::string::npos);

  // Seat touches and the lengths between their seats count as
  // armcal_calibrate counts them; alone they cannot fix theta1 and d1.
  const RunResult seats =
      RunCommand(plan + " --num_poses=5 --quiet --existing=" + kSeats + " --artifacts=" + kLengths +
                 " --out=" + dir.File("s.csv") + " --report=" + dir.File("s.json"));
  ASSERT_EQ(seats.status, 0) << seats.err;
  const auto with_seats = nlohmann::json::parse(ReadFile(dir.File("s.json")));
  EXPECT_TRUE(with_seats["plan"]["determined"].get<bool>());
  EXPECT_FALSE(with_seats["existing"]["determined"].get<bool>());
  EXPECT_NE(seats.err.find("the existing observations alone cannot determine theta1, d1 ("),
            std::string::npos)
      << seats.err;
  EXPECT_EQ(with_seats["inputs"]["artifacts"], kLengths);
  // An earlier plan, not yet measured (id,q1..qN), counts as the reference
  // points it will be: the existing poses predict what that plan did.
  const RunResult again =
      RunCommand(plan + " --num_poses=5 --quiet --existing=" + dir.File("a.csv") +
                 " --out=" + dir.File("again.csv") + " --report=" + dir.File("again.json"));
  ASSERT_EQ(again.status, 0) << again.err;
  const auto next_rows = CsvRows(dir.File("again.csv"));  // named after the existing p1..p12
  ASSERT_EQ(next_rows.size(), 5u);
  EXPECT_EQ(next_rows[0][0], "p13");
  EXPECT_EQ(next_rows[4][0], "p17");
  EXPECT_NEAR(nlohmann::json::parse(ReadFile(dir.File("again.json")))["existing"]["point_rms_mm"]
                      .get<double>() /
                  report["plan"]["point_rms_mm"].get<double>(),
              1.0, 1e-6);
}

// The model's prior: block counts in the plan as in armcal_calibrate;
// --noprior leaves the data alone.
TEST(Apps, PlanCountsTheModelsPrior) {
  testing::TempDir dir;
  const std::string model = dir.Write(
      "prior.yaml", ReadFile(SourcePath(kNominal)) +
                        "prior: {length_mm: 0.02, angle_deg: 0.01, parameters: {l: 0.5}}\n");
  const std::string plan = Bin("armcal_plan") + " --model=" + model +
                           " --num_candidates=800 --num_poses=12 --out=" + dir.File("plan.csv");
  const RunResult with = RunCommand(plan + " --report=" + dir.File("with.json"));
  ASSERT_EQ(with.status, 0) << with.err;
  EXPECT_NE(with.out.find("prior σ"), std::string::npos) << with.out;
  const RunResult without = RunCommand(plan + " --noprior --report=" + dir.File("without.json"));
  ASSERT_EQ(without.status, 0) << without.err;
  EXPECT_EQ(without.out.find("prior σ"), std::string::npos) << without.out;
  const auto a = nlohmann::json::parse(ReadFile(dir.File("with.json")));
  const auto b = nlohmann::json::parse(ReadFile(dir.File("without.json")));
  ASSERT_EQ(a["parameters"].size(), b["parameters"].size());
  for (size_t k = 0; k < a["parameters"].size(); ++k) {
    const auto& p = a["parameters"][k];
    const std::string name = p["name"];
    const bool angle = name.rfind("theta", 0) == 0 || name.rfind("alpha", 0) == 0;
    EXPECT_DOUBLE_EQ(p["prior_sigma"].get<double>(), name == "l" ? 0.5
                                                     : angle     ? 0.01
                                                                 : 0.02)
        << name;
    EXPECT_TRUE(b["parameters"][k]["prior_sigma"].is_null()) << name;
    EXPECT_LT(p["random_stddev"].get<double>(), b["parameters"][k]["random_stddev"].get<double>())
        << name;
  }
  EXPECT_LT(a["random"]["point_rms_mm"].get<double>(), b["random"]["point_rms_mm"].get<double>());
}

TEST(Apps, PlanChoosesOnlyFromTheCandidateFile) {
  testing::TempDir dir;
  std::string candidates = "id,q1,q2,q3,q4,q5,q6,note\n";
  sim::Rng rng(4);
  std::map<std::string, std::vector<std::string>> by_id;
  for (int i = 1; i <= 150; ++i) {
    std::vector<std::string> row = {"c" + std::to_string(i)};
    for (int j = 0; j < 6; ++j) row.push_back(std::to_string(std::round(rng.Uniform(-100, 100))));
    by_id[row[0]] = row;
    for (const std::string& f : row) candidates += f + ",";
    candidates += "x\n";
  }
  candidates += "far,0,170,0,0,0,0,outside the limit of joint 2\n";
  candidates += "c7,0,0,0,0,0,0,a second c7\n";
  const std::string file = dir.Write("candidates.csv", candidates);
  const RunResult r =
      RunCommand(Bin("armcal_plan") + " --model=" + kNominal + " --candidates=" + file +
                 " --num_poses=20 --out=" + dir.File("plan.csv"));
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.err.find("1 candidate pose outside the model's joint limits left out (the first "
                       "at line 152)"),
            std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("candidates.csv: 1 id names a candidate pose already named (the first, "
                       "\"c7\" at lines 8 and 153)"),
            std::string::npos)
      << r.err;
  const auto rows = CsvRows(dir.File("plan.csv"));
  ASSERT_EQ(rows.size(), 20u);
  std::set<std::string> seen;
  for (const auto& row : rows) {
    ASSERT_TRUE(by_id.count(row[0])) << row[0];
    EXPECT_TRUE(seen.insert(row[0]).second) << row[0] << " twice";
    for (int j = 1; j <= 6; ++j) EXPECT_DOUBLE_EQ(std::stod(row[j]), std::stod(by_id[row[0]][j]));
  }

  // Seat touches as candidates: planned as seat touches, their seats named.
  const RunResult seats = RunCommand(Bin("armcal_plan") + " --model=" + kNominal +
                                     " --candidates=" + kSeats + " --artifacts=" + kLengths +
                                     " --num_poses=20 --quiet --out=" + dir.File("seats.csv"));
  ASSERT_EQ(seats.status, 0) << seats.err;
  EXPECT_EQ(ReadFile(dir.File("seats.csv")).substr(0, 26), "id,q1,q2,q3,q4,q5,q6,seat\n");
  for (const auto& row : CsvRows(dir.File("seats.csv"))) {
    ASSERT_EQ(row.size(), 8u);
    EXPECT_TRUE(row[7] == "A" || row[7] == "B" || row[7] == "C") << row[7];
  }
}

// --seats: the candidates are articulations that reach the seats, and the
// plan is of seat touches; measured (simulated), they calibrate the arm
// with the standard errors the plan predicted; as --existing they count as
// the touches they will be.
TEST(Apps, PlanPlansSeatTouches) {
  testing::TempDir dir;
  const std::string seats_yaml = "datasets/gao2016_seats/seats.yaml";
  const std::string plan = Bin("armcal_plan") + " --model=" + kNominal + " --seats=" + seats_yaml +
                           " --artifacts=" + kLengths + " --num_candidates=300 --noprior";
  const RunResult r = RunCommand(plan + " --num_poses=40 --out=" + dir.File("plan.csv") +
                                 " --report=" + dir.File("plan.json"));
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(ReadFile(dir.File("plan.csv")).substr(0, 26), "id,q1,q2,q3,q4,q5,q6,seat\n");
  EXPECT_NE(r.out.find("Pose plan: 40 poses (40 of them seat touches, v-optimal) from 300 "
                       "candidates"),
            std::string::npos)
      << r.out;
  const ArmModel nominal = io::LoadModel(SourcePath(kNominal));
  const auto seat_positions = io::LoadSeatPositions(SourcePath(seats_yaml));
  const auto rows = CsvRows(dir.File("plan.csv"));
  ASSERT_EQ(rows.size(), 40u);
  std::set<std::string> touched;
  for (const auto& row : rows) {
    ASSERT_EQ(row.size(), 8u);
    Eigen::VectorXd q(6);
    for (int j = 0; j < 6; ++j) q[j] = DegToRad(std::stod(row[j + 1]));
    ASSERT_TRUE(seat_positions.count(row[7])) << row[7];
    touched.insert(row[7]);
    // Readings rounded to 1e-6°: the probe within a few µm of the seat.
    EXPECT_LT((ProbePosition(nominal, q.data()) - seat_positions.at(row[7])).norm(), 1e-3);
  }
  EXPECT_GE(touched.size(), 2u);
  // The same seed: the same articulations, byte for byte, on any number of
  // threads.
  ASSERT_EQ(
      RunCommand(plan + " --num_poses=40 --quiet --num_threads=1 --out=" + dir.File("again.csv"))
          .status,
      0);
  EXPECT_EQ(ReadFile(dir.File("plan.csv")), ReadFile(dir.File("again.csv")));
  ExpectCleanError(
      RunCommand(plan + " --num_poses=40 --num_threads=257 --out=" + dir.File("never.csv")),
      "armcal_plan", "--num_threads must be 0 (one per core) to 256, got 257");
  EXPECT_FALSE(std::filesystem::exists(dir.File("never.csv")));
  ExpectCleanError(RunCommand(plan + " --num_poses=40 --sigma_inflation_limit=-1 --out=" +
                              dir.File("never.csv")),
                   "armcal_plan", "--sigma_inflation_limit must be ≥ 0 (0: no check), got -1");
  EXPECT_FALSE(std::filesystem::exists(dir.File("never.csv")));
  ExpectCleanError(
      RunCommand(plan + " --num_poses=40 --near_parallel_deg=90 --out=" + dir.File("never.csv")),
      "armcal_plan", "--near_parallel_deg must be in [0, 90), got 90");
  EXPECT_FALSE(std::filesystem::exists(dir.File("never.csv")));
  const auto report = nlohmann::json::parse(ReadFile(dir.File("plan.json")));
  EXPECT_TRUE(report["plan"]["determined"].get<bool>());
  EXPECT_GE(report["parameters"][0]["planned_sigma_inflation"].get<double>(), 1.0);
  EXPECT_LT(report["plan"]["point_rms_mm"].get<double>(),
            report["random"]["point_rms_mm"].get<double>());
  EXPECT_EQ(report["poses"][0]["seat"], rows[0][7]);
  for (const char* held : {"theta1", "d1"}) {
    const auto& list = report["held"];
    EXPECT_NE(std::find(list.begin(), list.end(), held), list.end()) << held;
  }

  // The touches, measured (the plan.csv is a pose file: id, q, seat), and
  // calibrated with the plan's σ: the standard errors it predicted.
  const RunResult calibrated = RunCommand(
      Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + dir.File("plan.csv") +
      " --artifacts=" + kLengths + " --noise_mm=0.05 --noprior --out_dir=" + dir.File("cal"));
  ASSERT_EQ(calibrated.status, 0) << calibrated.err;
  const auto cal = nlohmann::json::parse(ReadFile(dir.File("cal") + "/report.json"));
  int compared = 0;
  for (const auto& p : report["parameters"]) {
    for (const auto& c : cal["parameters"]) {
      if (c["name"] != p["name"]) continue;
      ASSERT_TRUE(c["stddev"].is_number()) << c["name"];
      EXPECT_NEAR(p["planned_stddev"].get<double>() / c["stddev"].get<double>(), 1.0, 0.02)
          << p["name"];
      ++compared;
    }
  }
  EXPECT_EQ(compared, static_cast<int>(report["parameters"].size()));

  // The plan as --existing: its touches count (the next plan predicts them).
  const RunResult more =
      RunCommand(plan + " --num_poses=5 --quiet --existing=" + dir.File("plan.csv") +
                 " --report=" + dir.File("more.json") + " --out=" + dir.File("more.csv"));
  ASSERT_EQ(more.status, 0) << more.err;
  EXPECT_NEAR(nlohmann::json::parse(ReadFile(dir.File("more.json")))["existing"]["point_rms_mm"]
                      .get<double>() /
                  report["plan"]["point_rms_mm"].get<double>(),
              1.0, 1e-6);

  // A seat beyond the arm's reach: one line, exit 1, nothing written.
  const std::string far =
      dir.Write("far.yaml", "seats:\n  A: [600, 300, 100]\n  F: [9000, 0, 0]\n");
  const RunResult unreachable =
      RunCommand(Bin("armcal_plan") + " --model=" + kNominal + " --seats=" + far +
                 " --num_candidates=50 --num_poses=5 --out=" + dir.File("far.csv"));
  EXPECT_EQ(unreachable.status, 1);
  EXPECT_NE(unreachable.err.find("seat F at (9000, 0, 0) mm: no articulation"), std::string::npos)
      << unreachable.err;
  EXPECT_FALSE(std::filesystem::exists(dir.File("far.csv")));
}

TEST(Apps, PlanBadInputIsOneLineExitOneAndNoOutput) {
  testing::TempDir dir;
  const std::string out = dir.File("plan.csv");
  const std::string report = dir.File("plan.json");
  const std::string outputs = " --out=" + out + " --report=" + report;
  std::string no_limits = ReadFile(SourcePath(kNominal));
  no_limits = no_limits.substr(0, no_limits.find("joint_limits_deg:"));
  const std::string model = dir.Write("no_limits.yaml", no_limits);
  ExpectCleanError(RunCommand(Bin("armcal_plan") + " --model=" + model + outputs), "armcal_plan",
                   "no_limits.yaml: the model has no joint_limits_deg");
  const std::string few = dir.Write("few.csv", "q1,q2,q3,q4,q5,q6\n0,0,0,0,0,0\n1,2,3,4,5,6\n");
  ExpectCleanError(RunCommand(Bin("armcal_plan") + " --model=" + kNominal + " --candidates=" + few +
                              " --num_poses=3" + outputs),
                   "armcal_plan", "few.csv: --num_poses=3 is more than the 2 candidate poses");
  const std::string bad = dir.Write("bad.csv", "q1,q2,q3,q4,q5,q6\n0,0,0,0,0,0\n1,2,x3,4,5,6\n");
  ExpectCleanError(RunCommand(Bin("armcal_plan") + " --model=" + kNominal + " --candidates=" + bad +
                              " --num_poses=1" + outputs),
                   "armcal_plan", "bad.csv:3:5: column q3: expected a finite number, got \"x3\"");
  const std::string short_row = dir.Write("short.csv", "q1,q2,q3,q4,q5,q6\n0,0,0,0,0\n");
  ExpectCleanError(RunCommand(Bin("armcal_plan") + " --model=" + kNominal +
                              " --candidates=" + short_row + " --num_poses=1" + outputs),
                   "armcal_plan", "short.csv:2:");
  ExpectCleanError(
      RunCommand(Bin("armcal_plan") + " --model=" + kNominal + " --existing=" + bad + outputs),
      "armcal_plan", "bad.csv:3:5");
  ExpectCleanError(RunCommand(Bin("armcal_plan") + " --model=" + kNominal +
                              " --existing=" + kIdent + " --artifacts=" + kLengths + outputs),
                   "armcal_plan", "lengths.yaml:2:12: lengths[1].from: unknown seat \"A\"");
  const std::string tiny =
      dir.Write("tiny.csv", "id,q1,q2,q3,q4,q5,q6,sigma\np1,0,10,20,30,40,50,1e-200\n");
  ExpectCleanError(
      RunCommand(Bin("armcal_plan") + " --model=" + kNominal + " --existing=" + tiny + outputs),
      "armcal_plan",
      "tiny.csv:2:21: column sigma: expected a standard deviation of 1e-6 to 1e6 mm (a "
      "nanometre to a kilometre), got 1e-200");
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" +
                              kIdent + " --noise_mm=1e300 --out_dir=" + dir.File("noise")),
                   "armcal_calibrate", "error: --noise_mm must be a σ of 1e-6 to 1e6 mm");
  ExpectCleanError(
      RunCommand(Bin("armcal_plan") + " --model=" + kNominal + " --noise_mm=1e-300" + outputs),
      "armcal_plan", "--noise_mm must be a σ of 1e-6 to 1e6 mm (a nanometre to a kilometre), got");
  ExpectCleanError(RunCommand(Bin("armcal_plan") + " --model=" + kNominal +
                              " --num_candidates=10 --num_poses=30" + outputs),
                   "armcal_plan", "--num_candidates=10 is less than --num_poses=30");
  ExpectCleanError(RunCommand(Bin("armcal_plan") + " --model=" + kNominal +
                              " --num_candidates=2000000000" + outputs),
                   "armcal_plan", "--num_candidates=2000000000 is more than the 1000000");
  ExpectCleanError(
      RunCommand(Bin("armcal_plan") + " --model=" + kNominal + " --criterion=e" + outputs),
      "armcal_plan", "--criterion must be d, a or v");
  ExpectCleanError(
      RunCommand(Bin("armcal_plan") + " --model=" + kNominal + " --fix=theta9" + outputs),
      "armcal_plan", "unknown parameter \"theta9\"");
  ExpectCleanError(
      RunCommand(Bin("armcal_plan") + " --model=" + kNominal + " --prior_length_mm=-1" + outputs),
      "armcal_plan", "--prior_length_mm must be a σ of 1e-6 to 1e6 mm (0: the model's)");
  ExpectCleanError(RunCommand(Bin("armcal_plan") + " --model=" + kNominal + " --num_poses=5" +
                              " --num_candidates=100 --out=" + out + " --report=" + out),
                   "armcal_plan", "named for two outputs: give each output its own file");
  ExpectCleanError(RunCommand(Bin("armcal_plan") + " --model=" + kNominal +
                              " --fix=theta1,d1,a1,alpha1,theta2,d2,a2,alpha2,theta3,d3,a3,alpha3,"
                              "theta4,d4,a4,alpha4,theta5,d5,a5,alpha5,theta6,d6,a6,alpha6,l" +
                              outputs),
                   "armcal_plan", "every parameter is held");
  ExpectCleanError(RunCommand(Bin("armcal_plan") + " --model=" + kNominal), "armcal_plan",
                   "--out is required");
  EXPECT_FALSE(std::filesystem::exists(out));
  EXPECT_FALSE(std::filesystem::exists(report));
}

TEST(Apps, SimulatePerturbedTruthAndApplyRoundTrip) {
  testing::TempDir dir;
  const RunResult r = RunCommand(Bin("armcal_simulate") + " --model=" + kNominal +
                                 " --num_poses=20 --seed=3 --perturb_length_mm=0.3 "
                                 "--perturb_angle_deg=0.05 --out_model=" +
                                 dir.File("truth.yaml") + " --out=" + dir.File("p.csv"));
  ASSERT_EQ(r.status, 0) << r.err;
  const ArmModel truth = io::LoadModel(dir.File("truth.yaml"));
  const ArmModel nominal = io::LoadModel(SourcePath(kNominal));
  EXPECT_NE(truth.links[2].d, nominal.links[2].d);
  // armcal_apply with the truth reproduces the simulated positions.
  const RunResult apply = RunCommand(Bin("armcal_apply") + " --model=" + dir.File("truth.yaml") +
                                     " --in=" + dir.File("p.csv") + " --decimals=9");
  ASSERT_EQ(apply.status, 0) << apply.err;
  EXPECT_EQ(apply.out.substr(0, apply.out.find('\n')), "id,q1,q2,q3,q4,q5,q6,x,y,z");
  const std::string simulated = ReadFile(dir.File("p.csv"));
  const std::string first_sim = simulated.substr(simulated.find("\np1,") + 1, 200);
  const std::string first_out = apply.out.substr(apply.out.find("\np1,") + 1, 200);
  const auto fields = [](const std::string& line) {
    std::vector<double> v;
    std::stringstream s(line.substr(0, line.find('\n')));
    std::string f;
    std::getline(s, f, ',');
    while (std::getline(s, f, ',')) v.push_back(std::stod(f));
    return v;
  };
  const auto a = fields(first_sim), b = fields(first_out);
  ASSERT_EQ(a.size(), 9u);
  ASSERT_EQ(b.size(), 9u);
  for (int k = 6; k < 9; ++k) EXPECT_NEAR(a[k], b[k], 2e-9);
}

TEST(Apps, ApplyStreamsKeepsColumnsAddsSigmaAndNamesBadRows) {
  testing::TempDir dir;
  const std::string out = dir.File("cal");
  ASSERT_EQ(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + kIdent +
                       " --out_dir=" + out + " --quiet")
                .status,
            0);
  const std::string model = out + "/calibrated_model.yaml";
  const std::string in = dir.Write("in.csv",
                                   "# joints\nid,q1,q2,q3,q4,q5,q6,note\n"
                                   "a,0,0,0,0,0,0,\"x, y\"\n"
                                   "b,10,20,30,40,50,60,plain\n");
  RunResult r = RunCommand("cat " + in + " | " + Bin("armcal_apply") + " --model=" + model +
                           " --with_sigma --progress=off");
  ASSERT_EQ(r.status, 0) << r.err;
  // The progress callback outlives the block that made it (it held a
  // reference to a variable of that block; the sanitizer run checks it).
  const RunResult shown = RunCommand("cat " + in + " | " + Bin("armcal_apply") +
                                     " --model=" + model + " --with_sigma --progress=on");
  ASSERT_EQ(shown.status, 0) << shown.err;
  EXPECT_EQ(shown.out, r.out);
  EXPECT_NE(shown.err.find("armcal_apply: 2 rows in "), std::string::npos) << shown.err;
  std::istringstream lines(r.out);
  std::string header, a, b;
  std::getline(lines, header);
  std::getline(lines, a);
  std::getline(lines, b);
  EXPECT_EQ(header, "id,q1,q2,q3,q4,q5,q6,note,x,y,z,sx,sy,sz");
  EXPECT_EQ(a.rfind("a,0,0,0,0,0,0,\"x, y\",", 0), 0u) << a;
  EXPECT_EQ(std::count(b.begin(), b.end(), ','), 13) << b;
  // sx,sy,sz are positive and small (tens of micrometres).
  const double sz = std::stod(b.substr(b.rfind(',') + 1));
  EXPECT_GT(sz, 0.0);
  EXPECT_LT(sz, 0.2);
  // More than a chunk (4,096 rows): the same file on 1 and 3 threads, and
  // its σ are those of the library's ProbeCovariance.
  const std::string many = dir.File("many.csv");
  ASSERT_EQ(RunCommand(Bin("armcal_simulate") + " --model=" + kNominal +
                       " --num_poses=5000 --out=" + many)
                .status,
            0);
  const std::string apply =
      Bin("armcal_apply") + " --model=" + model + " --in=" + many + " --with_sigma --out=";
  ASSERT_EQ(RunCommand(apply + dir.File("one.csv") + " --num_threads=1").status, 0);
  ASSERT_EQ(RunCommand(apply + dir.File("three.csv") + " --num_threads=3").status, 0);
  EXPECT_EQ(ReadFile(dir.File("one.csv")), ReadFile(dir.File("three.csv")));
  const auto rows = CsvRows(dir.File("three.csv"));
  ASSERT_EQ(rows.size(), 5000u);
  const ProbeCovariance uncertainty(io::LoadModel(model));
  for (size_t k : {size_t{0}, size_t{4095}, size_t{4096}, size_t{4999}}) {
    const std::vector<std::string>& row = rows[k];
    ASSERT_GE(row.size(), 13u);
    Eigen::VectorXd q(6);
    for (int j = 0; j < 6; ++j) q[j] = DegToRad(std::stod(row[j + 1]));
    const Eigen::Matrix3d cov = uncertainty.Covariance(q.data());
    for (int a = 0; a < 3; ++a) {
      EXPECT_NEAR(std::stod(row[row.size() - 3 + a]), std::sqrt(cov(a, a)), 1e-6) << k;
    }
  }

  // --with_sigma needs a covariance.
  ExpectCleanError(
      RunCommand(Bin("armcal_apply") + " --model=" + kNominal + " --in=" + in + " --with_sigma"),
      "armcal_apply", "needs a model with a covariance");
  // A bad row stops the run and leaves no --out file; --skip_bad_rows counts it.
  const std::string bad = dir.Write("bad.csv",
                                    "q1,q2,q3,q4,q5,q6\n0,0,0,0,0,0\n1,2,x,4,5,6\n"
                                    "1,2,3\n7,8,9,10,11,12\n");
  const std::string dest = dir.File("points.csv");
  ExpectCleanError(
      RunCommand(Bin("armcal_apply") + " --model=" + model + " --in=" + bad + " --out=" + dest),
      "armcal_apply", "bad.csv:3:5: column q3: expected a finite number, got \"x\"");
  EXPECT_FALSE(std::filesystem::exists(dest));
  r = RunCommand(Bin("armcal_apply") + " --model=" + model + " --in=" + bad + " --out=" + dest +
                 " --skip_bad_rows");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.err.find("skipped 2 bad rows (first: " + bad + ":3:5"), std::string::npos) << r.err;
  const std::string written = ReadFile(dest);
  EXPECT_EQ(std::count(written.begin(), written.end(), '\n'), 3);  // header + 2 rows
  for (const auto& entry : std::filesystem::directory_iterator(dir.path())) {
    EXPECT_EQ(entry.path().string().find(".tmp."), std::string::npos) << entry.path();
  }
  // Readings in radians: converted as degrees (the file's unit), with a
  // warning that says what they look like; degrees pass silently.
  const std::string radians = dir.Write("radians.csv",
                                        "q1,q2,q3,q4,q5,q6\n0.1,-1.2,0.5,2.0,-0.3,1.1\n"
                                        "2.9,0.3,-1.5,-2.2,3.0,-0.7\n-3.1,1.4,0.2,0.9,-2.6,2.8\n");
  r = RunCommand(Bin("armcal_apply") + " --model=" + model + " --in=" + radians +
                 " --out=" + dir.File("radians_out.csv"));
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.err.find("armcal_apply: warning: " + radians +
                       ": every joint reading lies within ±π (the largest |q| is 3.1000), yet q1 "
                       "spans 6: radians? Joint readings are in degrees"),
            std::string::npos)
      << r.err;
  EXPECT_EQ(r.err.find("radians?"), r.err.rfind("radians?"));  // one warning
  r = RunCommand(Bin("armcal_apply") + " --model=" + model + " --in=" + kIdent + " --out=-");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(r.err.find("radians?"), std::string::npos) << r.err;
}

// Starts `argv` and sends it `signal` (SIGKILL unless said) after
// `delay_ms`; returns after it is gone.
void KillAfter(const std::vector<std::string>& argv, int delay_ms, int signal = SIGKILL) {
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    freopen("/dev/null", "w", stderr);
    freopen("/dev/null", "w", stdout);
    execv(args[0], args.data());
    _exit(127);
  }
  usleep(delay_ms * 1000);
  kill(pid, signal);
  int status = 0;
  waitpid(pid, &status, 0);
}

TEST(Apps, KilledMidWriteLeavesNoTruncatedFileUnderTheFinalName) {
  testing::TempDir dir;
  const std::string big = dir.File("big.csv");
  ASSERT_EQ(RunCommand(Bin("armcal_simulate") + " --model=" + kNominal +
                       " --num_poses=400000 --seed=3 --out=" + big)
                .status,
            0);
  const std::string model = SourcePath(kNominal);
  int killed_before_done = 0;
  // SIGKILL, and Ctrl-C and a terminate as well: where the temporaries are
  // unnamed, none is left behind by any of them.
  const std::vector<std::pair<int, int>> kills = {{40, SIGKILL},  {80, SIGKILL},  {120, SIGKILL},
                                                  {160, SIGKILL}, {200, SIGKILL}, {80, SIGINT},
                                                  {120, SIGTERM}};
  const std::string points = dir.File("points");
  std::filesystem::create_directory(points);
  for (const auto& [delay, signal] : kills) {
    const std::string dest =
        points + "/out" + std::to_string(delay) + "_" + std::to_string(signal) + ".csv";
    KillAfter(
        {Bin("armcal_apply"), "--model=" + model, "--in=" + big, "--out=" + dest, "--progress=off"},
        delay, signal);
    if (!std::filesystem::exists(dest)) {
      ++killed_before_done;
      continue;
    }
    // Present only when complete: header plus every row.
    const std::string text = ReadFile(dest);
    EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 400001) << delay;
  }
  EXPECT_GT(killed_before_done, 0);  // the kill did land mid-run
  if (testing::UnnamedTemporaries(points)) {
    for (const auto& entry : std::filesystem::directory_iterator(points)) {
      EXPECT_EQ(entry.path().string().find(".tmp."), std::string::npos) << entry.path();
    }
  }
  // Calibrations killed at random moments: a final file is complete or absent.
  for (int delay : {1, 3, 5, 8, 12, 20}) {
    const std::string out = dir.File("cal" + std::to_string(delay));
    KillAfter({Bin("armcal_calibrate"), "--model=" + model, "--poses=" + SourcePath(kIdent),
               "--validation=" + SourcePath(kValid), "--out_dir=" + out, "--quiet"},
              delay);
    if (std::filesystem::exists(out + "/report.json")) {
      EXPECT_NO_THROW(nlohmann::json::parse(ReadFile(out + "/report.json")));
      EXPECT_NO_THROW(io::LoadModel(out + "/calibrated_model.yaml"));
    }
  }
}

// Every number of two reports agrees to `relative` (or 1e-12 absolute, for
// values that are zero up to rounding); the rest is equal. Timings and the
// solver's step counts are left out. Returns the number of numbers compared.
int ExpectReportsAgree(const nlohmann::json& a, const nlohmann::json& b, double relative,
                       const std::string& path = "") {
  if (a.is_number() && b.is_number()) {
    const double x = a.get<double>(), y = b.get<double>();
    EXPECT_LE(std::abs(x - y), 1e-12 + relative * std::max(std::abs(x), std::abs(y))) << path;
    return 1;
  }
  EXPECT_EQ(a.type(), b.type()) << path;
  if (a.type() != b.type()) return 0;
  int numbers = 0;
  if (a.is_object()) {
    EXPECT_EQ(a.size(), b.size()) << path;
    for (auto it = a.begin(); it != a.end(); ++it) {
      if (it.key() == "time_s" || it.key() == "total_time_s" || it.key() == "stages" ||
          it.key() == "iterations" || it.key() == "jacobian_evaluations") {
        continue;
      }
      if (!b.contains(it.key())) {
        ADD_FAILURE() << path << "." << it.key() << " missing";
        continue;
      }
      numbers += ExpectReportsAgree(it.value(), b[it.key()], relative, path + "." + it.key());
    }
  } else if (a.is_array()) {
    EXPECT_EQ(a.size(), b.size()) << path;
    for (size_t i = 0; i < std::min(a.size(), b.size()); ++i) {
      numbers += ExpectReportsAgree(a[i], b[i], relative, path + "[" + std::to_string(i) + "]");
    }
  } else {
    EXPECT_EQ(a, b) << path;
  }
  return numbers;
}

// One thread twice: the same files, byte for byte (report.json's timings
// aside). One and two threads: Ceres sums per-thread partial sums, so the
// reports agree to rounding, 1e-9 relative (the number of steps to get
// there may differ).
TEST(Apps, ThreadCountsGiveTheSameReports) {
  testing::TempDir dir;
  nlohmann::json reports[3];
  for (int run = 0; run < 3; ++run) {
    const int threads = run < 2 ? 1 : 2;
    const std::string out = dir.File("r" + std::to_string(run));
    ASSERT_EQ(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" + kIdent +
                         " --validation=" + kValid + " --loss=huber --out_dir=" + out +
                         " --quiet --num_threads=" + std::to_string(threads))
                  .status,
              0);
    reports[run] = nlohmann::json::parse(ReadFile(out + "/report.json"));
    reports[run]["solver"].erase("time_s");
    reports[run]["solver"].erase("total_time_s");
    reports[run]["solver"].erase("stages");
    for (auto& pass : reports[run]["solver"]["passes"]) pass.erase("time_s");
  }
  EXPECT_EQ(reports[0].dump(), reports[1].dump());
  for (const char* file : {"/calibrated_model.yaml", "/report.html"}) {
    EXPECT_EQ(ReadFile(dir.File("r0") + file), ReadFile(dir.File("r1") + file)) << file;
  }
  EXPECT_EQ(reports[2]["solver"]["num_threads"], 2);
  reports[2]["solver"]["num_threads"] = 1;
  EXPECT_GT(ExpectReportsAgree(reports[0], reports[2], 1e-9), 1000);
}

// --batch: independent arms in parallel; a failing arm is reported and does
// not stop the others; the summary covers all; results do not depend on --jobs.
TEST(Apps, BatchCalibratesEveryArmAndReportsTheFailingOne) {
  testing::TempDir dir;
  const std::string src = std::string(ARMCAL_SOURCE_DIR) + "/";
  // A second arm: the Table 3 arm as nominal, its own simulated poses.
  ASSERT_EQ(RunCommand(Bin("armcal_simulate") +
                       " --model=config/gao2016_table3.yaml "
                       "--num_poses=60 --noise_mm=0.02 --seed=7 --perturb_length_mm=0.3 "
                       "--perturb_angle_deg=0.05 --out=" +
                       dir.File("arm2.csv") + " --out_model=" + dir.File("arm2_truth.yaml"))
                .status,
            0);
  dir.Write("bad.csv", "q1,q2,q3,q4,q5,q6,x,y,z\n0,0,0,0,0,0,1,2,3\n0,0,abc,0,0,0,1,2,3\n");
  for (const int jobs : {1, 2}) {
    const std::string tag = "j" + std::to_string(jobs);
    const std::string manifest =
        dir.Write("arms_" + tag + ".csv",
                  "# name, model, poses, validation, artifacts, out_dir\n"
                  "name,model,poses,validation,artifacts,out_dir\n"
                  "seed-arm," +
                      src + kNominal + "," + src + kIdent + "," + src + kValid + ",," + tag +
                      "/seed\n"
                      "broken," +
                      src + kNominal + ",bad.csv,,," + tag +
                      "/broken\n"
                      "arm-2," +
                      src + "config/gao2016_table3.yaml,arm2.csv,,," + tag + "/arm2\n");
    const RunResult r = RunCommand(Bin("armcal_calibrate") + " --batch=" + manifest +
                                   " --jobs=" + std::to_string(jobs) +
                                   " --batch_summary=" + dir.File(tag + "_summary.csv"));
    EXPECT_EQ(r.status, 1) << r.err;  // one arm failed
    EXPECT_NE(r.out.find("3 arms: 2 ok, 1 failed"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("FAILED"), std::string::npos) << r.out;
    // The failing arm names its file, line and column; it wrote nothing.
    EXPECT_NE(r.out.find("bad.csv:3:"), std::string::npos) << r.out;
    EXPECT_FALSE(std::filesystem::exists(dir.File(tag + "/broken/report.json")));
    for (const char* arm : {"seed", "arm2"}) {
      EXPECT_TRUE(std::filesystem::exists(dir.File(tag + "/" + arm + "/calibrated_model.yaml")));
      EXPECT_TRUE(std::filesystem::exists(dir.File(tag + "/" + arm + "/report.html")));
    }
    const std::string summary = ReadFile(dir.File(tag + "_summary.csv"));
    EXPECT_EQ(std::count(summary.begin(), summary.end(), '\n'), 4) << summary;
    EXPECT_NE(summary.find("seed-arm,ok,50,23,23,"), std::string::npos) << summary;
    EXPECT_NE(summary.find("broken,failed,"), std::string::npos) << summary;
    // The later columns, appended: weakly determined parameters and the
    // validation's observed/predicted ratio (only the seed arm has a validation).
    std::istringstream lines(summary);
    std::string line;
    std::map<std::string, std::vector<std::string>> rows;
    while (std::getline(lines, line)) {
      std::vector<std::string> fields;
      std::istringstream row(line);
      for (std::string field; std::getline(row, field, ',');) fields.push_back(field);
      if (!line.empty() && line.back() == ',') fields.push_back("");
      rows[fields[0]] = fields;
    }
    ASSERT_EQ(rows["name"].size(), 15u) << summary;
    EXPECT_EQ(rows["name"][12], "weakly_determined");
    EXPECT_EQ(rows["name"][13], "prediction_ratio");
    EXPECT_EQ(rows["name"][14], "start_p_value");
    ASSERT_EQ(rows["seed-arm"].size(), 15u) << summary;
    EXPECT_EQ(rows["seed-arm"][12], "0");
    EXPECT_NEAR(std::stod(rows["seed-arm"][13]), 0.95, 0.05);  // 0.0921 / 0.0971 mm
    EXPECT_LT(std::stod(rows["seed-arm"][14]), 1e-100);        // from the nominal: 4.6e-157
    ASSERT_EQ(rows["arm-2"].size(), 15u) << summary;
    EXPECT_EQ(rows["arm-2"][13], "");
    // The failed arm's later columns are empty (its quoted error holds commas).
    EXPECT_NE(summary.find("\",,,\n"), std::string::npos) << summary;
    EXPECT_NE(r.out.find("valid./pred."), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("0.95x"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("start p"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("4.6e-157"), std::string::npos) << r.out;
  }
  for (const char* arm : {"seed", "arm2"}) {
    EXPECT_EQ(ReadFile(dir.File(std::string("j1/") + arm + "/calibrated_model.yaml")),
              ReadFile(dir.File(std::string("j2/") + arm + "/calibrated_model.yaml")))
        << arm;
  }
  // The same arm alone gives the same model as in the batch.
  ASSERT_EQ(RunCommand(Bin("armcal_calibrate") + " --model=" + src + kNominal + " --poses=" + src +
                       kIdent + " --validation=" + src + kValid +
                       " --quiet --out_dir=" + dir.File("alone"))
                .status,
            0);
  EXPECT_EQ(ReadFile(dir.File("alone/calibrated_model.yaml")),
            ReadFile(dir.File("j2/seed/calibrated_model.yaml")));
}

// The fleet example: one manifest row per scheduler array task.
TEST(Apps, FleetJobArrayScriptRunsOneRowPerTask) {
  testing::TempDir dir;
  const std::string src = std::string(ARMCAL_SOURCE_DIR) + "/";
  const std::string manifest = dir.Write("arms.csv",
                                         "# two arms\nname,model,poses,out_dir\n"
                                         "first," +
                                             src + kNominal + "," + src + kIdent +
                                             ",out/first\n"
                                             "second," +
                                             src + kNominal + "," + src + kIdent + ",out/second\n");
  const std::string script = "ARMCAL_CALIBRATE=" + Bin("armcal_calibrate") +
                             " bash examples/fleet/job_array.sh " + manifest;
  const RunResult r = RunCommand("SLURM_ARRAY_TASK_ID=2 " + script);
  ASSERT_EQ(r.status, 0) << r.err << r.out;
  EXPECT_TRUE(std::filesystem::exists(dir.File("out/second/calibrated_model.yaml")));
  EXPECT_FALSE(std::filesystem::exists(dir.File("out/first")));
  EXPECT_NE(ReadFile(dir.File("summary_2.csv")).find("second,ok,50,23,23,"), std::string::npos);
  EXPECT_EQ(RunCommand("SLURM_ARRAY_TASK_ID=3 " + script).status, 1);  // no such row
  for (const auto& entry : std::filesystem::directory_iterator(dir.path())) {
    EXPECT_EQ(entry.path().filename().string().find(".armcal_task"), std::string::npos);
  }
}

TEST(Apps, BatchManifestErrorsNameLineAndColumn) {
  testing::TempDir dir;
  struct Case {
    std::string text, fragment;
  };
  const std::vector<Case> cases = {
      {"", "empty manifest"},
      {"model,poses\n", "no \"out_dir\" column"},
      {"model,poses,out_dir,colour\n", ":1:21: unknown manifest column \"colour\""},
      {"model,poses,out_dir\na.yaml,b.csv\n", ":2:"},
      {"model,poses,out_dir\na.yaml,,o\n", ":2:8: column poses: empty"},
      {"model,poses,out_dir\na.yaml,b.csv,o\na.yaml,c.csv,o\n", ":3:14: column out_dir"},
      // One folder spelt two ways: both arms wrote into it at once.
      {"model,poses,out_dir\na.yaml,b.csv,o\na.yaml,c.csv,./x/../o/\n",
       ":3:14: column out_dir: \"./x/../o/\" is used by an earlier arm"},
      {"name,model,poses,out_dir\narm,a.yaml,b.csv,o\narm,a.yaml,c.csv,p\n",
       ":3:1: column name: \"arm\" is used by an earlier arm"},
      // A terminal escape in a name would reach the console's summary.
      {"name,model,poses,out_dir\narm\x1b[2J,a.yaml,b.csv,o\n",
       ":2:1: column name: \"arm\\x1b[2J\" holds a control character"},
      {"model,poses,out_dir\n# nothing\n", "lists no arms"},
  };
  std::filesystem::create_directory(dir.File("x"));
  for (const Case& c : cases) {
    const std::string manifest = dir.Write("m.csv", c.text);
    const RunResult r = RunCommand(Bin("armcal_calibrate") + " --batch=" + manifest);
    ExpectCleanError(r, "armcal_calibrate", c.fragment);
  }
  // --batch replaces the per-arm flags; --jobs needs --batch.
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --batch=x.csv --model=" + kNominal),
                   "armcal_calibrate", "--model cannot be combined with --batch");
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal +
                              " --poses=" + kIdent + " --out_dir=" + dir.File("o") + " --jobs=2"),
                   "armcal_calibrate", "need --batch");
  ExpectCleanError(RunCommand(Bin("armcal_calibrate") + " --model=" + kNominal + " --poses=" +
                              kIdent + " --out_dir=" + dir.File("o") + " --num_threads=-1"),
                   "armcal_calibrate", "--num_threads must be 0 (one per core) to 256, got -1");
}

}  // namespace
}  // namespace armcal
