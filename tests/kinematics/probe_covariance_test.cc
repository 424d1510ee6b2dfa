#include "armcal/kinematics/probe_covariance.h"

#include <gtest/gtest.h>

#include <tuple>

#include "../testing/test_arms.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"

namespace armcal {
namespace {

class ProbeCovarianceForms : public ::testing::TestWithParam<std::tuple<int, int>> {};

// Against the definition, for every convention with and without beta and 1
// to 12 joints (both of the class's Jet layouts): Jacobian() is the central
// difference of the FK over the covariance's parameters, and Covariance() is
// J·Σ·Jᵀ, for a random Σ over a random part of the parameters.
TEST_P(ProbeCovarianceForms, IsJacobianTimesSigmaTimesItsTranspose) {
  const int n = std::get<0>(GetParam());
  const int form = std::get<1>(GetParam());
  const DhConvention convention = form / 2 ? DhConvention::kModified : DhConvention::kStandard;
  sim::Rng rng(2000 + 10 * n + form);
  for (int trial = 0; trial < 5; ++trial) {
    ArmModel arm = testing::RandomArmWithForm(n, &rng, convention, form % 2 == 1);
    std::vector<ParameterId> ids;
    for (const ParameterId& id : KinematicParameters(arm, true)) {
      if (rng.Uniform(0.0, 1.0) < 0.7) ids.push_back(id);
    }
    if (ids.empty()) ids.push_back(KinematicParameters(arm, true).front());
    const int p = static_cast<int>(ids.size());
    Eigen::MatrixXd root(p, p);
    for (int r = 0; r < p; ++r) {
      for (int c = 0; c < p; ++c) root(r, c) = rng.Uniform(-0.01, 0.01);
    }
    ParameterCovariance covariance;
    for (const ParameterId& id : ids) covariance.names.push_back(ParameterName(id));
    covariance.matrix = root * root.transpose();
    arm.covariance = covariance;
    const ProbeCovariance uncertainty(arm);
    std::vector<double> q(n);
    for (double& v : q) v = rng.Uniform(-kPi, kPi);
    Eigen::MatrixXd expected_j(3, p);
    for (int c = 0; c < p; ++c) {
      const double h = 1e-6;
      ArmModel plus = arm, minus = arm;
      SetParameter(&plus, ids[c], GetParameter(arm, ids[c]) + h);
      SetParameter(&minus, ids[c], GetParameter(arm, ids[c]) - h);
      expected_j.col(c) =
          (ProbePosition(plus, q.data()) - ProbePosition(minus, q.data())) / (2 * h);
    }
    const Eigen::MatrixXd j = uncertainty.Jacobian(q.data());
    EXPECT_LT((j - expected_j).norm(), 1e-6 * (1.0 + expected_j.norm())) << "trial " << trial;
    const Eigen::Matrix3d expected = j * covariance.matrix * j.transpose();
    const Eigen::Matrix3d c = uncertainty.Covariance(q.data());
    EXPECT_LT((c - expected).norm(), 1e-9 * expected.norm()) << "trial " << trial;
    EXPECT_TRUE(c == c.transpose());
  }
}

// dh, dh with beta, mdh, mdh with beta.
INSTANTIATE_TEST_SUITE_P(JointCountsAndForms, ProbeCovarianceForms,
                         ::testing::Combine(::testing::Range(1, kMaxJoints + 1),
                                            ::testing::Range(0, 4)));

}  // namespace
}  // namespace armcal
