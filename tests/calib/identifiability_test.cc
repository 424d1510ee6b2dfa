#include "armcal/calib/identifiability.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <cmath>
#include <stdexcept>

#include "../testing/test_arms.h"
#include "armcal/calib/calibration_problem.h"
#include "armcal/io/model_io.h"
#include "armcal/kinematics/forward_kinematics.h"

namespace armcal {
namespace {

Observations RandomPoses(const ArmModel& arm, int count, uint64_t seed) {
  sim::Rng rng(seed);
  Observations data;
  data.num_joints = arm.num_joints();
  for (int i = 0; i < count; ++i) {
    ReferencePoint p;
    p.joints_rad.resize(arm.num_joints());
    for (int j = 0; j < arm.num_joints(); ++j) {
      p.joints_rad[j] = rng.Uniform(arm.LimitOf(j).min, arm.LimitOf(j).max);
    }
    p.position_mm = ProbePosition(arm, p.joints_rad.data());
    data.points.push_back(p);
  }
  return data;
}

// People read seat partners by seat; report.json's relation keeps each term.
TEST(Identifiability, ReadableRelationNamesSeatsNotTheirCoordinates) {
  Coupling c;
  c.held = "theta2";
  auto add = [&](const std::string& partner, double coefficient, const std::string& unit) {
    c.partners.push_back(partner);
    c.coefficients.push_back(coefficient);
    c.units.push_back(unit);
  };
  add("d3", 319.14, "mm/rad");
  add("seat_plate_1_x", 2.5, "mm/rad");
  add("seat_plate_1_z", -1.0, "mm/rad");
  add("seat_B_y", 4.0, "mm/rad");
  c.relation = "(every term)";
  EXPECT_EQ(ReadableRelation(c),
            "Δd3 = 319.14 mm/rad · Δtheta2; Δtheta2 also moves the positions of seats plate_1, B "
            "(report.json has each term)");
  Coupling seats_only;
  seats_only.held = "d1";
  for (int k = 0; k < 11; ++k) {
    for (const char* axis : {"_x", "_z"}) {
      seats_only.partners.push_back("seat_S" + std::to_string(k) + axis);
      seats_only.coefficients.push_back(1.0);
      seats_only.units.push_back("");
    }
  }
  EXPECT_EQ(ReadableRelation(seats_only),
            "Δd1 moves the positions of seats S0, S1, S2, S3, S4, S5, S6, S7 and 3 more "
            "(report.json has each term)");
  seats_only.partners.resize(1);
  EXPECT_EQ(ReadableRelation(seats_only),
            "Δd1 moves the position of seat S0 (report.json has each term)");
  Coupling arm;
  arm.held = "theta6";
  arm.relation = "Δa6 = -97.864 mm/rad · Δtheta6";
  arm.partners = {"a6"};
  arm.coefficients = {-97.864};
  arm.units = {"mm/rad"};
  EXPECT_EQ(ReadableRelation(arm), arm.relation);
}

TEST(Identifiability, RankDecisionOnAKnownMatrix) {
  Eigen::MatrixXd j(6, 3);
  j << 1, 2, 3,  //
      4, 5, 9,   //
      7, 8, 15,  //
      1, 0, 1,   //
      0, 1, 1,   //
      2, 2, 4;   // column 3 = column 1 + column 2
  const auto a = AnalyzeJacobian(
      j, {"u", "v", "w"},
      {ParameterUnit::kMillimetre, ParameterUnit::kMillimetre, ParameterUnit::kRadian}, {});
  EXPECT_EQ(a.rank, 2);
  EXPECT_EQ(SelectIndependent(a, {0, 1, 2}), (std::vector<int>{0, 1}));
  EXPECT_EQ(SelectIndependent(a, {2, 0, 1}), (std::vector<int>{2, 0}));
  const Coupling c = DescribeCoupling(a, 2, {0, 1}, {});
  ASSERT_EQ(c.partners.size(), 2u);
  // J_w = J_u + J_v: moving w by 1 and u, v by −1 leaves J·Δx = 0.
  EXPECT_NEAR(c.coefficients[0], -1.0, 1e-12);
  EXPECT_NEAR(c.coefficients[1], -1.0, 1e-12);
  EXPECT_EQ(c.units[0], "mm/rad");

  // NaN or Inf: Eigen's SVD returned uninitialised singular values
  // (valgrind), from which a rank of 1 or 2 was counted.
  for (double bad : {double{NAN}, double{INFINITY}}) {
    Eigen::MatrixXd broken = j;
    broken(2, 1) = bad;
    const auto b = AnalyzeJacobian(broken, {"u", "v", "w"}, a.units, {});
    EXPECT_EQ(b.rank, 0) << bad;
    ASSERT_EQ(b.singular_values.size(), 3u);
    for (double s : b.singular_values) EXPECT_TRUE(std::isnan(s)) << bad;
    EXPECT_TRUE(std::isnan(b.condition_number)) << bad;
  }
}

// A caller's names, units or columns that do not fit the matrix are refused:
// they were read beyond their vectors.
TEST(Identifiability, NamesAndColumnsThatDoNotFitAreRefused) {
  const Eigen::MatrixXd j = Eigen::MatrixXd::Identity(4, 3);
  const std::vector<ParameterUnit> units(3, ParameterUnit::kMillimetre);
  EXPECT_THROW(AnalyzeJacobian(j, {"u", "v"}, units, {}), std::invalid_argument);
  EXPECT_THROW(AnalyzeJacobian(j, {"u", "v", "w"}, {ParameterUnit::kRadian}, {}),
               std::invalid_argument);
  EXPECT_NO_THROW(AnalyzeJacobian(j, {}, {}, {}));  // an analysis not described
  const auto unnamed = AnalyzeJacobian(j, {}, {}, {});
  EXPECT_THROW(DescribeCoupling(unnamed, 2, {0, 1}, {}), std::invalid_argument);
  const auto a = AnalyzeJacobian(j, {"u", "v", "w"}, units, {});
  EXPECT_THROW(DescribeCoupling(a, 3, {0, 1}, {}), std::invalid_argument);
  EXPECT_THROW(DescribeCoupling(a, 2, {0, -1}, {}), std::invalid_argument);
  EXPECT_THROW(SelectIndependent(a, {0, 3}), std::invalid_argument);
  EXPECT_THROW(RelativeMinSingularValue(a, {5}), std::invalid_argument);
  EXPECT_EQ(SelectIndependent(a, {2, 0}), (std::vector<int>{2, 0}));

  IdentifiabilityOptions options;
  options.partner_threshold = 2;
  std::string why;
  EXPECT_FALSE(options.IsValid(&why));
  EXPECT_EQ(why, "partner_threshold must be in (0, 1), got 2");
}

// The smallest singular value of a column subset, against a Jacobi SVD of
// the same columns, from well-conditioned sets down to exact dependence
// (σ_min/σ_1 from 1 to 1e-17): the rank decisions rest on it.
TEST(Identifiability, RelativeMinSingularValueAgreesWithJacobiSvd) {
  sim::Rng rng(11);
  int checked_small = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const int rows = 30, cols = 4 + trial % 20;
    Eigen::MatrixXd j(rows, cols);
    for (int r = 0; r < rows; ++r) {
      for (int c = 0; c < cols; ++c) j(r, c) = rng.Uniform(-1.0, 1.0);
    }
    // Column 1 nearly (or, every tenth trial, exactly) a mix of columns 0, 2.
    const double gap = trial % 10 == 0 ? 0.0 : std::pow(10.0, -rng.Uniform(0.0, 14.0));
    j.col(1) = 0.7 * j.col(0) - 1.3 * j.col(2) + gap * j.col(3);
    std::vector<std::string> names(cols, "x");
    std::vector<ParameterUnit> units(cols, ParameterUnit::kMillimetre);
    const IdentifiabilityAnalysis a = AnalyzeJacobian(j, names, units, {});
    std::vector<int> subset;
    for (int c = 0; c < cols; ++c) {
      if (c != 3 || trial % 3 == 0) subset.push_back(c);
    }
    Eigen::MatrixXd columns(a.r.rows(), subset.size());
    for (size_t k = 0; k < subset.size(); ++k) columns.col(k) = a.r.col(subset[k]);
    const Eigen::JacobiSVD<Eigen::MatrixXd> svd(columns);
    const double expected = svd.singularValues()[subset.size() - 1] / a.singular_values[0];
    const double got = RelativeMinSingularValue(a, subset);
    // Both SVDs are backward stable: they agree to a few ε·σ_1.
    EXPECT_NEAR(got, expected, 1e-13 + 1e-10 * expected) << "trial " << trial;
    if (expected < 1e-6) ++checked_small;
  }
  EXPECT_GT(checked_small, 50);  // nearly and exactly dependent sets, not only easy ones
}

// SelectIndependent (bisection over the order) against the greedy rule done
// literally (a Jacobi SVD for every candidate column) on random matrices
// whose column 1 is, up to a gap of 1 to 1e-15, a mix of columns 0 and 2, at
// the default threshold and at 1e-5. Cases within 1e-3 of the threshold are
// skipped: there rounding may decide either way.
TEST(Identifiability, SelectIndependentFollowsTheGreedyRule) {
  sim::Rng rng(23);
  int held = 0, compared = 0;
  for (double threshold : {1e-8, 1e-5}) {
    for (int trial = 0; trial < 150; ++trial) {
      const int rows = 40, cols = 5 + trial % 25;
      Eigen::MatrixXd j(rows, cols);
      for (int r = 0; r < rows; ++r) {
        for (int c = 0; c < cols; ++c) j(r, c) = rng.Uniform(-1.0, 1.0);
      }
      const double gap = std::pow(10.0, -rng.Uniform(0.0, 15.0));
      j.col(1) = 0.7 * j.col(0) - 1.3 * j.col(2) + gap * j.col(3);
      IdentifiabilityOptions options;
      options.rank_threshold = threshold;
      const IdentifiabilityAnalysis a =
          AnalyzeJacobian(j, std::vector<std::string>(cols, "x"),
                          std::vector<ParameterUnit>(cols, ParameterUnit::kMillimetre), options);
      std::vector<int> order(cols);
      for (int c = 0; c < cols; ++c) order[c] = (c + trial) % cols;
      std::vector<int> expected;
      bool ambiguous = false;
      for (int c : order) {
        std::vector<int> trial_set = expected;
        trial_set.push_back(c);
        Eigen::MatrixXd columns(a.r.rows(), trial_set.size());
        for (size_t k = 0; k < trial_set.size(); ++k) columns.col(k) = a.r.col(trial_set[k]);
        const double ratio =
            Eigen::JacobiSVD<Eigen::MatrixXd>(columns).singularValues().minCoeff() /
            a.singular_values[0];
        ambiguous |= std::abs(ratio / threshold - 1.0) < 1e-3;
        if (ratio > threshold) expected = trial_set;
      }
      if (ambiguous) continue;
      ++compared;
      held += static_cast<int>(order.size() - expected.size());
      EXPECT_EQ(SelectIndependent(a, order), expected)
          << "threshold " << threshold << " trial " << trial << " gap " << gap;
    }
  }
  EXPECT_GT(compared, 250);
  EXPECT_GT(held, 100);  // dependent columns found, not only independent sets
}

// At the nominal arm (a6 = 0) the null space is exactly seed eq. (17). (Where
// a6 ≠ 0, ∂p/∂θ6 = −l·∂p/∂a6 + a6·∂p/∂l and l joins the first set.)
TEST(Identifiability, SeedArmHasRank23WithTheTwoCouplingsOfEquation17) {
  const ArmModel arm = io::LoadModel(testing::SourcePath("config/gao2016_nominal.yaml"));
  CalibrationProblem problem(arm, RandomPoses(arm, 200, 1), {});
  Eigen::MatrixXd jacobian;
  problem.Evaluate(false, 1, &jacobian, nullptr);
  ASSERT_EQ(jacobian.cols(), 25);
  std::vector<std::string> names;
  std::vector<ParameterUnit> units;
  for (int k : problem.counted()) {
    names.push_back(problem.entries()[k].name);
    units.push_back(problem.entries()[k].unit);
  }
  const auto a = AnalyzeJacobian(jacobian, names, units, {});
  EXPECT_EQ(a.rank, 23);
  EXPECT_LT(a.singular_values[23] / a.singular_values[0], 1e-12);
  EXPECT_GT(a.singular_values[22] / a.singular_values[0], 1e-4);

  std::vector<int> order(25);
  for (int k = 0; k < 25; ++k) order[k] = k;
  const std::vector<int> independent = SelectIndependent(a, order);
  ASSERT_EQ(independent.size(), 23u);
  // Canonical order theta, d, a, alpha: a6 follows theta6 and alpha6 follows d6,
  // so a6 and alpha6 are the dependent ones here.
  std::vector<std::string> dependent;
  for (int k = 0; k < 25; ++k) {
    if (std::find(independent.begin(), independent.end(), k) == independent.end()) {
      dependent.push_back(names[k]);
    }
  }
  EXPECT_EQ(dependent, (std::vector<std::string>{"a6", "alpha6"}));
  const int a6 = problem.Find("a6"), alpha6 = problem.Find("alpha6");
  const Coupling ca = DescribeCoupling(a, a6, independent, {});
  ASSERT_EQ(ca.partners, std::vector<std::string>{"theta6"});
  EXPECT_NEAR(std::abs(1.0 / ca.coefficients[0]), arm.probe.l, 0.01 * arm.probe.l);
  const Coupling cd = DescribeCoupling(a, alpha6, independent, {});
  ASSERT_EQ(cd.partners, std::vector<std::string>{"d6"});
  EXPECT_NEAR(std::abs(cd.coefficients[0]), arm.probe.l, 0.01 * arm.probe.l);
  EXPECT_EQ(cd.units[0], "mm/rad");
}

TEST(Identifiability, SevenJointArmStructure) {
  const ArmModel arm = testing::SevenJointArm();
  CalibrationProblem problem(arm, RandomPoses(arm, 300, 2), {});
  Eigen::MatrixXd jacobian;
  problem.Evaluate(false, 1, &jacobian, nullptr);
  const auto a = AnalyzeJacobian(jacobian, std::vector<std::string>(29, "p"),
                                 std::vector<ParameterUnit>(29), {});
  // As for the seed arm, the last link's theta/a and alpha/d pairs couple
  // through the probe: 29 parameters, rank 27.
  EXPECT_EQ(a.rank, 27);
}

}  // namespace
}  // namespace armcal
