#include "armcal/sim/simulator.h"

#include <gtest/gtest.h>

#include <cmath>

#include "../testing/temp_files.h"
#include "../testing/test_arms.h"
#include "armcal/io/artifacts.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_csv.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/sim/inverse_kinematics.h"

namespace armcal {
namespace {

TEST(Random, UniformAndNormalAreReproducibleAndShaped) {
  sim::Rng a(5), b(5);
  for (int i = 0; i < 100; ++i) ASSERT_EQ(a.Uniform(), b.Uniform());
  sim::Rng rng(11);
  double sum = 0, sum_sq = 0;
  const int n = 200000;
  for (int i = 0; i < n; ++i) {
    const double x = rng.Normal();
    sum += x;
    sum_sq += x * x;
  }
  EXPECT_NEAR(sum / n, 0.0, 0.01);
  EXPECT_NEAR(std::sqrt(sum_sq / n), 1.0, 0.01);
}

TEST(Simulator, NoiseFreePositionsAreFkOfWrittenReadings) {
  const ArmModel truth = io::LoadModel(testing::SourcePath("config/gao2016_table3.yaml"));
  sim::SimulationOptions options;
  options.num_poses = 500;
  options.seed = 9;
  testing::TempDir dir;
  const std::string path = dir.Write("sim.csv", sim::SimulatePosesCsv(truth, options, "c"));
  const Observations data = io::LoadPoses(path, 6);
  ASSERT_EQ(data.points.size(), 500u);
  for (const ReferencePoint& p : data.points) {
    EXPECT_LT((ProbePosition(truth, p.joints_rad.data()) - p.position_mm).norm(), 1e-9);
    for (int j = 0; j < 6; ++j) {
      EXPECT_GE(p.joints_rad[j], truth.joint_limits[j].min - 1e-9);
      EXPECT_LE(p.joints_rad[j], truth.joint_limits[j].max + 1e-9);
    }
  }
}

TEST(Simulator, SameSeedSameBytesOtherSeedOtherBytes) {
  const ArmModel truth = testing::SevenJointArm();
  sim::SimulationOptions options;
  options.noise_mm = 0.05;
  options.joint_noise_deg = 0.001;
  const std::string a = sim::SimulatePosesCsv(truth, options);
  EXPECT_EQ(a, sim::SimulatePosesCsv(truth, options));
  options.seed = 2;
  EXPECT_NE(a, sim::SimulatePosesCsv(truth, options));
}

TEST(Simulator, NoiseHasTheRequestedStandardDeviation) {
  const ArmModel truth = io::LoadModel(testing::SourcePath("config/gao2016_nominal.yaml"));
  sim::SimulationOptions clean;
  clean.num_poses = 10000;
  clean.seed = 4;
  sim::SimulationOptions noisy = clean;
  noisy.noise_mm = 0.05;
  const auto a = sim::SimulatePoses(truth, clean);
  const auto b = sim::SimulatePoses(truth, noisy);
  double sum_sq = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].joints_deg, b[i].joints_deg);  // noise leaves the poses alone
    for (int k = 0; k < 3; ++k) {
      const double e = b[i].position_mm[k] - a[i].position_mm[k];
      sum_sq += e * e;
    }
  }
  const double sd = std::sqrt(sum_sq / (3.0 * a.size()));
  EXPECT_NEAR(sd, 0.05, 0.05 * 0.05);
}

TEST(Simulator, EncoderNoiseMovesTheReadingNotThePosition) {
  const ArmModel truth = io::LoadModel(testing::SourcePath("config/gao2016_nominal.yaml"));
  sim::SimulationOptions clean;
  clean.num_poses = 10000;
  sim::SimulationOptions noisy = clean;
  noisy.joint_noise_deg = 0.01;
  const auto a = sim::SimulatePoses(truth, clean);
  const auto b = sim::SimulatePoses(truth, noisy);
  double sum_sq = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    for (int k = 0; k < 3; ++k) ASSERT_EQ(a[i].position_mm[k], b[i].position_mm[k]);
    for (int j = 0; j < 6; ++j) {
      const double e = b[i].joints_deg[j] - a[i].joints_deg[j];
      sum_sq += e * e;
    }
  }
  EXPECT_NEAR(std::sqrt(sum_sq / (6.0 * a.size())), 0.01, 0.01 * 0.05);
}

