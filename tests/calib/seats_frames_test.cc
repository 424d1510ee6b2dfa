// Calibration without a reference CMM: seats, lengths, instrument frames.
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <map>
#include <optional>
#include <random>
#include <set>

#include "../testing/plan_trials.h"
#include "../testing/seed_data.h"
#include "../testing/test_arms.h"
#include "armcal/calib/calibration_problem.h"
#include "armcal/calib/calibrator.h"
#include "armcal/calib/frame_manifold.h"
#include "armcal/eval/error_statistics.h"
#include "armcal/eval/evaluation.h"
#include "armcal/eval/point_uncertainty.h"
#include "armcal/eval/seat_statistics.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_csv.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/report/report.h"
#include "armcal/sim/simulator.h"

namespace armcal {
namespace {

using testing::SourcePath;

const ArmModel& Nominal() {
  static const ArmModel* m = new ArmModel(io::LoadModel(SourcePath("config/gao2016_nominal.yaml")));
  return *m;
}
const ArmModel& Truth() {
  static const ArmModel* m = new ArmModel(io::LoadModel(SourcePath("config/gao2016_table3.yaml")));
  return *m;
}

const std::map<std::string, Eigen::Vector3d> kSeats = {
    {"A", {600, 300, 100}}, {"B", {400, -500, 300}}, {"C", {-300, 600, -100}}};

Observations Simulate(const sim::SimulationOptions& options) {
  return testing::SimulateObservations(Truth(), options);
}

Observations SeatData(double touch_noise, uint64_t seed) {
  sim::SimulationOptions o;
  o.num_poses = 0;
  o.seats = kSeats;
  o.touches_per_seat = 20;
  o.touch_noise_mm = touch_noise;
  o.joint_noise_deg = 1.0 / 3600.0;  // 1 arc-second
  o.seed = seed;
  return Simulate(o);
}

void AddLength(Observations* data, const std::string& a, const std::string& b, double sigma) {
  data->lengths.push_back(testing::BallBar(kSeats, a, b, sigma));
}

Observations ReferenceData(int poses, double noise, uint64_t seed) {
  return testing::SimulateObservations(Truth(), poses, noise, seed);
}

bool HasCoupling(const CalibrationResult& r, const std::string& held, const std::string& partner) {
  for (const CouplingReport& c : r.identifiability.couplings) {
    if (c.coupling.held != held) continue;
    for (const std::string& p : c.coupling.partners) {
      if (p == partner) return true;
    }
  }
  return false;
}

TEST(Seats, AloneTheyCannotSeeD1Theta1OrScale) {
  std::string error;
  const auto r = Calibrate(Nominal(), Nominal(), SeatData(0.01, 3), {}, &error);
  ASSERT_TRUE(r) << error;
  EXPECT_EQ(r->identifiability.num_parameters, 25 + 9);
  EXPECT_EQ(r->identifiability.structural_rank, 34 - 5);
  EXPECT_FALSE(r->identifiability.scale_observable);
  EXPECT_TRUE(HasCoupling(*r, "theta1", "seat_A_x"));  // rotation of all seats about z
  EXPECT_TRUE(HasCoupling(*r, "d1", "seat_B_z"));      // shift of all seats along z
  bool said = false;
  for (const std::string& w : r->warnings)
    said |= w.find("a calibrated length") != std::string::npos;
  EXPECT_TRUE(said);
}

TEST(Seats, OneLengthRestoresTheScale) {
  Observations data = SeatData(0.01, 3);
  AddLength(&data, "A", "B", 0.001);
  std::string error;
  const auto r = Calibrate(Nominal(), Nominal(), data, {}, &error);
  ASSERT_TRUE(r) << error;
  EXPECT_TRUE(r->identifiability.scale_observable);
  EXPECT_EQ(r->identifiability.structural_rank, 34 - 4);
  EXPECT_TRUE(HasCoupling(*r, "theta1", "seat_A_x"));
  EXPECT_TRUE(HasCoupling(*r, "d1", "seat_B_z"));
  // The seats' coordinates share the base's placement: their σ inflation
  // passes a strict limit (about 2 here; above 50 when the 0.001 mm length,
  // weighed against touches of 1 mm before σ̂, was all but exact:
  // --nosigma_by_kind), and they are never named as weakly determined.
  CalibrationOptions strict;
  strict.sigma_inflation_limit = 1.5;
  const auto s = Calibrate(Nominal(), Nominal(), data, strict, &error);
  ASSERT_TRUE(s) << error;
  double seat_inflation = 0.0;
  for (const ParameterEstimate& p : s->parameters) {
    if (p.id.kind == ParameterKind::kSeat && p.sigma_inflation) {
      seat_inflation = std::max(seat_inflation, *p.sigma_inflation);
    }
  }
  EXPECT_GT(seat_inflation, strict.sigma_inflation_limit);
  for (const std::string& name : s->identifiability.weakly_determined) {
    EXPECT_NE(name.rfind("seat_", 0), 0u) << name;
  }
}

// Data in metres or inches fit a model shrunk by 1000 or 25.4 (a perfect
// fit: nothing else shows it), so a warning compares the data's sizes with
// the starting model's: the points' spread about their centroid, which no
// frame changes, and the lengths against the distances of their seats.
TEST(Units, CoordinatesAndLengthsInOtherUnitsAreNamed) {
  auto warned = [](const Observations& data, const std::string& fragment) {
    std::string error;
    const auto r = Calibrate(Nominal(), Nominal(), data, {}, &error);
    EXPECT_TRUE(r) << error;
    int count = 0;
    for (const std::string& w : r ? r->warnings : std::vector<std::string>()) {
      count += w.find(fragment) != std::string::npos;
    }
    return count;
  };
  const Observations points = ReferenceData(60, 0.01, 5);
  EXPECT_EQ(warned(points, "times as far from their centroid"), 0);
  for (const auto& [scale, question] : {std::pair<double, std::string>{1e-3, "are they in metres?"},
                                        {1.0 / 25.4, "are they in inches?"},
                                        {25.4, "is the model in inches?"}}) {
    Observations scaled = points;
    for (ReferencePoint& p : scaled.points) p.position_mm *= scale;
    EXPECT_EQ(warned(scaled, "times as far from their centroid as the starting model puts them"),
              1);
    EXPECT_EQ(warned(scaled, question + " Coordinates and lengths are in millimetres"), 1);
  }
  Observations seats = SeatData(0.01, 3);
  AddLength(&seats, "A", "B", 0.001);
  AddLength(&seats, "B", "C", 0.001);
  EXPECT_EQ(warned(seats, "the calibrated lengths are"), 0);
  for (ArtifactLength& l : seats.lengths) l.length_mm /= 1000.0;
  EXPECT_EQ(warned(seats,
                   "the calibrated lengths are 0.001 times the starting model's distances "
                   "of their seats (the median ratio): are they in metres?"),
            1);
}

// A seat touched once (a misspelt name in one row, say) only locates
// itself: a warning names it and its line.
TEST(Seats, ASeatTouchedOnceIsNamed) {
  Observations data = SeatData(0.01, 3);
  AddLength(&data, "A", "B", 0.001);
  std::string error;
  auto r = Calibrate(Nominal(), Nominal(), data, {}, &error);
  ASSERT_TRUE(r) << error;
  for (const std::string& w : r->warnings) EXPECT_EQ(w.find("only one touch"), std::string::npos);
  SeatTouch typo = data.seat_touches.front();
  typo.seat = "a";
  typo.source.line = 62;
  data.seat_touches.push_back(typo);
  r = Calibrate(Nominal(), Nominal(), data, {}, &error);
  ASSERT_TRUE(r) << error;
  int said = 0;
  for (const std::string& w : r->warnings) {
    said += w.rfind("seat a (line 62) has only one touch, which only locates the seat", 0) == 0;
  }
  EXPECT_EQ(said, 1);
}

// A seat touched many times in one articulation (the touches repeated
// without turning the arm) only locates itself too: a warning names it,
// its touch count and first line; seats touched in varied articulations are
// not named.
TEST(Seats, ASeatTouchedInOneArticulationIsNamed) {
  Observations data = SeatData(0.01, 3);
  AddLength(&data, "A", "B", 0.001);
  std::string error;
  auto r = Calibrate(Nominal(), Nominal(), data, {}, &error);
  ASSERT_TRUE(r) << error;
  for (const std::string& w : r->warnings) {
    EXPECT_EQ(w.find("one articulation only"), std::string::npos) << w;
  }
  const SeatTouch repeated = data.seat_touches.front();
  for (int k = 0; k < 5; ++k) {
    SeatTouch t = repeated;
    t.seat = "D";
    t.source.line = 70 + k;
    t.joints_rad[1] += DegToRad(0.1 * k);  // the hand's tremor, not a new articulation
    data.seat_touches.push_back(t);
  }
  r = Calibrate(Nominal(), Nominal(), data, {}, &error);
  ASSERT_TRUE(r) << error;
  int said = 0;
  for (const std::string& w : r->warnings) {
    said += w.rfind(
                "seat D (5 touches from line 70) is touched in one articulation only "
                "(every joint that moves the probe within 1° of its first touch)",
                0) == 0;
  }
  EXPECT_EQ(said, 1);
}

// Rotating the arm about its base axis with its seats leaves the residuals'
// lengths unchanged but turns them: with noise-free touches the data's rank
// is the structural one, with noisy touches one more, by a singular value
// that grows with the noise; the rank's words say so, and the mask holds
// what the structure says.
TEST(Seats, RankAboveTheStructuralComesFromTheResiduals) {
  std::vector<double> extra;
  for (const double noise : {0.0, 0.01, 0.1}) {
    SCOPED_TRACE(noise);
    sim::SimulationOptions o;
    o.num_poses = 0;
    o.seats = kSeats;
    o.touches_per_seat = 20;
    o.touch_noise_mm = noise;
    o.seed = 21;
    Observations data = Simulate(o);
    AddLength(&data, "A", "B", 0.001);
    AddLength(&data, "B", "C", 0.001);
    // One weight for every touch: weighed by their own σ, the touches'
    // rows would shrink with the noise, and the residuals' share with them.
    CalibrationOptions one_sigma;
    one_sigma.sigma_by_kind = false;
    std::string error;
    const auto r = Calibrate(Nominal(), Nominal(), data, one_sigma, &error);
    ASSERT_TRUE(r) << error;
    const IdentifiabilityReport& id = r->identifiability;
    EXPECT_EQ(id.structural_rank, 30);
    EXPECT_EQ(id.num_free, 30);
    const std::string words = report::DescribeRank(id);
    if (noise == 0.0) {
      EXPECT_EQ(id.rank, 30);
      EXPECT_EQ(words, "rank 30 of 34 (structural 30)");
      continue;
    }
    ASSERT_EQ(id.rank, 31);
    extra.push_back(id.singular_values[30] / id.singular_values[0]);
    EXPECT_LT(extra.back(), 1e-5);
    EXPECT_EQ(
        words.rfind("rank 31 of 34 (structural 30; the data's one singular value above it, ", 0),
        0u)
        << words;
    EXPECT_NE(words.find("·σ₁, is a null direction of noise-free data that the residuals make "
                         "non-zero)"),
              std::string::npos)
        << words;
  }
  ASSERT_EQ(extra.size(), 2u);
  EXPECT_GT(extra[1], 4.0 * extra[0]);  // 10× the noise
  // Fewer than the structure allows: these poses leave directions open.
  IdentifiabilityReport few;
  few.rank = 21;
  few.num_parameters = 25;
  few.structural_rank = 23;
  EXPECT_EQ(report::DescribeRank(few),
            "rank 21 of 25 (structural 23; these poses leave 2 directions open that other poses "
            "would fix)");
}

// Four joints, 2 and 3 coaxial (a2 = 0, alpha2 = 0).
ArmModel CoaxialArm() {
  ArmModel arm;
  arm.name = "coaxial";
  arm.links = {{0.0, 300.0, 0.0, -kPi / 2},
               {0.0, 0.0, 0.0, 0.0},
               {0.0, 50.0, 400.0, kPi / 2},
               {0.0, 0.0, 300.0, -kPi / 2}};
  arm.probe.l = 100.0;
  return arm;
}

// The arm of CoaxialArm() with axis 3 tilted by 1° and its offsets
// millimetres off: holding theta3 and d3, coupled in the model, leaves a
// misfit far above the noise.
ArmModel TiltedCoaxialArm() {
  ArmModel truth = CoaxialArm();
  truth.links[1].alpha = DegToRad(1.0);
  truth.links[1].d = 2.0;
  truth.links[2].d = 47.0;
  truth.links[2].theta = DegToRad(0.5);
  return truth;
}

// The trial freed theta3 and d3 of TiltedCoaxialArm() and kept them.
void ExpectCoaxialCouplingsFreed(const ReleaseTrial& t) {
  EXPECT_EQ(t.outcome, ReleaseTrial::Outcome::kKept) << DescribeReleaseOutcome(t);
  EXPECT_EQ(t.parameters, (std::vector<std::string>{"d3", "theta3"}));
  EXPECT_LT(t.p_value, 1e-10);
}

// 300 joint readings within `truth`'s limits, for testing::WorkspaceError.
std::vector<Eigen::VectorXd> ValidationReadings(const ArmModel& truth) {
  std::vector<Eigen::VectorXd> readings;
  sim::Rng rng(4);
  for (int i = 0; i < 300; ++i) readings.push_back(sim::RandomJointReadings(truth, &rng));
  return readings;
}

// Joints 2 and 3 coaxial in the model (a2 = 0, alpha2 = 0): theta2 with
// theta3 and d2 with d3 are coupled there, and held. The truth tilts axis 3
// by a few hundredths of a degree, and so does the estimate, which makes
// those directions nearly but not exactly null at the solution: the ranks
// count them, and the words say that two of them are held all the same.
TEST(Identifiability, CouplingsTheSolutionBreaksSlightlyAreNamedInTheRank) {
  const ArmModel nominal = CoaxialArm();
  sim::Rng rng(2);
  const Observations data =
      testing::SimulateObservations(testing::Perturbed(nominal, 0.3, 0.05, &rng), 80, 0.02, 2);
  CalibrationOptions options;
  options.noise_mm = 0.02;
  std::string error;
  const auto r = Calibrate(nominal, nominal, data, options, &error);
  ASSERT_TRUE(r) << error;
  const IdentifiabilityReport& id = r->identifiability;
  EXPECT_EQ(id.num_parameters, 17);
  EXPECT_EQ(id.structural_rank, 15);
  EXPECT_EQ(id.rank, 15);
  EXPECT_EQ(id.num_free, 13);
  std::vector<std::string> held;
  for (const CouplingReport& c : id.couplings) {
    held.push_back(c.coupling.held);
    ASSERT_TRUE(c.freed_singular_value) << c.coupling.held;
    if (c.coupling.held == "theta3" || c.coupling.held == "d3") {
      EXPECT_GT(*c.freed_singular_value, 1e-6) << c.coupling.held;
      EXPECT_LT(*c.freed_singular_value, 1e-3) << c.coupling.held;
    } else {  // the last link's, exact for any values
      EXPECT_LT(*c.freed_singular_value, 1e-10) << c.coupling.held;
    }
  }
  EXPECT_EQ(held, (std::vector<std::string>{"theta3", "d3", "theta4", "alpha4"}));
  const std::string words = report::DescribeRank(id);
  EXPECT_EQ(words.rfind("rank 15 of 17 (structural 15, which counts 2 directions that the mask "
                        "holds: couplings of the starting model that the values at the solution "
                        "break only slightly (freed alone: theta3 ",
                        0),
            0u)
      << words;
  EXPECT_NE(words.find("·σ₁, d3 "), std::string::npos) << words;
  const std::string end = "·σ₁))";
  EXPECT_EQ(words.substr(words.size() - end.size()), end) << words;
  int said = 0;
  for (const std::string& w : r->warnings) {
    said += w.find(
                " is held at its initial value (exactly coupled in the starting model; the "
                "values at the solution break the coupling only slightly: freed alone, it "
                "would add a singular value of ") != std::string::npos;
  }
  EXPECT_EQ(said, 2);
  // Freed, they buy nothing the noise could not: held again, and the trial's
  // solve is not among the passes.
  ASSERT_TRUE(id.released);
  EXPECT_EQ(id.released->outcome, ReleaseTrial::Outcome::kWithinNoise);
  EXPECT_EQ(id.released->parameters, (std::vector<std::string>{"d3", "theta3"}));
  EXPECT_GT(id.released->p_value, 1e-3);
  std::printf("held again: F = %.3g, p = %.2g\n", id.released->f_statistic, id.released->p_value);
  EXPECT_EQ(r->summary.passes.size(), 1u);
  // The seed arm holds what its nullity says: no such words, nothing freed.
  sim::SimulationOptions seed_poses;
  seed_poses.num_poses = 50;
  seed_poses.noise_mm = 0.05;
  const auto seed = Calibrate(Nominal(), Nominal(), Simulate(seed_poses), {}, &error);
  ASSERT_TRUE(seed) << error;
  EXPECT_EQ(report::DescribeRank(seed->identifiability), "rank 23 of 25 (structural 23)");
  for (const CouplingReport& c : seed->identifiability.couplings) {
    EXPECT_FALSE(c.freed_singular_value) << c.coupling.held;
  }
  EXPECT_FALSE(seed->identifiability.released);
}

// The same coaxial model, but the arm's axis 3 is tilted by 1° and its
// offsets differ by millimetres: holding theta3 and d3 where the model
// couples them then leaves a misfit far above the noise. Freed, the data
// determine them (a nested F test), and the calibration with them freed is
// the result, its model error near the noise-free one; with the trial off
// (release_test_alpha = 0) it is many times larger.
TEST(Identifiability, CouplingsTheSolutionBreaksFarAreFreedWhenTheDataShowThem) {
  const ArmModel nominal = CoaxialArm();
  const ArmModel truth = TiltedCoaxialArm();
  const Observations data = testing::SimulateObservations(truth, 80, 0.02, 3);
  const std::vector<Eigen::VectorXd> validation = ValidationReadings(truth);
  std::string error;
  CalibrationOptions held;
  held.release_test_alpha = 0.0;
  const auto without = Calibrate(nominal, nominal, data, held, &error);
  ASSERT_TRUE(without) << error;
  EXPECT_FALSE(without->identifiability.released);
  const auto r = Calibrate(nominal, nominal, data, {}, &error);
  ASSERT_TRUE(r) << error;
  ASSERT_TRUE(r->identifiability.released);
  const ReleaseTrial& t = *r->identifiability.released;
  ExpectCoaxialCouplingsFreed(t);
  EXPECT_NEAR(t.fit_rms_held_mm, without->fit.rms_mm, 1e-9);
  EXPECT_NEAR(t.fit_rms_freed_mm, r->fit.rms_mm, 1e-9);
  EXPECT_GT(without->fit.rms_mm, 2.0 * 0.02);
  EXPECT_LT(r->fit.rms_mm, 1.2 * 0.02);
  const double error_held = testing::WorkspaceError(without->model, truth, validation),
               error_freed = testing::WorkspaceError(r->model, truth, validation);
  std::printf("model error: held %.4f mm, freed %.4f mm; %s\n", error_held, error_freed,
              r->warnings.back().c_str());
  EXPECT_LT(error_freed, 0.02);
  EXPECT_GT(error_held, 5.0 * error_freed);
  // Their estimates agree with the truth within their standard errors.
  for (const ParameterEstimate& p : r->parameters) {
    if (p.name != "theta3" && p.name != "d3") continue;
    EXPECT_EQ(p.status, ParameterStatus::kEstimated) << p.name;
    ASSERT_TRUE(p.stddev) << p.name;
    const double truth_value = ToFileUnits(p.id.kind, GetParameter(truth, p.id));
    EXPECT_NEAR(p.estimate, truth_value, 4.0 * *p.stddev) << p.name;
  }
  // The last pass is the freed solve, and the words say what it bought.
  ASSERT_EQ(r->summary.passes.size(), 2u);
  EXPECT_EQ(r->summary.passes.back().reason.rfind(
                "couplings of the starting model that the solution breaks: freeing d3, theta3; "
                "kept (F = ",
                0),
            0u)
      << r->summary.passes.back().reason;
  int said = 0;
  for (const std::string& w : r->warnings) {
    said += w.rfind(
                "couplings of the starting model that the solution breaks: d3, theta3 are "
                "free (the starting model couples them exactly, the data show that the arm "
                "does not: fit RMS ",
                0) == 0;
  }
  EXPECT_EQ(said, 1);
}

// The same arm with 4 of its 80 poses 3–6 mm off: the trial on the
// least-squares fit of every pose cannot see the coupling under their
// squares. After the rejection, or under Huber's loss, it runs once more on
// the robust fit, the listed poses left out of its squares, and stands.
TEST(Identifiability, CouplingsTheSolutionBreaksAreTriedAgainOnTheRobustFit) {
  const ArmModel nominal = CoaxialArm();
  const ArmModel truth = TiltedCoaxialArm();
  Observations data = testing::SimulateObservations(truth, 80, 0.02, 3);
  for (int k : {3, 20, 41, 66}) data.points[k].position_mm.y() += 3.0 + k / 22.0;
  const std::vector<Eigen::VectorXd> validation = ValidationReadings(truth);
  std::string error;
  const auto plain = Calibrate(nominal, nominal, data, {}, &error);
  ASSERT_TRUE(plain) << error;
  ASSERT_TRUE(plain->identifiability.released);
  std::printf("least squares: %s, F = %.3g, p = %.2g\n",
              DescribeReleaseOutcome(*plain->identifiability.released).c_str(),
              plain->identifiability.released->f_statistic,
              plain->identifiability.released->p_value);
  EXPECT_FALSE(plain->identifiability.released->kept());
  CalibrationOptions reject, huber;
  reject.reject_outliers = true;
  huber.loss = LossType::kHuber;
  for (const CalibrationOptions* options : {&reject, &huber}) {
    const auto r = Calibrate(nominal, nominal, data, *options, &error);
    ASSERT_TRUE(r) << error;
    ASSERT_TRUE(r->identifiability.released);
    const ReleaseTrial& t = *r->identifiability.released;
    ExpectCoaxialCouplingsFreed(t);
    EXPECT_EQ(t.num_outliers_left_out, options->reject_outliers ? 0 : 4);
    EXPECT_EQ(r->robust.outliers.size(), 4u);
    EXPECT_EQ(r->summary.passes.back().reason.rfind(
                  "couplings of the starting model that the solution breaks: freeing d3, theta3; "
                  "kept",
                  0),
              0u);
    const double model_error = testing::WorkspaceError(r->model, truth, validation);
    std::printf("%s: model error %.4f mm (least squares %.4f mm), F = %.3g\n",
                options->reject_outliers ? "rejected" : "huber", model_error,
                testing::WorkspaceError(plain->model, truth, validation), t.f_statistic);
    EXPECT_LT(model_error, 0.02);
  }
}

// A 3-joint MDH arm whose first two axes are parallel in the model and a
// degree apart in the arm, seen from a tracker: freed together, d2 and l
// lower the fit, but l runs away; held back, d2 and theta2 stand,
// and the fit reaches the noise.
TEST(Identifiability, WhatRunsAwayWhenFreedIsHeldBackAndTheRestStands) {
  const ArmModel nominal = io::ParseModel(R"(
convention: mdh
links:
  - {theta: -27.231, d: 2363.491, a: 1511.698, alpha: 0}
  - {theta: 27.269, d: 0, a: 0, alpha: 0}
  - {theta: -12.512, d: 0, a: 127.313, alpha: -17.337488702426754, beta: 0}
probe: {l: 350.39}
joint_limits_deg: [[-170, 170], [-170, 170], [-170, 170]]
)",
                                          "nominal");
  const ArmModel truth = io::ParseModel(R"(
convention: mdh
links:
  - {alpha: 1.003316181107, a: 1506.366414941035, theta: -25.741924376996, d: 2362.874857841784}
  - {alpha: -0.342977035804, a: 1.265949282883, theta: 26.826877133967, d: -0.798101476012}
  - {alpha: -17.090829418613, a: 130.776510727217, theta: -12.167899296472,
     d: -3.859954694869, beta: 1.237377518798}
probe: {l: 350.219483823718}
joint_limits_deg: [[-170, 170], [-170, 170], [-170, 170]]
)",
                                        "truth");
  sim::SimulationOptions poses;
  poses.num_poses = 80;
  poses.noise_mm = 0.02;
  poses.seed = 255;
  poses.instrument_frame = true;
  poses.frame_rotation_deg = {10, -5, 30};
  poses.frame_translation_mm = {1000, -200, 50};
  const Observations data = testing::SimulateObservations(truth, poses);
  CalibrationOptions options;
  options.estimate_base_frame = true;
  std::string error;
  const auto r = Calibrate(nominal, nominal, data, options, &error);
  ASSERT_TRUE(r) << error;
  ASSERT_TRUE(r->identifiability.released);
  const ReleaseTrial& t = *r->identifiability.released;
  EXPECT_EQ(t.outcome, ReleaseTrial::Outcome::kKept) << DescribeReleaseOutcome(t);
  EXPECT_EQ(t.held_back, (std::vector<std::string>{"l"}));
  EXPECT_EQ(t.parameters, (std::vector<std::string>{"d2", "theta2"}));
  EXPECT_LT(r->fit.rms_mm, 1.2 * 0.02);
  EXPECT_GT(t.fit_rms_held_mm, 1.1 * 0.02);
  int said = 0;
  for (const std::string& w : r->warnings) {
    said += w.find("; l, which ran away when freed with them, stays held; ") != std::string::npos;
  }
  EXPECT_EQ(said, 1);
}

