#include "armcal/kinematics/forward_kinematics.h"

#include <ceres/jet.h>
#include <gtest/gtest.h>

#include <tuple>

#include "../testing/independent_fk.h"
#include "../testing/test_arms.h"
#include "armcal/kinematics/parameters.h"

namespace armcal {
namespace {

using testing::SeedEquation1;

Eigen::Vector3d ByMatrixProduct(const ArmModel& arm, const double* q) {
  Eigen::Matrix4d t = Eigen::Matrix4d::Identity();
  for (int i = 0; i < arm.num_joints(); ++i) {
    const DhLink& l = arm.links[i];
    t = t * SeedEquation1(q[i] + l.theta, l.d, l.a, l.alpha);
  }
  return (t * Eigen::Vector4d(arm.probe.x, arm.probe.y, arm.probe.l, 1.0)).head<3>();
}

class ForwardKinematicsAgainstMatrices : public ::testing::TestWithParam<int> {};

TEST_P(ForwardKinematicsAgainstMatrices, AgreesOnRandomPoses) {
  sim::Rng rng(100 + GetParam());
  for (int trial = 0; trial < 200; ++trial) {
    const ArmModel arm = testing::RandomArm(GetParam(), &rng);
    std::vector<double> q(GetParam());
    for (double& v : q) v = rng.Uniform(-kPi, kPi);
    const Eigen::Vector3d expected = ByMatrixProduct(arm, q.data());
    const Eigen::Vector3d actual = ProbePosition(arm, q.data());
    EXPECT_LT((expected - actual).norm(), 1e-9) << "trial " << trial;
  }
}

INSTANTIATE_TEST_SUITE_P(JointCounts, ForwardKinematicsAgainstMatrices,
                         ::testing::Values(1, 6, 7, 12));

TEST(ForwardKinematics, LinkTransformIsSeedEquation1) {
  const DhLink link{0.3, 12.0, -7.0, -1.1};
  EXPECT_LT((LinkTransform(link, 0.2) - SeedEquation1(0.5, 12.0, -7.0, -1.1)).norm(), 1e-12);
}

ArmModel SeedNominal() {
  ArmModel arm;
  const double r = DegToRad(90.0);
  arm.links = {{0, 376, 0, -r}, {0, 0, 62, -r},  {0, 751, 0, -r},
               {0, 0, 62, -r},  {0, 500, 0, -r}, {0, 15, 0, r}};
  arm.probe.l = 98;
  return arm;
}

// Hand computation, from the probe backwards; with alpha = -90°,
// Rx(-90°)·(x, y, z) = (x, z, -y), and Rx(+90°)·(x, y, z) = (x, -z, y).
//   p = (0, 0, 98)
//   link 6 (α=+90, d=15):  Rx → (0, -98, 0),  + (0, 0, 15)  → (0, -98, 15)
//   link 5 (α=-90, d=500): Rx → (0, 15, 98),  + (0, 0, 500) → (0, 15, 598)
//   link 4 (α=-90, a=62):  Rx → (0, 598, -15), + (62, 0, 0) → (62, 598, -15)
//   link 3 (α=-90, d=751): Rx → (62, -15, -598), + d        → (62, -15, 153)
//   link 2 (α=-90, a=62):  Rx → (62, 153, 15), + a          → (124, 153, 15)
//   link 1 (α=-90, d=376): Rx → (124, 15, -153), + d        → (124, 15, 223)
// All joints at zero: (124, 15, 223).
// q2 = 90°: after link 2's Rx and a, (124, 153, 15) is rotated by Rz(90°),
//   (x, y) → (-y, x): (-153, 124, 15); link 1: Rx → (-153, 15, -124), + d:
//   (-153, 15, 252).
TEST(ForwardKinematics, SeedArmAtHandComputedPoses) {
  const ArmModel arm = SeedNominal();
  const double zero[6] = {0, 0, 0, 0, 0, 0};
  EXPECT_LT((ProbePosition(arm, zero) - Eigen::Vector3d(124, 15, 223)).norm(), 1e-9);
  const double q2[6] = {0, DegToRad(90), 0, 0, 0, 0};
  EXPECT_LT((ProbePosition(arm, q2) - Eigen::Vector3d(-153, 15, 252)).norm(), 1e-9);
}

TEST(ForwardKinematics, JetValueAndDerivativesMatchDoubleAndFiniteDifferences) {
  constexpr int kN = 6;
  constexpr int kP = 4 * kN + 3;
  using Jet = ceres::Jet<double, kP>;
  sim::Rng rng(7);
  for (int trial = 0; trial < 20; ++trial) {
    const ArmModel arm = testing::RandomArm(kN, &rng);
    double q[kN];
    for (double& v : q) v = rng.Uniform(-kPi, kPi);
    double packed[kP];
    for (int i = 0; i < kN; ++i) {
      packed[4 * i] = arm.links[i].theta;
      packed[4 * i + 1] = arm.links[i].d;
      packed[4 * i + 2] = arm.links[i].a;
      packed[4 * i + 3] = arm.links[i].alpha;
    }
    packed[4 * kN] = arm.probe.x;
    packed[4 * kN + 1] = arm.probe.y;
    packed[4 * kN + 2] = arm.probe.l;
    Jet jets[kP];
    for (int k = 0; k < kP; ++k) jets[k] = Jet(packed[k], k);
    const Jet* link_jets[kN];
    for (int i = 0; i < kN; ++i) link_jets[i] = &jets[4 * i];
    const Eigen::Matrix<Jet, 3, 1> pj = ProbePosition<Jet>(link_jets, &jets[4 * kN], q, kN);

    auto eval = [&](const double* values) {
      const double* blocks[kN];
      for (int i = 0; i < kN; ++i) blocks[i] = &values[4 * i];
      return ProbePosition<double>(blocks, &values[4 * kN], q, kN);
    };
    const Eigen::Vector3d pd = eval(packed);
    for (int r = 0; r < 3; ++r) EXPECT_NEAR(pj[r].a, pd[r], 1e-12 * (1 + std::abs(pd[r])));
    for (int k = 0; k < kP; ++k) {
      double plus[kP], minus[kP];
      std::copy(packed, packed + kP, plus);
      std::copy(packed, packed + kP, minus);
      const double h = 1e-5;
      plus[k] += h;
      minus[k] -= h;
      const Eigen::Vector3d fd = (eval(plus) - eval(minus)) / (2 * h);
      for (int r = 0; r < 3; ++r) {
        const double scale = std::max(1.0, std::abs(fd[r]));
        EXPECT_NEAR(pj[r].v[k], fd[r], 1e-6 * scale) << "parameter " << k << " row " << r;
      }
    }
  }
}

TEST(Parameters, NamesParseBack) {
  ArmModel twelve;
  twelve.links.resize(12);
  twelve.links[1].has_beta = twelve.links[10].has_beta = true;
  const std::vector<ParameterId> ids = KinematicParameters(twelve, true);
  EXPECT_EQ(ids.size(), 4u * 12 + 2 + 3);
  for (const ParameterId& id : ids) {
    const auto parsed = ParseParameterName(ParameterName(id), twelve);
    ASSERT_TRUE(parsed.has_value()) << ParameterName(id);
    EXPECT_TRUE(*parsed == id);
  }
  EXPECT_TRUE(ParseParameterName("beta2", twelve));
  EXPECT_TRUE(ParseParameterName("beta11", twelve));
  EXPECT_FALSE(ParseParameterName("beta1", twelve));  // link 1 carries no beta
  ArmModel six;
  six.links.resize(6);
  EXPECT_FALSE(ParseParameterName("theta7", six));
  EXPECT_FALSE(ParseParameterName("theta0", six));
  EXPECT_FALSE(ParseParameterName("d01", six));
  EXPECT_FALSE(ParseParameterName("beta1", six));
  EXPECT_EQ(KinematicParameters(6, false).size(), 25u);
  EXPECT_EQ(ParameterNamesHelp(twelve),
            "theta<i>, d<i>, a<i>, alpha<i> for i = 1..12, beta<i> for i = 2, 11, l, probe_x, "
            "probe_y");
}

// The travel of a joint is an arc of the circle, not max − min.
TEST(Parameters, JointTravelIsTheShortestArcHoldingEveryReading) {
  auto travel_deg = [](std::vector<double> deg) {
    for (double& q : deg) q = DegToRad(q);
    return RadToDeg(JointTravelRad(deg));
  };
  EXPECT_EQ(travel_deg({}), 0.0);
  EXPECT_EQ(travel_deg({42.0}), 0.0);
  EXPECT_NEAR(travel_deg({-30.0, 10.0, 50.0}), 80.0, 1e-9);
  EXPECT_NEAR(travel_deg({179.0, -179.0}), 2.0, 1e-9);               // across ±180°
  EXPECT_NEAR(travel_deg({10.0, 370.0, -350.0, 730.0}), 0.0, 1e-9);  // turns
  EXPECT_NEAR(travel_deg({0.0, 120.0, 240.0}), 240.0, 1e-9);
  EXPECT_NEAR(travel_deg({-180.0, -90.0, 0.0, 90.0}), 270.0, 1e-9);
}

// A change of an angle goes the short way round; a length's is plain.
TEST(Parameters, FileUnitChangeOfAnAngleIsTheShortArc) {
  EXPECT_NEAR(FileUnitChange(ParameterKind::kAlpha, 180.0, -179.95), 0.05, 1e-9);
  EXPECT_NEAR(FileUnitChange(ParameterKind::kTheta, -179.0, 179.0), -2.0, 1e-9);
  EXPECT_NEAR(FileUnitChange(ParameterKind::kTheta, 0.0, 725.0), 5.0, 1e-9);
  EXPECT_NEAR(FileUnitChange(ParameterKind::kAlpha, -90.0, 87.5), 177.5, 1e-9);
  EXPECT_EQ(FileUnitChange(ParameterKind::kD, 180.0, -179.95), -359.95);
}

using testing::ByLiteralProduct;

class ForwardKinematicsForms : public ::testing::TestWithParam<std::tuple<int, int>> {};

// Every convention with and without beta, 1 to 12 joints: the FK, the 4×4
// LinkTransform product and the literal product agree; the MDH form of a
// DH arm predicts the same points.
TEST_P(ForwardKinematicsForms, AgreeWithTheLiteralProduct) {
  const int n = std::get<0>(GetParam());
  const int form = std::get<1>(GetParam());
  const DhConvention convention = form / 2 ? DhConvention::kModified : DhConvention::kStandard;
  sim::Rng rng(1000 + 10 * n + form);
  for (int trial = 0; trial < 50; ++trial) {
    const ArmModel arm = testing::RandomArmWithForm(n, &rng, convention, form % 2 == 1);
    std::string why;
    ASSERT_TRUE(arm.IsValid(&why)) << why;
    std::vector<double> q(n);
    for (double& v : q) v = rng.Uniform(-kPi, kPi);
    const Eigen::Vector3d expected = ByLiteralProduct(arm, q.data());
    EXPECT_LT((ProbePosition(arm, q.data()) - expected).norm(), 1e-9) << "trial " << trial;
    Eigen::Matrix4d t = Eigen::Matrix4d::Identity();
    for (int i = 0; i < n; ++i) t = t * LinkTransform(arm.links[i], q[i], arm.convention);
    const Eigen::Vector3d by_transforms =
        (t * Eigen::Vector4d(arm.probe.x, arm.probe.y, arm.probe.l, 1.0)).head<3>();
    EXPECT_LT((by_transforms - expected).norm(), 1e-9) << "trial " << trial;
    if (convention == DhConvention::kStandard) {
      const ArmModel mdh = testing::ToModifiedDh(arm);
      EXPECT_LT((ProbePosition(mdh, q.data()) - expected).norm(), 1e-9) << "trial " << trial;
    }
  }
}

// dh, dh with beta, mdh, mdh with beta.
INSTANTIATE_TEST_SUITE_P(JointCountsAndForms, ForwardKinematicsForms,
                         ::testing::Combine(::testing::Range(1, kMaxJoints + 1),
                                            ::testing::Range(0, 4)));

TEST(ArmModel, ValidityChecks) {
  ArmModel arm;
  std::string why;
  EXPECT_FALSE(arm.IsValid(&why));
  arm.links.resize(13);
  EXPECT_FALSE(arm.IsValid(&why));
  arm.links.resize(6);
  EXPECT_TRUE(arm.IsValid(&why));
  arm.links[2].d = std::nan("");
  EXPECT_FALSE(arm.IsValid(&why));
  EXPECT_NE(why.find("link 3"), std::string::npos);
}

}  // namespace
}  // namespace armcal