TEST(Simulator, PerturbationHasTheRequestedSize) {
  const ArmModel nominal = testing::SevenJointArm();
  sim::Rng rng(1);
  double len_sq = 0, ang_sq = 0;
  int len_n = 0, ang_n = 0;
  for (int trial = 0; trial < 300; ++trial) {
    const ArmModel truth = sim::PerturbModel(nominal, 0.5, 0.1, &rng);
    for (const ParameterId& id : KinematicParameters(7, false)) {
      const double delta = GetParameter(truth, id) - GetParameter(nominal, id);
      if (IsAngle(id.kind)) {
        ang_sq += RadToDeg(delta) * RadToDeg(delta);
        ++ang_n;
      } else {
        len_sq += delta * delta;
        ++len_n;
      }
    }
    EXPECT_EQ(truth.probe.x, nominal.probe.x);
  }
  EXPECT_NEAR(std::sqrt(len_sq / len_n), 0.5, 0.05);
  EXPECT_NEAR(std::sqrt(ang_sq / ang_n), 0.1, 0.01);
  sim::Rng rng_for_refusals(1);
  EXPECT_THROW(sim::PerturbModel(nominal, std::nan(""), 0.1, &rng_for_refusals),
               std::invalid_argument);
  EXPECT_THROW(sim::PerturbModel(nominal, 0.3, -1.0, &rng_for_refusals), std::invalid_argument);
}

// Bad options are refused in words, and a model whose kinematics overflow
// throws instead of writing numbers no reader takes.
TEST(Simulator, RefusesNoiseBeyondTheSigmaRangeAndOverflowingModels) {
  sim::SimulationOptions options;
  std::string why;
  EXPECT_TRUE(options.IsValid(&why)) << why;
  for (double sigma : {-1.0, 1e300, double{INFINITY}, double{NAN}}) {
    options.noise_mm = sigma;
    EXPECT_FALSE(options.IsValid(&why)) << sigma;
    EXPECT_NE(why.find("noise_mm must be 0 or a σ of 1e-6 to 1e6 mm"), std::string::npos) << why;
  }
  options.noise_mm = 1e6;
  EXPECT_TRUE(options.IsValid(&why)) << why;
  options.num_poses = sim::kMaxSimulatedRows;
  EXPECT_TRUE(options.IsValid(&why)) << why;
  options.seats["A"] = Eigen::Vector3d(500, 0, 0);
  options.touches_per_seat = 1;
  EXPECT_FALSE(options.IsValid(&why));
  EXPECT_EQ(why,
            "num_poses and touches_per_seat ask for 10000001 rows, more than the 10000000 a "
            "simulation writes");
  options.num_poses = 50;
  options.touches_per_seat = 2'000'000'000;  // their product overflows an int
  EXPECT_FALSE(options.IsValid(&why));
  options = sim::SimulationOptions();
  options.noise_mm = 1e6;
  options.frame_translation_mm.x() = 1e300;
  EXPECT_FALSE(options.IsValid(&why));
  EXPECT_NE(why.find("frame_translation_mm"), std::string::npos) << why;

  // Parallel joint axes (alpha 0): the d's would add up along z to
  // 3.4e308 = inf. No reader makes such a model (lengths lie within ±1e6
  // mm), but a library caller may: it is refused before anything is drawn,
  // as are options that are not valid (a negative count reached
  // std::vector's constructor) and seats that are not places.
  ArmModel arm;
  arm.links.resize(2);
  for (DhLink& link : arm.links) link.d = 1.7e308;
  EXPECT_FALSE(arm.IsValid(&why));
  EXPECT_EQ(why, "link 1 has a d or a not within ±1e6 mm (a kilometre)");
  options = sim::SimulationOptions();
  auto refusal = [](const ArmModel& truth, const sim::SimulationOptions& o) -> std::string {
    try {
      sim::SimulatePoses(truth, o);
    } catch (const std::invalid_argument& e) {
      return e.what();
    }
    return "drawn";
  };
  EXPECT_EQ(refusal(arm, options), "model: link 1 has a d or a not within ±1e6 mm (a kilometre)");
  const ArmModel seed = io::LoadModel(testing::SourcePath("config/gao2016_nominal.yaml"));
  options.num_poses = -1;
  EXPECT_EQ(refusal(seed, options), "simulation options: num_poses must be at least 1, got -1");
  options.num_poses = 0;
  options.seats["A"] = Eigen::Vector3d(500, std::nan(""), 0);
  EXPECT_EQ(refusal(seed, options),
            "simulation options: seat A: its position must lie within ±1e6 mm (a kilometre)");
}

