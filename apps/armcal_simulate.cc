// armcal_simulate: synthetic poses from a (true) model.
#include <gflags/gflags.h>

#include <iostream>

#include "app_common.h"
#include "armcal/io/atomic_file.h"
#include "armcal/io/input_error.h"
#include "armcal/io/model_io.h"
#include "armcal/sim/simulator.h"
#include "armcal/version.h"

DEFINE_string(model, "", "Model YAML the poses are simulated from (the truth).");
DEFINE_int32(num_poses, 50, "Number of poses to draw (joint readings uniform within "
             "the model's joint_limits_deg, else ±180 deg).");
DEFINE_double(noise_mm, 0.0, "Standard deviation of Gaussian noise added to x, y, z (mm).");
DEFINE_double(joint_noise_deg, 0.0, "Standard deviation of Gaussian encoder noise (deg): "
              "the written reading differs from the angle the position was computed at.");
DEFINE_uint64(seed, 1, "Seed of the random generator (std::mt19937_64 with armcal's own "
              "uniform and normal transforms): the same seed gives the same bytes.");
DEFINE_string(out, "", "Pose CSV to write ('-' = stdout).");
DEFINE_double(perturb_length_mm, 0.0, "Make a perturbed truth first: add Gaussian noise "
              "of this standard deviation (mm) to every d, a and l.");
DEFINE_double(perturb_angle_deg, 0.0, "Make a perturbed truth first: add Gaussian noise "
              "of this standard deviation (deg) to every theta and alpha.");
DEFINE_string(out_model, "", "Write the (perturbed) truth to this model YAML.");

namespace {

constexpr char kUsage[] =
    "armcal_simulate: synthetic calibration poses from a known model.\n\n"
    "  armcal_simulate --model=config/gao2016_table3.yaml --num_poses=50 \\\n"
    "      --noise_mm=0.05 --seed=1 --out=ident_50.csv\n\n"
    "Writes a pose CSV (id,q1..qN,x,y,z; degrees and mm). Readings are rounded to\n"
    "1e-6 deg before the position is computed, so the written position is exactly\n"
    "FK(written reading) plus the requested noise. With --perturb_* the model is\n"
    "first perturbed (seeded from --seed as well) and --out_model keeps that truth.";

int Run() {
  armcal::app::RequireFlag("model", FLAGS_model);
  armcal::app::RequireFlag("out", FLAGS_out);
  if (FLAGS_out != "-" && armcal::io::SameFile(FLAGS_out, FLAGS_model)) {
    throw armcal::InputError(FLAGS_out, "refusing to overwrite the input model");
  }
  if (!FLAGS_out_model.empty() && armcal::io::SameFile(FLAGS_out_model, FLAGS_model)) {
    throw armcal::InputError(FLAGS_out_model, "refusing to overwrite the input model");
  }
  if (!(FLAGS_perturb_length_mm >= 0.0) || !(FLAGS_perturb_angle_deg >= 0.0)) {
    throw armcal::InputError("", "--perturb_length_mm and --perturb_angle_deg must be ≥ 0");
  }
  std::vector<std::string> warnings;
  armcal::ArmModel truth = armcal::io::LoadModel(FLAGS_model, &warnings);
  armcal::app::PrintWarnings("armcal_simulate", warnings);

  armcal::sim::SimulationOptions options;
  options.num_poses = FLAGS_num_poses;
  options.noise_mm = FLAGS_noise_mm;
  options.joint_noise_deg = FLAGS_joint_noise_deg;
  options.seed = FLAGS_seed;
  std::string why;
  if (!options.IsValid(&why)) throw armcal::InputError("", why);

  const bool perturb = FLAGS_perturb_length_mm > 0.0 || FLAGS_perturb_angle_deg > 0.0;
  if (perturb) {
    // A stream of its own, so that perturbing does not change the poses.
    armcal::sim::Rng rng(FLAGS_seed ^ 0x9e3779b97f4a7c15ULL);
    truth = armcal::sim::PerturbModel(truth, FLAGS_perturb_length_mm,
                                      FLAGS_perturb_angle_deg, &rng);
    truth.name += "-perturbed";
  }
  char comment[512];
  std::snprintf(comment, sizeof(comment),
                "simulated by armcal_simulate %s from model \"%s\": %d poses, seed %llu,\n"
                "noise %g mm on x,y,z, encoder noise %g deg%s",
                armcal::kVersion, truth.name.c_str(), options.num_poses,
                static_cast<unsigned long long>(options.seed), options.noise_mm,
                options.joint_noise_deg, perturb ? ", perturbed truth" : "");
  const std::string csv = armcal::sim::SimulatePosesCsv(truth, options, comment);

  armcal::io::AtomicOutputSet outputs;
  if (!FLAGS_out_model.empty()) {
    outputs.Add(FLAGS_out_model,
                armcal::io::ModelToYaml(truth, std::string("truth written by armcal_simulate ") +
                                                   armcal::kVersion));
  }
  if (FLAGS_out == "-") {
    outputs.Commit();
    std::cout << csv;
  } else {
    outputs.Add(FLAGS_out, csv);
    outputs.Commit();
    std::cerr << "armcal_simulate: wrote " << options.num_poses << " poses to " << FLAGS_out
              << "\n";
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return armcal::app::RunMain("armcal_simulate", kUsage, __FILE__, argc, argv, Run);
}
