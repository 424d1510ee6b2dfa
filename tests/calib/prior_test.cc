// Priors (maximum a posteriori): against the no-prior result, against an
// independent Gauss–Newton with the prior rows and its (JᵀJ + W)⁻¹, and on
// thin data from a small region of the workspace, where they must help.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <optional>

#include "../testing/calibration_results.h"
#include "../testing/independent_fk.h"
#include "../testing/seed_data.h"
#include "../testing/test_arms.h"
#include "armcal/calib/calibrator.h"
#include "armcal/eval/error_statistics.h"
#include "armcal/io/model_io.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/sim/random.h"

namespace armcal {
namespace {

using testing::Seed;

using testing::Find;

// `count` poses within ±spread of `center` (rad; joint `frozen` stays at
// its center), the truth's tips with N(0, noise²) on each axis.
Observations Poses(const ArmModel& truth, const Eigen::VectorXd& center, double spread, int count,
                   double noise, sim::Rng* rng, int frozen = -1) {
  Observations data;
  data.num_joints = truth.num_joints();
  for (int k = 0; k < count; ++k) {
    ReferencePoint p;
    p.joints_rad = center;
    for (int j = 0; j < center.size(); ++j) {
      if (j != frozen) p.joints_rad[j] += rng->Uniform(-spread, spread);
    }
    p.position_mm = ProbePosition(truth, p.joints_rad.data());
    for (int a = 0; a < 3; ++a) p.position_mm[a] += noise * rng->Normal();
    p.source = {"sim.csv", k + 2};
    data.points.push_back(p);
  }
  return data;
}

using testing::Perturbed;

// A configuration of the seed arm within 0.6 of its joint limits, the
// centre of thin local data.
Eigen::VectorXd LocalCenter(sim::Rng* rng) {
  Eigen::VectorXd center(6);
  for (int j = 0; j < 6; ++j) {
    const JointLimit limit = Seed().nominal.LimitOf(j);
    center[j] = rng->Uniform(0.6 * limit.min, 0.6 * limit.max);
  }
  return center;
}

// `count` noise-free points of the truth over the seed arm's joint limits.
std::vector<ReferencePoint> WorkspacePoints(const ArmModel& truth, int count, sim::Rng* rng) {
  std::vector<ReferencePoint> points;
  for (int k = 0; k < count; ++k) {
    ReferencePoint p;
    p.joints_rad.resize(6);
    for (int j = 0; j < 6; ++j) {
      const JointLimit limit = Seed().nominal.LimitOf(j);
      p.joints_rad[j] = rng->Uniform(limit.min, limit.max);
    }
    p.position_mm = ProbePosition(truth, p.joints_rad.data());
    points.push_back(p);
  }
  return points;
}

// The calibration with `options`, after checking that ceres::Covariance on
// the problem with its prior blocks gives the covariance of the R factor
// with the prior rows (the default method).
std::optional<CalibrationResult> CalibrateWithBothCovarianceMethods(const Observations& data,
                                                                    CalibrationOptions options) {
  std::string error;
  options.covariance_method = CovarianceMethod::kDenseQr;
  const auto qr = Calibrate(Seed().nominal, Seed().nominal, data, options, &error);
  EXPECT_TRUE(qr) << error;
  options.covariance_method = CovarianceMethod::kCeresDenseSvd;
  const auto svd = Calibrate(Seed().nominal, Seed().nominal, data, options, &error);
  EXPECT_TRUE(svd) << error;
  if (!qr || !svd) return std::nullopt;
  EXPECT_TRUE(qr->covariance.ok && svd->covariance.ok);
  if (!qr->covariance.ok || !svd->covariance.ok) return std::nullopt;
  const double scale = qr->covariance.matrix.cwiseAbs().maxCoeff();
  EXPECT_LT((qr->covariance.matrix - svd->covariance.matrix).cwiseAbs().maxCoeff(), 1e-8 * scale);
  return qr;
}

TEST(Priors, VeryWidePriorsGiveTheNoPriorResult) {
  std::string error;
  const auto plain = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, {}, &error);
  ASSERT_TRUE(plain) << error;
  CalibrationOptions options;
  options.prior_length_mm = 1e6;
  options.prior_angle_rad = DegToRad(1e6);
  const auto wide = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, options, &error);
  ASSERT_TRUE(wide) << error;
  ASSERT_TRUE(wide->prior.has_value());
  ASSERT_EQ(wide->parameters.size(), plain->parameters.size());
  for (size_t k = 0; k < plain->parameters.size(); ++k) {
    const ParameterEstimate &a = plain->parameters[k], &b = wide->parameters[k];
    EXPECT_NEAR(b.estimate, a.estimate, 1e-6) << a.name;
    EXPECT_NEAR(*b.stddev, *a.stddev, 1e-6 * *a.stddev) << a.name;
    EXPECT_EQ(b.status, a.status) << a.name;
    if (a.status == ParameterStatus::kEstimated) {
      ASSERT_TRUE(b.prior_sigma && b.data_fraction) << a.name;
      EXPECT_GT(*b.data_fraction, 1.0 - 1e-9) << a.name;
    }
  }
  EXPECT_NEAR(wide->fit.effective_parameters, plain->fit.effective_parameters, 1e-6);
  EXPECT_EQ(plain->fit.effective_parameters, 23);
  EXPECT_NEAR(wide->fit.sigma_mm, plain->fit.sigma_mm, 1e-9);
}