// What the simulator writes, the readers take: a model whose probe reaches
// 1,998,000 mm up wrote coordinates the pose reader refused, and seats
// 1,800,000 mm apart a length the artifact reader refused.
TEST(Simulator, WritesNothingTheReadersRefuse) {
  ArmModel arm;
  arm.links.resize(1);
  arm.links[0].d = 999000.0;
  arm.probe.l = 999000.0;
  sim::SimulationOptions options;
  options.num_poses = 3;
  EXPECT_THROW(sim::SimulatePoses(arm, options), std::overflow_error);
  arm.probe.l = 1000.0;  // 1,000,000 mm up: the bound itself is taken
  const std::string csv = sim::SimulatePosesCsv(arm, options);
  EXPECT_EQ(io::ParsePoses(csv, "sim.csv", 1).points.size(), 3u);
  const std::map<std::string, Eigen::Vector3d> seats = {
      {"A", {-900000.0, 0.0, 0.0}}, {"B", {900000.0, 0.0, 0.0}}, {"C", {100000.0, 0.0, 0.0}}};
  EXPECT_THROW(sim::LengthsYaml(seats, {{"A", "B"}}, 0.001), std::invalid_argument);
  EXPECT_EQ(io::ParseArtifacts(sim::LengthsYaml(seats, {{"A", "C"}}, 0.001), "a.yaml").size(), 1u);
}

// Seat names with a comma or a quote are quoted in the CSV (RFC 4180), so
// that the file reads back: they were written bare, and the reader counted
// one field too many.
TEST(Simulator, SeatNamesWithSeparatorsReadBack) {
  const ArmModel arm = io::LoadModel(testing::SourcePath("config/gao2016_nominal.yaml"));
  sim::SimulationOptions options;
  options.num_poses = 2;
  options.touches_per_seat = 2;
  options.seats = {{"A,B", {600, 300, 100}}, {"cone \"C\"", {400, -500, 300}}};
  testing::TempDir dir;
  const std::string path = dir.Write("s.csv", sim::SimulatePosesCsv(arm, options));
  const Observations data = io::LoadPoses(path, 6);
  ASSERT_EQ(data.points.size(), 2u);
  ASSERT_EQ(data.seat_touches.size(), 4u);
  EXPECT_EQ(data.seat_touches[0].seat, "A,B");
  EXPECT_EQ(data.seat_touches[3].seat, "cone \"C\"");
  // The lengths file, YAML, quotes them too (and the YAML null word).
  options.seats["null"] = Eigen::Vector3d(-300, 600, -100);
  const std::vector<ArtifactLength> lengths = io::ParseArtifacts(
      sim::LengthsYaml(options.seats, {{"A,B", "cone \"C\""}, {"cone \"C\"", "null"}}, 0.001),
      "l.yaml");
  ASSERT_EQ(lengths.size(), 2u);
  EXPECT_EQ(lengths[0].from, "A,B");
  EXPECT_EQ(lengths[0].to, "cone \"C\"");
  EXPECT_EQ(lengths[1].to, "null");
  EXPECT_NEAR(lengths[1].length_mm, (options.seats["null"] - options.seats["cone \"C\""]).norm(),
              1e-9);
}

