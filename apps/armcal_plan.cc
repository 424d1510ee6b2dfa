// armcal_plan: which poses to measure, and what they will buy.
#include <gflags/gflags.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <map>
#include <set>

#include "app_common.h"
#include "armcal/io/artifacts.h"
#include "armcal/io/atomic_file.h"
#include "armcal/io/input_error.h"
#include "armcal/io/model_io.h"
#include "armcal/io/number_format.h"
#include "armcal/io/pose_csv.h"
#include "armcal/io/text_table.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/plan/planner.h"
#include "armcal/report/plan_report.h"

DEFINE_string(model, "",
              "Nominal model YAML: the plan is made for it (its joint limits bound the "
              "random candidates).");
DEFINE_int32(num_poses, 30,
             "Poses to plan (added to --existing, when given). The time grows with the poses "
             "times the candidates: 30 of 5,000 take 0.3 s, 5,000 of 5,000 about 15 s.");
DEFINE_string(out, "",
              "Plan CSV to write: id,q1..qN (deg), and seat when seat touches are planned, in "
              "the order to measure; the first k rows are a good plan of k poses. Ids are the "
              "candidate file's, else p1, p2, … skipping the ids of --existing.");
DEFINE_string(candidates, "",
              "Candidate poses CSV (q1..qN in deg, optional id and seat; other columns "
              "ignored): poses the arm can reach and that clear the fixtures. A row with a seat "
              "is a seat touch (the probe held in that seat, in that articulation), the others "
              "reference points. Default: --num_candidates random poses within the model's "
              "joint limits, or with --seats touches of the seats.");
DEFINE_int32(num_candidates, 5000,
             "Random candidates within the joint limits (no --candidates); at most 1000000 "
             "(about 3 KB and 0.2 ms each; a seat touch also needs inverse kinematics, "
             "about 0.1 ms on each core).");
DEFINE_string(seats, "",
              "Seat positions YAML (seats: {A: [x, y, z], ...}, mm, the arm's base frame; as "
              "armcal_simulate's): plan seat touches instead of reference points, the "
              "candidates --num_candidates articulations reaching the seats in turn (inverse "
              "kinematics from random starts within the joint limits). The plan is for the "
              "articulations; the positions only place the seats.");
DEFINE_uint64(seed, 1,
              "Seed of the random candidates, the workspace sample and the random "
              "poses compared with the plan: the same seed gives the same plan, byte "
              "for byte.");
DEFINE_string(existing, "",
              "Poses already measured (a pose CSV, as armcal_calibrate reads it: reference "
              "points and seat touches count as it will count them, with their sigma or "
              "sx,sy,sz, else --noise_mm; the measured values do not matter), or planned "
              "and not yet measured (id,q1..qN and maybe seat, e.g. an earlier plan.csv: "
              "seat touches where a seat is given, else reference points, at --noise_mm). The "
              "plan adds --num_poses to them.");
DEFINE_string(artifacts, "",
              "Calibrated lengths between the seats that --existing or the candidates touch "
              "(YAML, as armcal_calibrate's --artifacts): they count too (without one, seat "
              "touches cannot determine the arm's scale).");
DEFINE_string(criterion, "v",
              "d (D-optimal: log det of the scaled information), a (A-optimal: sum of "
              "the scaled variances) or v (V-optimal: mean predicted variance of a "
              "point over the workspace).");
DEFINE_bool(estimate_base_frame, false,
            "The points will be measured in an instrument's own frame (laser "
            "tracker): plan for its six parameters too.");
DEFINE_double(noise_mm, 0.05,
              "σ of the planned measurements (mm, 1e-6 to 1e6): the predictions scale with it.");
DEFINE_string(fix, "",
              "Comma-separated parameters the calibration will hold (as armcal_calibrate).");
DEFINE_string(free, "", "Comma-separated parameters to keep free (as armcal_calibrate).");
DEFINE_bool(prior, true,
            "Use the model file's prior: block, as armcal_calibrate will: the "
            "predictions are then the MAP calibration's. --noprior: the data alone.");