// A 3-joint arm whose shoulder axes meet and whose probe stays at one
// distance from that point: its reach is a sphere, and seat S0, given to a
// millionth of a millimetre, lies just off it, so the starting model's
// inverse kinematics found no generic touch of it. The real touches stood
// in, and their misfit hid the seats' rotation with theta1 (found by a
// sweep: theta1 came out free at ± 9.2°). The structural analysis now
// places such a seat where the first real touch puts the probe, which the
// arm reaches: theta1 is held from the start at its initial value, and the
// free set is the structural rank. (Had the start still missed it, the
// structure at the solution would hold it, with a warning.)
TEST(Seats, ASeatJustOffTheStartingModelsReachStillShowsTheStructure) {
  const ArmModel nominal = io::ParseModel(R"(convention: dh
links:
  - {theta: 28.2012, d: 309.9496, a: 0.0000, alpha: 90.0000}
  - {theta: -9.7568, d: 0.0000, a: 0.0000, alpha: 90.0000}
  - {theta: -19.4142, d: 0.0000, a: -108.7838, alpha: -90.0000}
probe: {l: 100.63}
joint_limits_deg: [[-170, 170], [-170, 170], [-170, 170]]
)",
                                          "nominal.yaml");
  const ArmModel truth = io::ParseModel(R"(convention: dh
links:
  - {theta: 28.2458161306, d: 310.17947563369, a: 0.217709724441, alpha: 89.975361609103}
  - {theta: -9.817927816148, d: 0.267064184998, a: 0.315212375329, alpha: 90.007727213469}
  - {theta: -19.39870773301, d: 0.138751622768, a: -108.595075279379, alpha: -90.005357439918}
probe: {l: 100.354185097886}
joint_limits_deg: [[-170, 170], [-170, 170], [-170, 170]]
)",
                                        "truth.yaml");
  sim::SimulationOptions o;
  o.num_poses = 0;
  o.seats = {{"S0", {29.199564, 144.995986, 319.107197}},
             {"S1", {133.546614, 59.500638, 285.756872}},
             {"S2", {-123.049409, -50.837266, 375.024383}}};
  o.touches_per_seat = 8;
  o.touch_noise_mm = 0.005;
  o.seed = 11;
  Observations data = testing::SimulateObservations(truth, o);
  data.lengths = {testing::BallBar(o.seats, "S0", "S1", 0.001),
                  testing::BallBar(o.seats, "S1", "S2", 0.001)};
  std::string error;
  const auto r = Calibrate(nominal, nominal, data, {}, &error);
  ASSERT_TRUE(r) << error;
  EXPECT_EQ(r->identifiability.structural_rank, 18);
  EXPECT_EQ(r->identifiability.num_free, 18);
  const ParameterEstimate* theta1 = nullptr;
  for (const ParameterEstimate& p : r->parameters) theta1 = p.name == "theta1" ? &p : theta1;
  ASSERT_NE(theta1, nullptr);
  EXPECT_EQ(theta1->status, ParameterStatus::kFixedCoupled);
  EXPECT_NEAR(theta1->estimate, 28.2012, 1e-9);
  // Held from the start: one solve, and one more weighing the touches by
  // their own σ against the lengths'.
  ASSERT_EQ(r->summary.passes.size(), 2u);
  EXPECT_EQ(r->summary.passes[1].reason.rfind("weighted by the σ of their own residuals", 0), 0u);
  for (const SolvePass& pass : r->summary.passes) EXPECT_EQ(pass.held, r->summary.passes[0].held);
  for (const std::string& w : r->warnings) {
    EXPECT_EQ(w.find("the structure at the solution couples"), std::string::npos) << w;
  }
  EXPECT_LT(r->identifiability.free_condition_number, 1e5);
}

