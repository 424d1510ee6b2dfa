// Industrial arms: Hayati's beta for nearly parallel axes and Craig's
// modified DH, on simulated truth.
#include <gtest/gtest.h>

#include <Eigen/Dense>

#include "../testing/calibration_results.h"
#include "../testing/independent_fk.h"
#include "../testing/seed_data.h"
#include "../testing/test_arms.h"
#include "armcal/calib/calibrator.h"
#include "armcal/eval/error_statistics.h"
#include "armcal/eval/point_uncertainty.h"
#include "armcal/eval/seat_statistics.h"
#include "armcal/io/model_io.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/probe_covariance.h"
#include "armcal/sim/simulator.h"

namespace armcal {
namespace {

using testing::SourcePath;

using testing::Find;

double Rms(const ArmModel& model, const Observations& data) {
  return ComputeErrorStatistics(PositionErrors(model, data.points)).rms_3d;
}

ArmModel Industrial() { return io::LoadModel(SourcePath("config/industrial6_nominal.yaml")); }

// The industrial arm with axis 3 tilted 0.05° about y from parallel to axis
// 2, and its other parameters off by about 0.1 mm / 0.02°.
ArmModel IndustrialTruth() {
  sim::Rng rng(23);
  ArmModel truth = sim::PerturbModel(Industrial(), 0.1, 0.02, &rng);
  truth.links[1].beta = DegToRad(0.05);
  return truth;
}

struct BetaCase {
  Observations ident, valid;
  ArmModel truth = IndustrialTruth();
  BetaCase() {
    ident = testing::SimulateObservations(truth, 60, 0.05, 71);
    valid = testing::SimulateObservations(truth, 300, 0.05, 72);
  }
};
const BetaCase& Beta() {
  static const BetaCase c;
  return c;
}

TEST(Beta, HeldDOfTheBetaLinkAndCalibratesToTheNoiseFloor) {
  const ArmModel nominal = Industrial();
  std::string error;
  const auto r = Calibrate(nominal, nominal, Beta().ident, {}, &error);
  ASSERT_TRUE(r) << error;
  // Identifiability finds d2 coupled (with d3, axes 2 and 3 parallel) and holds it.
  EXPECT_EQ(Find(*r, "d2").status, ParameterStatus::kFixedCoupled);
  bool d2_coupled_with_d3 = false;
  for (const CouplingReport& c : r->identifiability.couplings) {
    if (c.coupling.held == "d2") {
      d2_coupled_with_d3 = std::find(c.coupling.partners.begin(), c.coupling.partners.end(),
                                     "d3") != c.coupling.partners.end();
    }
  }
  EXPECT_TRUE(d2_coupled_with_d3);
  const ParameterEstimate& beta2 = Find(*r, "beta2");
  EXPECT_EQ(beta2.status, ParameterStatus::kEstimated);
  EXPECT_EQ(beta2.unit, "deg");
  EXPECT_NEAR(beta2.estimate, 0.05, 4 * *beta2.stddev);
  EXPECT_TRUE(r->identifiability.near_parallel.empty());
  // The noise floor: the truth's own error on the (noisy) validation poses.
  const double floor = Rms(Beta().truth, Beta().valid);
  const double calibrated = Rms(r->model, Beta().valid);
  EXPECT_LE(calibrated, 1.25 * floor) << "floor " << floor;

  // The standard errors against an independent reference: σ̂²(JᵀJ)⁻¹ with J
  // by central differences of the literal matrix product, over the free
  // parameters at armcal's estimate.
  std::vector<ParameterId> free;
  for (const ParameterEstimate& p : r->parameters) {
    if (p.status == ParameterStatus::kEstimated) free.push_back(p.id);
  }
  const std::vector<ReferencePoint>& points = Beta().ident.points;
  auto residuals = [&](const ArmModel& m) {
    Eigen::VectorXd res(3 * points.size());
    for (size_t k = 0; k < points.size(); ++k) {
      res.segment<3>(3 * k) =
          testing::ByLiteralProduct(m, points[k].joints_rad.data()) - points[k].position_mm;
    }
    return res;
  };
  Eigen::MatrixXd j(3 * points.size(), free.size());
  for (size_t c = 0; c < free.size(); ++c) {
    ArmModel plus = r->model, minus = r->model;
    const double h = 1e-6;
    SetParameter(&plus, free[c], GetParameter(r->model, free[c]) + h);
    SetParameter(&minus, free[c], GetParameter(r->model, free[c]) - h);
    j.col(c) = (residuals(plus) - residuals(minus)) / (2 * h);
  }
  const double dof = static_cast<double>(j.rows() - j.cols());
  const double s2 = residuals(r->model).squaredNorm() / dof;
  const Eigen::MatrixXd cov = s2 * (j.transpose() * j).inverse();
  for (size_t c = 0; c < free.size(); ++c) {
    const double reference = ToFileUnits(free[c].kind, std::sqrt(cov(c, c)));
    const ParameterEstimate& p = Find(*r, ParameterName(free[c]));
    EXPECT_NEAR(*p.stddev, reference, 0.05 * reference) << p.name;
  }
  // The calibrated model carries beta back to its file and its covariance
  // to the points.
  const ArmModel back = io::ParseModel(io::ModelToYaml(r->model), "memory");
  EXPECT_TRUE(back.links[1].has_beta);
  EXPECT_NEAR(back.links[1].beta, r->model.links[1].beta, DegToRad(1e-9));
  const ProbeCovariance uncertainty(back);
  const std::vector<Eigen::Matrix3d> expected =
      PointCovariances(*r, {Beta().valid.points.begin(), Beta().valid.points.begin() + 5});
  for (size_t i = 0; i < expected.size(); ++i) {
    const Eigen::Matrix3d c = uncertainty.Covariance(Beta().valid.points[i].joints_rad.data());
    EXPECT_LT((c - expected[i]).norm(), 1e-9 * expected[i].norm());
  }
}

// beta is wrapped into (−180°, 180°] as theta and alpha are: a start two
// turns off is the same arm, and a solve that ends turns away (noise of
// 1e5 mm on a random arm of a millimetre put a beta beyond 1e6°) is not
// refused as out of range.
TEST(Beta, EstimatedBetaIsWrapped) {
  const ArmModel nominal = Industrial();
  ArmModel start = nominal;
  start.links[1].beta += 4 * kPi;
  std::string error;
  const auto r = Calibrate(nominal, start, Beta().ident, {}, &error);
  ASSERT_TRUE(r) << error;
  EXPECT_GT(r->model.links[1].beta, -kPi);
  EXPECT_LE(r->model.links[1].beta, kPi);
  const auto plain = Calibrate(nominal, nominal, Beta().ident, {}, &error);
  ASSERT_TRUE(plain) << error;
  EXPECT_NEAR(r->model.links[1].beta, plain->model.links[1].beta, 1e-9);
}

TEST(Beta, PlainDhOnTheSameDataIsToldAboutTheNearlyParallelAxes) {
  ArmModel plain = Industrial();
  plain.links[1].has_beta = false;
  std::string error;
  const double floor = Rms(Beta().truth, Beta().valid);
  // In dh the twist of axes 2 and 3 is link 2's alpha; in mdh it is row
  // 3's, and row 3 is the one to take beta.
  for (const auto& [model, link] : {std::pair{plain, 2}, {testing::ToModifiedDh(plain), 3}}) {
    const std::string form = DhConventionName(model.convention);
    const auto r = Calibrate(model, model, Beta().ident, {}, &error);
    ASSERT_TRUE(r) << form << ": " << error;
    ASSERT_EQ(r->identifiability.near_parallel.size(), 1u) << form;
    const NearParallelAxes& axes = r->identifiability.near_parallel[0];
    EXPECT_EQ(axes.axis, 2) << form;
    EXPECT_EQ(axes.link, link) << form;
    EXPECT_LT(axes.angle_deg, 0.5) << form;
    EXPECT_EQ(axes.offsets, (std::vector<std::string>{"d2", "d3"})) << form;
    EXPECT_NE(axes.message.find("axes 2 and 3 are"), std::string::npos) << axes.message;
    EXPECT_NE(axes.message.find("add beta: 0 to link " + std::to_string(link) + " (Hayati)"),
              std::string::npos)
        << axes.message;
    EXPECT_NE(std::find(r->warnings.begin(), r->warnings.end(), axes.message), r->warnings.end());
    // What the warning is about: the plain model cannot reach the floor.
    EXPECT_GT(Rms(r->model, Beta().valid), 2.0 * floor) << form;
    // The remedy tried: the calibration with beta finds the truth's tilt,
    // and the F test says that the data show it.
    ASSERT_TRUE(axes.with_beta) << form;
    const NearParallelAxes::BetaTrial& t = *axes.with_beta;
    std::printf("%s: %s\n", form.c_str(), axes.message.c_str());
    ASSERT_TRUE(t.beta_stddev_deg) << form;
    EXPECT_NEAR(t.beta_deg, RadToDeg(Beta().truth.links[1].beta), 3.0 * *t.beta_stddev_deg) << form;
    EXPECT_LT(t.fit_rms_mm, 0.5 * r->fit.rms_mm) << form;
    EXPECT_NEAR(t.dof_beta, 1.0, 1e-9) << form;
    EXPECT_LT(t.p_value, 1e-10) << form;
    EXPECT_TRUE(t.tilt_shown) << form;
    EXPECT_NE(axes.message.find("Calibrated with it: beta" + std::to_string(link)),
              std::string::npos)
        << axes.message;
    EXPECT_NE(axes.message.find("the data show the tilt"), std::string::npos) << axes.message;
  }
  // The trial is the calibration from the model with beta: the same estimate.
  const auto with_beta = Calibrate(Industrial(), Industrial(), Beta().ident, {}, &error);
  ASSERT_TRUE(with_beta) << error;
  const auto plain_result = Calibrate(plain, plain, Beta().ident, {}, &error);
  ASSERT_TRUE(plain_result) << error;
  EXPECT_NEAR(plain_result->identifiability.near_parallel[0].with_beta->beta_deg,
              Find(*with_beta, "beta2").estimate, 1e-9);
  EXPECT_NEAR(plain_result->identifiability.near_parallel[0].with_beta->fit_rms_mm,
              with_beta->fit.rms_mm, 1e-12);
  // With the noise stated, the failed χ² test names the tilt among its causes.
  CalibrationOptions stated;
  stated.noise_mm = 0.05;
  const auto chi2 = Calibrate(plain, plain, Beta().ident, stated, &error);
  ASSERT_TRUE(chi2) << error;
  EXPECT_FALSE(chi2->fit.chi2_passed);
  EXPECT_EQ(AxesWithShownTilt(chi2->identifiability), "axes 2 and 3");
  bool named = false;
  for (const std::string& w : chi2->warnings) {
    named |=
        w.rfind("χ² test failed", 0) == 0 &&
        w.find("among them the tilt of axes 2 and 3, which no beta describes") != std::string::npos;
  }
  EXPECT_TRUE(named);
  // With beta on row 3 (the mdh form of the dh model with beta2) there is
  // nothing to name.
  const auto mdh_beta = Calibrate(testing::ToModifiedDh(Industrial()),
                                  testing::ToModifiedDh(Industrial()), Beta().ident, {}, &error);
  ASSERT_TRUE(mdh_beta) << error;
  EXPECT_TRUE(mdh_beta->identifiability.near_parallel.empty());
  // Axes that are not nearly parallel are not named (the seed arm).
  const auto seed = Calibrate(testing::Seed().nominal, testing::Seed().nominal,
                              testing::Seed().ident, {}, &error);
  ASSERT_TRUE(seed) << error;
  EXPECT_TRUE(seed->identifiability.near_parallel.empty());
}

// Reference points and noisier seat touches, neither with a σ: the trial of
// beta is solved at the weights the calibration gave each kind, so that its
// F test compares like with like; it gives what the same data with those σ
// stated give. (Weighing the kinds again, the trial's whitened squares
// would come out near its degrees of freedom whatever the tilt.)
TEST(Beta, TheTrialWeighsEachKindAsTheCalibrationDid) {
  ArmModel plain = Industrial();
  plain.links[1].has_beta = false;
  const ArmModel& truth = Beta().truth;
  sim::SimulationOptions o;
  o.num_poses = 0;
  sim::Rng rng(31);
  for (int s = 0; s < 3; ++s) {
    Eigen::VectorXd q(truth.num_joints());
    for (int j = 0; j < q.size(); ++j) q[j] = DegToRad(rng.Uniform(-40.0, 40.0));
    o.seats["S" + std::to_string(s)] = ProbePosition(truth, q.data());
  }
  o.touches_per_seat = 15;
  o.touch_noise_mm = 0.2;
  o.seed = 32;
  Observations data = testing::SimulateObservations(truth, o);
  data.points = Beta().ident.points;
  data.lengths = {testing::BallBar(o.seats, "S0", "S1", 0.001)};
  std::string error;
  const auto r = Calibrate(plain, plain, data, {}, &error);
  ASSERT_TRUE(r) << error;
  // The points' σ holds the tilt the model misses (0.18 mm against their
  // noise of 0.05 mm); the touches' is their noise, 0.2 mm.
  EXPECT_GT(r->fit.sigma_points_mm, 0.05);
  EXPECT_NEAR(r->fit.sigma_seat_touches_mm, 0.2, 0.05);
  std::printf("σ by kind: points %.4f mm, touches %.4f mm\n", r->fit.sigma_points_mm,
              r->fit.sigma_seat_touches_mm);
  ASSERT_EQ(r->identifiability.near_parallel.size(), 1u);
  const auto& t = r->identifiability.near_parallel[0].with_beta;
  ASSERT_TRUE(t);
  EXPECT_TRUE(t->tilt_shown);
  EXPECT_LT(t->p_value, 1e-10);
  const Observations stated = testing::WithKindSigmas(data, r->fit);
  const auto s = Calibrate(plain, plain, stated, {}, &error);
  ASSERT_TRUE(s) << error;
  ASSERT_EQ(s->identifiability.near_parallel.size(), 1u);
  const auto& u = s->identifiability.near_parallel[0].with_beta;
  ASSERT_TRUE(u);
  std::printf("F of the trial: %.6g by kind, %.6g with the σ stated\n", t->f_statistic,
              u->f_statistic);
  EXPECT_NEAR(t->f_statistic, u->f_statistic, 1e-6 * u->f_statistic);
  EXPECT_NEAR(t->beta_deg, u->beta_deg, 1e-9);
}

// Where the truth's axes are parallel but for their twist (beta 0), the
// trial's test has its null distribution: over 100 simulated arms, p < 0.05
// about 5 times in 100. Without a loss that is the nested models' F test;
// under a robust loss, whose solve does not minimise the whitened squares,
// Wald's test of beta.
TEST(Beta, WithoutATiltTheTrialOfBetaFindsNoneBeyondChance) {
  ArmModel plain = Industrial();
  plain.links[1].has_beta = false;
  for (const LossType loss : {LossType::kNone, LossType::kHuber, LossType::kCauchy}) {
    CalibrationOptions options;
    options.loss = loss;
    int shown = 0;
    double mean_p = 0.0;
    constexpr int kArms = 100;
    for (int k = 0; k < kArms; ++k) {
      sim::Rng rng(500 + k);
      const ArmModel truth = sim::PerturbModel(plain, 0.1, 0.02, &rng);
      const Observations data = testing::SimulateObservations(truth, 60, 0.05, 900 + k);
      std::string error;
      const auto r = Calibrate(plain, plain, data, options, &error);
      ASSERT_TRUE(r) << error;
      ASSERT_EQ(r->identifiability.near_parallel.size(), 1u);
      const auto& t = r->identifiability.near_parallel[0].with_beta;
      ASSERT_TRUE(t);
      if (loss == LossType::kNone) {
        EXPECT_EQ(t->test, NearParallelAxes::BetaTrial::Test::kNestedF);
      } else {
        EXPECT_EQ(t->test, NearParallelAxes::BetaTrial::Test::kWald);
        EXPECT_EQ(t->dof_beta, 1.0);
      }
      shown += t->tilt_shown;
      mean_p += t->p_value / kArms;
      if (!t->tilt_shown) {
        EXPECT_NE(r->identifiability.near_parallel[0].message.find(
                      "within the noise, the data show no tilt"),
                  std::string::npos);
      }
    }
    std::printf("%s loss, trial of beta without a tilt: p < 0.05 in %d of %d, mean p %.3f\n",
                LossTypeName(loss), shown, kArms, mean_p);
    EXPECT_LE(shown, 12) << LossTypeName(loss);  // binomial(100, 0.05): 5 ± 2.2
    if (loss == LossType::kNone) {
      EXPECT_NEAR(mean_p, 0.5, 0.1);
    } else {
      EXPECT_GT(mean_p, 0.4) << LossTypeName(loss);
      EXPECT_LT(mean_p, 0.7) << LossTypeName(loss);
    }
  }
}

// Six gross errors (2–3 mm) among the 60 poses of the tilted arm: without a
// loss they swamp the nested F test; under Cauchy, Wald's test of beta still
// shows the tilt, stated as such.
TEST(Beta, UnderARobustLossWaldsTestShowsTheTiltThroughOutliers) {
  ArmModel plain = Industrial();
  plain.links[1].has_beta = false;
  Observations data = Beta().ident;
  for (size_t i = 2; i < data.points.size(); i += 10) {
    data.points[i].position_mm.x() += (i % 20 == 2 ? 2.0 : -2.5);
  }
  std::string error;
  const auto plain_fit = Calibrate(plain, plain, data, {}, &error);
  ASSERT_TRUE(plain_fit) << error;
  const auto& f = plain_fit->identifiability.near_parallel.at(0).with_beta;
  ASSERT_TRUE(f);
  EXPECT_EQ(f->test, NearParallelAxes::BetaTrial::Test::kNestedF);
  std::printf("without a loss: F = %.3g on %.3g and %.4g, p = %.2g\n", f->f_statistic, f->dof_beta,
              f->dof_residual, f->p_value);
  CalibrationOptions cauchy;
  cauchy.loss = LossType::kCauchy;
  for (const bool stated : {false, true}) {
    cauchy.noise_mm = stated ? 0.05 : 0.0;
    const auto r = Calibrate(plain, plain, data, cauchy, &error);
    ASSERT_TRUE(r) << error;
    const NearParallelAxes& axes = r->identifiability.near_parallel.at(0);
    ASSERT_TRUE(axes.with_beta);
    const NearParallelAxes::BetaTrial& t = *axes.with_beta;
    std::printf("%s\n", axes.message.c_str());
    EXPECT_EQ(t.test, NearParallelAxes::BetaTrial::Test::kWald);
    ASSERT_TRUE(t.beta_stddev_deg);
    EXPECT_NEAR(t.beta_deg, 0.05, 3.0 * *t.beta_stddev_deg);
    EXPECT_NEAR(t.f_statistic, std::pow(t.beta_deg / *t.beta_stddev_deg, 2), 1e-9 * t.f_statistic);
    EXPECT_EQ(std::isinf(t.dof_residual), stated);
    EXPECT_TRUE(t.tilt_shown);
    EXPECT_GT(t.f_statistic, 10.0 * f->f_statistic);
    EXPECT_NE(axes.message.find(stated ? "Wald test of beta under the cauchy loss, χ² = "
                                       : "Wald test of beta under the cauchy loss, F = "),
              std::string::npos)
        << axes.message;
  }
}

// Axes 2 and 3 parallel where axis 3 carries only the probe, on it: joint 3
// moves nothing, so no data tell axis 3's tilt. The calibration with beta
// holds beta3 as coupled; the axes are listed, but not as a warning, and
// theta3's coupling says that joint 3 moves nothing.
TEST(Beta, ATiltNoDataCanTellIsNotAWarning) {
  const ArmModel plain = testing::ProbeOnAxisArm();
  sim::Rng rng(7);
  const ArmModel truth = sim::PerturbModel(plain, 0.3, 0.05, &rng);
  std::string error;
  const auto r =
      Calibrate(plain, plain, testing::SimulateObservations(truth, 60, 0.02, 8), {}, &error);
  ASSERT_TRUE(r) << error;
  ASSERT_EQ(r->identifiability.near_parallel.size(), 1u);
  const NearParallelAxes& axes = r->identifiability.near_parallel[0];
  EXPECT_EQ(axes.link, 3);
  ASSERT_TRUE(axes.with_beta);
  EXPECT_FALSE(axes.with_beta->beta_determined);
  EXPECT_FALSE(axes.with_beta->tilt_shown);
  EXPECT_NE(axes.message.find("the data cannot tell the tilt of axis 3"), std::string::npos)
      << axes.message;
  // What joint 3's coupling says: it moves nothing, and only joint 3.
  int moves_nothing = 0;
  for (const std::string& w : r->warnings) {
    EXPECT_EQ(w.find("from parallel"), std::string::npos) << w;
    moves_nothing += w.find("does not move the probe") != std::string::npos;
    if (w.find("does not move the probe") != std::string::npos) {
      EXPECT_NE(w.find("Δtheta3 does not change any residual: joint 3 does not move the probe "
                       "(its axis passes through the probe tip)"),
                std::string::npos)
          << w;
    }
  }
  EXPECT_EQ(moves_nothing, 1);
}

// A 7-joint arm given in MDH calibrates to the validation error of its DH
// form. Its DH form places axis 1 on the base z axis, so the MDH form holds
// row 1's alpha1 and a1 there too; its last twist is -90°, so probe_x and
// probe_y (which carry the DH arm's a7 and alpha7) are freed.
TEST(Mdh, SevenJointArmCalibratesLikeItsDhForm) {
  const ArmModel dh = testing::SevenJointArm();
  ArmModel mdh = testing::ToModifiedDh(dh);
  mdh.fixed = {"alpha1", "a1"};
  sim::Rng rng(17);
  const ArmModel truth = sim::PerturbModel(dh, 0.2, 0.03, &rng);
  const Observations ident = testing::SimulateObservations(truth, 60, 0.05, 81);
  const Observations valid = testing::SimulateObservations(truth, 300, 0.0, 82);
  std::string error;
  const auto by_dh = Calibrate(dh, dh, ident, {}, &error);
  ASSERT_TRUE(by_dh) << error;
  CalibrationOptions options;
  options.free = {"probe_x", "probe_y"};
  const auto by_mdh = Calibrate(mdh, mdh, ident, options, &error);
  ASSERT_TRUE(by_mdh) << error;
  EXPECT_EQ(by_mdh->model.convention, DhConvention::kModified);
  const double e_dh = Rms(by_dh->model, valid), e_mdh = Rms(by_mdh->model, valid);
  EXPECT_NEAR(e_mdh / e_dh, 1.0, 0.02) << "dh " << e_dh << " mdh " << e_mdh;
  EXPECT_EQ(by_mdh->identifiability.num_free, by_dh->identifiability.num_free);
}

// Seats with lengths, priors, a robust loss and both covariance methods on
// the beta (dh) and the mdh forms of the industrial arm, from its truth.
TEST(Conventions, EveryDataTypeAndOptionWorksWithBetaAndMdh) {
  ArmModel mdh_truth = testing::ToModifiedDh(Beta().truth);
  mdh_truth.fixed.clear();
  ArmModel mdh_nominal = io::LoadModel(SourcePath("config/industrial6_nominal_mdh.yaml"));
  const std::vector<std::pair<ArmModel, ArmModel>> forms = {{Industrial(), Beta().truth},
                                                            {mdh_nominal, mdh_truth}};
  for (const auto& [nominal, truth] : forms) {
    SCOPED_TRACE(DhConventionName(nominal.convention));
    // Seats where the truth reaches: three probe positions of random poses.
    sim::SimulationOptions o;
    o.num_poses = 0;
    o.touches_per_seat = 20;
    o.touch_noise_mm = 0.01;
    o.seed = 5;
    const double reach[3][6] = {
        {10, -60, 20, 30, 40, 50}, {-40, -80, 60, -20, -50, 10}, {70, -30, -10, 90, 30, -60}};
    for (int s = 0; s < 3; ++s) {
      double q[6];
      for (int j = 0; j < 6; ++j) q[j] = DegToRad(reach[s][j]);
      o.seats[std::string(1, "ABC"[s])] = ProbePosition(truth, q);
    }
    Observations seats = testing::SimulateObservations(truth, o);
    seats.lengths = {testing::BallBar(o.seats, "A", "B", 0.001),
                     testing::BallBar(o.seats, "B", "C", 0.001)};
    CalibrationOptions free_probe;
    free_probe.free = nominal.convention == DhConvention::kModified
                          ? std::vector<std::string>{"probe_x", "probe_y"}
                          : std::vector<std::string>{};
    std::string error;
    const auto by_seats = Calibrate(nominal, nominal, seats, free_probe, &error);
    ASSERT_TRUE(by_seats) << error;
    const double aligned =
        ComputeErrorStatistics(AlignedPositionErrors(by_seats->model, Beta().valid.points)).rms_3d;
    EXPECT_LT(aligned, 1.25 * Rms(Beta().truth, Beta().valid)) << aligned;

    // Priors and a Cauchy loss with reference points; the covariance by
    // ceres::Covariance agrees with armcal's own.
    CalibrationOptions options = free_probe;
    options.prior_length_mm = 0.5;
    options.prior_angle_rad = DegToRad(0.1);
    options.loss = LossType::kCauchy;
    const Observations points = testing::SimulateObservations(truth, 60, 0.05, 91);
    const auto robust = Calibrate(nominal, nominal, points, options, &error);
    ASSERT_TRUE(robust) << error;
    EXPECT_LT(Rms(robust->model, Beta().valid), 1.25 * Rms(Beta().truth, Beta().valid));
    const std::string beta = nominal.convention == DhConvention::kModified ? "beta3" : "beta2";
    EXPECT_TRUE(Find(*robust, beta).prior_sigma.has_value());
    CalibrationOptions plain = free_probe;
    const auto qr = Calibrate(nominal, nominal, points, plain, &error);
    ASSERT_TRUE(qr) << error;
    plain.covariance_method = CovarianceMethod::kCeresDenseSvd;
    const auto svd = Calibrate(nominal, nominal, points, plain, &error);
    ASSERT_TRUE(svd) << error;
    for (size_t k = 0; k < qr->parameters.size(); ++k) {
      const ParameterEstimate& a = qr->parameters[k];
      EXPECT_NEAR(*svd->parameters[k].stddev, *a.stddev, 1e-6 * *a.stddev + 1e-12) << a.name;
    }
  }
}

}  // namespace
}  // namespace armcal
