// armcal_simulate: synthetic poses from a (true) model.
#include <gflags/gflags.h>

#include <iostream>

#include "app_common.h"
#include "armcal/data/observations.h"
#include "armcal/io/artifacts.h"
#include "armcal/io/atomic_file.h"
#include "armcal/io/input_error.h"
#include "armcal/io/model_io.h"
#include "armcal/io/number_format.h"
#include "armcal/sim/simulator.h"
#include "armcal/version.h"

DEFINE_string(model, "", "Model YAML the poses are simulated from (the truth).");
DEFINE_int32(num_poses, 50,
             "Number of poses to draw (joint readings uniform within "
             "the model's joint_limits_deg, else ±180 deg); with the seat touches at "
             "most 10,000,000 rows.");
DEFINE_double(noise_mm, 0.0,
              "Standard deviation of Gaussian noise added to x, y, z (mm, 0 or 1e-6 to 1e6).");
DEFINE_double(joint_noise_deg, 0.0,
              "Standard deviation of Gaussian encoder noise (deg, 0 or 1e-6 to 1e6): "
              "the written reading differs from the angle the position was computed at.");
DEFINE_uint64(seed, 1,
              "Seed of the random generator (std::mt19937_64 with armcal's own "
              "uniform and normal transforms): the same seed gives the same bytes.");
DEFINE_string(out, "", "Pose CSV to write ('-' = stdout).");
DEFINE_double(perturb_length_mm, 0.0,
              "Make a perturbed truth first: add Gaussian noise "
              "of this standard deviation (mm, 0 or 1e-6 to 1e6) to every d, a and l.");
DEFINE_double(perturb_angle_deg, 0.0,
              "Make a perturbed truth first: add Gaussian noise "
              "of this standard deviation (deg, 0 or 1e-6 to 1e6) to every theta, alpha and beta.");
DEFINE_string(out_model, "", "Write the (perturbed) truth to this model YAML.");
DEFINE_string(seats, "",
              "Seat positions YAML (seats: {A: [x, y, z], ...}, mm, base frame): "
              "also write seat rows, each seat reached in --touches_per_seat articulations "
              "by inverse kinematics from random starts within the joint limits.");
DEFINE_int32(touches_per_seat, 20, "Articulations per seat (with --seats).");
DEFINE_double(touch_noise_mm, 0.0,
              "Standard deviation of the touched point around the seat "
              "centre (mm, each axis; 0 or 1e-6 to 1e6).");
DEFINE_string(artifacts_out, "",
              "With --seats: write calibrated lengths between the seat "
              "pairs of --lengths at their true distances (artifact YAML).");
DEFINE_string(lengths, "",
              "Seat pairs for --artifacts_out, e.g. A-B,B-C (default: "
              "consecutive seats in name order).");
DEFINE_double(length_sigma_mm, 0.001, "sigma_mm written for each length (mm, 1e-6 to 1e6).");
DEFINE_string(frame_rotation_deg, "",
              "Write the reference points in an instrument's frame "
              "(laser tracker): x = R·p + T with R this rotation vector rx,ry,rz (deg).");
DEFINE_string(frame_translation_mm, "", "T of the instrument frame: tx,ty,tz (mm).");