DEFINE_double(prior_length_mm, 0.0,
              "Prior σ (mm) of every d, a and l, as armcal_calibrate's (0 = the model's).");
DEFINE_double(prior_angle_deg, 0.0,
              "Prior σ (deg) of every theta, alpha and beta, as armcal_calibrate's (0 = the "
              "model's).");
DEFINE_double(sigma_inflation_limit, 1000.0,
              "Warn about a parameter of the arm (without a prior) whose planned σ is more "
              "than this many times the σ it would have if the other parameters were known, "
              "as armcal_calibrate will (0 turns it off).");
DEFINE_double(near_parallel_deg, 3.0,
              "Warn about consecutive joint axes of the model closer than this to parallel "
              "(deg) where no beta describes their tilt, with the advice to add beta to their "
              "link before measuring, as armcal_calibrate will name them (0 turns it off).");
DEFINE_int32(num_threads, 0,
             "Threads of the seat touches' inverse kinematics (with --seats); 0 = one "
             "per core. The same plan on any number.");
DEFINE_string(report, "", "Also write the plan's report (JSON) to this file.");
DEFINE_bool(quiet, false, "Do not print the console summary.");

namespace {

constexpr char kProgram[] = "armcal_plan";
// Candidates at most, from a file or drawn: the plan keeps about 3 KB per
// candidate (its rows and their products with M⁻¹), so that 10⁶ need 3 GB
// and a few minutes; more would exhaust a workstation.
constexpr int kMaxCandidates = 1000000;
constexpr char kUsage[] =
    "armcal_plan: which poses to measure for a calibration, and what they will buy.\n\n"
    "  armcal_plan --model=config/gao2016_nominal.yaml --num_poses=30 --out=plan.csv\n"
    "      [--candidates=C.csv | --num_candidates=5000 [--seats=S.yaml] --seed=K]\n"
    "      [--existing=P.csv] [--artifacts=A.yaml] [--criterion=d|a|v]\n"
    "      [--estimate_base_frame] [--report=plan.json]\n\n"
    "Chooses the poses from the candidates (greedy, then exchanges) that minimise the\n"
    "criterion for the parameters armcal_calibrate will estimate: reference points, or\n"
    "with --seats (or a seat column in --candidates) seat touches. Predicts their\n"
    "standard errors and the point uncertainty over the workspace, against as many\n"
    "random poses (and the existing ones: measured, their seat touches and lengths\n"
    "count as armcal_calibrate counts them). A prior: block in the model counts as\n"
    "armcal_calibrate counts it (--noprior: the data alone). On any error nothing is\n"
    "written and the exit status is 1.";

armcal::PlanCriterion CriterionFromFlag() {
  if (FLAGS_criterion == "d") return armcal::PlanCriterion::kD;
  if (FLAGS_criterion == "a") return armcal::PlanCriterion::kA;
  if (FLAGS_criterion == "v") return armcal::PlanCriterion::kV;
  throw armcal::InputError("", "--criterion must be d, a or v, got \"" + FLAGS_criterion + "\"");
}

// The plan's options from the flags (num_threads: --num_threads, checked).
armcal::PlanOptions OptionsFromFlags(int* num_threads) {
  armcal::PlanOptions options;
  options.num_poses = FLAGS_num_poses;
  options.criterion = CriterionFromFlag();
  options.noise_mm = FLAGS_noise_mm;
  options.estimate_base_frame = FLAGS_estimate_base_frame;
  options.fix = armcal::app::SplitList(FLAGS_fix);
  options.free = armcal::app::SplitList(FLAGS_free);
  options.seed = FLAGS_seed;
  options.sigma_inflation_limit = FLAGS_sigma_inflation_limit;
  options.near_parallel_deg = FLAGS_near_parallel_deg;
  if (!(FLAGS_near_parallel_deg >= 0.0 && FLAGS_near_parallel_deg < 90.0)) {
    throw armcal::InputError("", "--near_parallel_deg must be in [0, 90), got " +
                                     armcal::io::FormatShortest(FLAGS_near_parallel_deg));
  }
  options.use_model_prior = FLAGS_prior;
  options.prior_length_mm =
      armcal::app::PriorSigmaFlag("prior_length_mm", FLAGS_prior_length_mm, "mm");
  options.prior_angle_rad = armcal::DegToRad(
      armcal::app::PriorSigmaFlag("prior_angle_deg", FLAGS_prior_angle_deg, "deg"));
  if (FLAGS_num_poses < 1) {
    throw armcal::InputError(
        "", "--num_poses must be at least 1, got " + std::to_string(FLAGS_num_poses));
  }
  *num_threads = armcal::app::ThreadsFlag(FLAGS_num_threads);
  if (!armcal::IsSigmaMm(FLAGS_noise_mm)) {
    throw armcal::InputError("", std::string("--noise_mm must be a σ of ") + armcal::kSigmaMmRange +
                                     armcal::io::GotValue(FLAGS_noise_mm));
  }
  std::string why;
  if (!options.IsValid(&why)) armcal::app::ThrowInvalidOptions(why);
  return options;
}

// The poses to choose from, and what the report says of them.
struct Candidates {
  std::vector<armcal::PlanCandidate> poses;
  std::vector<std::string> ids;  // per pose; "" where none was given
  std::string source;
};

// The --candidates file's poses within the model's joint limits.
Candidates CandidatesFromFile(const armcal::ArmModel& model, std::vector<std::string>* warnings) {
  const int n = model.num_joints();
  Candidates candidates;
  int outside = 0, repeated = 0;
  std::string first_outside, first_repeated;
  std::map<std::string, int> line_of_id;  // plan.csv names the poses by these
  for (const armcal::io::JointReadings& row :
       armcal::io::LoadJointReadings(FLAGS_candidates, n, warnings)) {
    if (!row.id.empty()) {
      const auto [it, is_new] = line_of_id.emplace(row.id, row.source.line);
      if (!is_new && repeated++ == 0) {
        first_repeated = "\"" + row.id + "\" at lines " + std::to_string(it->second) + " and " +
                         std::to_string(row.source.line);
      }
    }
    bool within = true;
    for (int j = 0; j < n && !model.joint_limits.empty(); ++j) {
      within &= row.joints_rad[j] >= model.joint_limits[j].min &&
                row.joints_rad[j] <= model.joint_limits[j].max;
    }
    if (!within) {
      if (outside++ == 0) first_outside = std::to_string(row.source.line);
      continue;
    }
    candidates.poses.push_back({row.joints_rad, row.seat});
    candidates.ids.push_back(row.id);
  }
  if (outside > 0) {
    warnings->push_back(FLAGS_candidates + ": " + std::to_string(outside) +
                        (outside == 1 ? " candidate pose" : " candidate poses") +
                        " outside the model's joint limits left out (the first at line " +
                        first_outside + ")");
  }
  if (repeated > 0) {
    warnings->push_back(FLAGS_candidates + ": " + std::to_string(repeated) +
                        (repeated == 1 ? " id names" : " ids name") +
                        " a candidate pose already named (the first, " + first_repeated +
                        "): plan.csv names its poses by these ids");
  }
  if (candidates.poses.size() > static_cast<size_t>(kMaxCandidates)) {
    throw armcal::InputError(FLAGS_candidates, std::to_string(candidates.poses.size()) +
                                                   " candidate poses within the joint limits "
                                                   "are more than the 1000000 a plan takes");
  }
  if (static_cast<int>(candidates.poses.size()) < FLAGS_num_poses) {
    throw armcal::InputError(FLAGS_candidates, "--num_poses=" + std::to_string(FLAGS_num_poses) +
                                                   " is more than the " +
                                                   std::to_string(candidates.poses.size()) +
                                                   " candidate poses within the joint limits");
  }
  candidates.source = FLAGS_candidates;
  return candidates;
}

// --num_candidates random poses within the joint limits, or with --seats
// touches of its seats.
Candidates DrawnCandidates(const armcal::ArmModel& model, int num_threads,
                           std::vector<std::string>* warnings) {
  if (model.joint_limits.empty()) {
    throw armcal::InputError(FLAGS_model,
                             "the model has no joint_limits_deg to draw candidate poses "
                             "within: give --candidates=FILE (poses the arm can reach) or "
                             "joint limits in the model");
  }
  if (FLAGS_num_candidates > kMaxCandidates) {
    throw armcal::InputError("", "--num_candidates=" + std::to_string(FLAGS_num_candidates) +
                                     " is more than the 1000000 a plan takes");
  }
  if (FLAGS_num_candidates < FLAGS_num_poses) {
    throw armcal::InputError("",
                             "--num_candidates=" + std::to_string(FLAGS_num_candidates) +
                                 " is less than --num_poses=" + std::to_string(FLAGS_num_poses));
  }
  Candidates candidates;
  if (FLAGS_seats.empty()) {
    for (Eigen::VectorXd& q : armcal::RandomCandidates(model, FLAGS_num_candidates, FLAGS_seed)) {
      candidates.poses.push_back({std::move(q), ""});
    }
    candidates.source = std::to_string(FLAGS_num_candidates) +
                        " random poses within the joint limits, seed " + std::to_string(FLAGS_seed);
  } else {
    std::map<std::string, armcal::io::SeatPlace> places;
    const std::map<std::string, Eigen::Vector3d> seats =
        armcal::io::LoadSeatPositions(FLAGS_seats, &places);
    std::string error, unreachable;
    auto touches = armcal::SeatCandidates(model, seats, FLAGS_num_candidates, FLAGS_seed, &error,
                                          num_threads, &unreachable);
    if (!touches) throw armcal::io::SeatError(FLAGS_seats, places, unreachable, error);
    if (const int missed = FLAGS_num_candidates - static_cast<int>(touches->size())) {
      warnings->push_back(FLAGS_seats + ": " + std::to_string(missed) + " of the " +
                          std::to_string(FLAGS_num_candidates) +
                          " candidate touches left out: no articulation within the joint limits "
                          "from 40 random starts each (narrow joint limits?)");
    }
    candidates.poses = std::move(*touches);
    candidates.source = std::to_string(candidates.poses.size()) + " touches of the " +
                        std::to_string(seats.size()) + " seats of " + FLAGS_seats +
                        " (inverse kinematics from random starts, seed " +
                        std::to_string(FLAGS_seed) + ")";
  }
  candidates.ids.assign(candidates.poses.size(), "");
  return candidates;
}

// plan.csv (id,q1..qN[,seat], deg), with the report's poses filled in.
// Poses without an id are p1, p2, …, skipping the existing poses' ids, so
// that the files can be merged (an earlier plan's p1..p30: these p31, …).
std::string PlanCsv(const Candidates& candidates, const armcal::Observations& existing,
                    int num_joints, armcal::report::PlanReport* report) {
  const bool touches = std::any_of(candidates.poses.begin(), candidates.poses.end(),
                                   [](const armcal::PlanCandidate& c) { return !c.seat.empty(); });
  std::string csv = "id";
  for (int j = 1; j <= num_joints; ++j) csv += ",q" + std::to_string(j);
  csv += touches ? ",seat\n" : "\n";
  std::set<std::string> taken;
  for (const armcal::ReferencePoint& p : existing.points) taken.insert(p.id);
  for (const armcal::SeatTouch& t : existing.seat_touches) taken.insert(t.id);
  int next_id = 1;
  auto fresh_id = [&] {
    std::string id;
    do id = "p" + std::to_string(next_id++);
    while (taken.count(id));
    return id;
  };
  for (const int c : report->result->poses) {
    const armcal::PlanCandidate& pose = candidates.poses[c];
    const std::string id = candidates.ids[c].empty() ? fresh_id() : candidates.ids[c];
    report->ids.push_back(id);
    report->joints_rad.push_back(pose.joints_rad);
    report->seats.push_back(pose.seat);
    csv += armcal::io::CsvField(id);
    for (int j = 0; j < num_joints; ++j) {
      csv += "," + armcal::io::FormatFixed(armcal::RadToDeg(pose.joints_rad[j]), 6);
    }
    if (touches) csv += "," + armcal::io::CsvField(pose.seat);
    csv += "\n";
  }
  return csv;
}

int Run() {
  armcal::app::RequireFlag("model", FLAGS_model);
  armcal::app::RequireFlag("out", FLAGS_out);
  armcal::io::RefuseToOverwriteInputs(
      {FLAGS_out, FLAGS_report},
      {FLAGS_model, FLAGS_candidates, FLAGS_existing, FLAGS_artifacts, FLAGS_seats});
  armcal::io::CheckOutputsCanBeWritten({FLAGS_out, FLAGS_report});
  int num_threads = 0;
  armcal::PlanOptions options = OptionsFromFlags(&num_threads);
  std::vector<std::string> warnings;
  const armcal::ArmModel model = armcal::io::LoadModel(FLAGS_model, &warnings);
  const int n = model.num_joints();
  if (!FLAGS_candidates.empty() && !FLAGS_seats.empty()) {
    throw armcal::InputError("", "--seats draws the candidates: give it or --candidates, not both");
  }
  // Before the candidates, which may take long to draw (seat touches).
  if (!FLAGS_existing.empty()) {
    options.existing = armcal::io::LoadExistingPoses(FLAGS_existing, n, &warnings);
  }
  const Candidates candidates = !FLAGS_candidates.empty()
                                    ? CandidatesFromFile(model, &warnings)
                                    : DrawnCandidates(model, num_threads, &warnings);
  if (!FLAGS_artifacts.empty()) {
    std::set<std::string> seats = armcal::TouchedSeats(options.existing.seat_touches);
    for (const armcal::PlanCandidate& c : candidates.poses) {
      if (!c.seat.empty()) seats.insert(c.seat);
    }
    options.existing.lengths = armcal::io::LoadArtifacts(FLAGS_artifacts, &seats, &warnings);
  }

  std::string error;
  const std::optional<armcal::PlanResult> plan =
      armcal::PlanPoses(model, candidates.poses, options, &error);
  if (!plan) throw armcal::InputError("", error);

  armcal::report::PlanReport report;
  report.result = &*plan;
  report.model_path = FLAGS_model;
  report.convention = model.convention;
  report.candidates = candidates.source;
  report.existing_path = FLAGS_existing;
  report.artifacts_path = FLAGS_artifacts;
  report.num_candidates = static_cast<int>(candidates.poses.size());
  report.noise_mm = FLAGS_noise_mm;
  report.warnings = warnings;
  report.warnings.insert(report.warnings.end(), plan->warnings.begin(), plan->warnings.end());
  const std::string csv = PlanCsv(candidates, options.existing, n, &report);
  armcal::io::AtomicOutputSet outputs;
  outputs.Add(FLAGS_out, csv);
  if (!FLAGS_report.empty()) outputs.Add(FLAGS_report, armcal::report::PlanJson(report));
  outputs.Commit();
  if (!FLAGS_quiet) std::cout << armcal::report::PlanConsole(report);
  armcal::app::PrintWarnings(kProgram, report.warnings);
  if (!FLAGS_quiet) {
    std::cout << "wrote " << FLAGS_out << (FLAGS_report.empty() ? "" : ", " + FLAGS_report) << "\n";
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return armcal::app::RunMain(kProgram, kUsage, __FILE__, argc, argv, Run);
}