// Joint 2 within [30°, 35°] or [0°, 2°]: the structural analysis must reach
// its generic touches within so narrow a window (free solves hold the joint
// at its start; before they did, the [0°, 2°] case reached seat A from 1
// start in 120 and fell back to the real touches' articulations) and find
// every coupling: with the real touches themselves, misfit at the nominal
// model hid theta1's (rank 31).
TEST(Seats, NarrowJointLimitsStillShowTheStructure) {
  struct Case {
    double min_deg, max_deg;
    std::vector<Eigen::Vector3d> seats;  // on the nominal arm within the limits
  };
  auto probe_at = [](const std::vector<double>& q_deg) {
    Eigen::VectorXd q(6);
    for (int j = 0; j < 6; ++j) q[j] = DegToRad(q_deg[j]);
    return ProbePosition(Nominal(), q.data());  // joint limits play no part
  };
  const std::vector<Case> cases = {
      {30,
       35,
       {probe_at({20, 32.5, -30, 40, 10, 30}), probe_at({-60, 32.5, 50, -70, 30, -40}),
        probe_at({120, 32.5, 10, 100, -60, 20})}},
      {0,
       2,
       {{-158.5492, -140.6543, 197.8508},
        {-270.0697, 295.9776, 102.0866},
        {-368.7091, 57.0262, 109.9636}}}};
  for (const Case& c : cases) {
    SCOPED_TRACE(std::to_string(c.min_deg) + " to " + std::to_string(c.max_deg) + " deg");
    ArmModel arm = Nominal();
    arm.joint_limits[1] = {DegToRad(c.min_deg), DegToRad(c.max_deg)};
    ArmModel truth = Truth();
    truth.joint_limits = arm.joint_limits;
    sim::SimulationOptions o;
    o.num_poses = 0;
    for (size_t s = 0; s < c.seats.size(); ++s) {
      o.seats[std::string(1, static_cast<char>('A' + s))] = c.seats[s];
    }
    o.touches_per_seat = 20;
    o.touch_noise_mm = 0.01;
    o.seed = 3;
    Observations data = testing::SimulateObservations(truth, o);
    data.lengths = {testing::BallBar(o.seats, "A", "B", 0.001),
                    testing::BallBar(o.seats, "B", "C", 0.001)};
    std::string error;
    const auto r = Calibrate(arm, arm, data, {}, &error);
    ASSERT_TRUE(r) << error;
    EXPECT_EQ(r->identifiability.structural_rank, 34 - 4);
    EXPECT_TRUE(HasCoupling(*r, "theta1", "seat_A_x"));
    EXPECT_TRUE(HasCoupling(*r, "d1", "seat_B_z"));
    // Seen: 1.87e4 and 8.92e4; 1.2e7 from the real touches.
    EXPECT_LT(r->identifiability.free_condition_number, 1e5);
  }
}