namespace {

constexpr char kUsage[] =
    "armcal_simulate: synthetic calibration poses from a known model.\n\n"
    "  armcal_simulate --model=config/gao2016_table3.yaml --num_poses=50 \\\n"
    "      --noise_mm=0.05 --seed=1 --out=ident_50.csv\n\n"
    "Writes a pose CSV (id,q1..qN,x,y,z; degrees and mm). Readings are rounded to\n"
    "1e-6 deg before the position is computed, so the written position is exactly\n"
    "FK(written reading) plus the requested noise. With --perturb_* the model is\n"
    "first perturbed (seeded from --seed as well) and --out_model keeps that truth.";

// Three numbers a,b,c of --flag.
Eigen::Vector3d Vector3Flag(const std::string& flag, const std::string& text) {
  const std::vector<std::string> parts = armcal::app::SplitList(text);
  Eigen::Vector3d v;
  for (int k = 0; k < 3 && parts.size() == 3; ++k) {
    const auto value = armcal::io::ParseFiniteDouble(parts[k]);
    if (!value) break;
    v[k] = *value;
    if (k == 2) return v;
  }
  throw armcal::InputError("", "--" + flag + " expects three numbers a,b,c, got \"" + text + "\"");
}

// The simulation's options from the flags, with the --seats file read.
armcal::sim::SimulationOptions OptionsFromFlags(
    std::map<std::string, armcal::io::SeatPlace>* seat_places) {
  armcal::sim::SimulationOptions options;
  options.num_poses = FLAGS_num_poses;
  options.noise_mm = FLAGS_noise_mm;
  options.joint_noise_deg = FLAGS_joint_noise_deg;
  options.seed = FLAGS_seed;
  if (!FLAGS_seats.empty()) {
    options.seats = armcal::io::LoadSeatPositions(FLAGS_seats, seat_places);
    options.touches_per_seat = FLAGS_touches_per_seat;
    options.touch_noise_mm = FLAGS_touch_noise_mm;
  }
  if (!FLAGS_frame_rotation_deg.empty() || !FLAGS_frame_translation_mm.empty()) {
    options.instrument_frame = true;
    if (!FLAGS_frame_rotation_deg.empty()) {
      options.frame_rotation_deg = Vector3Flag("frame_rotation_deg", FLAGS_frame_rotation_deg);
    }
    if (!FLAGS_frame_translation_mm.empty()) {
      options.frame_translation_mm =
          Vector3Flag("frame_translation_mm", FLAGS_frame_translation_mm);
    }
  }
  if (!FLAGS_artifacts_out.empty() && options.seats.empty()) {
    throw armcal::InputError("", "--artifacts_out needs --seats");
  }
  if (!armcal::IsSigmaMm(FLAGS_length_sigma_mm)) {
    throw armcal::InputError("", std::string("--length_sigma_mm must be a σ of ") +
                                     armcal::kSigmaMmRange +
                                     armcal::io::GotValue(FLAGS_length_sigma_mm));
  }
  std::string why;
  if (!options.IsValid(&why)) armcal::app::ThrowInvalidOptions(why);
  return options;
}

// The seat pairs of --artifacts_out: --lengths, or consecutive seats in
// name order.
std::vector<std::pair<std::string, std::string>> LengthPairs(
    const std::map<std::string, Eigen::Vector3d>& seats) {
  std::vector<std::pair<std::string, std::string>> pairs;
  if (FLAGS_lengths.empty()) {
    for (auto it = seats.begin(); it != seats.end() && std::next(it) != seats.end(); ++it) {
      pairs.emplace_back(it->first, std::next(it)->first);
    }
  } else {
    for (const std::string& pair : armcal::app::SplitList(FLAGS_lengths)) {
      const size_t dash = pair.find('-');
      const std::string a = pair.substr(0, dash),
                        b = dash == std::string::npos ? "" : pair.substr(dash + 1);
      if (!seats.count(a) || !seats.count(b) || a == b) {
        throw armcal::InputError(
            "", "--lengths: \"" + pair + "\" is not a pair of two seats of " + FLAGS_seats);
      }
      pairs.emplace_back(a, b);
    }
  }
  if (pairs.empty()) throw armcal::InputError("", "--artifacts_out needs at least two seats");
  return pairs;
}

// The model perturbed by --perturb_length_mm and --perturb_angle_deg.
armcal::ArmModel PerturbedTruth(const armcal::ArmModel& model) {
  // A stream of its own, so that perturbing does not change the poses.
  armcal::sim::Rng rng(FLAGS_seed ^ 0x9e3779b97f4a7c15ULL);
  armcal::ArmModel truth =
      armcal::sim::PerturbModel(model, FLAGS_perturb_length_mm, FLAGS_perturb_angle_deg, &rng);
  truth.name += "-perturbed";
  std::string why;
  if (!truth.IsValid(&why)) {  // --out_model must load again
    std::string flags;
    if (FLAGS_perturb_length_mm > 0.0) {
      flags = "--perturb_length_mm=" + armcal::io::FormatShortest(FLAGS_perturb_length_mm);
    }
    if (FLAGS_perturb_angle_deg > 0.0) {
      flags += (flags.empty() ? "" : " or ") + std::string("--perturb_angle_deg=") +
               armcal::io::FormatShortest(FLAGS_perturb_angle_deg);
    }
    throw armcal::InputError("", flags + " is too large: in the perturbed truth, " + why);
  }
  return truth;
}

// The pose file's comment: what made it.
std::string CsvComment(const armcal::ArmModel& truth, const armcal::sim::SimulationOptions& options,
                       bool perturbed) {
  char comment[512];
  std::snprintf(comment, sizeof(comment),
                "simulated by armcal_simulate %s from model \"%s\": %d poses, seed %llu,\n"
                "noise %g mm on x,y,z, encoder noise %g deg%s%s",
                armcal::kVersion, truth.name.c_str(), options.num_poses,
                static_cast<unsigned long long>(options.seed), options.noise_mm,
                options.joint_noise_deg, perturbed ? ", perturbed truth" : "",
                options.instrument_frame ? ", points in an instrument frame" : "");
  if (options.seats.empty()) return comment;
  return comment + ("\n" + std::to_string(options.seats.size()) + " seats x " +
                    std::to_string(options.touches_per_seat) + " touches, touch noise " +
                    armcal::io::FormatShortest(options.touch_noise_mm) + " mm");
}

int Run() {
  armcal::app::RequireFlag("model", FLAGS_model);
  armcal::app::RequireFlag("out", FLAGS_out);
  armcal::io::RefuseToOverwriteInputs({FLAGS_out, FLAGS_out_model, FLAGS_artifacts_out},
                                      {FLAGS_model, FLAGS_seats});
  armcal::io::CheckOutputsCanBeWritten({FLAGS_out, FLAGS_out_model, FLAGS_artifacts_out});
  // 0 (none) or a σ the readers take: an infinite one made a model of inf.
  for (const auto& [flag, sigma] : {std::pair{"perturb_length_mm", FLAGS_perturb_length_mm},
                                    std::pair{"perturb_angle_deg", FLAGS_perturb_angle_deg}}) {
    if (sigma != 0.0 && !armcal::IsSigmaMm(sigma)) {
      throw armcal::InputError("", std::string("--") + flag +
                                       " must be 0 or a σ of 1e-6 to 1e6 (mm or deg), got " +
                                       armcal::io::FormatShortest(sigma));
    }
  }
  std::vector<std::string> warnings;
  armcal::ArmModel truth = armcal::io::LoadModel(FLAGS_model, &warnings);
  armcal::app::PrintWarnings("armcal_simulate", warnings);
  std::map<std::string, armcal::io::SeatPlace> seat_places;
  const armcal::sim::SimulationOptions options = OptionsFromFlags(&seat_places);
  // Before the simulation, which may take long: the pairs are the user's.
  const std::string lengths_yaml =
      FLAGS_artifacts_out.empty()
          ? ""
          : armcal::sim::LengthsYaml(options.seats, LengthPairs(options.seats),
                                     FLAGS_length_sigma_mm);
  const bool perturbed = FLAGS_perturb_length_mm > 0.0 || FLAGS_perturb_angle_deg > 0.0;
  if (perturbed) truth = PerturbedTruth(truth);
  std::string csv;
  try {
    csv = armcal::sim::SimulatePosesCsv(truth, options, CsvComment(truth, options, perturbed));
  } catch (const armcal::sim::UnreachableSeat& e) {
    throw armcal::io::SeatError(FLAGS_seats, seat_places, e.seat(), e.what());
  }

  armcal::io::AtomicOutputSet outputs;
  if (!FLAGS_out_model.empty()) {
    outputs.Add(FLAGS_out_model,
                armcal::io::ModelToYaml(
                    truth, std::string("truth written by armcal_simulate ") + armcal::kVersion));
  }
  if (!FLAGS_artifacts_out.empty()) {
    outputs.Add(FLAGS_artifacts_out, lengths_yaml);
  }
  if (FLAGS_out == "-") {
    outputs.Commit();
    std::cout << csv;
  } else {
    outputs.Add(FLAGS_out, csv);
    outputs.Commit();
    const int rows = options.num_poses + static_cast<int>(options.seats.size()) *
                                             (options.seats.empty() ? 0 : options.touches_per_seat);
    std::cerr << "armcal_simulate: wrote " << rows << " rows to " << FLAGS_out << "\n";
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return armcal::app::RunMain("armcal_simulate", kUsage, __FILE__, argc, argv, Run);
}