// The MAP estimate and its posterior covariance, with a stated σ, against
// an independent Gauss–Newton on [J; W^½] written here (finite-difference
// Jacobian of the literal 4×4 product of seed eq. 1–2).
TEST(Priors, MapIsGaussNewtonWithThePriorRowsAndCovarianceIsTheirInverse) {
  sim::Rng rng(77);
  const ArmModel truth = Perturbed(Seed().nominal, 0.3, 0.05, &rng);
  Eigen::VectorXd center(6);
  center << 0.3, -0.6, 0.2, 0.9, -0.4, 0.5;
  const double noise = 0.05;
  const Observations data = Poses(truth, center, DegToRad(25), 25, noise, &rng);
  const double sigma_length = 0.3, sigma_angle = DegToRad(0.05);
  CalibrationOptions options;
  options.noise_mm = noise;
  options.prior_length_mm = sigma_length;
  options.prior_angle_rad = sigma_angle;
  std::string error;
  const auto r = Calibrate(Seed().nominal, Seed().nominal, data, options, &error);
  ASSERT_TRUE(r) << error;
  // Gauss–Newton on the parameters the calibration left free.
  const Eigen::VectorXd x0 = testing::Pack(Seed().nominal);
  const std::vector<ParameterId> ids = KinematicParameters(6, false);
  std::vector<int> free;
  Eigen::VectorXd w(ids.size());
  for (size_t k = 0; k < ids.size(); ++k) {
    w[k] = 1.0 / (IsAngle(ids[k].kind) ? sigma_angle : sigma_length);
    if (Find(*r, ParameterName(ids[k])).status == ParameterStatus::kEstimated) {
      free.push_back(static_cast<int>(k));
    }
  }
  ASSERT_EQ(free.size(), 23u);  // theta6 and alpha6 held: the structural couplings
  Eigen::VectorXd x = x0;
  Eigen::MatrixXd information;
  for (int it = 0; it < 30; ++it) {
    const Eigen::MatrixXd j = testing::FiniteDifferenceJacobian(x, data.points, free) / noise;
    const Eigen::VectorXd r_data = testing::Residuals(x, data.points) / noise;
    Eigen::VectorXd gradient = j.transpose() * r_data;
    information = j.transpose() * j;
    for (size_t c = 0; c < free.size(); ++c) {
      const int k = free[c];
      gradient[c] += w[k] * w[k] * (x[k] - x0[k]);
      information(c, c) += w[k] * w[k];
    }
    const Eigen::VectorXd step = information.ldlt().solve(-gradient);
    for (size_t c = 0; c < free.size(); ++c) x[free[c]] += step[c];
    if (step.norm() < 1e-13) break;
  }
  const Eigen::MatrixXd posterior = information.inverse();
  ASSERT_TRUE(r->covariance.ok) << r->covariance.failure;
  for (size_t c = 0; c < free.size(); ++c) {
    const ParameterEstimate& p = Find(*r, ParameterName(ids[free[c]]));
    EXPECT_NEAR(p.estimate, ToFileUnits(ids[free[c]].kind, x[free[c]]), 1e-6) << p.name;
    const auto row = std::find(r->covariance.names.begin(), r->covariance.names.end(), p.name) -
                     r->covariance.names.begin();
    for (size_t d = 0; d < free.size(); ++d) {
      const auto col = std::find(r->covariance.names.begin(), r->covariance.names.end(),
                                 ParameterName(ids[free[d]])) -
                       r->covariance.names.begin();
      EXPECT_NEAR(r->covariance.matrix(row, col), posterior(c, d),
                  1e-5 * std::sqrt(posterior(c, c) * posterior(d, d)))
          << p.name << " × " << ParameterName(ids[free[d]]);
    }
    EXPECT_NEAR(*p.data_fraction, 1.0 - posterior(c, c) * w[free[c]] * w[free[c]], 1e-5) << p.name;
  }
  // p_eff = trace((JᵀJ + W)⁻¹ JᵀJ) at the solution.
  const Eigen::MatrixXd j = testing::FiniteDifferenceJacobian(x, data.points, free) / noise;
  EXPECT_NEAR(r->fit.effective_parameters, (posterior * (j.transpose() * j)).trace(), 1e-4);
  EXPECT_LT(r->fit.effective_parameters, 23.0);
}