// The issue's comparison: 3 seats × 20 articulations, 2 lengths (σ 1 µm),
// 1″ encoder noise, 10 µm touch noise, against a reference-point calibration
// with the same number of poses and 10 µm noise.
TEST(Seats, SeatAndLengthCalibrationMatchesReferencePoints) {
  Observations data = SeatData(0.01, 5);
  AddLength(&data, "A", "B", 0.001);
  AddLength(&data, "B", "C", 0.001);
  const Observations valid = ReferenceData(200, 0.0, 77);
  std::string error;
  const auto seats = Calibrate(Nominal(), Nominal(), data, {}, &error);
  ASSERT_TRUE(seats) << error;
  const auto reference = Calibrate(Nominal(), Nominal(), ReferenceData(60, 0.01, 6), {}, &error);
  ASSERT_TRUE(reference) << error;
  const double seat_rms =
      ComputeErrorStatistics(AlignedPositionErrors(seats->model, valid.points)).rms_3d;
  const double reference_rms =
      ComputeErrorStatistics(AlignedPositionErrors(reference->model, valid.points)).rms_3d;
  std::printf("aligned validation RMS: seats+lengths %.5f mm, reference points %.5f mm\n", seat_rms,
              reference_rms);
  EXPECT_LE(seat_rms, 2.0 * reference_rms);
  double before = 0, after = 0;
  for (const SeatSpat& s : ComputeSpat(Nominal(), data.seat_touches))
    before = std::max(before, s.max_mm);
  for (const SeatSpat& s : ComputeSpat(seats->model, data.seat_touches))
    after = std::max(after, s.max_mm);
  std::printf("SPAT max: nominal %.4f mm, calibrated %.4f mm\n", before, after);
  EXPECT_GE(before / after, 20.0);
  const LengthSummary lengths = ComputeLengthErrors(seats->model, data.seat_touches, data.lengths);
  EXPECT_LT(lengths.max_abs_mm, 0.01);
}

TEST(Frames, LaserTrackerFrameRotated120DegreesAndShiftedByMetres) {
  sim::SimulationOptions o;
  o.num_poses = 60;
  o.seed = 8;
  o.instrument_frame = true;
  o.frame_rotation_deg = {20, -35, 120};
  o.frame_translation_mm = {2500, -1800, 3000};
  CalibrationOptions options;
  options.estimate_base_frame = true;
  std::string error;
  const auto r = Calibrate(Nominal(), Nominal(), Simulate(o), options, &error);
  ASSERT_TRUE(r) << error;
  EXPECT_LT(r->fit.rms_mm, 1e-6);
  EXPECT_EQ(r->identifiability.num_parameters, 31);
  EXPECT_EQ(r->identifiability.structural_rank, 27);
  EXPECT_TRUE(HasCoupling(*r, "theta1", "base_rz"));
  EXPECT_TRUE(HasCoupling(*r, "d1", "base_tz"));
  ASSERT_TRUE(r->base_frame.has_value());
  const Eigen::Vector3d rv = o.frame_rotation_deg * kPi / 180.0;
  const Eigen::Quaterniond truth(Eigen::AngleAxisd(rv.norm(), rv.normalized()));
  // R·(p + t) = R·p + T: the recovered transform maps points like the truth.
  const Eigen::Vector3d probe(100, -200, 300);
  const Eigen::Vector3d expected = truth * probe + o.frame_translation_mm;
  // θ1 and d1 are held, so the frame absorbs their true offsets: compare the
  // mapping of a point at the arm's base axis after undoing them.
  EXPECT_LT((r->base_frame->ToInstrument(Eigen::Vector3d::Zero()) -
             (truth * Eigen::Vector3d(0, 0, Truth().links[0].d - Nominal().links[0].d) +
              o.frame_translation_mm))
                .norm(),
            1e-6);
  (void)expected;
}

// Reference points with 0.02 mm of noise in a tracker's frame, rotated by
// 10°, 20°, 30° and shifted by (100, 200, 300) mm from the arm's base.
sim::SimulationOptions TrackerSimulation(int num_poses, uint64_t seed) {
  sim::SimulationOptions o;
  o.num_poses = num_poses;
  o.noise_mm = 0.02;
  o.seed = seed;
  o.instrument_frame = true;
  o.frame_rotation_deg = {10, 20, 30};
  o.frame_translation_mm = {100, 200, 300};
  return o;
}

// The variance of a point in the instrument's frame, x = R·(p + t), by
// central differences: each free parameter moved by ±h, the rotation through
// BaseFrameRotationManifold::Plus itself (its tangent convention).
TEST(Frames, PointVariancesInTheInstrumentsFrameAreTheFramedFksPropagation) {
  sim::SimulationOptions o = TrackerSimulation(40, 21);
  CalibrationOptions options;
  options.estimate_base_frame = true;
  std::string error;
  const auto r = Calibrate(Nominal(), Nominal(), Simulate(o), options, &error);
  ASSERT_TRUE(r && r->covariance.ok) << error;
  const std::vector<ReferencePoint> poses = ReferenceData(4, 0.0, 22).points;
  const std::vector<double> variances = FramedPointVariances(*r, poses);
  ASSERT_EQ(variances.size(), poses.size());
  const CovarianceReport& cov = r->covariance;
  const BaseFrame& frame = *r->base_frame;
  auto framed = [&](const ArmModel& m, const BaseFrame& f, const ReferencePoint& p) {
    return f.ToInstrument(ProbePosition(m, p.joints_rad.data()));
  };
  const BaseFrameRotationManifold rotation;
  bool frame_correlated = false;
  Eigen::MatrixXd stacked(3 * poses.size(), cov.names.size());
  for (size_t i = 0; i < poses.size(); ++i) {
    Eigen::MatrixXd jacobian(3, cov.names.size());
    for (size_t k = 0; k < cov.names.size(); ++k) {
      const std::string& name = cov.names[k];
      const auto kind = CalibrationParameterKind(name, r->model);
      ASSERT_TRUE(kind) << name;
      const double h = IsAngle(*kind) ? 1e-6 : 1e-4;
      Eigen::Vector3d side[2];
      for (int s = 0; s < 2; ++s) {
        const double step = s ? -h : h;
        ArmModel m = r->model;
        BaseFrame f = frame;
        if (*kind == ParameterKind::kFrameTranslation) {
          f.translation[name.back() - 'x'] += step;
        } else if (*kind == ParameterKind::kFrameRotation) {
          const double q[4] = {frame.rotation.w(), frame.rotation.x(), frame.rotation.y(),
                               frame.rotation.z()};
          double delta[3] = {0, 0, 0}, moved[4];
          delta[name.back() - 'x'] = step;
          ASSERT_TRUE(rotation.Plus(q, delta, moved));
          f.rotation = Eigen::Quaterniond(moved[0], moved[1], moved[2], moved[3]);
        } else {
          const auto id = ParseParameterName(name, m);
          ASSERT_TRUE(id) << name;
          SetParameter(&m, *id, GetParameter(m, *id) + step);
        }
        side[s] = framed(m, f, poses[i]);
      }
      jacobian.col(k) = (side[0] - side[1]) / (2 * h);
    }
    const double expected = (jacobian * cov.matrix * jacobian.transpose()).trace();
    EXPECT_NEAR(variances[i], expected, 1e-4 * expected) << "pose " << i;
    // The frame's share: the arm's columns alone give another variance.
    Eigen::MatrixXd arm_jacobian = jacobian;
    for (size_t k = 0; k < cov.names.size(); ++k) {
      if (!IsArmParameter(*CalibrationParameterKind(cov.names[k], r->model))) {
        arm_jacobian.col(k).setZero();
      }
    }
    const double arm_only = (arm_jacobian * cov.matrix * arm_jacobian.transpose()).trace();
    frame_correlated |= std::abs(arm_only - expected) > 0.05 * expected;
    stacked.middleRows(3 * i, 3) = jacobian;
  }
  EXPECT_TRUE(frame_correlated);
  // The validation check as given, in the instrument's frame, with noise
  // that differs per axis (so that the frame's rotation counts): its mean
  // and scatter from C = J·Σ·Jᵀ + D on the stacked Jacobian.
  std::vector<Eigen::Vector3d> sigmas;
  Eigen::VectorXd d(3 * poses.size());
  for (size_t i = 0; i < poses.size(); ++i) {
    sigmas.push_back(Eigen::Vector3d(0.002, 0.02, 0.006) * (1.0 + i));
    d.segment<3>(3 * i) = sigmas.back().cwiseAbs2();
  }
  const Eigen::MatrixXd c =
      stacked * cov.matrix * stacked.transpose() + Eigen::MatrixXd(d.asDiagonal());
  const PredictionCheck check = CheckPrediction(*r, poses, sigmas);
  EXPECT_NEAR(check.predicted_rms_mm, std::sqrt(c.trace() / poses.size()),
              1e-4 * check.predicted_rms_mm);
  const double dof = c.trace() * c.trace() / (c * c).trace();
  EXPECT_NEAR(check.effective_dof, dof, 1e-4 * dof);
}

