// Pose planning on simulated truth: planned poses calibrate an arm as well as
// more random ones, their predicted standard errors are what calibrations
// at those poses scatter by, and the plan is deterministic.
#include "armcal/plan/planner.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <stdexcept>

#include "../testing/calibration_results.h"
#include "../testing/design_bound.h"
#include "../testing/plan_trials.h"
#include "../testing/seed_data.h"
#include "../testing/test_arms.h"
#include "armcal/calib/calibration_problem.h"
#include "armcal/calib/calibrator.h"
#include "armcal/eval/error_statistics.h"
#include "armcal/io/model_io.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/sim/inverse_kinematics.h"
#include "armcal/sim/random.h"

namespace armcal {
namespace {

using testing::BallBar;
using testing::Seed;

using testing::Measure;
using testing::Median;
using testing::Perturbed;
using testing::Pick;

// Poses still to be measured, as PlanOptions::existing (and as a plan.csv
// given to --existing reads): reference points without positions.
Observations ToBeMeasured(const ArmModel& model, const std::vector<Eigen::VectorXd>& poses) {
  Observations data;
  data.num_joints = model.num_joints();
  for (const Eigen::VectorXd& q : poses) {
    ReferencePoint p;
    p.joints_rad = q;
    p.position_mm.setConstant(NAN);
    data.points.push_back(p);
  }
  return data;
}

// What a set of poses predicts (PlanResult::existing of a plan that adds
// one of a few candidates to them; its point RMS does not depend on them).
PlanPrediction Predicted(const ArmModel& model, const std::vector<Eigen::VectorXd>& poses) {
  const std::vector<Eigen::VectorXd> candidates = RandomCandidates(model, 10, 1);
  PlanOptions options;
  options.num_poses = 1;
  options.max_exchange_passes = 0;
  options.existing = ToBeMeasured(model, poses);
  std::string error;
  const auto plan = PlanPoses(model, candidates, options, &error);
  EXPECT_TRUE(plan && plan->existing) << error;
  return plan && plan->existing ? *plan->existing : PlanPrediction{};
}

// The default plan (V-optimal) of 30 poses from `candidates`.
std::optional<PlanResult> ThirtyPoses(const ArmModel& nominal,
                                      const std::vector<Eigen::VectorXd>& candidates) {
  PlanOptions options;
  options.num_poses = 30;
  std::string error;
  auto plan = PlanPoses(nominal, candidates, options, &error);
  EXPECT_TRUE(plan) << error;
  return plan;
}

// The calibration the plan is made for: its mask, priors and σ.
CalibrationOptions CalibrationFor(const PlanOptions& plan) {
  CalibrationOptions calibration;
  calibration.noise_mm = plan.noise_mm;
  calibration.estimate_base_frame = plan.estimate_base_frame;
  calibration.fix = plan.fix;
  calibration.free = plan.free;
  calibration.use_model_prior = plan.use_model_prior;
  calibration.prior_length_mm = plan.prior_length_mm;
  calibration.prior_angle_rad = plan.prior_angle_rad;
  return calibration;
}

// The plan predicts what Calibrate reports (`r`, from measurements at the
// planned poses and any existing ones): the same free parameters (seats
// aside: the plan does not report them), each standard error within 1 %;
// the frame's too unless `with_frame` is false.
void ExpectTheCalibrationsStandardErrors(const PlanResult& plan, const CalibrationResult& r,
                                         bool with_frame = true) {
  std::vector<std::string> estimated;
  for (const ParameterEstimate& p : r.parameters) {
    if (p.status == ParameterStatus::kEstimated && p.id.kind != ParameterKind::kSeat) {
      estimated.push_back(p.name);
    }
  }
  EXPECT_EQ(estimated, plan.parameters);
  for (size_t k = 0; k < plan.parameters.size(); ++k) {
    if (!with_frame && plan.parameters[k].rfind("base_", 0) == 0) continue;
    const ParameterEstimate& p = testing::Find(r, plan.parameters[k]);
    ASSERT_TRUE(p.stddev) << p.name;
    EXPECT_NEAR(plan.plan.stddev[k] / *p.stddev, 1.0, 0.01) << p.name;
    ASSERT_TRUE(p.sigma_inflation) << p.name;
    EXPECT_NEAR(plan.plan.sigma_inflation[k] / *p.sigma_inflation, 1.0, 0.01) << p.name;
  }
}

// The predicted workspace RMS (noise-free: the expectation of what
// calibrations from those poses achieve; PredictedStandardErrorsAre… shows
// that it is) of 30 planned poses against that of 30 and 50 random poses,
// averaged in the square over 40 random sets of each.
void ExpectPlannedPosesBeatRandomInExpectation(const ArmModel& nominal) {
  const std::vector<Eigen::VectorXd> candidates = RandomCandidates(nominal, 5000, 3);
  const auto plan = ThirtyPoses(nominal, candidates);
  ASSERT_TRUE(plan);
  double random_30 = 0.0, random_50 = 0.0;
  for (uint64_t set = 0; set < 40; ++set) {
    random_30 +=
        std::pow(Predicted(nominal, RandomCandidates(nominal, 30, 100 + set)).point_rms_mm, 2);
    random_50 +=
        std::pow(Predicted(nominal, RandomCandidates(nominal, 50, 200 + set)).point_rms_mm, 2);
  }
  random_30 = std::sqrt(random_30 / 40);
  random_50 = std::sqrt(random_50 / 40);
  std::printf(
      "%s: predicted workspace RMS: 30 planned %.4f mm, 30 random %.4f mm, 50 random %.4f mm\n",
      nominal.name.c_str(), plan->plan.point_rms_mm, random_30, random_50);
  EXPECT_LE(plan->plan.point_rms_mm, 0.85 * random_30);
  // Not 1.05× of 50 random: the best 30 of these candidates cannot
  // (PlannedPosesAreNearTheBestDesign); measured 1.16 and 1.17.
  EXPECT_LE(plan->plan.point_rms_mm, 1.20 * random_50);
}

TEST(Planner, ThirtyPlannedPosesBeatThirtyRandomOnesOnTheSeedArm) {
  ExpectPlannedPosesBeatRandomInExpectation(Seed().nominal);
}

TEST(Planner, ThirtyPlannedPosesBeatThirtyRandomOnesOnASevenJointArm) {
  ExpectPlannedPosesBeatRandomInExpectation(testing::SevenJointArm());
}

// Realised: over 40 simulated arms (the nominal moved by up to 0.3 mm /
// 0.05°, σ = 0.05 mm), the workspace errors of calibrations from the 30
// planned poses and from 30 and 50 random ones. One calibration's error
// scatters by ±25 % (a median of 10 by ±10 %): 40 draws, and the RMS over
// them, whose expectation is the prediction above.
TEST(Planner, CalibrationsFromPlannedPosesHaveTheSmallerWorkspaceError) {
  for (const ArmModel& nominal : {Seed().nominal, testing::SevenJointArm()}) {
    const std::vector<Eigen::VectorXd> candidates = RandomCandidates(nominal, 5000, 3);
    const auto plan = ThirtyPoses(nominal, candidates);
    ASSERT_TRUE(plan);
    const testing::RealisedErrors e =
        testing::CalibrateSimulatedArms(nominal, Pick(candidates, plan->poses), 40);
    using testing::RootMeanSquare;
    for (const std::vector<double>* errors : {&e.planned, &e.random_30, &e.random_50}) {
      for (double x : *errors) ASSERT_TRUE(std::isfinite(x)) << "a calibration failed";
    }
    std::printf(
        "%s: workspace error of 40 calibrations, RMS (median): 30 planned %.4f (%.4f) mm, "
        "30 random %.4f (%.4f) mm, 50 random %.4f (%.4f) mm; predicted for the plan %.4f mm\n",
        nominal.name.c_str(), RootMeanSquare(e.planned), Median(e.planned),
        RootMeanSquare(e.random_30), Median(e.random_30), RootMeanSquare(e.random_50),
        Median(e.random_50), plan->plan.point_rms_mm);
    EXPECT_LE(RootMeanSquare(e.planned), 0.90 * RootMeanSquare(e.random_30)) << nominal.name;
    EXPECT_NEAR(RootMeanSquare(e.planned) / plan->plan.point_rms_mm, 1.0, 0.15) << nominal.name;
  }
}

// The plan against the best any design from the same candidates can do:
// the convex relaxation (design_bound.h) and the lower bound it proves for
// every set of 30 of them. Jacobians by central differences, A from a
// workspace sample of the test's own: nothing here is the planner's.
TEST(Planner, PlannedPosesAreNearTheBestDesign) {
  const ArmModel& nominal = Seed().nominal;
  const std::vector<Eigen::VectorXd> candidates = RandomCandidates(nominal, 1000, 21);
  const auto plan = ThirtyPoses(nominal, candidates);
  ASSERT_TRUE(plan);
  std::vector<ParameterId> ids;
  for (const std::string& name : plan->parameters) {
    ids.push_back(*ParseParameterName(name, nominal));
  }
  const Eigen::MatrixXd workspace =
      testing::MeanInformation(nominal, ids, RandomCandidates(nominal, 1000, 22));
  std::vector<Eigen::MatrixXd> rows;
  for (const Eigen::VectorXd& joints : candidates) {
    rows.push_back(testing::FiniteDifferenceJacobian(nominal, ids, joints));
  }
  const testing::RelaxedDesign relaxed = testing::RelaxedOptimum(rows, workspace, 30, 400);
  const double planned =
      (testing::Information(nominal, ids, Pick(candidates, plan->poses)).inverse() * workspace)
          .trace();
  std::printf(
      "trace(M⁻¹A): 30 planned %.5g; relaxation %.5g, its lower bound %.5g (planned / bound "
      "%.4f)\n",
      planned, relaxed.criterion, relaxed.lower_bound, planned / relaxed.lower_bound);
  EXPECT_GE(planned, relaxed.lower_bound);  // a bound: else the test is wrong
  EXPECT_LE(relaxed.lower_bound, relaxed.criterion);
  EXPECT_LE(planned, 1.05 * relaxed.lower_bound);
}

// The predicted standard errors are the scatter of calibrations from
// simulated measurements at the planned poses (1,000 of them, σ known).
TEST(Planner, PredictedStandardErrorsAreTheMonteCarloScatter) {
  const std::vector<Eigen::VectorXd> candidates = RandomCandidates(Seed().nominal, 2000, 8);
  const auto plan = ThirtyPoses(Seed().nominal, candidates);
  ASSERT_TRUE(plan);
  std::string error;
  ASSERT_TRUE(plan->plan.determined);
  const std::vector<Eigen::VectorXd> planned = Pick(candidates, plan->poses);
  const int runs = 1000;
  const size_t q = plan->parameters.size();
  std::vector<double> sum(q, 0.0), sum_sq(q, 0.0);
  sim::Rng rng(31);
  CalibrationOptions calibration;
  calibration.noise_mm = 0.05;
  for (int run = 0; run < runs; ++run) {
    const auto r = Calibrate(Seed().nominal, Seed().nominal,
                             Measure(Seed().table3, planned, 0.05, &rng), calibration, &error);
    ASSERT_TRUE(r) << error;
    for (size_t k = 0; k < q; ++k) {
      for (const ParameterEstimate& p : r->parameters) {
        if (p.name != plan->parameters[k]) continue;
        sum[k] += p.estimate;
        sum_sq[k] += p.estimate * p.estimate;
      }
    }
  }
  for (size_t k = 0; k < q; ++k) {
    const double mean = sum[k] / runs;
    const double scatter = std::sqrt((sum_sq[k] - runs * mean * mean) / (runs - 1));
    EXPECT_NEAR(scatter / plan->plan.stddev[k], 1.0, 0.10) << plan->parameters[k];
  }
}

TEST(Planner, ThePlanRespectsTheCandidatesAndTheSeed) {
  PlanOptions options;
  options.num_poses = 12;
  const std::vector<Eigen::VectorXd> candidates = RandomCandidates(Seed().nominal, 400, 5);
  std::string error;
  const auto a = PlanPoses(Seed().nominal, candidates, options, &error);
  const auto b = PlanPoses(Seed().nominal, candidates, options, &error);
  ASSERT_TRUE(a && b) << error;
  EXPECT_EQ(a->poses, b->poses);
  std::vector<int> sorted = a->poses;
  std::sort(sorted.begin(), sorted.end());
  EXPECT_EQ(std::adjacent_find(sorted.begin(), sorted.end()), sorted.end());  // each once
  for (int i : a->poses) {
    ASSERT_GE(i, 0);
    ASSERT_LT(i, 400);
    for (int j = 0; j < 6; ++j) {
      EXPECT_GE(candidates[i][j], Seed().nominal.joint_limits[j].min);
      EXPECT_LE(candidates[i][j], Seed().nominal.joint_limits[j].max);
    }
  }
  // Every criterion beats as many random poses on its own measure.
  for (PlanCriterion criterion : {PlanCriterion::kD, PlanCriterion::kA, PlanCriterion::kV}) {
    options.criterion = criterion;
    const auto plan = PlanPoses(Seed().nominal, candidates, options, &error);
    ASSERT_TRUE(plan) << error;
    EXPECT_LT(plan->plan.criterion, plan->random.criterion) << PlanCriterionName(criterion);
  }
  EXPECT_FALSE(
      PlanPoses(Seed().nominal, std::vector<Eigen::VectorXd>(5, candidates[0]), options, &error));
  EXPECT_NE(error.find("more than the 5 candidate poses"), std::string::npos) << error;
  // More seats than a plan takes: refused before any work.
  std::vector<PlanCandidate> touches;
  for (int k = 0; k <= kMaxPlanSeats; ++k)
    touches.push_back({candidates[k], "S" + std::to_string(k)});
  options.num_poses = 12;
  EXPECT_FALSE(PlanPoses(Seed().nominal, touches, options, &error));
  EXPECT_NE(error.find("touch 51 seats: a plan takes at most 50"), std::string::npos) << error;
}

// Poses already measured: the planned additions lower the criterion more
// than as many random additions.
TEST(Planner, PlannedAdditionsToExistingPosesBeatRandomAdditions) {
  PlanOptions options;
  options.num_poses = 10;
  options.existing = ToBeMeasured(Seed().nominal, RandomCandidates(Seed().nominal, 20, 11));
  const std::vector<Eigen::VectorXd> candidates = RandomCandidates(Seed().nominal, 3000, 12);
  std::string error;
  const auto plan = PlanPoses(Seed().nominal, candidates, options, &error);
  ASSERT_TRUE(plan) << error;
  ASSERT_TRUE(plan->existing.has_value());
  EXPECT_LT(plan->plan.criterion, plan->random.criterion);
  EXPECT_LT(plan->random.criterion, plan->existing->criterion);
  EXPECT_LT(plan->plan.point_rms_mm, plan->random.point_rms_mm);
  EXPECT_EQ(plan->existing->num_poses, 0);  // the existing poses alone
}

TEST(Planner, CandidatesThatFreezeAJointAreNamed) {
  std::vector<Eigen::VectorXd> candidates = RandomCandidates(Seed().nominal, 500, 13);
  for (Eigen::VectorXd& q : candidates) q[3] = 0.4;
  PlanOptions options;
  std::string error;
  const auto plan = PlanPoses(Seed().nominal, candidates, options, &error);
  ASSERT_TRUE(plan) << error;
  EXPECT_NE(std::find(plan->warnings.begin(), plan->warnings.end(),
                      "no candidate moves joint 4 more than 2°"),
            plan->warnings.end());
  bool cannot = false;
  for (const std::string& w : plan->warnings)
    cannot |= w.find("cannot determine") != std::string::npos;
  EXPECT_TRUE(cannot);
}

// Axes parallel in the model with no beta for their tilt: the plan says to
// give their link beta before measuring, unless no data of the plan's kinds
// could tell that tilt (axis 3 carrying only the probe, on it), and says
// nothing where the model has beta.
TEST(Planner, NearlyParallelAxesWithoutBetaAreNamedBeforeMeasuring) {
  ArmModel plain = io::LoadModel(testing::SourcePath("config/industrial6_nominal.yaml"));
  plain.links[1].has_beta = false;
  const ArmModel probe_on_axis = testing::ProbeOnAxisArm();
  auto joined = [](const std::vector<std::string>& warnings) {
    std::string all;
    for (const std::string& w : warnings) all += w + "\n";
    return all;
  };
  for (const auto& [model, named] :
       {std::pair{plain, true},
        {io::LoadModel(testing::SourcePath("config/industrial6_nominal.yaml")), false},
        {probe_on_axis, false}}) {
    PlanOptions options;
    std::string error;
    const auto plan = PlanPoses(model, RandomCandidates(model, 500, 5), options, &error);
    ASSERT_TRUE(plan) << error;
    const std::string warnings = joined(plan->warnings);
    EXPECT_EQ(warnings.find("axes 2 and 3 are 0.00° from parallel in the model and no beta "
                            "describes their tilt") != std::string::npos,
              named)
        << model.name << ": " << warnings;
    if (named) {
      EXPECT_NE(warnings.find("give link 2 beta: 0 (Hayati) and plan again, so that the plan "
                              "determines beta2 too"),
                std::string::npos);
    }
    options.near_parallel_deg = 0.0;
    const auto off = PlanPoses(model, RandomCandidates(model, 500, 5), options, &error);
    ASSERT_TRUE(off) << error;
    EXPECT_EQ(joined(off->warnings).find("from parallel"), std::string::npos);
  }
}

// Candidates that move joint 4 within ±3° leave alpha3 and alpha4 nearly
// indistinguishable: the plan says so before anything is measured (with the
// limit at 100; their inflation is a few hundred, as in
// Calibrator.WeaklyDeterminedParametersAreNamed).
TEST(Planner, WeaklyDeterminedParametersAreNamedBeforeMeasuring) {
  std::vector<Eigen::VectorXd> candidates = RandomCandidates(Seed().nominal, 500, 13);
  for (size_t k = 0; k < candidates.size(); ++k) {
    candidates[k][3] = DegToRad(3.0 * std::sin(static_cast<double>(k)));
  }
  PlanOptions options;
  options.sigma_inflation_limit = 100.0;
  std::string error;
  const auto narrow = PlanPoses(Seed().nominal, candidates, options, &error);
  const auto spread =
      PlanPoses(Seed().nominal, RandomCandidates(Seed().nominal, 500, 13), options, &error);
  ASSERT_TRUE(narrow && spread) << error;
  auto weak_warning = [](const PlanResult& plan) {
    for (const std::string& w : plan.warnings) {
      if (w.rfind("the planned poses leave weakly determined: ", 0) == 0) return w;
    }
    return std::string();
  };
  const std::string warning = weak_warning(*narrow);
  EXPECT_NE(warning.find("alpha3 ("), std::string::npos) << warning;
  EXPECT_NE(warning.find("alpha4 ("), std::string::npos) << warning;
  EXPECT_EQ(weak_warning(*spread), "");
  for (size_t k = 0; k < spread->parameters.size(); ++k) {
    EXPECT_LT(spread->plan.sigma_inflation[k], 20.0) << spread->parameters[k];
    EXPECT_GE(spread->plan.sigma_inflation[k], 1.0 - 1e-9) << spread->parameters[k];
  }
  options.sigma_inflation_limit = 1000.0;
  const auto lenient = PlanPoses(Seed().nominal, candidates, options, &error);
  ASSERT_TRUE(lenient) << error;
  EXPECT_EQ(weak_warning(*lenient), "");
}

// Fewer equations than free parameters determine nothing, whatever the
// rounding of the information says: 5 poses (15 equations) for this
// 5-joint arm's 17 factored by Cholesky with no pivot below 1.5e-11 and were
// reported determined, with a point uncertainty of 209 m, where
// armcal_calibrate said "rank 15 of the 17".
TEST(Planner, FewerEquationsThanParametersAreNotDetermined) {
  const ArmModel model = io::ParseModel(
      "name: rand73\nconvention: dh\nlinks:\n"
      "  - {theta: -1.187, d: 0, a: 520.419, alpha: 90}\n"
      "  - {theta: -28.674, d: 0, a: -506.341, alpha: -0.6412530012295008}\n"
      "  - {theta: -26.641, d: -1127.662, a: 0, alpha: 0}\n"
      "  - {theta: 27.055, d: 0, a: 2207.292, alpha: -90}\n"
      "  - {theta: 21.25, d: 22.499, a: 0, alpha: -90}\n"
      "probe: {l: 326.38}\n"
      "joint_limits_deg: [[-170, 170], [-170, 170], [-170, 170], [-170, 170], [-170, 170]]\n",
      "rand73.yaml");
  const std::vector<Eigen::VectorXd> candidates = RandomCandidates(model, 5000, 87);
  PlanOptions options;
  options.criterion = PlanCriterion::kD;
  options.seed = 87;
  for (int n : {3, 5}) {
    options.num_poses = n;
    std::string error;
    const auto plan = PlanPoses(model, candidates, options, &error);
    ASSERT_TRUE(plan) << error;
    ASSERT_GT(static_cast<int>(plan->parameters.size()), 3 * n);
    EXPECT_FALSE(plan->plan.determined) << n << " poses: " << plan->plan.point_rms_mm << " mm";
    EXPECT_FALSE(plan->random.determined);
    EXPECT_FALSE(std::isfinite(plan->plan.point_rms_mm));
    EXPECT_NE(std::find(plan->warnings.begin(), plan->warnings.end(),
                        "the planned poses do not determine every free parameter: plan more "
                        "poses, or give candidates that move every joint"),
              plan->warnings.end());
  }
  // Enough of them do.
  options.num_poses = 12;
  std::string error;
  const auto plan = PlanPoses(model, candidates, options, &error);
  ASSERT_TRUE(plan) << error;
  EXPECT_TRUE(plan->plan.determined);
}

// With priors the plan predicts the MAP calibration's covariance,
// (JᵀJ/σ² + W)⁻¹: what Calibrate with the same priors reports from
// measurements at the planned poses, even where the candidates alone cannot
// determine every parameter (joint 4 frozen).
TEST(Planner, WithPriorsThePredictionIsTheMapCalibrations) {
  std::vector<Eigen::VectorXd> candidates = RandomCandidates(Seed().nominal, 500, 13);
  for (Eigen::VectorXd& q : candidates) q[3] = 0.4;
  PlanOptions options;
  options.prior_length_mm = 0.3;
  options.prior_angle_rad = DegToRad(0.05);
  std::string error;
  const auto plan = PlanPoses(Seed().nominal, candidates, options, &error);
  ASSERT_TRUE(plan) << error;
  ASSERT_TRUE(plan->plan.determined);
  PlanOptions data_alone = options;
  data_alone.use_model_prior = false;
  data_alone.prior_length_mm = data_alone.prior_angle_rad = 0.0;
  const auto without = PlanPoses(Seed().nominal, candidates, data_alone, &error);
  ASSERT_TRUE(without) << error;
  EXPECT_FALSE(without->random.determined);

  const CalibrationOptions calibration = CalibrationFor(options);
  sim::Rng rng(14);
  const auto r =
      Calibrate(Seed().nominal, Seed().nominal,
                Measure(Seed().nominal, Pick(candidates, plan->poses), options.noise_mm, &rng),
                calibration, &error);
  ASSERT_TRUE(r) << error;
  ExpectTheCalibrationsStandardErrors(*plan, *r);
  ASSERT_EQ(plan->prior_sigma.size(), plan->parameters.size());
  for (size_t k = 0; k < plan->parameters.size(); ++k) {
    const ParameterEstimate& p = testing::Find(*r, plan->parameters[k]);
    ASSERT_TRUE(p.prior_sigma) << p.name;
    EXPECT_NEAR(plan->prior_sigma[k], *p.prior_sigma, 1e-12) << p.name;
    EXPECT_LE(plan->plan.stddev[k], plan->prior_sigma[k]) << p.name;
  }
}

// Observations already made count as Calibrate will count them: seat
// touches (their seats' unknown positions estimated with the arm), a length between
// two seats, and each row's own σ. The plan's predicted standard errors are
// those Calibrate reports from the existing data with measurements at the
// planned poses added; and a seat's touches are worth less than reference
// points at the same poses.
TEST(Planner, ExistingSeatTouchesAndSigmasCountAsInTheCalibration) {
  const ArmModel& nominal = Seed().nominal;
  sim::Rng rng(41);
  Observations existing = ToBeMeasured(nominal, RandomCandidates(nominal, 8, 42));
  for (ReferencePoint& p : existing.points) {
    p.sigma_mm = {0.1, 0.1, 0.2};
    p.has_sigma = true;
  }
  const std::vector<Eigen::VectorXd> seat_poses = RandomCandidates(nominal, 3, 43);
  std::vector<Eigen::VectorXd> touched;
  for (size_t s = 0; s < seat_poses.size(); ++s) {
    const Eigen::Vector3d seat = ProbePosition(nominal, seat_poses[s].data());
    for (int k = 0; k < 12; ++k) {
      const auto q = sim::ReachPoint(nominal, seat, &rng);
      ASSERT_TRUE(q);
      SeatTouch touch;
      touch.seat = std::string(1, static_cast<char>('A' + s));
      touch.joints_rad = Eigen::Map<const Eigen::VectorXd>(q->data(), q->size());
      touch.sigma_mm.setConstant(0.02);
      touch.has_sigma = true;
      existing.seat_touches.push_back(touch);
      touched.push_back(touch.joints_rad);
    }
  }
  ArtifactLength length;
  length.from = "A";
  length.to = "B";
  length.length_mm =
      (ProbePosition(nominal, seat_poses[0].data()) - ProbePosition(nominal, seat_poses[1].data()))
          .norm();
  length.sigma_mm = 0.005;
  existing.lengths.push_back(length);

  PlanOptions options;
  options.num_poses = 15;
  options.use_model_prior = false;
  options.existing = existing;
  const std::vector<Eigen::VectorXd> candidates = RandomCandidates(nominal, 1000, 44);
  std::string error;
  const auto plan = PlanPoses(nominal, candidates, options, &error);
  ASSERT_TRUE(plan) << error;
  ASSERT_TRUE(plan->plan.determined);

  // The calibration from the existing data (at their true, here nominal,
  // values) and measurements at the planned poses.
  Observations data = Measure(nominal, Pick(candidates, plan->poses), options.noise_mm, &rng);
  for (const ReferencePoint& p : existing.points) {
    ReferencePoint measured = p;
    measured.position_mm = ProbePosition(nominal, p.joints_rad.data());
    data.points.push_back(measured);
  }
  data.seat_touches = existing.seat_touches;
  data.lengths = existing.lengths;
  const auto r = Calibrate(nominal, nominal, data, CalibrationFor(options), &error);
  ASSERT_TRUE(r) << error;
  ExpectTheCalibrationsStandardErrors(*plan, *r);

  // The touches as reference points (σ 0.02 mm) would determine the arm
  // better than touches of seats whose positions are unknown.
  PlanOptions as_points = options;
  as_points.existing.seat_touches.clear();
  as_points.existing.lengths.clear();
  const Observations points = ToBeMeasured(nominal, touched);
  for (ReferencePoint p : points.points) {
    p.sigma_mm.setConstant(0.02);
    p.has_sigma = true;
    as_points.existing.points.push_back(p);
  }
  const auto overstated = PlanPoses(nominal, candidates, as_points, &error);
  ASSERT_TRUE(overstated && overstated->existing && plan->existing) << error;
  EXPECT_LT(overstated->existing->point_rms_mm, 0.5 * plan->existing->point_rms_mm);
}

// Points in an instrument's frame (a laser tracker placed anywhere, σ per
// instrument axis): the plan predicts what Calibrate with the frame
// estimated reports, for the arm's parameters and for the frame's six.
TEST(Planner, InAnInstrumentsFrameThePredictionIsTheFramedCalibrations) {
  const ArmModel& nominal = Seed().nominal;
  BaseFrame frame;
  frame.rotation = Eigen::AngleAxisd(0.45, Eigen::Vector3d(1, 2, 3).normalized());
  frame.translation = {800.0, -300.0, 150.0};
  sim::Rng rng(51);
  auto measured = [&](const std::vector<Eigen::VectorXd>& poses, const Eigen::Vector3d& sigma) {
    Observations data = Measure(nominal, poses, 0.0, &rng);
    for (ReferencePoint& p : data.points) {
      p.position_mm = frame.ToInstrument(p.position_mm);
      for (int a = 0; a < 3; ++a) p.position_mm[a] += sigma[a] * rng.Normal();
      p.sigma_mm = sigma;
      p.has_sigma = true;
    }
    return data;
  };
  PlanOptions options;
  options.num_poses = 20;
  options.estimate_base_frame = true;
  options.use_model_prior = false;
  options.existing = measured(RandomCandidates(nominal, 10, 52), {0.02, 0.02, 0.1});
  const std::vector<Eigen::VectorXd> candidates = RandomCandidates(nominal, 1000, 53);
  std::string error;
  const auto plan = PlanPoses(nominal, candidates, options, &error);
  ASSERT_TRUE(plan) << error;
  ASSERT_TRUE(plan->plan.determined);
  ASSERT_NE(std::find(plan->parameters.begin(), plan->parameters.end(), "base_rz"),
            plan->parameters.end());

  Observations data = measured(Pick(candidates, plan->poses), Eigen::Vector3d::Constant(0.05));
  data.points.insert(data.points.end(), options.existing.points.begin(),
                     options.existing.points.end());
  const CalibrationOptions calibration = CalibrationFor(options);
  const auto r = Calibrate(nominal, nominal, data, calibration, &error);
  ASSERT_TRUE(r) << error;
  ExpectTheCalibrationsStandardErrors(*plan, *r);

  // Without measured points the placement is unknown: the arm's standard
  // errors (σ the same on every axis) hold wherever the instrument stands.
  PlanOptions unplaced = options;
  unplaced.num_poses = 30;
  unplaced.existing = {};
  const auto blind = PlanPoses(nominal, candidates, unplaced, &error);
  ASSERT_TRUE(blind) << error;
  EXPECT_NE(std::find_if(blind->warnings.begin(), blind->warnings.end(),
                         [](const std::string& w) {
                           return w.find("placement is not known") != std::string::npos;
                         }),
            blind->warnings.end());
  const auto from_blind = Calibrate(
      nominal, nominal,
      measured(Pick(candidates, blind->poses), Eigen::Vector3d::Constant(options.noise_mm)),
      calibration, &error);
  ASSERT_TRUE(from_blind) << error;
  ExpectTheCalibrationsStandardErrors(*blind, *from_blind, /*with_frame=*/false);
}

// --fix and --free (probe_x made a parameter) give the plan Calibrate's
// mask, and the predictions are what Calibrate with them reports.
TEST(Planner, FixAndFreeAreCalibratesMask) {
  const ArmModel& nominal = Seed().nominal;
  PlanOptions options;
  options.num_poses = 25;
  options.use_model_prior = false;
  options.fix = {"a2", "theta3"};
  options.free = {"probe_x"};
  const std::vector<Eigen::VectorXd> candidates = RandomCandidates(nominal, 1000, 61);
  std::string error;
  const auto plan = PlanPoses(nominal, candidates, options, &error);
  ASSERT_TRUE(plan) << error;
  ASSERT_TRUE(plan->plan.determined);
  for (const char* name : {"a2", "theta3"}) {
    EXPECT_NE(std::find(plan->held.begin(), plan->held.end(), name), plan->held.end()) << name;
  }
  const CalibrationOptions calibration = CalibrationFor(options);
  sim::Rng rng(62);
  const auto r = Calibrate(nominal, nominal,
                           Measure(nominal, Pick(candidates, plan->poses), options.noise_mm, &rng),
                           calibration, &error);
  ASSERT_TRUE(r) << error;
  ExpectTheCalibrationsStandardErrors(*plan, *r);
  EXPECT_NE(std::find(plan->parameters.begin(), plan->parameters.end(), "probe_x"),
            plan->parameters.end());
}

// Seats in reach of the arm (probe points of `count` random poses), named
// A, B, ….
std::map<std::string, Eigen::Vector3d> SeatsInReach(const ArmModel& model, int count,
                                                    uint64_t seed) {
  std::map<std::string, Eigen::Vector3d> seats;
  const std::vector<Eigen::VectorXd> poses = RandomCandidates(model, count, seed);
  for (int s = 0; s < count; ++s) {
    seats[std::string(1, static_cast<char>('A' + s))] = ProbePosition(model, poses[s].data());
  }
  return seats;
}

// The touches of `candidates` at `poses`, as a calibration reads them.
Observations Touches(const std::vector<PlanCandidate>& candidates, const std::vector<int>& poses,
                     int num_joints) {
  Observations data;
  data.num_joints = num_joints;
  for (int c : poses) {
    SeatTouch t;
    t.joints_rad = candidates[c].joints_rad;
    t.seat = candidates[c].seat;
    data.seat_touches.push_back(t);
  }
  return data;
}

// Each touch draws from a random stream of its own: the same articulations
// on 1, 2 or 3 threads, each on its seat and within the joint limits, the
// seats in turn; a touch that misses is left out; a seat out of reach is
// named at once.
TEST(Planner, SeatCandidatesAreTheSameOnAnyNumberOfThreads) {
  const ArmModel& nominal = Seed().nominal;
  const auto seats = SeatsInReach(nominal, 3, 71);
  std::string error;
  const auto one = SeatCandidates(nominal, seats, 200, 5, &error, 1);
  ASSERT_TRUE(one) << error;
  ASSERT_EQ(one->size(), 200u);
  for (int threads : {2, 3}) {
    const auto other = SeatCandidates(nominal, seats, 200, 5, &error, threads);
    ASSERT_TRUE(other) << error;
    ASSERT_EQ(other->size(), one->size());
    for (size_t k = 0; k < one->size(); ++k) {
      EXPECT_EQ((*other)[k].seat, (*one)[k].seat) << k;
      EXPECT_EQ((*other)[k].joints_rad, (*one)[k].joints_rad) << k;
    }
  }
  std::vector<std::string> names;
  for (const auto& [name, position] : seats) names.push_back(name);
  for (size_t k = 0; k < one->size(); ++k) {
    const PlanCandidate& c = (*one)[k];
    EXPECT_EQ(c.seat, names[k % names.size()]);
    EXPECT_LT((ProbePosition(nominal, c.joints_rad.data()) - seats.at(c.seat)).norm(), 1e-9);
    EXPECT_TRUE(nominal.AreJointReadings(c.joints_rad));
    for (int j = 0; j < nominal.num_joints(); ++j) {
      EXPECT_GE(c.joints_rad[j], nominal.LimitOf(j).min);
      EXPECT_LE(c.joints_rad[j], nominal.LimitOf(j).max);
    }
  }
  // Joint 2 within [30°, 35°]: free solves hold it at its start, and every
  // touch is reached (1,999 of 2,000 before they held it).
  ArmModel narrow = nominal;
  narrow.joint_limits[1] = {DegToRad(30.0), DegToRad(35.0)};
  std::map<std::string, Eigen::Vector3d> placed;
  for (const auto& [name, q_deg] :
       {std::pair<std::string, std::vector<double>>{"A", {20, 32.5, -30, 40, 10, 30}},
        {"B", {-60, 32.5, 50, -70, 30, -40}}}) {
    Eigen::VectorXd q(6);
    for (int j = 0; j < 6; ++j) q[j] = DegToRad(q_deg[j]);
    placed[name] = ProbePosition(narrow, q.data());
  }
  const auto all = SeatCandidates(narrow, placed, 2000, 1, &error);
  ASSERT_TRUE(all) << error;
  EXPECT_EQ(all->size(), 2000u);
  for (const PlanCandidate& c : *all) {
    EXPECT_LT((ProbePosition(narrow, c.joints_rad.data()) - placed.at(c.seat)).norm(), 1e-9);
    EXPECT_GE(c.joints_rad[1], narrow.LimitOf(1).min);
    EXPECT_LE(c.joints_rad[1], narrow.LimitOf(1).max);
  }
  // A seat at the edge of the reach (the farthest of 200,000 random poses)
  // with joint 2 within [0°, 2°]: now and then a touch's 40 starts all miss;
  // it is left out, not taken for a seat out of reach.
  ArmModel edge = nominal;
  edge.joint_limits[1] = {0.0, DegToRad(2.0)};
  const double edge_deg[] = {-126.1233, 0.0146, 17.3541, -148.9449, -125.9894, -18.2171};
  Eigen::VectorXd edge_q(6);
  for (int j = 0; j < 6; ++j) edge_q[j] = DegToRad(edge_deg[j]);
  const std::map<std::string, Eigen::Vector3d> far_seat{{"F", ProbePosition(edge, edge_q.data())}};
  const auto sparse = SeatCandidates(edge, far_seat, 500, 1, &error);
  ASSERT_TRUE(sparse) << error;
  EXPECT_LT(sparse->size(), 500u);  // seen: 490
  EXPECT_GT(sparse->size(), 450u);
  for (const PlanCandidate& c : *sparse) {
    EXPECT_LT((ProbePosition(edge, c.joints_rad.data()) - far_seat.at("F")).norm(), 1e-9);
    EXPECT_GE(c.joints_rad[1], 0.0);
    EXPECT_LE(c.joints_rad[1], DegToRad(2.0));
  }
  // Joint 2 within [0°, 2°]: a seat whose first touch missed 20 + 20 starts
  // for 9 of these 20 seeds before free solves held joint 2 (reached then
  // with ten times the starts), reached for every seed.
  ArmModel narrower = nominal;
  narrower.joint_limits[1] = {0.0, DegToRad(2.0)};
  const double hard_deg[] = {179.5625, 0.1971, -125.3543, 41.5375, 76.6859, -3.4232};
  Eigen::VectorXd hard(6);
  for (int j = 0; j < 6; ++j) hard[j] = DegToRad(hard_deg[j]);
  const std::map<std::string, Eigen::Vector3d> hard_seat{
      {"H", ProbePosition(narrower, hard.data())}};
  for (uint64_t seed = 1; seed <= 20; ++seed) {
    const auto touch = SeatCandidates(narrower, hard_seat, 1, seed, &error, 1);
    ASSERT_TRUE(touch) << seed << ": " << error;
    ASSERT_EQ(touch->size(), 1u);
    EXPECT_LT((ProbePosition(narrower, (*touch)[0].joints_rad.data()) - hard_seat.at("H")).norm(),
              1e-9);
    EXPECT_GE((*touch)[0].joints_rad[1], 0.0);
    EXPECT_LE((*touch)[0].joints_rad[1], DegToRad(2.0));
  }
  auto far = seats;
  far["Z"] = Eigen::Vector3d(9000.0, 0.0, 0.0);
  EXPECT_FALSE(SeatCandidates(nominal, far, 5000, 5, &error, 2));
  EXPECT_EQ(error.rfind("seat Z at (9000, 0, 0) mm: no articulation", 0), 0u) << error;
}

// A seat that is not a place, or a model that is not valid, is named before
// any inverse kinematics.
TEST(Planner, SeatCandidatesRefuseSeatsThatAreNotPlaces) {
  const ArmModel& nominal = Seed().nominal;
  std::string error;
  EXPECT_FALSE(
      SeatCandidates(nominal, {{"A", Eigen::Vector3d(500, 0, std::nan(""))}}, 10, 1, &error));
  EXPECT_EQ(error, "seat A at (500, 0, nan) mm: a position must lie within ±1e6 mm (a kilometre)");
  ArmModel broken = nominal;
  broken.probe.l = std::nan("");
  EXPECT_FALSE(SeatCandidates(broken, {{"A", Eigen::Vector3d(500, 0, 300)}}, 10, 1, &error));
  EXPECT_EQ(error, "model: the probe has a non-finite value");
  // A negative count was taken for none; it is a caller's mistake.
  EXPECT_FALSE(SeatCandidates(nominal, {{"A", Eigen::Vector3d(500, 0, 300)}}, -1, 1, &error));
  EXPECT_EQ(error, "count must be at least 0, got -1");
  EXPECT_THROW(RandomCandidates(nominal, -1, 1), std::invalid_argument);
  EXPECT_TRUE(RandomCandidates(nominal, 0, 1).empty());
}

// Seat touches planned (an AACMM with cones and a ball bar, no tracker): the
// seats' positions are unknowns shared by their touches, planned and
// existing. The predicted standard errors are what Calibrate reports from
// touches at the planned articulations; the plan beats as many random
// touches; and each criterion's gains, seat terms included, rate a touch as
// the criterion does.
TEST(Planner, PlannedSeatTouchesPredictTheCalibrationsStandardErrors) {
  const ArmModel& nominal = Seed().nominal;
  const auto seats = SeatsInReach(nominal, 3, 71);
  std::string error;
  const auto candidates = SeatCandidates(nominal, seats, 600, 72, &error);
  ASSERT_TRUE(candidates) << error;
  ASSERT_EQ(candidates->size(), 600u);
  for (const PlanCandidate& c : *candidates) {
    EXPECT_LT((ProbePosition(nominal, c.joints_rad.data()) - seats.at(c.seat)).norm(), 1e-6);
  }
  PlanOptions options;
  options.num_poses = 45;
  options.use_model_prior = false;
  // Existing: a ball bar between A and B, and 10 touches of C.
  const ArtifactLength bar = BallBar(seats, "A", "B", 0.002);
  options.existing = Touches(*candidates, {2, 5, 8, 11, 14, 17, 20, 23, 26, 29}, 6);
  options.existing.lengths.push_back(bar);
  const auto plan = PlanPoses(nominal, *candidates, options, &error);
  ASSERT_TRUE(plan) << error;
  ASSERT_TRUE(plan->plan.determined);
  for (const char* held : {"theta1", "d1"}) {
    EXPECT_NE(std::find(plan->held.begin(), plan->held.end(), held), plan->held.end()) << held;
  }
  std::printf("planned touches: workspace RMS %.4f mm, random %.4f mm\n", plan->plan.point_rms_mm,
              plan->random.point_rms_mm);
  EXPECT_LT(plan->plan.point_rms_mm, 0.9 * plan->random.point_rms_mm);  // seen: 0.855

  Observations data = Touches(*candidates, plan->poses, 6);
  data.seat_touches.insert(data.seat_touches.end(), options.existing.seat_touches.begin(),
                           options.existing.seat_touches.end());
  data.lengths = options.existing.lengths;
  const auto r = Calibrate(nominal, nominal, data, CalibrationFor(options), &error);
  ASSERT_TRUE(r) << error;
  ExpectTheCalibrationsStandardErrors(*plan, *r);

  // The best single touch to add to existing ones (30 of B and of C, a
  // bar between them): one exchange from any start finds it, by the
  // criterion's gains, and it must be the candidate whose addition the
  // criterion itself rates best: of B or C, as a first touch of A tells
  // nothing. (Fewer candidates and workspace poses: each rating is a plan.)
  std::vector<int> spread;
  for (int c = 150; c < 600; ++c) {  // (the candidates take A, B, C in turn)
    if (c % 3 != 0 && (c / 3) % 5 == 0) spread.push_back(c);
  }
  const ArtifactLength b_to_c = BallBar(seats, "B", "C", 0.002);
  const std::vector<PlanCandidate> few(candidates->begin(), candidates->begin() + 40);
  for (PlanCriterion criterion : {PlanCriterion::kD, PlanCriterion::kV}) {
    PlanOptions one = options;
    one.criterion = criterion;
    one.num_poses = 1;
    one.num_workspace_poses = 200;
    one.existing = Touches(*candidates, spread, 6);
    one.existing.lengths = {b_to_c};
    const auto best = PlanPoses(nominal, few, one, &error);
    ASSERT_TRUE(best && best->plan.determined) << error;
    int argmin = -1;
    double min = INFINITY;
    for (int c = 0; c < 40; ++c) {
      PlanOptions rated = one;
      rated.max_exchange_passes = 0;
      const Observations added = Touches(few, {c}, 6);
      rated.existing.seat_touches.push_back(added.seat_touches[0]);
      const auto with = PlanPoses(nominal, few, rated, &error);
      ASSERT_TRUE(with && with->existing) << error;
      if (with->existing->criterion < min) {
        min = with->existing->criterion;
        argmin = c;
      }
    }
    EXPECT_EQ(best->poses[0], argmin) << PlanCriterionName(criterion);
    EXPECT_NE(few[argmin].seat, "A") << PlanCriterionName(criterion);
    EXPECT_NEAR(best->plan.criterion, min, 1e-9 * std::abs(min)) << PlanCriterionName(criterion);
  }
}

// A length to a seat that no pose touches tells the arm nothing (the seat
// is free to satisfy it; armcal_calibrate refuses it): the predictions are
// those without it. It used to leave information on the other seat's
// position along the bar, as if that seat were partly known.
TEST(Planner, ALengthToAnUntouchedSeatCountsForNothing) {
  const ArmModel& nominal = Seed().nominal;
  const auto seats = SeatsInReach(nominal, 3, 95);
  std::string error;
  const auto candidates = SeatCandidates(nominal, seats, 150, 96, &error);
  ASSERT_TRUE(candidates) << error;
  std::vector<int> of_b_and_c;  // the candidates take A, B, C in turn
  for (int c = 0; c < 150; ++c) {
    if (c % 3 != 0) of_b_and_c.push_back(c);
  }
  PlanOptions options;
  options.num_poses = 10;
  options.use_model_prior = false;
  options.existing = Touches(*candidates, of_b_and_c, nominal.num_joints());
  options.existing.lengths = {BallBar(seats, "B", "C", 0.001)};
  const auto without_a = PlanPoses(nominal, *candidates, options, &error);
  ASSERT_TRUE(without_a && without_a->existing && without_a->existing->determined) << error;
  options.existing.lengths.push_back(BallBar(seats, "A", "B", 0.001));
  const auto with_a = PlanPoses(nominal, *candidates, options, &error);
  ASSERT_TRUE(with_a && with_a->existing && with_a->existing->determined) << error;
  ASSERT_EQ(with_a->existing->stddev.size(), without_a->existing->stddev.size());
  for (size_t k = 0; k < with_a->existing->stddev.size(); ++k) {
    EXPECT_NEAR(with_a->existing->stddev[k], without_a->existing->stddev[k],
                1e-9 * without_a->existing->stddev[k])
        << with_a->parameters[k];
  }
  EXPECT_NEAR(with_a->existing->point_rms_mm, without_a->existing->point_rms_mm,
              1e-9 * without_a->existing->point_rms_mm);
}

// Fewer equations than free parameters determine nothing: the first k rows
// of a plan have no prediction while 3k is below the free parameters, and
// one from the first k that can on. For this 9-joint arm (a random one of a
// sweep; 34 free), 11 rows, one equation short, made a singular information
// matrix that still factored, with a pivot at rounding level, and
// armcal_plan predicted "the first 11 rows: 149393.2346 mm".
TEST(Planner, PrefixesWithFewerEquationsThanParametersPredictNothing) {
  const ArmModel arm = io::ParseModel(R"(convention: mdh
links:
  - {theta: -13.5536, d: 0.0000, a: 0.0000, alpha: 0.0000}
  - {theta: -11.0897, d: 0.0000, a: 21.9183, alpha: 90.0000}
  - {theta: 19.7079, d: 0.0000, a: -0.2268, alpha: -90.0000}
  - {theta: 0.7573, d: 0.0000, a: 0.0000, alpha: -21.9077}
  - {theta: 22.3553, d: 49.7229, a: 0.0000, alpha: -90.0000}
  - {theta: -9.6944, d: 0.0000, a: -29.7134, alpha: -165.5784}
  - {theta: -16.1689, d: -8.8792, a: -23.8779, alpha: 25.6240}
  - {theta: 11.0442, d: 0.0000, a: 27.5783, alpha: 90.0000}
  - {theta: 29.6955, d: -44.5852, a: 0.0000, alpha: 0.0000}
probe: {l: 10.853, x: 14.68}
)",
                                      "r116.yaml");
  std::vector<PlanCandidate> points;
  for (const Eigen::VectorXd& q : RandomCandidates(arm, 5000, 1)) points.push_back({q, ""});
  PlanOptions options;  // armcal_plan's defaults
  options.num_poses = 30;
  std::string error;
  const auto plan = PlanPoses(arm, points, options, &error);
  ASSERT_TRUE(plan) << error;
  const int free = static_cast<int>(plan->plan.stddev.size());
  ASSERT_EQ(free, 34);
  ASSERT_EQ(plan->prefix_point_rms_mm.size(), 30u);
  for (int k = 1; k <= 30; ++k) {
    const double rms = plan->prefix_point_rms_mm[k - 1];
    if (3 * k < free) {
      EXPECT_FALSE(std::isfinite(rms)) << k << " rows: " << rms;
    } else {
      EXPECT_TRUE(std::isfinite(rms)) << k << " rows";
      EXPECT_LT(rms, 1.0) << k << " rows";  // mm: σ = 0.05 mm
    }
  }
}

// A plan of barely more equations than parameters: 8 poses (24 equations)
// for the seed arm's 23. Each chosen pose alone determines a direction of
// M, so M without it is nearly singular; exchanges through it once made
// such plans worse with every pass (V: 1.09 mm over the workspace after 4
// passes against 0.53 mm for 8 random poses). Every pass may only improve.
TEST(Planner, ExchangesImproveAPlanOfBarelyEnoughPoses) {
  const ArmModel& nominal = Seed().nominal;
  std::vector<PlanCandidate> points;
  for (const Eigen::VectorXd& q : RandomCandidates(nominal, 2000, 1)) points.push_back({q, ""});
  for (PlanCriterion criterion : {PlanCriterion::kD, PlanCriterion::kA, PlanCriterion::kV}) {
    double before = INFINITY;
    for (int passes : {0, 1, 2, 4, 16}) {
      PlanOptions options;
      options.num_poses = 8;
      options.criterion = criterion;
      options.max_exchange_passes = passes;
      std::string error;
      const auto plan = PlanPoses(nominal, points, options, &error);
      ASSERT_TRUE(plan) << error;
      ASSERT_EQ(plan->plan.stddev.size(), 23u);
      EXPECT_LE(plan->plan.criterion, before + 1e-9 * std::abs(before))
          << PlanCriterionName(criterion) << ", " << passes << " passes";
      before = plan->plan.criterion;
      if (passes == 4) {
        EXPECT_LT(plan->plan.point_rms_mm, 0.5 * plan->random.point_rms_mm)
            << PlanCriterionName(criterion);
      }
    }
  }
}

// The order to measure: each prefix of the plan ends with the pose whose
// removal from it raises the criterion least, as the criterion itself rates
// the prefix without each of its poses (seat terms included), for touches
// and for points. So the first k rows are a good plan of k, and a seat's
// first touch is not taken long before its second.
TEST(Planner, EachPrefixOfThePlanEndsWithItsLeastValuablePose) {
  const ArmModel& nominal = Seed().nominal;
  const auto seats = SeatsInReach(nominal, 3, 91);
  std::string error;
  const auto touches = SeatCandidates(nominal, seats, 150, 92, &error);
  ASSERT_TRUE(touches) << error;
  std::vector<PlanCandidate> points;
  for (const Eigen::VectorXd& q : RandomCandidates(nominal, 150, 93)) points.push_back({q, ""});
  const std::vector<PlanCandidate>* const kinds[] = {&*touches, &points};
  for (const std::vector<PlanCandidate>* candidates : kinds) {
    for (PlanCriterion criterion : {PlanCriterion::kD, PlanCriterion::kV}) {
      const bool seat_plan = candidates == kinds[0];
      SCOPED_TRACE(std::string(seat_plan ? "touches, " : "points, ") +
                   PlanCriterionName(criterion));
      PlanOptions options;
      options.criterion = criterion;
      options.num_poses = 30;
      options.num_workspace_poses = 200;
      options.use_model_prior = false;
      options.existing.num_joints = nominal.num_joints();
      if (seat_plan) options.existing.lengths = {BallBar(seats, "A", "B", 0.002)};
      const auto plan = PlanPoses(nominal, *candidates, options, &error);
      ASSERT_TRUE(plan && plan->plan.determined) << error;
      ASSERT_EQ(plan->prefix_point_rms_mm.size(), 30u);
      EXPECT_EQ(plan->prefix_point_rms_mm.back(), plan->plan.point_rms_mm);
      for (int k : {30, 27, 24}) {
        // The prediction of the first k rows without row r (−1: none), by a
        // plan of one pose with them as existing observations.
        auto without = [&](int r) -> std::optional<PlanPrediction> {
          PlanOptions rated = options;
          rated.num_poses = 1;
          rated.max_exchange_passes = 0;
          for (int i = 0; i < k; ++i) {
            if (i == r) continue;
            const PlanCandidate& c = (*candidates)[plan->poses[i]];
            if (seat_plan) {
              SeatTouch t;
              t.joints_rad = c.joints_rad;
              t.seat = c.seat;
              rated.existing.seat_touches.push_back(t);
            } else {
              ReferencePoint p;
              p.joints_rad = c.joints_rad;
              rated.existing.points.push_back(p);
            }
          }
          if (seat_plan) {  // (a length counts only between touched seats)
            std::set<std::string> touched;
            for (const SeatTouch& t : rated.existing.seat_touches) touched.insert(t.seat);
            if (!touched.count("A") || !touched.count("B")) rated.existing.lengths.clear();
          }
          const auto with = PlanPoses(nominal, *candidates, rated, &error);
          EXPECT_TRUE(with && with->existing) << error;
          if (!with || !with->existing) return std::nullopt;
          return with->existing;
        };
        // The plan's prefix prediction is the first k rows'.
        const auto first = without(-1);
        ASSERT_TRUE(first && first->determined);
        EXPECT_NEAR(plan->prefix_point_rms_mm[k - 1], first->point_rms_mm,
                    1e-9 * first->point_rms_mm);
        int least = -1;
        double lowest = INFINITY;
        for (int r = 0; r < k; ++r) {
          const auto prediction = without(r);
          const double value =
              prediction && prediction->determined ? prediction->criterion : INFINITY;
          if (value < lowest) {
            lowest = value;
            least = r;
          }
        }
        EXPECT_EQ(least, k - 1) << "prefix of " << k;
      }
    }
  }
}

// Realised: over 20 simulated arms (the nominal moved by up to 0.3 mm /
// 0.05°; theta1 and d1 kept, as touches cannot tell them from the seats'
// positions), an engineer holds the probe in each seat near each planned
// articulation (the true arm's inverse kinematics from it; the probe within
// σ = 0.05 mm of the seat centre), with the two ball-bar lengths: the
// workspace errors of calibrations from the 45 planned touches and from 45
// random ones.
TEST(Planner, CalibrationsFromPlannedTouchesHaveTheSmallerWorkspaceError) {
  const ArmModel& nominal = Seed().nominal;
  const auto seats = SeatsInReach(nominal, 3, 81);
  std::string error;
  const auto candidates = SeatCandidates(nominal, seats, 2000, 82, &error);
  ASSERT_TRUE(candidates) << error;
  PlanOptions options;
  options.num_poses = 45;
  for (const auto& [from, to] : {std::pair<std::string, std::string>{"A", "B"}, {"B", "C"}}) {
    options.existing.lengths.push_back(BallBar(seats, from, to, 0.001));
  }
  options.existing.num_joints = nominal.num_joints();
  const auto plan = PlanPoses(nominal, *candidates, options, &error);
  ASSERT_TRUE(plan && plan->plan.determined) << error;
  sim::Rng rng(83);
  std::vector<double> planned, random;
  for (int draw = 0; draw < 20; ++draw) {
    ArmModel truth = Perturbed(nominal, 0.3, 0.05, &rng);
    truth.links[0].theta = nominal.links[0].theta;
    truth.links[0].d = nominal.links[0].d;
    const std::vector<Eigen::VectorXd> validation = RandomCandidates(nominal, 300, 8000 + draw);
    // (A length counts only between touched seats: the plan warns of one
    // that it leaves out, and armcal_calibrate refuses it.)
    auto calibrate = [&](const std::vector<int>& poses) -> double {
      Observations data;
      data.num_joints = nominal.num_joints();
      std::set<std::string> touched;
      for (int c : poses) touched.insert((*candidates)[c].seat);
      for (const ArtifactLength& l : options.existing.lengths) {
        if (touched.count(l.from) && touched.count(l.to)) data.lengths.push_back(l);
      }
      for (int c : poses) {
        const PlanCandidate& planned_touch = (*candidates)[c];
        Eigen::Vector3d centre = seats.at(planned_touch.seat);
        for (int a = 0; a < 3; ++a) centre[a] += 0.05 * rng.Normal();
        const Eigen::VectorXd& near = planned_touch.joints_rad;
        const std::vector<double> start(near.begin(), near.end());
        // (Near a joint limit the true arm's articulation may lie beyond it:
        // then the one at the limit, to 1e-6 mm, as the bounded solve
        // converges only linearly along it; σ is 0.05 mm.)
        auto q = sim::SolveInverseKinematics(truth, centre, start);
        if (!q) {
          q = sim::SolveInverseKinematics(truth, centre, start, sim::JointLimitHandling::kBounds,
                                          1e-6);
        }
        if (!q) return INFINITY;
        SeatTouch t;
        t.seat = planned_touch.seat;
        t.joints_rad = Eigen::Map<const Eigen::VectorXd>(q->data(), q->size());
        data.seat_touches.push_back(t);
      }
      std::string why;
      const auto r = Calibrate(nominal, nominal, data, {}, &why);
      EXPECT_TRUE(r) << why;
      return r ? testing::WorkspaceError(r->model, truth, validation) : INFINITY;
    };
    std::vector<int> drawn(45);
    for (int& c : drawn) c = static_cast<int>(rng.Uniform() * 2000) % 2000;
    planned.push_back(calibrate(plan->poses));
    random.push_back(calibrate(drawn));
  }
  for (double x : planned) ASSERT_TRUE(std::isfinite(x)) << "a calibration failed";
  for (double x : random) ASSERT_TRUE(std::isfinite(x)) << "a calibration failed";
  using testing::RootMeanSquare;
  std::printf(
      "touches: workspace error of 20 calibrations, RMS (median): 45 planned %.4f (%.4f) mm, 45 "
      "random %.4f (%.4f) mm; predicted %.4f and %.4f mm\n",
      RootMeanSquare(planned), Median(planned), RootMeanSquare(random), Median(random),
      plan->plan.point_rms_mm, plan->random.point_rms_mm);
  EXPECT_LE(RootMeanSquare(planned), 0.9 * RootMeanSquare(random));
}

}  // namespace
}  // namespace armcal