// The seed arm, 25 poses within ±25° of one configuration: priors of the
// perturbation's size give a model that extrapolates better over the
// workspace than the data alone (with --hold_unexcited).
TEST(Priors, ThinDataFromASmallRegionExtrapolateBetterWithPriors) {
  std::vector<double> with_prior, without;
  int well_excited_checked = 0;
  for (uint64_t draw = 0; draw < 10; ++draw) {
    sim::Rng rng(500 + draw);
    const ArmModel truth = Perturbed(Seed().nominal, 0.3, 0.05, &rng);
    const Observations data = Poses(truth, LocalCenter(&rng), DegToRad(25), 25, 0.05, &rng);
    Observations validation;
    validation.num_joints = 6;
    validation.points = WorkspacePoints(truth, 200, &rng);
    std::string error;
    CalibrationOptions plain;
    plain.hold_unexcited = true;
    const auto a = Calibrate(Seed().nominal, Seed().nominal, data, plain, &error);
    ASSERT_TRUE(a) << error;
    CalibrationOptions map = plain;
    map.prior_length_mm = 0.3;
    map.prior_angle_rad = DegToRad(0.05);
    const auto b = Calibrate(Seed().nominal, Seed().nominal, data, map, &error);
    ASSERT_TRUE(b) << error;
    without.push_back(
        ComputeErrorStatistics(PositionErrors(a->model, validation.points)).MeanAbsAveraged());
    with_prior.push_back(
        ComputeErrorStatistics(PositionErrors(b->model, validation.points)).MeanAbsAveraged());
    for (const ParameterEstimate& p : b->parameters) {
      if (!p.data_fraction) continue;
      // l is seen by every pose; a prior of 0.3 mm cannot compete.
      if (p.name == "l") {
        EXPECT_GT(*p.data_fraction, 0.9) << "draw " << draw;
        ++well_excited_checked;
      }
    }
  }
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  const double ratio = median(with_prior) / median(without);
  RecordProperty("ratio", std::to_string(ratio));
  std::printf("workspace mean |error|: %.4f mm with priors, %.4f mm without (ratio %.3f)\n",
              median(with_prior), median(without), ratio);
  EXPECT_LE(ratio, 0.7);
  EXPECT_EQ(well_excited_checked, 10);
}

// A coupled set is held where its priors are tightest: with a loose angle
// prior (1°) and lengths of 0.3 mm, Δa6 = -l·Δtheta6 (98 mm/rad) would
// move a6 by 1.7 mm for a 1° error of theta6, so a6 and d6 are held instead
// and theta6, alpha6 absorb their errors (0.18° for 0.3 mm). With a tight
// angle prior (0.05°) the order's choice stands. On thin local data (25
// poses within ±25°; theta6 and alpha6 off by 1° and 0.8°), holding theta6
// and alpha6 instead (--fix, the former choice) extrapolates worse over the
// workspace in most draws.
TEST(Priors, ACoupledSetIsHeldWhereItsPriorsAreTightest) {
  auto held = [](const CalibrationResult& r) {
    std::vector<std::string> names;
    for (const CouplingReport& c : r.identifiability.couplings) names.push_back(c.coupling.held);
    return names;
  };
  std::string error;
  CalibrationOptions tight;
  tight.prior_length_mm = 0.3;
  tight.prior_angle_rad = DegToRad(0.05);
  const auto order = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, tight, &error);
  ASSERT_TRUE(order) << error;
  EXPECT_EQ(held(*order), (std::vector<std::string>{"theta6", "alpha6"}));
  CalibrationOptions loose = tight;
  loose.prior_angle_rad = DegToRad(1.0);
  std::vector<double> chosen, former;
  for (uint64_t draw = 0; draw < 20; ++draw) {
    sim::Rng rng(900 + draw);
    ArmModel truth = Perturbed(Seed().nominal, 0.3, 0.05, &rng);
    truth.links[5].theta += DegToRad(1.0);
    truth.links[5].alpha += DegToRad(0.8);
    const Observations data = Poses(truth, LocalCenter(&rng), DegToRad(25), 25, 0.05, &rng);
    const std::vector<ReferencePoint> validation = WorkspacePoints(truth, 200, &rng);
    const auto a = Calibrate(Seed().nominal, Seed().nominal, data, loose, &error);
    ASSERT_TRUE(a) << error;
    EXPECT_EQ(held(*a), (std::vector<std::string>{"d6", "a6"})) << "draw " << draw;
    if (draw == 0) {
      bool said = false;
      for (const std::string& w : a->warnings) {
        said |= w.find(
                    "a6 is held at its initial value (of the set, its prior is the tightest "
                    "for its share of the coupling)") != std::string::npos;
      }
      EXPECT_TRUE(said);
    }
    CalibrationOptions forced = loose;
    forced.fix = {"theta6", "alpha6"};
    const auto b = Calibrate(Seed().nominal, Seed().nominal, data, forced, &error);
    ASSERT_TRUE(b) << error;
    chosen.push_back(ComputeErrorStatistics(PositionErrors(a->model, validation)).rms_3d);
    former.push_back(ComputeErrorStatistics(PositionErrors(b->model, validation)).rms_3d);
  }
  std::vector<double> ratios;
  for (size_t k = 0; k < chosen.size(); ++k) ratios.push_back(chosen[k] / former[k]);
  std::sort(ratios.begin(), ratios.end());
  std::printf(
      "workspace 3-D RMS, held where the priors are tightest / as the order chose: "
      "median %.3f, range %.3f to %.3f\n",
      ratios[ratios.size() / 2], ratios.front(), ratios.back());
  EXPECT_LT(ratios[ratios.size() / 2], 0.8);
}