// An instrument frame registered with the arm held (every arm parameter
// fixed): the validation's prediction is the frame's uncertainty and the
// noise, from the frame's columns alone, and agrees with simulation.
TEST(Frames, PredictionWithTheArmHeldIsTheFramesAndTheNoise) {
  sim::SimulationOptions o = TrackerSimulation(20, 24);
  CalibrationOptions options;
  options.estimate_base_frame = true;
  for (const ParameterId& id : KinematicParameters(Truth(), false)) {
    options.fix.push_back(ParameterName(id));
  }
  std::string error;
  const auto r = Calibrate(Truth(), Truth(), Simulate(o), options, &error);
  ASSERT_TRUE(r && r->covariance.ok && r->base_frame) << error;
  ASSERT_FALSE(r->model.covariance);  // no arm parameter is free
  // ... which is said, since armcal_apply --with_sigma then has nothing to use.
  EXPECT_NE(std::find_if(r->warnings.begin(), r->warnings.end(),
                         [](const std::string& w) {
                           return w.rfind("no parameter of the arm is estimated", 0) == 0;
                         }),
            r->warnings.end());
  o.num_poses = 200;
  o.noise_mm = 0.0;
  o.seed = 25;
  std::vector<ReferencePoint> poses = Simulate(o).points;
  const std::vector<Eigen::Vector3d> sigmas(poses.size(), Eigen::Vector3d::Constant(0.02));
  const PredictionCheck check = CheckPrediction(*r, poses, sigmas);
  // The frame's part: the points' variance in the instrument's frame.
  double framed = 0.0;
  for (double v : FramedPointVariances(*r, poses)) framed += v;
  EXPECT_GT(framed, 0.0);
  EXPECT_NEAR(check.predicted_rms_mm * check.predicted_rms_mm,
              framed / poses.size() + 3 * 0.02 * 0.02, 1e-12);
  EXPECT_GT(check.effective_dof, 100.0);
  // The references are the truth's points; the fitted frame is off by its
  // own error, which the prediction holds: the ratio is near 1 with noise.
  for (size_t k = 0; k < poses.size(); ++k) {
    poses[k].position_mm += Eigen::Vector3d(0.02, -0.02, 0.02) * ((k % 2) ? 1.0 : -1.0);
  }
  EXPECT_NEAR(CheckPrediction(*r, poses, sigmas).ratio, 1.0, 0.15);
}

// Tight priors on a seat do not move the hold off the arm's placement: the
// seats leave theta1 and d1 open, and a seat's prior centres on its first
// estimate (the mean of its touches).
TEST(Seats, PriorsOnASeatLeaveThePlacementHeld) {
  Observations data = SeatData(0.01, 3);
  AddLength(&data, "A", "B", 0.001);
  ArmModel model = Nominal();
  ParameterPrior prior;
  prior.length_mm = 0.5;
  prior.angle_rad = DegToRad(0.1);
  for (const char* axis : {"x", "y", "z"}) {
    prior.parameters.push_back({std::string("seat_A_") + axis, 0.01});
  }
  model.prior = prior;
  std::string error;
  const auto r = Calibrate(model, model, data, {}, &error);
  ASSERT_TRUE(r) << error;
  std::vector<std::string> held;
  for (const CouplingReport& c : r->identifiability.couplings) held.push_back(c.coupling.held);
  EXPECT_EQ(held, (std::vector<std::string>{"theta1", "d1", "theta6", "alpha6"}));
}

// Q = Σ_k |e_k|² of each of `draws` simulated validations: a model drawn
// from the calibration's covariance against references with noise of their
// σ per axis, aligned as the report aligns them where `aligned`.
// Models drawn from a calibration's covariance: its model moved by δ ~ N(0, Σ).
class ModelSampler {
 public:
  explicit ModelSampler(const CalibrationResult& r) : r_(r) {
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(r.model.covariance->matrix);
    root_ = eigen.eigenvectors() * eigen.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal();
  }
  ArmModel Draw(std::mt19937_64* rng) const {
    const std::vector<std::string>& names = r_.model.covariance->names;
    std::normal_distribution<double> normal;
    Eigen::VectorXd z(names.size());
    for (int i = 0; i < z.size(); ++i) z[i] = normal(*rng);
    const Eigen::VectorXd delta = root_ * z;
    ArmModel drawn = r_.model;
    for (size_t i = 0; i < names.size(); ++i) {
      const auto id = ParseParameterName(names[i], drawn);
      EXPECT_TRUE(id) << names[i];
      if (id) SetParameter(&drawn, *id, GetParameter(drawn, *id) + delta[i]);
    }
    return drawn;
  }

 private:
  const CalibrationResult& r_;
  Eigen::MatrixXd root_;
};

// The shipped-like seat calibration: three seats of 20 touches, one length.
std::optional<CalibrationResult> SeatCalibration() {
  Observations data = SeatData(0.01, 3);
  AddLength(&data, "A", "B", 0.001);
  std::string error;
  auto r = Calibrate(Nominal(), Nominal(), data, {}, &error);
  EXPECT_TRUE(r && r->covariance.ok && r->model.covariance) << error;
  return r;
}

std::vector<double> SimulatedSquaredErrors(const CalibrationResult& r,
                                           const std::vector<ReferencePoint>& poses,
                                           const std::vector<Eigen::Vector3d>& sigmas, bool aligned,
                                           int draws, std::mt19937_64* rng) {
  const ModelSampler sampler(r);
  std::normal_distribution<double> normal;
  std::vector<double> out;
  for (int d = 0; d < draws; ++d) {
    const ArmModel drawn = sampler.Draw(rng);
    std::vector<ReferencePoint> noisy = poses;
    for (size_t k = 0; k < noisy.size(); ++k) {
      for (int a = 0; a < 3; ++a) noisy[k].position_mm[a] += sigmas[k][a] * normal(*rng);
    }
    double q = 0.0;
    for (const Eigen::Vector3d& e :
         aligned ? AlignedPositionErrors(drawn, noisy) : PositionErrors(drawn, noisy)) {
      q += e.squaredNorm();
    }
    out.push_back(q);
  }
  return out;
}

// The check's mean, scatter and p value against simulated validations: the
// predicted RMS is √(mean Q/n), the effective degrees of freedom k =
// (mean Q)²/(var Q/2), and p < 0.1 in a tenth of them.
void ExpectCheckMatchesSimulation(const PredictionCheck& check, const std::vector<double>& q,
                                  size_t num_poses) {
  double mean = 0.0, square = 0.0;
  for (double v : q) mean += v / q.size();
  for (double v : q) square += (v - mean) * (v - mean) / (q.size() - 1);
  const double simulated_rms = std::sqrt(mean / num_poses);
  EXPECT_NEAR(check.predicted_rms_mm, simulated_rms, 0.03 * simulated_rms);
  const double simulated_dof = mean * mean / (square / 2.0);
  EXPECT_NEAR(check.effective_dof, simulated_dof, 0.15 * simulated_dof);
  int below = 0;
  for (double v : q) {
    below += PredictionPValue(std::sqrt(v / num_poses) / check.predicted_rms_mm,
                              check.effective_dof, INFINITY) < 0.1;
  }
  EXPECT_NEAR(below / static_cast<double>(q.size()), 0.1, 0.03);
}

