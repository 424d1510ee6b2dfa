#include "armcal/calib/calibrator.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <memory>
#include <set>

#include "../testing/calibration_results.h"
#include "../testing/independent_fk.h"
#include "../testing/seed_data.h"
#include "../testing/test_arms.h"
#include "armcal/calib/calibration_problem.h"
#include "armcal/eval/error_statistics.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_csv.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/sim/simulator.h"

namespace armcal {
namespace {

using testing::SourcePath;

using testing::Seed;
using testing::SeedData;

Observations Simulate(const ArmModel& truth, int poses, double noise, uint64_t seed) {
  return testing::SimulateObservations(truth, poses, noise, seed);
}

using testing::Find;

TEST(Calibrator, SeedArmRank23CouplingsAndStatuses) {
  std::string error;
  const auto result = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, {}, &error);
  ASSERT_TRUE(result) << error;
  const IdentifiabilityReport& id = result->identifiability;
  EXPECT_EQ(id.num_parameters, 25);
  EXPECT_EQ(id.rank, 23);
  EXPECT_EQ(id.structural_rank, 23);
  ASSERT_EQ(id.couplings.size(), 2u);
  const double l = result->model.probe.l;
  // {theta6, a6} and {alpha6, d6}, each with factor |l| (seed eq. 17).
  EXPECT_EQ(id.couplings[0].coupling.held, "theta6");
  EXPECT_EQ(id.couplings[0].coupling.partners, std::vector<std::string>{"a6"});
  EXPECT_NEAR(std::abs(id.couplings[0].coupling.coefficients[0]), l, 0.01 * l);
  EXPECT_EQ(id.couplings[1].coupling.held, "alpha6");
  EXPECT_EQ(id.couplings[1].coupling.partners, std::vector<std::string>{"d6"});
  EXPECT_NEAR(std::abs(id.couplings[1].coupling.coefficients[0]), l, 0.01 * l);
  EXPECT_EQ(id.couplings[0].kind, HoldReason::kStructural);
  EXPECT_NE(id.couplings[0].coupling.relation.find("mm/rad"), std::string::npos);
  EXPECT_EQ(Find(*result, "theta6").status, ParameterStatus::kFixedCoupled);
  EXPECT_EQ(Find(*result, "alpha6").status, ParameterStatus::kFixedCoupled);
  EXPECT_EQ(Find(*result, "a6").status, ParameterStatus::kEstimated);
  int estimated = 0;
  for (const ParameterEstimate& p : result->parameters) {
    estimated += p.status == ParameterStatus::kEstimated;
  }
  EXPECT_EQ(estimated, 23);
}

// The shipped dataset against the noise floor, an independent least-squares
// solution and Table 3 with standard errors computed here.
TEST(Calibrator, SeedDatasetMatchesIndependentLeastSquaresAndTable3) {
  const SeedData& s = Seed();
  std::string error;
  const auto result = Calibrate(s.nominal, s.nominal, s.ident, {}, &error);
  ASSERT_TRUE(result) << error;

  const double floor = 0.05 * std::sqrt(2.0 / kPi);  // E|N(0, σ²)|
  const double ours =
      ComputeErrorStatistics(PositionErrors(result->model, s.valid.points)).MeanAbsAveraged();
  const double nominal =
      ComputeErrorStatistics(PositionErrors(s.nominal, s.valid.points)).MeanAbsAveraged();
  EXPECT_LT(ours, 1.25 * floor);
  EXPECT_GT(nominal, 10.0 * ours);

  // Independent Gauss–Newton over the same 23 parameters (theta6 = index 20,
  // alpha6 = index 23 held).
  std::vector<int> free;
  for (int k = 0; k < 25; ++k) {
    if (k != 20 && k != 23) free.push_back(k);
  }
  const Eigen::VectorXd x = testing::GaussNewton(testing::Pack(s.nominal), s.ident.points, free);
  double independent = 0.0;
  for (int k = 0; k < 3; ++k) {
    double sum = 0.0;
    for (const ReferencePoint& p : s.valid.points) {
      sum += std::abs((testing::IndependentFk(x, p.joints_rad) - p.position_mm)[k]);
    }
    independent += sum / s.valid.points.size() / 3.0;
  }
  EXPECT_NEAR(ours, independent, 0.02 * independent);

  // Standard errors from finite differences: (JᵀJ)⁻¹ σ̂².
  const Eigen::MatrixXd j = testing::FiniteDifferenceJacobian(x, s.ident.points, free);
  const Eigen::VectorXd r = testing::Residuals(x, s.ident.points);
  const double sigma2 = r.squaredNorm() / (r.size() - free.size());
  const Eigen::MatrixXd cov = sigma2 * (j.transpose() * j).inverse();
  const Eigen::VectorXd truth = testing::Pack(s.table3);
  const Eigen::VectorXd estimate = testing::Pack(result->model);
  const std::vector<ParameterId> ids = KinematicParameters(6, false);
  for (size_t c = 0; c < free.size(); ++c) {
    const int k = free[c];
    const double se = std::sqrt(cov(c, c));
    // a6 and d6 are the identifiable combinations a6 ± l·θ6, d6 ∓ l·α6 of their
    // coupled sets: θ6 and α6 are held at the Table 3 values, so they compare
    // directly.
    EXPECT_LT(std::abs(estimate[k] - truth[k]), 5.0 * se)
        << ParameterName(ids.size() > size_t(k) ? ids[k] : ParameterId{ParameterKind::kProbeL, 0});
    // The reported standard error agrees with the finite-difference one.
    const ParameterEstimate& p = Find(*result, ParameterName(ids[k]));
    ASSERT_TRUE(p.stddev.has_value());
    const double reported = FromFileUnits(p.id.kind, *p.stddev);
    EXPECT_NEAR(reported, se, 0.02 * se) << p.name;
  }
}

TEST(Calibrator, RecoversPerturbedSevenJointArm) {
  const ArmModel nominal = testing::SevenJointArm();
  sim::Rng rng(77);
  const ArmModel truth = sim::PerturbModel(nominal, 0.5, 0.1, &rng);
  const Observations ident = Simulate(truth, 80, 0.0, 1);
  const Observations valid = Simulate(truth, 200, 0.0, 2);

  ArmModel far = truth;  // lengths 10 mm and angles 5° off the truth
  for (const ParameterId& id : KinematicParameters(7, false)) {
    const double sign = (id.joint + static_cast<int>(id.kind)) % 2 ? 1.0 : -1.0;
    const double offset = IsAngle(id.kind) ? DegToRad(5.0) : 10.0;
    SetParameter(&far, id, GetParameter(truth, id) + sign * offset);
  }
  for (const ArmModel* start : {&nominal, static_cast<const ArmModel*>(&far)}) {
    std::string error;
    const auto result = Calibrate(nominal, *start, ident, {}, &error);
    ASSERT_TRUE(result) << error;
    EXPECT_EQ(result->identifiability.rank, 27);
    EXPECT_LT(result->fit.rms_mm, 1e-6);
    const ErrorStatistics v = ComputeErrorStatistics(PositionErrors(result->model, valid.points));
    EXPECT_LT(v.max_3d, 1e-6);
    // Parameters outside the coupled sets are the truth's. (With a7 ≠ 0 the
    // theta7 set is {theta7, a7, l}: ∂p/∂θ7 = −l·∂p/∂a7 + a7·∂p/∂l.)
    std::set<std::string> coupled;
    for (const CouplingReport& c : result->identifiability.couplings) {
      coupled.insert(c.coupling.held);
      coupled.insert(c.coupling.partners.begin(), c.coupling.partners.end());
    }
    EXPECT_TRUE(coupled.count("l"));
    for (const ParameterEstimate& p : result->parameters) {
      if (coupled.count(p.name) || p.status != ParameterStatus::kEstimated) continue;
      const double tolerance = IsAngle(p.id.kind) ? 1e-6 : 1e-6;
      EXPECT_NEAR(p.estimate, ToFileUnits(p.id.kind, GetParameter(truth, p.id)), tolerance)
          << p.name << (start == &far ? " (far start)" : " (nominal start)");
    }
  }
}

// The structural analysis uses max(num_generic_poses, 4p) random poses; the
// default count must already show the generic structure: eight times as many
// poses, drawn from another seed, change no decision and no coupling.
TEST(Calibrator, StructuralAnalysisDoesNotDependOnTheGenericPoses) {
  struct Case {
    std::string name;
    ArmModel nominal;
    Observations data;
    bool base_frame;
  };
  std::vector<Case> cases;
  cases.push_back({"seed arm", Seed().nominal, Seed().ident, false});
  cases.push_back({"seven joints", testing::SevenJointArm(),
                   Simulate(testing::SevenJointArm(), 80, 0.01, 5), false});
  sim::Rng rng(91);
  for (int joints : {4, 6}) {
    const ArmModel arm = testing::RandomArm(joints, &rng);
    cases.push_back({"random " + std::to_string(joints), arm, Simulate(arm, 60, 0.01, 6), false});
  }
  sim::SimulationOptions framed;
  framed.num_poses = 60;
  framed.seed = 9;
  framed.instrument_frame = true;
  framed.frame_rotation_deg = {10, -20, 75};
  framed.frame_translation_mm = {1500, -800, 200};
  cases.push_back({"instrument frame", Seed().nominal,
                   testing::SimulateObservations(Seed().table3, framed), true});
  for (const Case& c : cases) {
    CalibrationOptions defaults;
    defaults.estimate_base_frame = c.base_frame;
    CalibrationOptions many = defaults;
    many.num_generic_poses = 8 * defaults.num_generic_poses;
    many.generic_seed = defaults.generic_seed + 12345;
    std::string error;
    const auto a = Calibrate(c.nominal, c.nominal, c.data, defaults, &error);
    ASSERT_TRUE(a) << c.name << ": " << error;
    const auto b = Calibrate(c.nominal, c.nominal, c.data, many, &error);
    ASSERT_TRUE(b) << c.name << ": " << error;
    const IdentifiabilityReport& ia = a->identifiability;
    const IdentifiabilityReport& ib = b->identifiability;
    EXPECT_EQ(ia.structural_rank, ib.structural_rank) << c.name;
    EXPECT_EQ(ia.rank, ib.rank) << c.name;
    ASSERT_EQ(a->parameters.size(), b->parameters.size()) << c.name;
    for (size_t k = 0; k < a->parameters.size(); ++k) {
      EXPECT_EQ(a->parameters[k].status, b->parameters[k].status)
          << c.name << ": " << a->parameters[k].name;
      EXPECT_NEAR(a->parameters[k].estimate, b->parameters[k].estimate,
                  1e-9 * (1.0 + std::abs(a->parameters[k].estimate)))
          << c.name << ": " << a->parameters[k].name;
    }
    ASSERT_EQ(ia.couplings.size(), ib.couplings.size()) << c.name;
    EXPECT_GT(ia.couplings.size(), 0u) << c.name;
    for (size_t k = 0; k < ia.couplings.size(); ++k) {
      const Coupling& ca = ia.couplings[k].coupling;
      const Coupling& cb = ib.couplings[k].coupling;
      EXPECT_EQ(ca.held, cb.held) << c.name;
      EXPECT_EQ(ca.partners, cb.partners) << c.name << ": " << ca.held;
      ASSERT_EQ(ca.coefficients.size(), cb.coefficients.size()) << c.name << ": " << ca.held;
      for (size_t j = 0; j < ca.coefficients.size(); ++j) {
        EXPECT_NEAR(ca.coefficients[j], cb.coefficients[j],
                    1e-6 * (1.0 + std::abs(ca.coefficients[j])))
            << c.name << ": " << ca.held;
      }
    }
  }
}

TEST(Calibrator, NinePosesRunFivePosesAreInsufficient) {
  const SeedData& s = Seed();
  Observations nine = s.ident;
  nine.points.resize(9);
  std::string error;
  const auto result = Calibrate(s.nominal, s.nominal, nine, {}, &error);
  ASSERT_TRUE(result) << error;
  EXPECT_EQ(result->identifiability.num_free, 23);

  Observations five = s.ident;
  five.points.resize(5);
  EXPECT_FALSE(Calibrate(s.nominal, s.nominal, five, {}, &error));
  EXPECT_NE(error.find("rank 15 of the 23"), std::string::npos) << error;
  EXPECT_NE(error.find("15 equations for 23"), std::string::npos) << error;
  EXPECT_NE(error.find("not excited: "), std::string::npos) << error;

  CalibrationOptions hold;
  hold.hold_unexcited = true;
  const auto held = Calibrate(s.nominal, s.nominal, five, hold, &error);
  ASSERT_TRUE(held) << error;
  EXPECT_EQ(held->identifiability.num_free, 15);
  EXPECT_EQ(held->identifiability.unexcited.size(), 8u);
}

// σ stated 1e12 apart leave the loose rows none of the rank: the message
// names the weights, not the poses, as the cause. σ 1e4 apart are solved.
TEST(Calibrator, WeightsThatHideThePosesAreNamed) {
  const SeedData& s = Seed();
  Observations data = s.ident;
  for (size_t k = 0; k < data.points.size(); ++k) {
    data.points[k].sigma_mm.setConstant(k < 3 ? 1e-6 : 1e6);
    data.points[k].has_sigma = true;
  }
  std::string error;
  EXPECT_FALSE(Calibrate(s.nominal, s.nominal, data, {}, &error));
  EXPECT_NE(error.find("rank 9 of the 23"), std::string::npos) << error;
  EXPECT_NE(error.find("not determined: "), std::string::npos) << error;
  EXPECT_NE(error.find("weighted alike, the same poses determine all 23: the rows' σ span "
                       "1e-06 to 1e+06 mm"),
            std::string::npos)
      << error;
  EXPECT_NE(error.find("Check the σ the rows state"), std::string::npos) << error;
  EXPECT_EQ(error.find("not excited"), std::string::npos) << error;

  // Five poses determine 15 weighted alike: too few poses as well.
  Observations five = data;
  five.points.resize(5);
  EXPECT_FALSE(Calibrate(s.nominal, s.nominal, five, {}, &error));
  EXPECT_NE(error.find("weighted alike, the same poses determine 15 of the 23"), std::string::npos)
      << error;
  EXPECT_NE(error.find("Check the σ the rows state and add poses that move every joint"),
            std::string::npos)
      << error;

  for (size_t k = 0; k < data.points.size(); ++k) {
    data.points[k].sigma_mm.setConstant(k % 2 ? 0.01 : 100.0);
  }
  const auto solved = Calibrate(s.nominal, s.nominal, data, {}, &error);
  ASSERT_TRUE(solved) << error;
  EXPECT_EQ(solved->identifiability.rank, 23);
}

// A library caller's joint reading beyond the readers' bound is refused
// before it reaches Ceres: at 1e300 deg sin and cos are noise.
TEST(Calibrator, RefusesAJointReadingBeyondTheAngleBound) {
  const SeedData& s = Seed();
  Observations data = s.ident;
  data.points[4].joints_rad[2] = DegToRad(1e300);
  std::string error;
  EXPECT_FALSE(Calibrate(s.nominal, s.nominal, data, {}, &error));
  EXPECT_NE(error.find("a joint reading not within ±1e6 deg"), std::string::npos) << error;
  data.points[4].joints_rad[2] = DegToRad(-1e6);  // the bound itself is taken
  EXPECT_TRUE(Calibrate(s.nominal, s.nominal, data, {}, &error)) << error;
}

// A library caller's models are checked before Ceres sees them: a nominal
// model with a NaN (the prior's centre and the report's "nominal") made the
// solver fail with its own words and log to stderr.
TEST(Calibrator, RefusesAnInvalidModelBeforeTheSolve) {
  const SeedData& s = Seed();
  ArmModel broken = s.nominal;
  broken.links[0].d = std::nan("");
  std::string error;
  EXPECT_FALSE(Calibrate(broken, s.nominal, s.ident, {}, &error));
  EXPECT_EQ(error.rfind("nominal model: ", 0), 0u) << error;
  EXPECT_FALSE(Calibrate(s.nominal, broken, s.ident, {}, &error));
  EXPECT_EQ(error.rfind("initial model: ", 0), 0u) << error;
}

// The solution must be a model a file holds, or the calibrated model would
// not load again: one joint at 999,000 mm with the probe 1,000 mm below,
// and points 999,900 mm up. l is coupled with d1 and held, so d1 goes to
// 1,000,900 mm, beyond the ±1e6 mm every reader takes.
TEST(Calibrator, RefusesASolutionNoModelFileHolds) {
  ArmModel arm;
  arm.links.resize(1);
  arm.links[0].d = 999000.0;
  arm.links[0].a = 100.0;
  arm.probe.l = -1000.0;
  Observations data;
  data.num_joints = 1;
  for (int i = 0; i < 20; ++i) {
    ReferencePoint p;
    const double q = -3.0 + 0.3 * i;
    p.joints_rad = Eigen::VectorXd::Constant(1, q);
    p.position_mm = {100.0 * std::cos(q), 100.0 * std::sin(q), 999900.0 + 0.01 * std::sin(7.0 * i)};
    p.sigma_mm.setConstant(0.01);
    data.points.push_back(p);
  }
  std::string error;
  EXPECT_FALSE(Calibrate(arm, arm, data, {}, &error));
  EXPECT_EQ(error.rfind("the solution is no arm a model file can hold (link 1 has a d or a not "
                        "within ±1e6 mm (a kilometre))",
                        0),
            0u)
      << error;
  // 1,000 mm lower, the same data calibrate (d1 = 998,900 + 1,000 = 999,900 mm).
  for (ReferencePoint& p : data.points) p.position_mm.z() -= 1000.0;
  EXPECT_TRUE(Calibrate(arm, arm, data, {}, &error)) << error;
}

// Stopping at the iteration limit is said in words, not only in
// solver.termination.
TEST(Calibrator, WarnsWhenTheSolverStopsAtTheIterationLimit) {
  const SeedData& s = Seed();
  std::string error;
  const auto converged = Calibrate(s.nominal, s.nominal, s.ident, {}, &error);
  ASSERT_TRUE(converged) << error;
  auto stopped_early = [](const CalibrationResult& r) {
    return std::any_of(r.warnings.begin(), r.warnings.end(), [](const std::string& w) {
      return w.find("the solver stopped at --max_iterations=") != std::string::npos;
    });
  };
  EXPECT_FALSE(stopped_early(*converged));
  CalibrationOptions options;
  options.solver.max_num_iterations = 2;
  const auto result = Calibrate(s.nominal, s.nominal, s.ident, options, &error);
  ASSERT_TRUE(result) << error;
  EXPECT_EQ(result->summary.passes.back().termination, "NO_CONVERGENCE");
  EXPECT_TRUE(stopped_early(*result));
}

// At the time limit the warning names that limit, not the iterations.
TEST(Calibrator, WarnsWhenTheSolverStopsAtTheTimeLimit) {
  const SeedData& s = Seed();
  CalibrationOptions options;
  options.solver.max_solver_time_in_seconds = 0.0;
  std::string error;
  const auto result = Calibrate(s.nominal, s.nominal, s.ident, options, &error);
  ASSERT_TRUE(result) << error;
  EXPECT_EQ(result->summary.passes.back().termination, "NO_CONVERGENCE");
  EXPECT_TRUE(std::any_of(result->warnings.begin(), result->warnings.end(), [](const auto& w) {
    return w.find(
               "the solver stopped at its time limit "
               "(solver.max_solver_time_in_seconds = 0 s)") != std::string::npos;
  }));
}

// Solver options that ceres::Solver::Options::IsValid takes but on which
// Ceres 2.1 aborts the process (CHECK, LOG(FATAL)) or dereferences null:
// each is refused before any solve.
TEST(Calibrator, RefusesSolverOptionsCeresWouldAbortOn) {
  const SeedData& s = Seed();
  std::vector<std::pair<std::function<void(ceres::Solver::Options*)>, std::string>> cases = {
      {[](ceres::Solver::Options* o) {
         o->linear_solver_type = ceres::CGNR;
         o->preconditioner_type = ceres::SCHUR_JACOBI;
       },
       "CGNR takes the IDENTITY or JACOBI preconditioner, got SCHUR_JACOBI"},
      {[](ceres::Solver::Options* o) {
         o->linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
         o->sparse_linear_algebra_library_type = ceres::SUITE_SPARSE;
         o->use_mixed_precision_solves = true;
       },
       "use_mixed_precision_solves with SPARSE_NORMAL_CHOLESKY needs"},
      {[](ceres::Solver::Options* o) {
         o->linear_solver_ordering = std::make_shared<ceres::ParameterBlockOrdering>();
       },
       "linear_solver_ordering and inner_iteration_ordering must be unset"},
      {[](ceres::Solver::Options* o) {
         o->inner_iteration_ordering = std::make_shared<ceres::ParameterBlockOrdering>();
       },
       "linear_solver_ordering and inner_iteration_ordering must be unset"},
      {[](ceres::Solver::Options* o) { o->callbacks.push_back(nullptr); },
       "callbacks holds a null pointer"},
  };
  for (const auto& [set, message] : cases) {
    CalibrationOptions options;
    options.dense_qr_max_residuals = 0;  // the solver as set
    set(&options.solver);
    std::string why;
    EXPECT_FALSE(options.IsValid(&why)) << message;
    EXPECT_NE(why.find("solver options: " + message), std::string::npos) << why;
    EXPECT_FALSE(Calibrate(s.nominal, s.nominal, s.ident, options, &why)) << message;
  }
  // The same solvers with what they take still calibrate.
  CalibrationOptions cgnr;
  cgnr.dense_qr_max_residuals = 0;
  cgnr.solver.linear_solver_type = ceres::CGNR;
  cgnr.solver.preconditioner_type = ceres::JACOBI;
  std::string error;
  EXPECT_TRUE(Calibrate(s.nominal, s.nominal, s.ident, cgnr, &error)) << error;
  CalibrationOptions mixed;
  mixed.dense_qr_max_residuals = 0;
  mixed.solver.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  mixed.solver.sparse_linear_algebra_library_type = ceres::EIGEN_SPARSE;
  mixed.solver.use_mixed_precision_solves = true;
  EXPECT_TRUE(Calibrate(s.nominal, s.nominal, s.ident, mixed, &error)) << error;
}

TEST(Calibrator, FrozenJointIsNamed) {
  const SeedData& s = Seed();
  Observations frozen = s.ident;
  // A multi-turn encoder: 10° and 370° are one articulation.
  for (size_t k = 0; k < frozen.points.size(); ++k) {
    frozen.points[k].joints_rad[3] = DegToRad(k % 2 ? 370.0 : 10.0);
  }
  for (ReferencePoint& p : frozen.points) {
    p.position_mm = ProbePosition(s.table3, p.joints_rad.data());
  }
  std::string error;
  EXPECT_FALSE(Calibrate(s.nominal, s.nominal, frozen, {}, &error));
  EXPECT_NE(error.find("joint 4 barely moved (range 0 deg)"), std::string::npos) << error;
  // Across ±180°: 179.9°, −179.8°, 179.7° span 0.5°, though the readings
  // differ by nearly 360°.
  Observations across = frozen;
  const double across_deg[] = {179.9, -179.8, 179.7};
  for (size_t k = 0; k < across.points.size(); ++k) {
    across.points[k].joints_rad[3] = DegToRad(across_deg[k % 3]);
    across.points[k].position_mm = ProbePosition(s.table3, across.points[k].joints_rad.data());
  }
  const auto moved_little = Calibrate(s.nominal, s.nominal, across, {}, &error);
  ASSERT_TRUE(moved_little) << error;  // noise-free: half a degree determines them
  const std::vector<std::string>& warnings = moved_little->warnings;
  EXPECT_TRUE(std::any_of(warnings.begin(), warnings.end(), [](const std::string& w) {
    return w.find("joint 4 barely moved (range 0.5 deg)") != std::string::npos;
  }));
  CalibrationOptions hold;
  hold.hold_unexcited = true;
  const auto result = Calibrate(s.nominal, s.nominal, frozen, hold, &error);
  ASSERT_TRUE(result) << error;
  EXPECT_FALSE(result->identifiability.unexcited.empty());
  EXPECT_LT(result->fit.rms_mm, 1e-6);
}

// The data analysis stops at the first chunks of poses that determine every
// parameter; a joint that moves only in later poses is still seen.
TEST(Calibrator, AJointThatMovesOnlyInLaterPosesCounts) {
  const SeedData& s = Seed();
  Observations data =
      Simulate(s.table3, CalibrationProblem::kResidualBlocksPerChunk + 300, 0.01, 3);
  for (size_t k = 0; k < CalibrationProblem::kResidualBlocksPerChunk; ++k) {
    data.points[k].joints_rad[3] = 0.4;
    data.points[k].position_mm = ProbePosition(s.table3, data.points[k].joints_rad.data());
  }
  std::string error;
  const auto r = Calibrate(s.nominal, s.nominal, data, {}, &error);
  ASSERT_TRUE(r) << error;
  EXPECT_TRUE(r->identifiability.unexcited.empty());
  EXPECT_EQ(r->identifiability.rank, 23);
  data.points.resize(CalibrationProblem::kResidualBlocksPerChunk);
  EXPECT_FALSE(Calibrate(s.nominal, s.nominal, data, {}, &error));
  EXPECT_NE(error.find("not excited"), std::string::npos) << error;
}

TEST(Calibrator, UserChoices) {
  const SeedData& s = Seed();
  std::string error;
  CalibrationOptions options;
  options.fix = {"theta9"};
  EXPECT_FALSE(Calibrate(s.nominal, s.nominal, s.ident, options, &error));
  EXPECT_NE(error.find("--fix: unknown parameter \"theta9\""), std::string::npos) << error;
  options.fix = {"l", "l"};
  EXPECT_FALSE(Calibrate(s.nominal, s.nominal, s.ident, options, &error));
  EXPECT_NE(error.find("named twice"), std::string::npos) << error;
  options.fix = {"l"};
  options.free = {"l"};
  EXPECT_FALSE(Calibrate(s.nominal, s.nominal, s.ident, options, &error));
  EXPECT_NE(error.find("both name \"l\""), std::string::npos) << error;

  // Freeing both members of a coupled set is refused with the relation.
  options = {};
  options.free = {"theta6", "a6"};
  EXPECT_FALSE(Calibrate(s.nominal, s.nominal, s.ident, options, &error));
  EXPECT_NE(error.find("a6 cannot be free"), std::string::npos) << error;
  EXPECT_NE(error.find("Δtheta6 = "), std::string::npos) << error;

  // --free picks the other member; --fix replaces the automatic choice.
  options = {};
  options.free = {"theta6"};
  options.fix = {"d6"};
  auto result = Calibrate(s.nominal, s.nominal, s.ident, options, &error);
  ASSERT_TRUE(result) << error;
  EXPECT_EQ(Find(*result, "theta6").status, ParameterStatus::kEstimated);
  EXPECT_EQ(Find(*result, "a6").status, ParameterStatus::kFixedCoupled);
  EXPECT_EQ(Find(*result, "d6").status, ParameterStatus::kFixedUser);
  EXPECT_EQ(Find(*result, "alpha6").status, ParameterStatus::kEstimated);
  EXPECT_EQ(result->identifiability.num_free, 23);
  // The user's hold is reported as the coupling it resolves.
  bool user_coupling = false;
  for (const CouplingReport& c : result->identifiability.couplings) {
    user_coupling |= c.kind == HoldReason::kUser && c.coupling.held == "d6";
  }
  EXPECT_TRUE(user_coupling);

  // Freed probe offsets become parameters; the tip offset and l then couple
  // with the last link, and the mask resolves that automatically.
  options = {};
  options.free = {"probe_x", "probe_y"};
  result = Calibrate(s.nominal, s.nominal, s.ident, options, &error);
  ASSERT_TRUE(result) << error;
  EXPECT_EQ(result->identifiability.num_parameters, 27);
  EXPECT_EQ(Find(*result, "probe_x").status, ParameterStatus::kEstimated);
}

TEST(Calibrator, ModelFixedListIsHonoured) {
  const SeedData& s = Seed();
  ArmModel nominal = s.nominal;
  nominal.fixed = {"l"};
  std::string error;
  const auto result = Calibrate(nominal, nominal, s.ident, {}, &error);
  ASSERT_TRUE(result) << error;
  EXPECT_EQ(Find(*result, "l").status, ParameterStatus::kFixedUser);
  EXPECT_DOUBLE_EQ(Find(*result, "l").estimate, 98.0);
  EXPECT_EQ(result->model.fixed, std::vector<std::string>{"l"});
}

TEST(Calibrator, WeaklyDeterminedParametersAreNamed) {
  // Joint 4 within ±3°: the twists of axes 3 and 4 (alpha3, alpha4) are
  // separated only by that arc, so the data fix their combination far
  // better than either (σ about 270 times their σ alone); well-spread poses
  // stay near 10 on this arm.
  const SeedData& s = Seed();
  ArmModel narrow = s.table3;
  narrow.joint_limits = s.nominal.joint_limits;
  narrow.joint_limits[3] = {DegToRad(-3.0), DegToRad(3.0)};
  const Observations data = Simulate(narrow, 50, 0.05, 7);
  CalibrationOptions strict;
  strict.sigma_inflation_limit = 100.0;
  std::string error;
  const auto spread = Calibrate(s.nominal, s.nominal, s.ident, strict, &error);
  const auto weak = Calibrate(s.nominal, s.nominal, data, strict, &error);
  const auto lenient = Calibrate(s.nominal, s.nominal, data, {}, &error);
  ASSERT_TRUE(spread && weak && lenient) << error;
  EXPECT_TRUE(spread->identifiability.weakly_determined.empty());
  EXPECT_TRUE(lenient->identifiability.weakly_determined.empty());
  const std::vector<std::string>& named = weak->identifiability.weakly_determined;
  ASSERT_GE(named.size(), 2u);
  EXPECT_EQ(std::set<std::string>(named.begin(), named.begin() + 2),
            (std::set<std::string>{"alpha3", "alpha4"}));
  double largest_spread = 0.0;
  for (const ParameterEstimate& p : spread->parameters) {
    if (p.sigma_inflation) largest_spread = std::max(largest_spread, *p.sigma_inflation);
  }
  EXPECT_LT(largest_spread, 20.0);
  const double alpha4 = *Find(*weak, "alpha4").sigma_inflation;
  EXPECT_GT(alpha4, 100.0);
  EXPECT_LT(alpha4, 1000.0);
  for (const std::string& name : named) {
    EXPECT_GT(*Find(*weak, name).sigma_inflation, 100.0) << name;
  }
  const std::vector<std::string>& warnings = weak->warnings;
  const auto warning = std::find_if(warnings.begin(), warnings.end(), [](const std::string& w) {
    return w.rfind("weakly determined: alpha", 0) == 0;
  });
  ASSERT_NE(warning, warnings.end());
  EXPECT_NE(warning->find(" deg"), std::string::npos) << *warning;
  // Priors bound every parameter (and have their own warning).
  CalibrationOptions with_priors = strict;
  with_priors.prior_length_mm = 0.5;
  with_priors.prior_angle_rad = DegToRad(0.1);
  const auto map = Calibrate(s.nominal, s.nominal, data, with_priors, &error);
  ASSERT_TRUE(map) << error;
  EXPECT_TRUE(map->identifiability.weakly_determined.empty());
  strict.sigma_inflation_limit = -1.0;
  EXPECT_FALSE(Calibrate(s.nominal, s.nominal, data, strict, &error));
  EXPECT_NE(error.find("sigma_inflation_limit"), std::string::npos) << error;
}

// Corrections far beyond manufacturing tolerances are named: here a true
// arm 20 mm longer in d3 and 8° off in theta2 (found, and named, d3 first:
// 2 times its limit against 1.6), and the poses of another arm's
// file, joints 2 and 3 swapped (a fit of 248 mm RMS that converges).
TEST(Calibrator, LargeCorrectionsAreNamed) {
  const SeedData& s = Seed();
  ArmModel far = s.table3;
  far.links[2].d += 20.0;
  far.links[1].theta += DegToRad(8.0);
  const Observations data = Simulate(far, 50, 0.05, 11);
  std::string error;
  const auto close = Calibrate(s.nominal, s.nominal, s.ident, {}, &error);
  const auto found = Calibrate(s.nominal, s.nominal, data, {}, &error);
  ASSERT_TRUE(close && found) << error;
  EXPECT_TRUE(close->large_corrections.empty());
  EXPECT_EQ(found->large_corrections, (std::vector<std::string>{"d3", "theta2"}));
  EXPECT_NEAR(Find(*found, "d3").estimate, far.links[2].d, 0.05);
  const auto warning =
      std::find_if(found->warnings.begin(), found->warnings.end(),
                   [](const std::string& w) { return w.rfind("large corrections: d3 ", 0) == 0; });
  ASSERT_NE(warning, found->warnings.end());
  EXPECT_NE(warning->find("theta2 0.000 → 8.0"), std::string::npos) << *warning;
  // The limits are options; 0 turns a check off.
  CalibrationOptions lenient;
  lenient.large_correction_mm = 25.0;
  const auto angles_only = Calibrate(s.nominal, s.nominal, data, lenient, &error);
  lenient.large_correction_deg = 0.0;
  const auto neither = Calibrate(s.nominal, s.nominal, data, lenient, &error);
  ASSERT_TRUE(angles_only && neither) << error;
  EXPECT_EQ(angles_only->large_corrections, std::vector<std::string>{"theta2"});
  EXPECT_TRUE(neither->large_corrections.empty());
  Observations swapped = s.ident;
  for (ReferencePoint& p : swapped.points) std::swap(p.joints_rad[1], p.joints_rad[2]);
  const auto wrong = Calibrate(s.nominal, s.nominal, swapped, {}, &error);
  ASSERT_TRUE(wrong) << error;
  EXPECT_GE(wrong->large_corrections.size(), 3u);
  // A twist of 180° calibrated to -179.95° moved by 0.05°, not 360° less.
  ArmModel flipped = s.nominal;
  flipped.links[1].alpha = DegToRad(180.0);
  ArmModel flipped_truth = flipped;
  flipped_truth.links[1].alpha = DegToRad(180.05);
  const auto across =
      Calibrate(flipped, flipped, Simulate(flipped_truth, 50, 0.05, 12), {}, &error);
  ASSERT_TRUE(across) << error;
  EXPECT_NEAR(Find(*across, "alpha2").estimate, -179.95, 0.01);
  EXPECT_TRUE(across->large_corrections.empty());
  // A steep coupling: axis 3 of this arm (from a sweep of random arms) is
  // 1.2° from the probe's line, so d3 and l move 9118 mm per radian of the
  // held alpha3; its 0.083° error moves them by 13 mm, and says nothing
  // about the arm.
  ArmModel steep;
  steep.links = {{DegToRad(125.07), 249.98, 0.0, 0.0},
                 {DegToRad(128.265), -732.822, 0.0, DegToRad(90.0)},
                 {DegToRad(-45.513), 0.0, 0.0, DegToRad(1.209)}};
  steep.probe = {-2.39, 0.0, 206.401};
  steep.joint_limits = {{DegToRad(-145.96), DegToRad(147.14)},
                        {DegToRad(-152.41), DegToRad(-126.9)},
                        {DegToRad(-52.74), DegToRad(109.69)}};
  ArmModel steep_truth = steep;
  steep_truth.links[2].alpha = DegToRad(1.126);
  const auto absorbed = Calibrate(steep, steep, Simulate(steep_truth, 300, 0.02, 13), {}, &error);
  ASSERT_TRUE(absorbed) << error;
  EXPECT_EQ(Find(*absorbed, "alpha3").status, ParameterStatus::kFixedCoupled);
  EXPECT_GT(std::abs(Find(*absorbed, "d3").estimate), 10.0);
  EXPECT_TRUE(absorbed->large_corrections.empty());
  lenient.large_correction_mm = -1.0;
  EXPECT_FALSE(Calibrate(s.nominal, s.nominal, data, lenient, &error));
  EXPECT_NE(error.find("large_correction_mm"), std::string::npos) << error;
}

// A library caller's data with more seats than a calibration takes: one
// line, before any work (the pose reader says the same with a location).
TEST(Calibrator, MoreSeatsThanACalibrationTakesAreRefused) {
  const SeedData& s = Seed();
  Observations data = s.ident;
  for (int k = 0; k <= kMaxSeats; ++k) {
    SeatTouch touch;
    touch.joints_rad = s.ident.points[k % s.ident.points.size()].joints_rad;
    touch.seat = "S" + std::to_string(k);
    data.seat_touches.push_back(touch);
  }
  std::string error;
  EXPECT_FALSE(Calibrate(s.nominal, s.nominal, data, {}, &error));
  EXPECT_EQ(error.rfind("201 seats: a calibration takes at most 200", 0), 0u) << error;
}

// The Wald test of the starting model holds its level: calibrating from the
// truth, p values spread over [0, 1] (5 % below 0.05 in expectation), with σ
// estimated (F) and known (χ²); from the nominal the data contradict it.
TEST(Calibrator, WaldTestOfTheStartHoldsItsLevel) {
  const ArmModel& truth = Seed().table3;
  for (const bool known : {false, true}) {
    SCOPED_TRACE(known ? "noise known" : "noise estimated");
    CalibrationOptions options;
    if (known) options.noise_mm = 0.05;
    const int draws = 40;
    int below = 0, warned = 0;
    double sum = 0.0;
    for (int k = 0; k < draws; ++k) {
      std::string error;
      const auto result =
          Calibrate(truth, truth, Simulate(truth, 50, 0.05, 700 + k), options, &error);
      ASSERT_TRUE(result) << error;
      ASSERT_TRUE(result->fit.start_tested);
      EXPECT_EQ(result->fit.start_dof_arm, 23);
      // m − p = 127, less 3 per pose listed as an outlier.
      EXPECT_NEAR(result->fit.start_dof_residual, known ? 0.0 : 124.0, known ? 0.0 : 3.0);
      const double p = result->fit.start_p_value;
      below += p < 0.05;
      sum += p;
      EXPECT_EQ(result->fit.start_contradicted, p <= 0.05);
      for (const std::string& w : result->warnings) {
        warned += w.rfind("the data do not show the starting model to be wrong", 0) == 0;
      }
    }
    std::printf("start test (%s): %d of %d p values below 0.05, mean %.3f\n", known ? "chi2" : "F",
                below, draws, sum / draws);
    EXPECT_LE(below, 6);  // binomial(40, 0.05): P(> 6) < 0.5 %
    EXPECT_NEAR(sum / draws, 0.5, 0.12);
    EXPECT_EQ(warned, draws - below);
  }
  std::string error;
  const auto from_nominal = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, {}, &error);
  ASSERT_TRUE(from_nominal) << error;
  EXPECT_LT(from_nominal->fit.start_p_value, 1e-100);
  EXPECT_TRUE(from_nominal->fit.start_contradicted);
  // Priors pull the estimates towards the start: no test.
  CalibrationOptions priors;
  priors.prior_length_mm = 0.3;
  priors.prior_angle_rad = DegToRad(0.05);
  const auto with_priors = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, priors, &error);
  ASSERT_TRUE(with_priors) << error;
  EXPECT_FALSE(with_priors->fit.start_tested);
  CalibrationOptions bad;
  bad.start_test_alpha = 0.0;
  std::string why;
  EXPECT_FALSE(bad.IsValid(&why));
  EXPECT_NE(why.find("start_test_alpha must be in (0, 1)"), std::string::npos) << why;
}

TEST(Calibrator, SigmaColumnsWeightTheRows) {
  // Halving every σ doubles the whitened residuals: same estimate, variance
  // factor ×4, same reported standard errors (they are rescaled by it).
  const SeedData& s = Seed();
  Observations weighted = s.ident;
  for (ReferencePoint& p : weighted.points) {
    p.sigma_mm.setConstant(0.5);
    p.has_sigma = true;
  }
  std::string error;
  const auto plain = Calibrate(s.nominal, s.nominal, s.ident, {}, &error);
  const auto w = Calibrate(s.nominal, s.nominal, weighted, {}, &error);
  ASSERT_TRUE(plain && w) << error;
  EXPECT_NEAR(w->fit.variance_factor, 4.0 * plain->fit.variance_factor,
              1e-6 * plain->fit.variance_factor);
  EXPECT_NEAR(Find(*w, "d3").estimate, Find(*plain, "d3").estimate, 1e-9);
  EXPECT_NEAR(*Find(*w, "d3").stddev, *Find(*plain, "d3").stddev, 1e-9);
}

}  // namespace
}  // namespace armcal