// 60 poses of the seed arm within ±60° of one articulation, joint 4 never
// moving (σ = 0.05 mm): its offset is unexcited.
Observations JointFourFrozen() {
  sim::Rng rng(9);
  Eigen::VectorXd center(6);
  center << 0.2, -0.5, 0.4, 1.0, -0.3, 0.6;
  return Poses(Seed().table3, center, DegToRad(60), 60, 0.05, &rng, /*frozen=*/3);
}

// A joint that never moves: its offset is unexcited. Without a prior that is
// an error (or a hold); with one, the prior sets it, and says so.
TEST(Priors, WhatTheDataCannotSeeIsSetByThePrior) {
  const Observations data = JointFourFrozen();
  std::string error;
  EXPECT_FALSE(Calibrate(Seed().nominal, Seed().nominal, data, {}, &error));
  EXPECT_NE(error.find("not excited"), std::string::npos) << error;
  CalibrationOptions options;
  options.prior_length_mm = 0.5;
  options.prior_angle_rad = DegToRad(0.1);
  const auto r = Calibrate(Seed().nominal, Seed().nominal, data, options, &error);
  ASSERT_TRUE(r) << error;
  int prior_set = 0, data_set = 0;
  for (const ParameterEstimate& p : r->parameters) {
    if (!p.data_fraction) continue;
    if (*p.data_fraction < 0.5) {
      ++prior_set;
      bool said = false;
      for (const std::string& w : r->warnings) {
        said |= w.rfind(p.name + " is set by its prior (data ", 0) == 0 &&
                w.find("measure poses that move joint") != std::string::npos;
      }
      EXPECT_TRUE(said) << p.name;
    } else if (*p.data_fraction > 0.9) {
      ++data_set;
    }
  }
  EXPECT_GE(prior_set, 1);  // what joint 4's freeze hides
  EXPECT_GE(data_set, 15);  // the rest, well seen
  EXPECT_GT(*Find(*r, "l").data_fraction, 0.9);
  EXPECT_TRUE(r->covariance.ok) << r->covariance.failure;
}

// Under a robust loss the data's information shrinks by the M-estimator's
// factor, the priors' does not: what joint 4's freeze hides (data fraction
// about 0.5) keeps the stddev it has without a loss, the well-seen
// parameters' grow a little, and both covariance methods agree.
TEST(Priors, UnderARobustLossWhatTheDataCannotSeeKeepsItsPriorSigma) {
  const Observations data = JointFourFrozen();
  CalibrationOptions options;
  options.prior_length_mm = 0.5;
  options.prior_angle_rad = DegToRad(0.1);
  std::string error;
  const auto plain = Calibrate(Seed().nominal, Seed().nominal, data, options, &error);
  ASSERT_TRUE(plain) << error;
  options.loss = LossType::kCauchy;
  const auto qr = CalibrateWithBothCovarianceMethods(data, options);
  ASSERT_TRUE(qr);
  EXPECT_LT(qr->fit.covariance_factor, 0.9 * qr->fit.variance_factor);  // Cauchy's efficiency
  int prior_set = 0, data_set = 0;
  for (const ParameterEstimate& p : plain->parameters) {
    if (p.status != ParameterStatus::kEstimated) continue;
    ASSERT_TRUE(p.data_fraction && p.stddev) << p.name;
    const double robust = *testing::Find(*qr, p.name).stddev;
    if (*p.data_fraction < 0.6) {  // a combination the prior sets
      ++prior_set;
      EXPECT_NEAR(robust, *p.stddev, 0.02 * *p.stddev) << p.name;
    } else if (*p.data_fraction > 0.9) {
      ++data_set;
      EXPECT_GT(robust, *p.stddev) << p.name;
      EXPECT_LT(robust, 1.2 * *p.stddev) << p.name;
    }
  }
  EXPECT_GE(data_set, 15);
  EXPECT_GE(prior_set, 4);
}