// The prediction after a best-fit alignment against Monte Carlo, in a
// rotated frame. Few points show the alignment's share: with four, it takes
// half of the noise (6 of 12 coordinates).
TEST(Seats, AlignedPredictionIsTheMeanAndScatterOfAlignedErrors) {
  const auto r = SeatCalibration();
  ASSERT_TRUE(r && r->model.covariance);
  const Eigen::Matrix3d rotation = (Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitZ()) *
                                    Eigen::AngleAxisd(-1.1, Eigen::Vector3d::UnitX()))
                                       .toRotationMatrix();
  const Eigen::Vector3d shift(250, -40, 1200);
  std::mt19937_64 rng(9);
  // The last: less noise, so that its cross terms with the model's error,
  // and the alignment's share of them, count.
  for (const auto& [num_poses, percent] :
       std::vector<std::pair<int, int>>{{4, 100}, {30, 100}, {4, 30}}) {
    SCOPED_TRACE(::testing::Message() << num_poses << " poses, σ at " << percent << " %");
    const double scale = percent / 100.0;
    std::vector<ReferencePoint> poses = ReferenceData(num_poses, 0.0, 23).points;
    std::vector<Eigen::Vector3d> sigmas;
    for (size_t k = 0; k < poses.size(); ++k) {
      poses[k].position_mm = rotation * ProbePosition(r->model, poses[k].joints_rad.data()) + shift;
      sigmas.push_back(Eigen::Vector3d(0.004, 0.012, 0.008) * (1.0 + (k % 3)) * scale);
    }
    PredictionCheckOptions options;
    options.aligned = true;
    options.num_threads = 2;
    const PredictionCheck check = CheckPrediction(*r, poses, sigmas, options);
    EXPECT_TRUE(check.aligned);
    EXPECT_LT(check.observed_rms_mm, 1e-9);  // the references are the model's own points
    double unaligned = 0.0;                  // what the check without the alignment would predict
    const std::vector<double> variances = [&] {
      std::vector<double> v;
      for (const Eigen::Matrix3d& c : PointCovariances(*r, poses)) v.push_back(c.trace());
      return v;
    }();
    for (size_t k = 0; k < poses.size(); ++k) unaligned += variances[k] + sigmas[k].squaredNorm();
    unaligned = std::sqrt(unaligned / poses.size());
    ExpectCheckMatchesSimulation(check, SimulatedSquaredErrors(*r, poses, sigmas, true, 3000, &rng),
                                 poses.size());
    EXPECT_LT(check.predicted_rms_mm, (num_poses == 4 ? 0.8 : 0.98) * unaligned);
  }
}

// The same for errors as given, in the base frame, where noise dominates
// (k near 3n) and where the parameters' error does (k near the few
// directions it moves the points in); σ̂ on ν degrees of freedom that scales
// every σ makes the prediction's own ν' = ν.
TEST(Points, PredictionIsTheMeanAndScatterOfErrors) {
  CalibrationOptions calibration;
  std::string error;
  const auto r = Calibrate(Nominal(), Nominal(), ReferenceData(12, 0.05, 31), calibration, &error);
  ASSERT_TRUE(r && r->covariance.ok && r->model.covariance) << error;
  std::vector<ReferencePoint> poses = ReferenceData(200, 0.0, 32).points;
  for (ReferencePoint& p : poses) p.position_mm = ProbePosition(r->model, p.joints_rad.data());
  std::mt19937_64 rng(10);
  for (const double noise : {0.5, 0.001}) {
    SCOPED_TRACE(noise);
    const std::vector<Eigen::Vector3d> sigmas(poses.size(), Eigen::Vector3d::Constant(noise));
    const PredictionCheck check = CheckPrediction(*r, poses, sigmas);
    EXPECT_FALSE(check.aligned);
    EXPECT_EQ(check.sigma_dof, INFINITY);
    ExpectCheckMatchesSimulation(
        check, SimulatedSquaredErrors(*r, poses, sigmas, false, 3000, &rng), poses.size());
    if (noise == 0.001) {
      EXPECT_LT(check.effective_dof, 10.0);
    } else {
      EXPECT_GT(check.effective_dof, 200.0);
    }
    PredictionCheckOptions estimated;
    estimated.sigma_dof = 13.0;
    EXPECT_NEAR(CheckPrediction(*r, poses, sigmas, estimated).sigma_dof, 13.0, 1e-9);
    // σ given per pose does not scale with σ̂: the prediction's share that
    // does is the model's, and ν' = ν/share².
    std::vector<ReferencePoint> stated = poses;
    for (ReferencePoint& p : stated) {
      p.has_sigma = true;
      p.sigma_mm = Eigen::Vector3d::Constant(noise);
    }
    const PredictionCheck partly = CheckPrediction(*r, stated, sigmas, estimated);
    double model = 0.0;
    for (const Eigen::Matrix3d& c : PointCovariances(*r, poses)) model += c.trace();
    const double share = model / (partly.predicted_rms_mm * partly.predicted_rms_mm * poses.size());
    EXPECT_NEAR(partly.sigma_dof, 13.0 / (share * share), 1e-6 * partly.sigma_dof);
  }
}

// The spread of validation seat touches against its prediction: each draw
// moves every touch by the drawn model's error and its noise, and the
// deviations from each seat's mean give Q. With 5 touches of a seat the
// noise keeps 4/5 of its variance; with the touches' σ per axis and a seat
// touched once (no deviation), the same sums.
TEST(Seats, SpatPredictionIsTheMeanAndScatterOfDeviations) {
  const auto r = SeatCalibration();
  ASSERT_TRUE(r && r->model.covariance);
  const ModelSampler sampler(*r);
  std::mt19937_64 rng(12);
  std::normal_distribution<double> normal;
  for (const double scale : {1.0, 0.1}) {
    SCOPED_TRACE(scale);
    // Five touches of each seat, in other articulations than the
    // calibration's, and one more of A as a seat of its own.
    std::vector<SeatTouch> touches;
    std::map<std::string, int> count;
    for (const SeatTouch& t : SeatData(0.0, 4).seat_touches) {
      if (count[t.seat]++ < 5) touches.push_back(t);
    }
    touches.push_back(touches.front());
    touches.back().seat = "once";
    std::vector<Eigen::Vector3d> sigmas;
    for (size_t k = 0; k < touches.size(); ++k) {
      sigmas.push_back(Eigen::Vector3d(0.01, 0.004, 0.007) * (1.0 + (k % 2)) * scale);
    }
    const PredictionCheck check = CheckSpatPrediction(*r, touches, sigmas);
    std::vector<double> q;
    for (int d = 0; d < 3000; ++d) {
      const ArmModel drawn = sampler.Draw(&rng);
      std::map<std::string, std::vector<Eigen::Vector3d>> moved;
      for (size_t k = 0; k < touches.size(); ++k) {
        const double* joints = touches[k].joints_rad.data();
        Eigen::Vector3d u = ProbePosition(drawn, joints) - ProbePosition(r->model, joints);
        for (int a = 0; a < 3; ++a) u[a] += sigmas[k][a] * normal(rng);
        moved[touches[k].seat].push_back(u);
      }
      double sum = 0.0;
      for (const auto& [seat, u] : moved) {
        Eigen::Vector3d mean = Eigen::Vector3d::Zero();
        for (const Eigen::Vector3d& v : u) mean += v / static_cast<double>(u.size());
        for (const Eigen::Vector3d& v : u) sum += (v - mean).squaredNorm();
      }
      q.push_back(sum);
    }
    ExpectCheckMatchesSimulation(check, q, touches.size());
  }
}

// Lengths between validation seats against their prediction: each draw
// moves every touch by the drawn model's error and its noise and every
// length by its σ; lengths that share a seat share its noise.
TEST(Seats, LengthPredictionIsTheMeanAndScatterOfErrors) {
  const auto r = SeatCalibration();
  ASSERT_TRUE(r && r->model.covariance);
  const ModelSampler sampler(*r);
  std::mt19937_64 rng(13);
  std::normal_distribution<double> normal;
  std::vector<SeatTouch> touches;
  std::map<std::string, int> count;
  for (const SeatTouch& t : SeatData(0.0, 5).seat_touches) {
    if (count[t.seat]++ < 4) touches.push_back(t);
  }
  // A–B measured twice: its two errors share both seats' noise.
  const std::vector<ArtifactLength> lengths = {{"A", "B", 0.0, 0.002, {}},
                                               {"A", "B", 0.0, 0.001, {}},
                                               {"B", "C", 0.0, 0.001, {}},
                                               {"A", "C", 0.0, 0.003, {}}};
  for (const double scale : {1.0, 0.05}) {
    SCOPED_TRACE(scale);
    std::vector<Eigen::Vector3d> sigmas;
    for (size_t k = 0; k < touches.size(); ++k) {
      sigmas.push_back(Eigen::Vector3d(0.01, 0.004, 0.007) * (1.0 + (k % 2)) * scale);
    }
    const PredictionCheck check = CheckLengthPrediction(*r, touches, sigmas, lengths);
    const auto means = MeanSeatPositions(r->model, touches);
    std::vector<double> q;
    for (int d = 0; d < 3000; ++d) {
      const ArmModel drawn = sampler.Draw(&rng);
      std::map<std::string, Eigen::Vector3d> moved;
      for (const auto& [seat, mean] : means) moved[seat] = mean;
      for (size_t k = 0; k < touches.size(); ++k) {
        const double* joints = touches[k].joints_rad.data();
        Eigen::Vector3d u = ProbePosition(drawn, joints) - ProbePosition(r->model, joints);
        for (int a = 0; a < 3; ++a) u[a] += sigmas[k][a] * normal(rng);
        moved[touches[k].seat] += u / 4.0;  // four touches a seat
      }
      double sum = 0.0;
      for (const ArtifactLength& l : lengths) {
        const double error = (means.at(l.from) - means.at(l.to)).norm() + l.sigma_mm * normal(rng) -
                             (moved.at(l.from) - moved.at(l.to)).norm();
        sum += error * error;
      }
      q.push_back(sum);
    }
    ExpectCheckMatchesSimulation(check, q, lengths.size());
  }
}