// Joint 2 within [0°, 2°]: 50 bounded starts miss some touches of these
// seats (seat A's first, for seed 3); more starts reach them all. A seat out
// of reach is an error that names it.
TEST(Simulator, SeatTouchesReachSeatsThatNarrowJointLimitsMakeHard) {
  ArmModel arm = io::LoadModel(testing::SourcePath("config/gao2016_nominal.yaml"));
  arm.joint_limits[1] = {0.0, DegToRad(2.0)};
  sim::SimulationOptions options;
  options.num_poses = 0;
  options.seed = 3;
  options.seats = {{"A", {-158.5492, -140.6543, 197.8508}},
                   {"B", {-270.0697, 295.9776, 102.0866}},
                   {"C", {-368.7091, 57.0262, 109.9636}}};
  const std::vector<sim::SimulatedPose> touches = sim::SimulatePoses(arm, options);
  ASSERT_EQ(touches.size(), 60u);
  for (const sim::SimulatedPose& touch : touches) {
    std::vector<double> q(6);
    for (int j = 0; j < 6; ++j) q[j] = DegToRad(touch.joints_deg[j]);
    EXPECT_LT((ProbePosition(arm, q.data()) - options.seats.at(touch.seat)).norm(), 1e-4);
    EXPECT_GE(touch.joints_deg[1], 0.0);
    EXPECT_LE(touch.joints_deg[1], 2.0);
  }
  options.seats["Z"] = Eigen::Vector3d(9000.0, 0.0, 0.0);
  try {
    sim::SimulatePoses(arm, options);
    ADD_FAILURE() << "seat Z at 9 m was reached";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()),
              "seat Z at (9000, 0, 0) mm, touch 1: no articulation of the arm within its joint "
              "limits reaches it (inverse kinematics from 450 random starts)");
  }
}

// A planar arm reaches its seat but no point off its plane: with touch
// noise, the message says it is the touched point that is out of reach.
TEST(Simulator, TouchNoiseOffAnArmsReachingSurfaceIsNamed) {
  ArmModel arm;
  arm.links.resize(2);
  arm.links[0].a = 100.0;
  arm.links[1].a = 100.0;
  sim::SimulationOptions options;
  options.num_poses = 0;
  options.seats = {{"P", {150.0, 0.0, 0.0}}};
  options.touches_per_seat = 3;
  EXPECT_EQ(sim::SimulatePoses(arm, options).size(), 3u);
  options.touch_noise_mm = 0.01;
  try {
    sim::SimulatePoses(arm, options);
    ADD_FAILURE() << "a point off the plane was reached";
  } catch (const std::runtime_error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("seat P at (150, 0, 0) mm, touch 1: no articulation of the arm within "
                           "its joint limits reaches its touched point "),
              std::string::npos)
        << message;
    EXPECT_NE(message.find(" mm from the seat (inverse kinematics from 450 random starts; "
                           "--touch_noise_mm moves the touched point off the seat, and an arm "
                           "whose reach near the seat is a surface"),
              std::string::npos)
        << message;
  }
}

