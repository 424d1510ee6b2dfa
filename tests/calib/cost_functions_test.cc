// The cost functors: residuals are the whitened formulas of their header,
// and their autodiff Jacobians match central differences, for every joint
// count the run-time dispatch covers.
#include "calib/cost_functions.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <memory>
#include <tuple>
#include <vector>

#include "../testing/test_arms.h"
#include "armcal/kinematics/forward_kinematics.h"

namespace armcal {
namespace {

// Parameter blocks of an arm: links {theta, d, a, alpha}, probe {x, y, l},
// then any extra blocks.
struct Blocks {
  std::vector<std::vector<double>> values;
  std::vector<double*> Pointers() {
    std::vector<double*> p;
    for (std::vector<double>& v : values) p.push_back(v.data());
    return p;
  }
};

Blocks ArmBlocks(const ArmModel& arm) {
  Blocks b;
  for (const DhLink& l : arm.links) {
    b.values.push_back({l.theta, l.d, l.a, l.alpha});
    if (arm.HasBeta()) b.values.back().push_back(l.beta);
  }
  b.values.push_back({arm.probe.x, arm.probe.y, arm.probe.l});
  return b;
}

// Evaluates `cost` at `blocks`; the residuals, and the Jacobian of each block
// (row-major, as Ceres writes it) when `jacobians` is given.
std::vector<double> Evaluate(const ceres::CostFunction& cost, Blocks& blocks,
                             std::vector<std::vector<double>>* jacobians = nullptr) {
  std::vector<double> residuals(cost.num_residuals());
  std::vector<double*> jacobian_pointers;
  if (jacobians) {
    jacobians->clear();
    for (int size : cost.parameter_block_sizes()) {
      jacobians->emplace_back(static_cast<size_t>(size) * cost.num_residuals());
    }
    for (std::vector<double>& j : *jacobians) jacobian_pointers.push_back(j.data());
  }
  const std::vector<double*> pointers = blocks.Pointers();
  EXPECT_TRUE(cost.Evaluate(pointers.data(), residuals.data(),
                            jacobians ? jacobian_pointers.data() : nullptr));
  return residuals;
}

// Every Jacobian entry against a central difference of the residuals.
void ExpectJacobianMatchesCentralDifferences(const ceres::CostFunction& cost, Blocks blocks,
                                             const std::string& what) {
  std::vector<std::vector<double>> jacobians;
  Evaluate(cost, blocks, &jacobians);
  const int m = cost.num_residuals();
  for (size_t b = 0; b < blocks.values.size(); ++b) {
    const int size = static_cast<int>(blocks.values[b].size());
    for (int i = 0; i < size; ++i) {
      const double h = 1e-6, saved = blocks.values[b][i];
      blocks.values[b][i] = saved + h;
      const std::vector<double> plus = Evaluate(cost, blocks);
      blocks.values[b][i] = saved - h;
      const std::vector<double> minus = Evaluate(cost, blocks);
      blocks.values[b][i] = saved;
      for (int r = 0; r < m; ++r) {
        const double numeric = (plus[r] - minus[r]) / (2 * h);
        const double automatic = jacobians[b][r * size + i];
        EXPECT_NEAR(automatic, numeric, 1e-5 * (1 + std::abs(numeric)))
            << what << ": block " << b << " coordinate " << i << " residual " << r;
      }
    }
  }
}

// (joints, form): form 0 dh, 1 dh with beta, 2 mdh, 3 mdh with beta.
class CostFunctionsTest : public ::testing::TestWithParam<std::tuple<int, int>> {
 protected:
  int Joints() const { return std::get<0>(GetParam()); }
  ArmModel Arm(sim::Rng* rng) const {
    const int form = std::get<1>(GetParam());
    return testing::RandomArmWithForm(
        Joints(), rng, form / 2 ? DhConvention::kModified : DhConvention::kStandard, form % 2);
  }
};

TEST_P(CostFunctionsTest, ResidualsAreTheWhitenedFormulas) {
  const int n = Joints();
  sim::Rng rng(100 + n);
  const ArmModel arm = Arm(&rng);
  const LinkForm form = FormOf(arm);
  std::vector<double> q(n);
  for (double& v : q) v = rng.Uniform(-kPi, kPi);
  const Eigen::Vector3d tip = ProbePosition(arm, q.data());
  const Eigen::Vector3d x(10, -20, 30), w(2.0, 0.5, 4.0);

  Blocks point = ArmBlocks(arm);
  const std::unique_ptr<ceres::CostFunction> point_cost(
      CreateReferencePointCost(n, form, q.data(), x, w));
  ASSERT_NE(point_cost, nullptr);
  const Eigen::Vector3d expected_point = (tip - x).cwiseProduct(w);
  const std::vector<double> r_point = Evaluate(*point_cost, point);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(r_point[k], expected_point[k], 1e-9) << k;

  const Eigen::Quaterniond rotation(Eigen::AngleAxisd(0.9, Eigen::Vector3d(1, -2, 1).normalized()));
  const Eigen::Vector3d t(100, 200, -300);
  Blocks framed = ArmBlocks(arm);
  framed.values.push_back({rotation.w(), rotation.x(), rotation.y(), rotation.z()});
  framed.values.push_back({t.x(), t.y(), t.z()});
  const std::unique_ptr<ceres::CostFunction> framed_cost(
      CreateFramedReferencePointCost(n, form, q.data(), x, w));
  const Eigen::Vector3d expected_framed = (rotation * (tip + t) - x).cwiseProduct(w);
  const std::vector<double> r_framed = Evaluate(*framed_cost, framed);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(r_framed[k], expected_framed[k], 1e-9) << k;

  const Eigen::Vector3d seat(-5, 15, 25);
  Blocks touch = ArmBlocks(arm);
  touch.values.push_back({seat.x(), seat.y(), seat.z()});
  const std::unique_ptr<ceres::CostFunction> touch_cost(CreateSeatTouchCost(n, form, q.data(), w));
  const Eigen::Vector3d expected_touch = (tip - seat).cwiseProduct(w);
  const std::vector<double> r_touch = Evaluate(*touch_cost, touch);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(r_touch[k], expected_touch[k], 1e-9) << k;

  for (const ceres::CostFunction* cost : {point_cost.get(), framed_cost.get(), touch_cost.get()}) {
    EXPECT_EQ(cost->num_residuals(), 3);
    for (int i = 0; i < n; ++i) EXPECT_EQ(cost->parameter_block_sizes()[i], form.block_size());
    EXPECT_EQ(cost->parameter_block_sizes()[n], kProbeBlockSize);
  }
}

TEST_P(CostFunctionsTest, AutoDiffJacobiansMatchCentralDifferences) {
  const int n = Joints();
  sim::Rng rng(200 + n);
  const ArmModel arm = Arm(&rng);
  const LinkForm form = FormOf(arm);
  std::vector<double> q(n);
  for (double& v : q) v = rng.Uniform(-kPi, kPi);
  const Eigen::Vector3d x(1, 2, 3), w(1.0, 2.0, 0.5);
  const std::unique_ptr<ceres::CostFunction> point(
      CreateReferencePointCost(n, form, q.data(), x, w));
  ExpectJacobianMatchesCentralDifferences(*point, ArmBlocks(arm), "point");
  Blocks framed = ArmBlocks(arm);
  const Eigen::Quaterniond rotation(Eigen::AngleAxisd(-0.4, Eigen::Vector3d(3, 1, 2).normalized()));
  framed.values.push_back({rotation.w(), rotation.x(), rotation.y(), rotation.z()});
  framed.values.push_back({50, -60, 70});
  const std::unique_ptr<ceres::CostFunction> framed_cost(
      CreateFramedReferencePointCost(n, form, q.data(), x, w));
  ExpectJacobianMatchesCentralDifferences(*framed_cost, framed, "framed point");
  Blocks touch = ArmBlocks(arm);
  touch.values.push_back({7, 8, 9});
  const std::unique_ptr<ceres::CostFunction> touch_cost(CreateSeatTouchCost(n, form, q.data(), w));
  ExpectJacobianMatchesCentralDifferences(*touch_cost, touch, "seat touch");
}

INSTANTIATE_TEST_SUITE_P(JointCountsAndForms, CostFunctionsTest,
                         ::testing::Combine(::testing::Range(1, kMaxJoints + 1),
                                            ::testing::Range(0, 4)));

TEST(CostFunctions, LengthIsTheWhitenedDistanceError) {
  const std::unique_ptr<ceres::CostFunction> cost(LengthCost::Create(500.0, 0.002));
  Blocks seats;
  seats.values = {{0, 0, 0}, {300, 400, 1.0}};
  const std::vector<double> r = Evaluate(*cost, seats);
  EXPECT_NEAR(r[0], (std::sqrt(300.0 * 300 + 400 * 400 + 1) - 500.0) / 0.002, 1e-9);
  ExpectJacobianMatchesCentralDifferences(*cost, seats, "length");
}

TEST(CostFunctions, JointCountsOutsideTheRangeHaveNoCostFunction) {
  const double q[kMaxJoints + 1] = {};
  const Eigen::Vector3d one = Eigen::Vector3d::Ones();
  const LinkForm form;
  EXPECT_EQ(CreateReferencePointCost(0, form, q, one, one), nullptr);
  EXPECT_EQ(CreateReferencePointCost(kMaxJoints + 1, form, q, one, one), nullptr);
  EXPECT_EQ(CreateFramedReferencePointCost(kMaxJoints + 1, form, q, one, one), nullptr);
  EXPECT_EQ(CreateSeatTouchCost(0, form, q, one), nullptr);
}

}  // namespace
}  // namespace armcal