TEST(Mixed, SeatsReferencePointsAndLengthsInOneSolve) {
  Observations data = SeatData(0.01, 11);
  const Observations points = ReferenceData(30, 0.01, 12);
  data.points = points.points;
  AddLength(&data, "A", "C", 0.001);
  std::string error;
  const auto r = Calibrate(Nominal(), Nominal(), data, {}, &error);
  ASSERT_TRUE(r) << error;
  // Reference points in the base frame fix d1, theta1 and the scale: only the
  // last link's two couplings remain.
  EXPECT_EQ(r->identifiability.num_parameters, 34);
  EXPECT_EQ(r->identifiability.structural_rank, 32);
  EXPECT_EQ(r->fit.num_poses, 90);
  const Observations valid = ReferenceData(200, 0.0, 13);
  EXPECT_LT(ComputeErrorStatistics(PositionErrors(r->model, valid.points)).rms_3d, 0.03);
  for (const auto& [name, c] : r->seats) EXPECT_LT((c - kSeats.at(name)).norm(), 0.02) << name;
}

// Reference points from a tracker and touches from the arm's own probe
// scatter differently, and stated with one σ (here none) the outlier list
// judged both by their pooled robust σ: it listed the noisier touches
// wholesale, and --reject_outliers stripped them round by round until the
// rest no longer determined the arm (80 of 155 poses on a random 7-joint
// arm). Each kind is now judged by its own scatter; weighed with one σ
// (sigma_by_kind off), a warning names the two σ.
TEST(Mixed, TouchesNoisierThanThePointsAreJudgedByTheirOwnScatter) {
  Observations data = SeatData(0.04, 11);
  data.points = ReferenceData(60, 0.005, 12).points;
  AddLength(&data, "A", "C", 0.001);
  std::set<std::string> corrupted;
  for (int k : {5, 17, 33}) {
    data.points[k].position_mm.x() += 0.5 + 0.2 * k / 10.0;
    corrupted.insert(data.points[k].id);
  }
  for (int k : {4, 27}) {
    data.seat_touches[k].joints_rad[1] += DegToRad(0.2);
    corrupted.insert(data.seat_touches[k].id);
  }
  CalibrationOptions reject;
  reject.reject_outliers = true;
  reject.sigma_by_kind = false;
  std::string error;
  const auto r = Calibrate(Nominal(), Nominal(), data, reject, &error);
  ASSERT_TRUE(r) << error;
  std::set<std::string> rejected;
  for (const OutlierReport& o : r->robust.outliers) rejected.insert(o.id);
  EXPECT_EQ(rejected, corrupted);
  // The points' residuals carry what the touches' noise, weighed alike,
  // puts into the arm's parameters: above their own 0.005 mm.
  EXPECT_GT(r->robust.robust_sigma_points_mm, 0.004);
  EXPECT_LT(r->robust.robust_sigma_points_mm, 0.009);
  EXPECT_NEAR(r->robust.robust_sigma_seat_touches_mm, 0.04, 0.012);
  std::printf("robust σ of the points %.4f mm, of the touches %.4f mm\n",
              r->robust.robust_sigma_points_mm, r->robust.robust_sigma_seat_touches_mm);
  int warned = 0;
  for (const std::string& w : r->warnings) {
    if (w.rfind("the seat touches scatter ", 0) != 0) continue;
    ++warned;
    EXPECT_NE(w.find("or leave out --nosigma_by_kind and each kind is weighed by its own"),
              std::string::npos)
        << w;
  }
  EXPECT_EQ(warned, 1);
  const Observations valid = ReferenceData(200, 0.0, 13);
  const double one_sigma_error =
      ComputeErrorStatistics(PositionErrors(r->model, valid.points)).rms_3d;
  EXPECT_LT(one_sigma_error, 0.02);

  // Each kind weighed by its own σ (the default): the same outliers, the two
  // σ found, no warning, and a better arm.
  reject.sigma_by_kind = true;
  const auto by_kind = Calibrate(Nominal(), Nominal(), data, reject, &error);
  ASSERT_TRUE(by_kind) << error;
  rejected.clear();
  for (const OutlierReport& o : by_kind->robust.outliers) rejected.insert(o.id);
  EXPECT_EQ(rejected, corrupted);
  EXPECT_NEAR(by_kind->fit.sigma_points_mm, 0.005, 0.0015);
  EXPECT_NEAR(by_kind->fit.sigma_seat_touches_mm, 0.04, 0.012);
  EXPECT_NEAR(by_kind->robust.robust_sigma_points_mm, 0.005, 0.0015);
  for (const std::string& w : by_kind->warnings) {
    EXPECT_EQ(w.find("scatter"), std::string::npos) << w;
  }
  const double by_kind_error =
      ComputeErrorStatistics(PositionErrors(by_kind->model, valid.points)).rms_3d;
  std::printf("validation 3-D RMS %.4f mm with one σ, %.4f mm by kind\n", one_sigma_error,
              by_kind_error);
  EXPECT_LT(by_kind_error, 0.8 * one_sigma_error);

  // Both kinds at one σ: no warning.
  Observations alike = SeatData(0.01, 11);
  alike.points = ReferenceData(60, 0.01, 12).points;
  const auto same = Calibrate(Nominal(), Nominal(), alike, {}, &error);
  ASSERT_TRUE(same) << error;
  EXPECT_GT(same->robust.robust_sigma_points_mm, 0.0);
  for (const std::string& w : same->warnings) EXPECT_EQ(w.find("scatter"), std::string::npos) << w;
}

// Reference points and touches that state no σ each take the σ of their
// own residuals; the calibration is then the one with those σ stated in
// sigma columns. Points alone are left as they were; noise-free touches
// settle at the floor; a stated σ, or --noise_mm, is not replaced.
TEST(Mixed, EachKindIsWeighedByTheSigmaOfItsOwnResiduals) {
  Observations data = SeatData(0.05, 11);
  data.points = ReferenceData(60, 0.01, 12).points;
  AddLength(&data, "A", "C", 0.001);
  std::string error;
  const auto r = Calibrate(Nominal(), Nominal(), data, {}, &error);
  ASSERT_TRUE(r) << error;
  EXPECT_NEAR(r->fit.sigma_points_mm, 0.01, 0.002);
  EXPECT_NEAR(r->fit.sigma_seat_touches_mm, 0.05, 0.01);
  EXPECT_LE(r->summary.passes.size(), 5u);
  EXPECT_NEAR(r->fit.variance_factor, 1.0, 0.2);
  const Observations stated = testing::WithKindSigmas(data, r->fit);
  const auto s = Calibrate(Nominal(), Nominal(), stated, {}, &error);
  ASSERT_TRUE(s) << error;
  EXPECT_EQ(s->fit.sigma_points_mm, 0.0);  // stated: not replaced
  EXPECT_EQ(s->summary.passes.size(), 1u);
  ASSERT_EQ(r->parameters.size(), s->parameters.size());
  for (size_t k = 0; k < r->parameters.size(); ++k) {
    const ParameterEstimate& a = r->parameters[k];
    const ParameterEstimate& b = s->parameters[k];
    EXPECT_NEAR(a.estimate, b.estimate, 1e-6) << a.name;
    EXPECT_NEAR(*a.stddev, *b.stddev, 1e-6 * std::max(1e-9, *b.stddev)) << a.name;
  }
  // One σ for all: a worse arm, and the covariance mixes the two.
  CalibrationOptions one_sigma;
  one_sigma.sigma_by_kind = false;
  const auto o = Calibrate(Nominal(), Nominal(), data, one_sigma, &error);
  ASSERT_TRUE(o) << error;
  EXPECT_EQ(o->fit.sigma_points_mm, 0.0);
  const Observations valid = ReferenceData(200, 0.0, 13);
  const double by_kind = ComputeErrorStatistics(PositionErrors(r->model, valid.points)).rms_3d;
  const double alike = ComputeErrorStatistics(PositionErrors(o->model, valid.points)).rms_3d;
  std::printf("validation 3-D RMS %.4f mm by kind, %.4f mm with one σ\n", by_kind, alike);
  EXPECT_LT(by_kind, 0.8 * alike);
  // --noise_mm: known, one σ.
  CalibrationOptions known;
  known.noise_mm = 0.02;
  const auto k = Calibrate(Nominal(), Nominal(), data, known, &error);
  ASSERT_TRUE(k) << error;
  EXPECT_EQ(k->fit.sigma_points_mm, 0.0);
  EXPECT_EQ(k->fit.sigma_seat_touches_mm, 0.0);
  // Points alone: nothing to weigh them against.
  Observations points;
  points.num_joints = data.num_joints;
  points.points = data.points;
  const auto p = Calibrate(Nominal(), Nominal(), points, {}, &error);
  ASSERT_TRUE(p) << error;
  EXPECT_EQ(p->fit.sigma_points_mm, 0.0);
  EXPECT_EQ(p->summary.passes.size(), 1u);
  // Noise-free touches and lengths: σ settles at what rounding leaves, and
  // the solves stop.
  sim::SimulationOptions exact;
  exact.num_poses = 0;
  exact.seats = kSeats;
  exact.touches_per_seat = 20;
  exact.seed = 21;
  Observations touches = Simulate(exact);
  AddLength(&touches, "A", "B", 0.001);
  AddLength(&touches, "B", "C", 0.001);
  const auto t = Calibrate(Nominal(), Nominal(), touches, {}, &error);
  ASSERT_TRUE(t) << error;
  EXPECT_GE(t->fit.sigma_seat_touches_mm, kMinSigmaMm);
  EXPECT_LT(t->fit.sigma_seat_touches_mm, 1e-4);
  EXPECT_LE(t->summary.passes.size(), 4u);
  std::printf("noise-free touches: σ %.3g mm after %zu solves\n", t->fit.sigma_seat_touches_mm,
              t->summary.passes.size());
  EXPECT_EQ(t->fit.sigma_points_mm, 0.0);
}