// Angles lie within ±1e6 deg: the model's, its joint limits (the bound
// itself converts exactly) and the simulated readings.
TEST(Simulator, KeepsAnglesWithinTheBoundTheReadersTake) {
  ArmModel arm;
  arm.links.resize(2);
  arm.probe.l = 10.0;
  std::string why;
  ASSERT_TRUE(arm.IsValid(&why)) << why;
  arm.links[1].alpha = DegToRad(2e6);
  EXPECT_FALSE(arm.IsValid(&why));
  EXPECT_EQ(why, "link 2 has a theta, alpha or beta not within ±1e6 deg");
  arm.links[1].alpha = 0.0;
  arm.joint_limits = {{DegToRad(-1e6), DegToRad(1e6)}, {0.0, DegToRad(1e300)}};
  EXPECT_FALSE(arm.IsValid(&why));
  EXPECT_EQ(why, "joint 2 limits must be within ±1e6 deg with min < max");
  arm.joint_limits[1].max = 1.0;
  EXPECT_TRUE(arm.IsValid(&why)) << why;
  EXPECT_TRUE(arm.AreJointReadings(Eigen::Vector2d(DegToRad(-1e6), 0.0)));
  EXPECT_FALSE(arm.AreJointReadings(Eigen::Vector2d(DegToRad(1.000001e6), 0.0)));
  EXPECT_FALSE(arm.AreJointReadings(Eigen::Vector2d(NAN, 0.0)));
  EXPECT_FALSE(arm.AreJointReadings(Eigen::Vector3d::Zero()));

  // Encoder noise of 1e6 deg takes readings beyond the bound.
  sim::SimulationOptions options;
  options.joint_noise_deg = 1e6;
  ASSERT_TRUE(options.IsValid(&why)) << why;
  EXPECT_THROW(sim::SimulatePoses(arm, options), std::overflow_error);
  options.joint_noise_deg = 1.0;
  EXPECT_NO_THROW(sim::SimulatePoses(arm, options));
  options.frame_rotation_deg.z() = -2e6;
  EXPECT_FALSE(options.IsValid(&why));
  EXPECT_EQ(why, "frame_rotation_deg must lie within ±1e6 deg, got -2e+06");
}

// The free solve turned into the limits reaches the target with every
// reading within its limits, also limits that do not contain the solve's own
// turn (joint 1 in [200°, 500°]).
TEST(InverseKinematics, FreeSolveTurnedIntoTheLimitsReachesTheTarget) {
  ArmModel arm = io::LoadModel(testing::SourcePath("config/gao2016_nominal.yaml"));
  arm.joint_limits[0] = {DegToRad(200.0), DegToRad(500.0)};
  sim::Rng rng(3);
  int reached = 0;
  const int targets = 200;
  for (int t = 0; t < targets; ++t) {
    const Eigen::VectorXd pose = sim::RandomJointReadings(arm, &rng);
    const Eigen::VectorXd start = sim::RandomJointReadings(arm, &rng);
    const Eigen::Vector3d target = ProbePosition(arm, pose.data());
    const auto q = sim::SolveInverseKinematics(arm, target, {start.begin(), start.end()});
    if (!q) continue;
    ++reached;
    EXPECT_LE((ProbePosition(arm, q->data()) - target).norm(), 1e-9);
    for (int j = 0; j < 6; ++j) {
      EXPECT_GE((*q)[j], arm.LimitOf(j).min) << "joint " << j + 1;
      EXPECT_LE((*q)[j], arm.LimitOf(j).max) << "joint " << j + 1;
    }
  }
  // Seen: 129 of 200 (the other starts' solutions need a hinge beyond its limit).
  EXPECT_GE(reached, targets / 2);
}