// The posterior covariance by ceres::Covariance on the problem with its
// prior blocks is the one from the R factor with the prior rows; and a
// robust loss with outlier rejection keeps the priors and their weight.
TEST(Priors, BothCovarianceMethodsAgreeAndRejectionKeepsThePriors) {
  sim::Rng rng(21);
  Eigen::VectorXd center(6);
  center << -0.2, 0.4, -0.3, 0.8, 0.5, -0.6;
  Observations data = Poses(Seed().table3, center, DegToRad(30), 30, 0.05, &rng);
  data.points[4].position_mm.x() += 3.0;  // a gross error
  CalibrationOptions options;
  options.prior_length_mm = 0.3;
  options.prior_angle_rad = DegToRad(0.05);
  ASSERT_TRUE(CalibrateWithBothCovarianceMethods(data, options));
  options.loss = LossType::kCauchy;
  options.reject_outliers = true;
  std::string error;
  const auto robust = Calibrate(Seed().nominal, Seed().nominal, data, options, &error);
  ASSERT_TRUE(robust) << error;
  EXPECT_EQ(robust->robust.num_rejected, 1);
  EXPECT_EQ(robust->robust.outliers[0].index, 4);
  int with_prior = 0;
  for (const ParameterEstimate& p : robust->parameters) with_prior += p.data_fraction.has_value();
  EXPECT_EQ(with_prior, 23);
  EXPECT_LT(robust->fit.effective_parameters, 23.0);
}

TEST(Priors, PerParameterOverridesAndUnknownNames) {
  ArmModel nominal = Seed().nominal;
  ParameterPrior prior;
  prior.length_mm = 0.5;
  prior.parameters = {{"d3", 0.01, 7, 3}, {"seat_Q_x", 1.0, 8, 3}};
  prior.source = "m.yaml";
  nominal.prior = prior;
  std::string error;
  const auto r = Calibrate(nominal, nominal, Seed().ident, {}, &error);
  ASSERT_TRUE(r) << error;
  EXPECT_DOUBLE_EQ(*Find(*r, "d3").prior_sigma, 0.01);
  EXPECT_DOUBLE_EQ(*Find(*r, "d2").prior_sigma, 0.5);
  EXPECT_FALSE(Find(*r, "theta2").prior_sigma.has_value());  // no angle prior
  EXPECT_NE(std::find(r->warnings.begin(), r->warnings.end(),
                      "m.yaml:8:3: prior.parameters: seat_Q_x is not a parameter of this "
                      "calibration; its prior is ignored"),
            r->warnings.end());
  // --noprior: the model's prior is ignored.
  CalibrationOptions options;
  options.use_model_prior = false;
  const auto none = Calibrate(nominal, nominal, Seed().ident, options, &error);
  ASSERT_TRUE(none) << error;
  EXPECT_FALSE(none->prior.has_value());
  EXPECT_FALSE(Find(*none, "d3").prior_sigma.has_value());
}

// Angles are reported, and written, within (−180°, 180°]: the same arm.
TEST(Priors, EstimatedAnglesAreWrapped) {
  ArmModel start = Seed().nominal;
  start.links[2].theta += 4 * kPi;  // two turns off: the same arm
  std::string error;
  const auto r = Calibrate(Seed().nominal, start, Seed().ident, {}, &error);
  ASSERT_TRUE(r) << error;
  for (const DhLink& link : r->model.links) {
    EXPECT_GT(link.theta, -kPi);
    EXPECT_LE(link.theta, kPi);
    EXPECT_GT(link.alpha, -kPi);
    EXPECT_LE(link.alpha, kPi);
  }
  const auto plain = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, {}, &error);
  EXPECT_NEAR(Find(*r, "theta3").estimate, Find(*plain, "theta3").estimate, 1e-6);
}

}  // namespace
}  // namespace armcal