// Each kind's σ stated in the identification, none in the validation: the
// validation points are predicted with the points' own scatter, not with
// the σ̂ of every residual in mm, which holds the touches' scatter too
// (before: 0.32 times the errors seen), nor with the stated σ scaled by
// √variance_factor, as wrong as the stated σ are unlike each other.
TEST(Mixed, ValidationWithoutSigmaTakesItsKindsScatter) {
  Observations data = SeatData(0.05, 11);
  data.points = ReferenceData(60, 0.01, 12).points;
  AddLength(&data, "A", "C", 0.001);
  FitReport truth;
  truth.sigma_points_mm = 0.01;
  truth.sigma_seat_touches_mm = 0.05;
  const Observations stated = testing::WithKindSigmas(data, truth);
  std::string error;
  const auto r = Calibrate(Nominal(), Nominal(), stated, {}, &error);
  ASSERT_TRUE(r) << error;
  EXPECT_NEAR(r->fit.scatter_points_mm, 0.01, 0.0015);
  EXPECT_NEAR(r->fit.scatter_seat_touches_mm, 0.05, 0.0075);
  const Observations valid = ReferenceData(300, 0.01, 13);
  const std::optional<Evaluation> e = Evaluate(Nominal(), *r, stated, valid, {}, &error);
  ASSERT_TRUE(e && e->validation_prediction) << error;
  EXPECT_EQ(e->measurement_sigma_from, "the identification's reference points' scatter");
  EXPECT_EQ(e->measurement_sigma_mm, r->fit.scatter_points_mm);
  EXPECT_GT(r->fit.sigma_mm, 2.0 * e->measurement_sigma_mm);  // what it was
  std::printf("validation ratio %.3f (σ %.4f mm; pooled σ̂ %.4f mm)\n",
              e->validation_prediction->ratio, e->measurement_sigma_mm, r->fit.sigma_mm);
  EXPECT_NEAR(e->validation_prediction->ratio, 1.0, 0.15);
  // Validation touches take the touches' scatter.
  Observations touches;
  touches.num_joints = data.num_joints;
  touches.seat_touches = SeatData(0.05, 14).seat_touches;
  const std::optional<Evaluation> t = Evaluate(Nominal(), *r, stated, touches, {}, &error);
  ASSERT_TRUE(t && t->validation_spat_prediction) << error;
  EXPECT_EQ(t->validation_spat_sigma_mm, r->fit.scatter_seat_touches_mm);
  EXPECT_NEAR(t->validation_spat_prediction->ratio, 1.0, 0.15);
  // Points stated at 0.001 and 100 mm by turns, all at 0.01 in truth: still
  // 0.01 mm, and the prediction near its mark (1.19: the covariance's one
  // scale cannot mend σ stated wrong against the touches').
  Observations unlike = stated;
  for (size_t k = 0; k < unlike.points.size(); ++k) {
    unlike.points[k].sigma_mm.setConstant(k % 2 ? 100.0 : 0.001);
  }
  const auto u = Calibrate(Nominal(), Nominal(), unlike, {}, &error);
  ASSERT_TRUE(u) << error;
  EXPECT_NEAR(u->fit.scatter_points_mm, 0.01, 0.002);
  const std::optional<Evaluation> f = Evaluate(Nominal(), *u, unlike, valid, {}, &error);
  ASSERT_TRUE(f && f->validation_prediction) << error;
  std::printf("σ unlike each other: ratio %.3f (σ %.4f mm)\n", f->validation_prediction->ratio,
              f->measurement_sigma_mm);
  EXPECT_GT(f->validation_prediction->ratio, 0.8);
  EXPECT_LT(f->validation_prediction->ratio, 1.4);
  // No σ stated: the points are not scattered apart from σ̂ but weighed.
  const auto n = Calibrate(Nominal(), Nominal(), data, {}, &error);
  ASSERT_TRUE(n) << error;
  EXPECT_EQ(n->fit.scatter_points_mm, 0.0);
  EXPECT_GT(n->fit.sigma_points_mm, 0.0);
}

// A few reference points beside many touches: the points' scatter, which
// validation points without σ take, rests on the points' residuals alone
// (about 35 degrees of freedom, not σ̂'s 190), so the ratio scatters by
// ±12 % from draw to draw, and the check must say so: ratio² ≈ F(k, ν'),
// whose variance is about 2/k + 2/ν'. On σ̂'s degrees of freedom the check
// expected half that spread and gave p < 0.1 in 9 of 40 draws.
TEST(Mixed, AKindsScatterIsAsUncertainAsItsFewPoses) {
  FitReport truth;
  truth.sigma_points_mm = 0.05;
  truth.sigma_seat_touches_mm = 0.01;
  const Observations valid = ReferenceData(300, 0.05, 99);
  constexpr int kDraws = 40;
  int low_p = 0, low_p_as_sigma_hat = 0;
  double sum = 0.0, sum_squares = 0.0, variance = 0.0, variance_as_sigma_hat = 0.0;
  for (int draw = 0; draw < kDraws; ++draw) {
    Observations data = SeatData(0.01, 1000 + draw);
    data.points = ReferenceData(12, 0.05, 2000 + draw).points;
    AddLength(&data, "A", "C", 0.001);
    const Observations stated = testing::WithKindSigmas(data, truth);
    std::string error;
    const auto r = Calibrate(Nominal(), Nominal(), stated, {}, &error);
    ASSERT_TRUE(r) << error;
    ASSERT_GT(r->fit.scatter_points_mm, 0.0);
    EXPECT_NEAR(r->fit.sigma_points_dof, 36.0 * r->fit.inlier_dof / (3 * r->fit.num_inliers + 1),
                4.0);
    const std::optional<Evaluation> e = Evaluate(Nominal(), *r, stated, valid, {}, &error);
    ASSERT_TRUE(e && e->validation_prediction) << error;
    const PredictionCheck& check = *e->validation_prediction;
    const double ratio2 = check.ratio * check.ratio;
    sum += ratio2;
    sum_squares += ratio2 * ratio2;
    variance += 2.0 / check.effective_dof + 2.0 / check.sigma_dof;
    low_p += check.p_value < 0.1;
    // The same check with the points' σ counted on σ̂'s degrees of freedom.
    PredictionCheckOptions as_sigma_hat;
    as_sigma_hat.sigma_dof = r->fit.inlier_dof;
    const PredictionCheck old = CheckPrediction(
        *r, valid.points,
        std::vector<Eigen::Vector3d>(valid.points.size(),
                                     Eigen::Vector3d::Constant(r->fit.scatter_points_mm)),
        as_sigma_hat);
    EXPECT_NEAR(old.ratio, check.ratio, 1e-12);
    EXPECT_LT(check.sigma_dof, 0.5 * old.sigma_dof);
    variance_as_sigma_hat += 2.0 / old.effective_dof + 2.0 / old.sigma_dof;
    low_p_as_sigma_hat += old.p_value < 0.1;
  }
  const double mean = sum / kDraws;
  const double spread = std::sqrt((sum_squares - kDraws * mean * mean) / (kDraws - 1));
  const double predicted = std::sqrt(variance / kDraws);
  const double predicted_as_sigma_hat = std::sqrt(variance_as_sigma_hat / kDraws);
  std::printf(
      "ratio²: mean %.3f, spread %.3f; predicted %.3f (on σ̂'s degrees of freedom %.3f); "
      "p < 0.1 in %d of %d draws (%d)\n",
      mean, spread, predicted, predicted_as_sigma_hat, low_p, kDraws, low_p_as_sigma_hat);
  EXPECT_NEAR(mean, 1.0, 0.1);
  // 40 draws give the spread within ±11 % (1σ).
  EXPECT_NEAR(spread / predicted, 1.0, 0.3);
  EXPECT_LT(predicted_as_sigma_hat, 0.7 * spread);
  EXPECT_LE(low_p, 9);  // 4 expected; P(≥ 10) < 0.01
}

// Rejecting every touch of a seat would leave its three coordinates with
// nothing: the run stops and names the seat and its lines (before, an
// internal "37 names for 34 columns", or a length "names seat D, which no
// pose touches").
TEST(Seats, RejectingEveryTouchOfASeatIsRefusedByName) {
  Observations data = SeatData(0.01, 3);
  AddLength(&data, "A", "B", 0.001);
  sim::SimulationOptions o;
  o.num_poses = 0;
  o.seats = {{"D", {500, 500, 400}}};
  o.touches_per_seat = 2;
  o.touch_noise_mm = 0.01;
  o.seed = 4;
  const Observations d = Simulate(o);
  for (SeatTouch t : d.seat_touches) {
    t.source.line += 100;
    data.seat_touches.push_back(t);
  }
  data.seat_touches.back().joints_rad[0] += DegToRad(0.2);  // one of two touches slipped
  std::string error;
  const auto listed = Calibrate(Nominal(), Nominal(), data, {}, &error);
  ASSERT_TRUE(listed) << error;
  int listed_d = 0;
  for (const OutlierReport& o : listed->robust.outliers) {
    listed_d += data.seat_touches[o.index - data.points.size()].seat == "D";
  }
  EXPECT_EQ(listed_d, 2);
  CalibrationOptions reject;
  reject.reject_outliers = true;
  for (bool with_length : {false, true}) {
    if (with_length) {
      data.lengths.push_back(
          testing::BallBar({{"A", kSeats.at("A")}, {"D", {500, 500, 400}}}, "D", "A", 0.001));
    }
    EXPECT_FALSE(Calibrate(Nominal(), Nominal(), data, reject, &error));
    EXPECT_EQ(error,
              "every touch of seat \"D\" is an outlier (lines 102, 103): rejected, they "
              "would leave its position undetermined; touch it again, or remove its rows "
              "and the lengths that name it (without --reject_outliers the calibration "
              "lists them and keeps them)");
  }
}

}  // namespace
}  // namespace armcal