// What Ceres would take badly is refused before a solve: a start of the
// wrong size (a block of another size than its memory), a target or a model
// with NaN (Ceres failed its evaluations and logged them on stderr).
TEST(InverseKinematics, RefusesInputsBeforeTheSolve) {
  ArmModel arm = io::LoadModel(testing::SourcePath("config/gao2016_nominal.yaml"));
  const std::vector<double> pose = {0.3, 0.5, -0.4, 0.8, 0.2, 0.5};
  const Eigen::Vector3d target = ProbePosition(arm, pose.data());
  EXPECT_TRUE(sim::SolveInverseKinematics(arm, target, pose));
  EXPECT_FALSE(sim::SolveInverseKinematics(arm, target, {0.3, 0.5, -0.4}));
  EXPECT_FALSE(sim::SolveInverseKinematics(arm, Eigen::Vector3d(500, std::nan(""), 0), pose));
  EXPECT_FALSE(sim::SolveInverseKinematics(arm, Eigen::Vector3d(2e6, 0, 0), pose));
  arm.links[2].a = std::nan("");
  EXPECT_FALSE(sim::SolveInverseKinematics(arm, target, pose));
}

// Free and bounded solves from the same 100 random starts; joint 2 within
// [30°, 30° + width_deg]. Returns {free, bounded} reached.
std::pair<int, int> FreeAndBoundedReached(double width_deg, bool expect_held) {
  ArmModel arm = io::LoadModel(testing::SourcePath("config/gao2016_nominal.yaml"));
  arm.joint_limits[1] = {DegToRad(30.0), DegToRad(30.0 + width_deg)};
  const std::vector<double> pose = {0.3, DegToRad(32.5), -0.4, 0.8, 0.2, 0.5};
  const Eigen::Vector3d target = ProbePosition(arm, pose.data());
  sim::Rng starts(5);
  int free = 0, bounded = 0;
  for (int a = 0; a < 100; ++a) {
    const Eigen::VectorXd drawn = sim::RandomJointReadings(arm, &starts);
    const std::vector<double> start(drawn.begin(), drawn.end());
    if (const auto q = sim::SolveInverseKinematics(arm, target, start)) {
      ++free;
      if (expect_held) {
        EXPECT_EQ((*q)[1], start[1]);
      }
    }
    bounded += sim::SolveInverseKinematics(arm, target, start, sim::JointLimitHandling::kBounds)
                   .has_value();
  }
  return {free, bounded};
}

// Joint 2 within [30°, 35°], narrower than kNarrowJointLimitsDeg: the free
// solve holds it at its start reading, and reaches the target from most
// starts (it did from 3 in 100 when it moved the joint).
TEST(InverseKinematics, FreeSolveHoldsAJointWithNarrowLimitsAtItsStart) {
  const auto [free, bounded] = FreeAndBoundedReached(5.0, true);
  EXPECT_GE(free, 90);  // seen: 100 (bounded: 25)
}

// Joint 2 within [30°, 55°], wider than kNarrowJointLimitsDeg: fewer free
// solves than bounded ones turn into the window, so ReachPoint, having tried
// them, bounds the solve by the limits.
TEST(InverseKinematics, ReachPointBoundsTheSolveWhereFreeSolvesMissTheLimits) {
  const auto [free, bounded] = FreeAndBoundedReached(25.0, false);
  EXPECT_LE(free, 40);     // seen: 23
  EXPECT_GE(bounded, 60);  // seen: 82
  ArmModel arm = io::LoadModel(testing::SourcePath("config/gao2016_nominal.yaml"));
  arm.joint_limits[1] = {DegToRad(30.0), DegToRad(55.0)};
  const std::vector<double> pose = {0.3, DegToRad(32.5), -0.4, 0.8, 0.2, 0.5};
  const Eigen::Vector3d target = ProbePosition(arm, pose.data());
  int reached = 0;
  for (uint64_t seed = 1; seed <= 20; ++seed) {
    sim::Rng rng(seed);
    const auto q = sim::ReachPoint(arm, target, &rng);
    if (!q) continue;
    ++reached;
    EXPECT_LE((ProbePosition(arm, q->data()) - target).norm(), 1e-9);
    EXPECT_GE((*q)[1], arm.LimitOf(1).min);
    EXPECT_LE((*q)[1], arm.LimitOf(1).max);
  }
  EXPECT_GE(reached, 19);  // seen: 20 of 20
}

}  // namespace
}  // namespace armcal
