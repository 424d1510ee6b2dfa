#include "armcal/calib/covariance.h"

#include <gtest/gtest.h>

#include <optional>
#include <stdexcept>
#include <thread>

#include "../testing/independent_fk.h"
#include "../testing/seed_data.h"
#include "../testing/test_arms.h"
#include "armcal/calib/calibration_problem.h"
#include "armcal/calib/calibrator.h"
#include "armcal/calib/distributions.h"
#include "armcal/eval/error_statistics.h"
#include "armcal/eval/point_uncertainty.h"
#include "armcal/eval/seat_statistics.h"
#include "armcal/io/input_error.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_csv.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/probe_covariance.h"
#include "armcal/sim/simulator.h"

namespace armcal {
namespace {

using testing::SourcePath;

using testing::Seed;

TEST(Distributions, KnownValues) {
  EXPECT_NEAR(ChiSquareUpperTail(3.841458820694124, 1), 0.05, 1e-10);
  EXPECT_NEAR(ChiSquareUpperTail(18.307038053275146, 10), 0.05, 1e-10);
  EXPECT_NEAR(ChiSquareUpperTail(124.34211340400407, 100), 0.05, 1e-9);
  EXPECT_NEAR(ChiSquareUpperTail(2.0, 2), std::exp(-1.0), 1e-12);  // k = 2: e^{-x/2}
  EXPECT_NEAR(NormalQuantile(0.975), 1.959963984540054, 1e-10);
  EXPECT_NEAR(NormalQuantile(0.001), -3.090232306167813, 1e-9);
  // Reference values to 17 digits from mpmath (50 digits).
  EXPECT_NEAR(StudentTQuantile(0.975, 1), 12.706204736174705, 1e-12);
  EXPECT_NEAR(StudentTQuantile(0.975, 2), 4.3026527297494639, 1e-12);
  EXPECT_NEAR(StudentTQuantile(0.975, 7.5), 2.3330396268649746, 1e-12);
  EXPECT_NEAR(StudentTQuantile(0.975, 10), 2.2281388519862747, 1e-12);
  EXPECT_NEAR(StudentTQuantile(0.975, 127), 1.9788195347028542, 1e-12);
  EXPECT_NEAR(StudentTQuantile(0.025, 127), -1.9788195347028542, 1e-12);
  EXPECT_EQ(StudentTQuantile(0.975, 1e8), NormalQuantile(0.975));
  // χ² at its mean with the degrees of freedom of 33,000, 100,000 and
  // 333,000 poses: a series cut off after 1,000 or 2,000 terms gives 0.4994,
  // 0.5046 and 0.578 here.
  EXPECT_NEAR(ChiSquareUpperTail(1e5, 1e5), 0.49940529189520669, 1e-10);
  EXPECT_NEAR(ChiSquareUpperTail(3e5, 3e5), 0.49965664514104051, 1e-7);
  EXPECT_NEAR(ChiSquareUpperTail(1e6 - 1414.2135623730951, 1e6), 0.84134482680665003, 1e-7);
  EXPECT_NEAR(ChiSquareUpperTail(1e6, 1e6), 0.4998119368033945, 1e-7);
  // A small lower tail keeps its digits (1 − the upper tail would be 0).
  EXPECT_NEAR(ChiSquareLowerTail(1e-6, 5) / 5.3192285056276603e-17, 1.0, 1e-9);
  EXPECT_NEAR(ChiSquareLowerTail(16.0, 3), 1.0 - ChiSquareUpperTail(16.0, 3), 1e-15);
  EXPECT_NEAR(ChiSquareLowerTail(1e6 - 1414.2135623730951, 1e6), 1.0 - 0.84134482680665003, 1e-7);
  // F upper tails (scipy.stats.f.sf): both branches of the continued fraction.
  EXPECT_NEAR(FUpperTail(1.0216976287241983, 23, 127), 0.4438855774594719, 1e-12);
  EXPECT_NEAR(FUpperTail(1.7039506778954259, 26, 34), 0.07221546576837684, 1e-12);
  EXPECT_NEAR(FUpperTail(3.0, 1, 1), 1.0 / 3.0, 1e-12);
  EXPECT_NEAR(FUpperTail(0.5, 5, 2), 0.7699518541666883, 1e-12);
  EXPECT_NEAR(FUpperTail(2.5, 10, 1000), 0.005755889047227843, 1e-12);
  EXPECT_NEAR(FUpperTail(1.0, 100, 100), 0.5, 1e-12);
  EXPECT_NEAR(FUpperTail(1.6146596341648822, 23, 127), 0.05, 1e-12);
  // The lower tail keeps the digits of a small one (mpmath, 50 digits).
  EXPECT_NEAR(FLowerTail(0.5, 5, 2), 0.23004814583331172, 1e-12);
  EXPECT_NEAR(FLowerTail(0.2263, 68.08, 149), 1.0812203493494982e-10, 1e-21);
  EXPECT_NEAR(FLowerTail(0.25, 300, 35), 2.1559296464226557e-11, 1e-22);
  EXPECT_NEAR(FLowerTail(2.5, 10, 1000) + FUpperTail(2.5, 10, 1000), 1.0, 1e-14);
  EXPECT_EQ(FLowerTail(0.0, 3, 4), 0.0);
  EXPECT_TRUE(std::isnan(FLowerTail(1.0, 0, 4)));
  EXPECT_EQ(FUpperTail(0.0, 3, 10), 1.0);
  EXPECT_TRUE(std::isnan(FUpperTail(1.0, 0, 10)));
  // The ends of the quantiles are infinite; beyond them is no probability.
  EXPECT_EQ(NormalQuantile(0.0), -INFINITY);
  EXPECT_EQ(StudentTQuantile(1.0, 5), INFINITY);
  for (double p : {-0.1, 1.5, double{NAN}}) {
    EXPECT_TRUE(std::isnan(NormalQuantile(p))) << p;
    EXPECT_TRUE(std::isnan(StudentTQuantile(p, 5))) << p;
  }
}

TEST(Covariance, DenseQrAndCeresDenseSvdAgree) {
  std::string error;
  CalibrationOptions qr, svd;
  svd.covariance_method = CovarianceMethod::kCeresDenseSvd;
  const auto a = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, qr, &error);
  const auto b = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, svd, &error);
  ASSERT_TRUE(a && b) << error;
  ASSERT_TRUE(a->covariance.ok) << a->covariance.failure;
  ASSERT_TRUE(b->covariance.ok) << b->covariance.failure;
  EXPECT_EQ(a->covariance.method, "dense_qr");
  EXPECT_EQ(b->covariance.method, "ceres_dense_svd");
  EXPECT_EQ(a->covariance.names, b->covariance.names);
  EXPECT_EQ(a->covariance.names.size(), 23u);
  const double scale = a->covariance.matrix.cwiseAbs().maxCoeff();
  EXPECT_LT((a->covariance.matrix - b->covariance.matrix).cwiseAbs().maxCoeff(), 1e-8 * scale);
  // Exactly symmetric, to the last bit: a covariance read by other tools
  // (a Cholesky factorisation, a symmetry check) must not differ between
  // (i, j) and (j, i).
  EXPECT_TRUE(a->covariance.matrix == a->covariance.matrix.transpose());
  EXPECT_TRUE(b->covariance.matrix == b->covariance.matrix.transpose());
  EXPECT_TRUE(a->model.covariance->matrix == a->model.covariance->matrix.transpose());
  // σ inflation is √VIF, the diagonal of the inverse correlation matrix
  // (Σ_jj·(Σ⁻¹)_jj): ≥ 1, the same by both methods.
  const Eigen::MatrixXd& cov = a->covariance.matrix;
  const Eigen::VectorXd inv_sd = cov.diagonal().cwiseSqrt().cwiseInverse();
  const Eigen::MatrixXd correlation = inv_sd.asDiagonal() * cov * inv_sd.asDiagonal();
  const Eigen::VectorXd vif = correlation.inverse().diagonal();
  ASSERT_EQ(a->covariance.sigma_inflation.size(), 23);
  for (int k = 0; k < 23; ++k) {
    const double inflation = a->covariance.sigma_inflation[k];
    EXPECT_NEAR(inflation, std::sqrt(vif[k]), 1e-6 * inflation) << a->covariance.names[k];
    EXPECT_NEAR(b->covariance.sigma_inflation[k], inflation, 1e-6 * inflation);
    EXPECT_GE(inflation, 1.0 - 1e-12);
  }
}

// A library caller's held flags, prior rows or factor of another width, or
// threads and rank threshold out of range, are refused: they were read
// beyond their vectors (or handed to ceres::Covariance).
TEST(Covariance, InputsThatDoNotFitTheProblemAreRefused) {
  CalibrationProblem problem(Seed().nominal, Seed().ident, {});
  const int n = problem.num_counted();
  const std::vector<bool> held(n, false);
  EXPECT_THROW(EstimateCovariance(problem, std::vector<bool>(3, false), {}), std::invalid_argument);
  CovarianceOptions prior;
  prior.prior_jacobian = Eigen::MatrixXd::Identity(2, 2);
  EXPECT_THROW(EstimateCovariance(problem, held, prior), std::invalid_argument);
  const JacobianFactor narrow{Eigen::MatrixXd::Identity(2, 2), 2, true};
  EXPECT_THROW(EstimateCovariance(problem, held, {}, &narrow), std::invalid_argument);
  CovarianceOptions threads;
  threads.num_threads = 0;
  EXPECT_THROW(EstimateCovariance(problem, held, threads), std::invalid_argument);
  CovarianceOptions threshold;
  threshold.rank_threshold = 1.0;
  EXPECT_THROW(EstimateCovariance(problem, held, threshold), std::invalid_argument);
  // The problem as it is (rank deficient: nothing is held) fails in words.
  const CovarianceReport report = EstimateCovariance(problem, held, {});
  EXPECT_FALSE(report.ok);
  EXPECT_NE(report.failure.find("rank deficient"), std::string::npos) << report.failure;
}

TEST(Covariance, HeldParametersHaveZeroStddevAndIntervalsBracketTheEstimate) {
  std::string error;
  const auto r = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, {}, &error);
  ASSERT_TRUE(r) << error;
  for (const ParameterEstimate& p : r->parameters) {
    ASSERT_TRUE(p.stddev.has_value()) << p.name;
    if (p.status != ParameterStatus::kEstimated) {
      EXPECT_EQ(*p.stddev, 0.0) << p.name;
      EXPECT_FALSE(p.ci95_low.has_value());
    } else {
      EXPECT_GT(*p.stddev, 0.0) << p.name;
      // t(0.975, 127) ≈ 1.979.
      EXPECT_NEAR(*p.ci95_high - p.estimate, 1.9788 * *p.stddev, 1e-3 * *p.stddev);
      EXPECT_NEAR(p.estimate - *p.ci95_low, *p.ci95_high - p.estimate, 1e-9);
    }
  }
}

TEST(Covariance, FailurePathsKeepTheCalibration) {
  std::string error;
  // No mask on rank-deficient data: the solve runs, the covariance says why not.
  CalibrationOptions unmasked;
  unmasked.auto_mask = false;
  for (CovarianceMethod method : {CovarianceMethod::kDenseQr, CovarianceMethod::kCeresDenseSvd}) {
    unmasked.covariance_method = method;
    const auto r = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, unmasked, &error);
    ASSERT_TRUE(r) << error;
    EXPECT_FALSE(r->covariance.ok);
    EXPECT_NE(r->covariance.failure.find("rank deficient"), std::string::npos)
        << r->covariance.failure;
    EXPECT_LT(r->fit.rms_mm, 0.06);  // the model is still a good calibration
    bool warned = false;
    for (const std::string& w : r->warnings) warned |= w.find("no covariance: ") == 0;
    EXPECT_TRUE(warned);
    for (const ParameterEstimate& p : r->parameters) {
      EXPECT_FALSE(p.stddev.has_value() && p.status == ParameterStatus::kEstimated) << p.name;
    }
  }
  // Unmasked, nothing is held: naming both of a coupled pair free is no
  // conflict (with the mask it is refused).
  unmasked.free = {"theta6", "a6"};
  EXPECT_TRUE(Calibrate(Seed().nominal, Seed().nominal, Seed().ident, unmasked, &error)) << error;
  CalibrationOptions masked;
  masked.free = unmasked.free;
  EXPECT_FALSE(Calibrate(Seed().nominal, Seed().nominal, Seed().ident, masked, &error));
  EXPECT_NE(error.find("cannot be free together"), std::string::npos) << error;
  // Singular data: every pose identical; a problem with nothing held.
  Observations same = Seed().ident;
  for (ReferencePoint& p : same.points) p = Seed().ident.points[0];
  CalibrationProblem problem(Seed().nominal, same, {});
  const std::vector<bool> nothing_held(problem.num_counted(), false);
  for (CovarianceMethod method : {CovarianceMethod::kDenseQr, CovarianceMethod::kCeresDenseSvd}) {
    CovarianceOptions options;
    options.method = method;
    const CovarianceReport cov = EstimateCovariance(problem, nothing_held, options);
    EXPECT_FALSE(cov.ok);
    EXPECT_NE(cov.failure.find("rank deficient"), std::string::npos) << cov.failure;
  }
  // Identical poses through Calibrate: refused with the rank, or held.
  EXPECT_FALSE(Calibrate(Seed().nominal, Seed().nominal, same, {}, &error));
  EXPECT_NE(error.find("rank 3 of the 23"), std::string::npos) << error;
}

TEST(Covariance, ChiSquareTestWhenNoiseIsStated) {
  std::string error;
  CalibrationOptions options;
  options.noise_mm = 0.05;  // the truth
  auto r = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, options, &error);
  ASSERT_TRUE(r) << error;
  EXPECT_TRUE(r->fit.chi2_tested);
  EXPECT_TRUE(r->fit.chi2_passed) << r->fit.chi2_p_value;
  EXPECT_NEAR(r->covariance.scale, 1.0, 0.0);
  // The degrees of freedom reported are those the p value was computed on.
  EXPECT_DOUBLE_EQ(r->fit.inlier_dof, r->fit.degrees_of_freedom);
  EXPECT_DOUBLE_EQ(r->fit.chi2_p_value, ChiSquareUpperTail(r->fit.chi2, r->fit.inlier_dof));
  // A gross error in one pose: outliers (it, and a pose its pull displaces),
  // their 3 residuals each out of the test.
  Observations gross = Seed().ident;
  gross.points[7].position_mm.x() += 5.0;
  r = Calibrate(Seed().nominal, Seed().nominal, gross, options, &error);
  ASSERT_TRUE(r) << error;
  const int outliers = static_cast<int>(r->robust.outliers.size());
  ASSERT_GE(outliers, 1);
  EXPECT_DOUBLE_EQ(r->fit.inlier_dof, r->fit.degrees_of_freedom - 3 * outliers);
  EXPECT_DOUBLE_EQ(r->fit.chi2_p_value, ChiSquareUpperTail(r->fit.chi2, r->fit.inlier_dof));
  options.noise_mm = 0.015;
  r = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, options, &error);
  ASSERT_TRUE(r) << error;
  EXPECT_FALSE(r->fit.chi2_passed);
  bool found = false;
  for (const std::string& w : r->warnings) {
    found |= w.find("× larger than the stated instrument σ: unmodelled errors or a wrong σ") !=
             std::string::npos;
  }
  EXPECT_TRUE(found);
  EXPECT_NEAR(r->fit.residual_ratio, 0.0515 / 0.015, 0.1);
  options.noise_mm = 0.5;
  r = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, options, &error);
  ASSERT_TRUE(r) << error;
  EXPECT_FALSE(r->fit.chi2_passed);
  // Unknown noise: no test, covariance scaled by the variance factor.
  r = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, {}, &error);
  ASSERT_TRUE(r) << error;
  EXPECT_FALSE(r->fit.chi2_tested);
  EXPECT_DOUBLE_EQ(r->covariance.scale, r->fit.variance_factor);
}

// Two threads, each with its own share of 9,000 poses: the same matrices,
// bit for bit, in the order of the poses.
TEST(PointUncertainty, TwoThreadsGiveTheSerialCovariances) {
  std::string error;
  const auto r = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, {}, &error);
  ASSERT_TRUE(r) << error;
  std::vector<ReferencePoint> poses;
  while (poses.size() < 9000) {
    poses.insert(poses.end(), Seed().valid.points.begin(), Seed().valid.points.end());
  }
  poses.resize(9000);
  const std::vector<Eigen::Matrix3d> serial = PointCovariances(*r, poses, 1);
  const std::vector<Eigen::Matrix3d> parallel = PointCovariances(*r, poses, 2);
  ASSERT_EQ(serial.size(), poses.size());
  ASSERT_EQ(parallel.size(), poses.size());
  for (size_t i = 0; i < poses.size(); ++i) {
    ASSERT_EQ(serial[i], parallel[i]) << "pose " << i;
  }
  // The copies of one pose (200 apart) have the same covariance.
  EXPECT_EQ(serial[7], serial[7 + 200 * 30]);
  EXPECT_EQ(PointCovariances(*r, {}, 2).size(), 0u);
}

// A library caller's pose of another joint count, or σ of another count
// than the poses, is refused: the kinematics read six readings through a
// pointer, and the check one σ per pose (valgrind: reads beyond both).
TEST(PointUncertainty, PosesAndSigmasOfAnotherCountAreRefused) {
  std::string error;
  const auto r = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, {}, &error);
  ASSERT_TRUE(r) << error;
  std::vector<ReferencePoint> poses(Seed().valid.points.begin(), Seed().valid.points.begin() + 10);
  std::vector<Eigen::Vector3d> sigmas(poses.size(), Eigen::Vector3d::Constant(0.05));
  EXPECT_NO_THROW(CheckPrediction(*r, poses, sigmas));
  sigmas.pop_back();
  EXPECT_THROW(CheckPrediction(*r, poses, sigmas), std::invalid_argument);
  sigmas.emplace_back(Eigen::Vector3d::Constant(0.05));
  poses[3].joints_rad.conservativeResize(3);
  EXPECT_THROW(PointCovariances(*r, poses), std::invalid_argument);
  EXPECT_THROW(CheckPrediction(*r, poses, sigmas), std::invalid_argument);
  // The evaluation's other functions of observations, and the frame's fit.
  EXPECT_THROW(PositionErrors(r->model, poses), std::invalid_argument);
  EXPECT_THROW(AlignedPositionErrors(r->model, poses), std::invalid_argument);
  EXPECT_THROW(FitBaseFrame(r->model, poses), std::invalid_argument);
  SeatTouch touch;
  touch.seat = "A";
  touch.joints_rad = Eigen::VectorXd::Zero(7);
  EXPECT_THROW(ComputeSpat(r->model, {touch}), std::invalid_argument);
  EXPECT_THROW(MeanSeatPositions(r->model, {touch}), std::invalid_argument);
}

TEST(PointUncertainty, MatchesAnIndependentPropagation) {
  std::string error;
  const auto r = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, {}, &error);
  ASSERT_TRUE(r) << error;
  const std::vector<ReferencePoint> poses(Seed().valid.points.begin(),
                                          Seed().valid.points.begin() + 5);
  const std::vector<Eigen::Matrix3d> covariances = PointCovariances(*r, poses);
  ASSERT_EQ(covariances.size(), 5u);
  // Finite-difference FK Jacobian w.r.t. the free parameters (independent FK).
  const Eigen::VectorXd x = testing::Pack(r->model);
  std::vector<int> free;
  const std::vector<ParameterId> ids = KinematicParameters(6, false);
  for (const std::string& name : r->covariance.names) {
    for (size_t k = 0; k < ids.size(); ++k) {
      if (ParameterName(ids[k]) == name) free.push_back(static_cast<int>(k));
    }
  }
  for (size_t i = 0; i < poses.size(); ++i) {
    const Eigen::MatrixXd j = testing::FiniteDifferenceJacobian(x, {poses[i]}, free);
    const Eigen::Matrix3d expected = j * r->covariance.matrix * j.transpose();
    EXPECT_LT((expected - covariances[i]).norm(), 1e-6 * expected.norm());
  }
  const PointUncertainty u = PredictPointUncertainty(*r, Seed().valid.points);
  ASSERT_TRUE(u.ok);
  EXPECT_GT(u.mean_radius_mm, 0.005);
  EXPECT_LT(u.mean_radius_mm, 0.1);
  EXPECT_GE(u.max_radius_mm, u.mean_radius_mm);
}

// Monte Carlo: the reported 95 % intervals cover the truth 92–98 % of the time.
TEST(CovarianceMonteCarlo, NinetyFivePercentIntervalsCoverTheTruth) {
  const ArmModel& truth = Seed().table3;
  int inside = 0, total = 0;
  for (uint64_t seed = 1000; seed < 1100; ++seed) {
    const Observations data = testing::SimulateObservations(truth, 50, 0.05, seed);
    std::string error;
    const auto r = Calibrate(Seed().nominal, Seed().nominal, data, {}, &error);
    ASSERT_TRUE(r) << error;
    for (const ParameterEstimate& p : r->parameters) {
      if (p.status != ParameterStatus::kEstimated) continue;
      // theta6 and alpha6 are held at their Table 3 values, so every free
      // parameter estimates its own true value.
      const double t = ToFileUnits(p.id.kind, GetParameter(truth, p.id));
      inside += (t >= *p.ci95_low && t <= *p.ci95_high) ? 1 : 0;
      ++total;
    }
  }
  const double coverage = static_cast<double>(inside) / total;
  RecordProperty("coverage", std::to_string(coverage));
  std::printf("95%% interval coverage: %d of %d = %.4f\n", inside, total, coverage);
  EXPECT_EQ(total, 2300);
  EXPECT_GE(coverage, 0.92);
  EXPECT_LE(coverage, 0.98);
}

// Under a robust loss the stated errors are those of the M-estimator
// (docs/ROBUSTNESS.md): over 200 simulated sets, the standardised errors
// (estimate − truth)/σ have a mean square near 1 and the 95 % intervals
// cover the truth 92–98 % of the time, as without a loss: on clean data,
// with the noise estimated or stated, and with 3 of the 50 poses given a
// gross error of 2–10 mm that stays in the fit.
TEST(CovarianceMonteCarlo, RobustLossesStateTheScatterOfTheirEstimates) {
  const ArmModel& truth = Seed().table3;
  struct Case {
    LossType loss;
    double noise_mm;
    bool gross_errors;
  };
  for (const Case& c : {Case{LossType::kNone, 0.0, false}, Case{LossType::kNone, 0.05, false},
                        Case{LossType::kHuber, 0.0, false}, Case{LossType::kCauchy, 0.0, false},
                        Case{LossType::kCauchy, 0.05, false}, Case{LossType::kHuber, 0.0, true},
                        Case{LossType::kCauchy, 0.0, true}}) {
    CalibrationOptions options;
    options.loss = c.loss;
    options.noise_mm = c.noise_mm;
    int inside = 0, total = 0;
    double z2 = 0.0;
    for (uint64_t seed = 3000; seed < 3200; ++seed) {
      Observations data = testing::SimulateObservations(truth, 50, 0.05, seed);
      sim::Rng rng(seed);
      for (int k = 0; c.gross_errors && k < 3; ++k) {
        const Eigen::Vector3d direction(rng.Normal(), rng.Normal(), rng.Normal());
        data.points[(7 * seed + 13 * k) % 50].position_mm +=
            direction.normalized() * rng.Uniform(2.0, 10.0);
      }
      std::string error;
      const auto r = Calibrate(Seed().nominal, Seed().nominal, data, options, &error);
      ASSERT_TRUE(r) << error;
      for (const ParameterEstimate& p : r->parameters) {
        if (p.status != ParameterStatus::kEstimated) continue;
        const double t = ToFileUnits(p.id.kind, GetParameter(truth, p.id));
        inside += (t >= *p.ci95_low && t <= *p.ci95_high) ? 1 : 0;
        z2 += std::pow((p.estimate - t) / *p.stddev, 2);
        ++total;
      }
    }
    const double coverage = static_cast<double>(inside) / total;
    const std::string what = std::string(LossTypeName(c.loss)) +
                             (c.noise_mm > 0.0 ? ", noise stated" : "") +
                             (c.gross_errors ? ", 3 gross errors" : "");
    std::printf("%s: 95%% interval coverage %d of %d = %.4f, mean square of z %.4f\n", what.c_str(),
                inside, total, coverage, z2 / total);
    EXPECT_GE(coverage, 0.92) << what;
    EXPECT_LE(coverage, 0.98) << what;
    EXPECT_NEAR(z2 / total, 1.0, 0.15) << what;
  }
}

}  // namespace
}  // namespace armcal

namespace armcal {
namespace {

TEST(ModelCovariance, CalibratedModelCarriesItAndItRoundTrips) {
  std::string error;
  const auto r = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, {}, &error);
  ASSERT_TRUE(r) << error;
  ASSERT_TRUE(r->model.covariance.has_value());
  EXPECT_EQ(r->model.covariance->names, r->covariance.names);
  const ArmModel back = io::ParseModel(io::ModelToYaml(r->model), "memory");
  ASSERT_TRUE(back.covariance.has_value());
  EXPECT_EQ(back.covariance->names, r->covariance.names);
  const double scale = r->covariance.matrix.cwiseAbs().maxCoeff();
  EXPECT_LT((back.covariance->matrix - r->covariance.matrix).cwiseAbs().maxCoeff(), 1e-12 * scale);
  // The library's point covariance from the model equals the calibration's.
  const ProbeCovariance uncertainty(back);
  const std::vector<Eigen::Matrix3d> expected =
      PointCovariances(*r, {Seed().valid.points.begin(), Seed().valid.points.begin() + 10});
  for (size_t i = 0; i < expected.size(); ++i) {
    const Eigen::Matrix3d c = uncertainty.Covariance(Seed().valid.points[i].joints_rad.data());
    EXPECT_LT((c - expected[i]).norm(), 1e-9 * expected[i].norm());
    EXPECT_TRUE(c == c.transpose());
    EXPECT_TRUE(expected[i] == expected[i].transpose());
  }
  EXPECT_THROW(ProbeCovariance{Seed().nominal}, std::invalid_argument);

  // However large the σ a calibration states, its model loads again: with
  // noise of 1e6 mm, d4's σ is 1.4e6 mm, beyond the 1e6 mm the reader took.
  CalibrationOptions noisy;
  noisy.noise_mm = 1e6;
  const auto n = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, noisy, &error);
  ASSERT_TRUE(n) << error;
  ASSERT_TRUE(n->model.covariance.has_value());
  EXPECT_GT(n->model.covariance->matrix.diagonal().maxCoeff(), 1e12);
  EXPECT_NO_THROW(io::ParseModel(io::ModelToYaml(n->model), "memory"));
}

TEST(ModelCovariance, BadCovarianceBlocksAreRejected) {
  const std::string base =
      "links:\n  - {theta: 0, d: 1, a: 2, alpha: 3}\nprobe: {l: 9}\ncovariance:\n";
  EXPECT_THROW(io::ParseModel(base + "  parameters: [d1, zz]\n  matrix: [[1, 0], [0, 1]]\n", "m"),
               InputError);
  EXPECT_THROW(io::ParseModel(base + "  parameters: [d1, a1]\n  matrix: [[1, 0]]\n", "m"),
               InputError);
  EXPECT_THROW(io::ParseModel(base + "  parameters: [d1, a1]\n  matrix: [[1, 2], [0, 1]]\n", "m"),
               InputError);
  EXPECT_THROW(io::ParseModel(base + "  parameters: [d1]\n  matrix: [[-1]]\n", "m"), InputError);
  const ArmModel ok = io::ParseModel(base + "  parameters: [theta1]\n  matrix: [[1]]\n", "m");
  EXPECT_NEAR(ok.covariance->matrix(0, 0), DegToRad(1) * DegToRad(1), 1e-18);
  // Within the tolerance of rounding, an asymmetry is accepted and averaged
  // away: the loaded matrix is exactly symmetric.
  const ArmModel rounded = io::ParseModel(
      base + "  parameters: [theta1, d1]\n  matrix: [[4, 0.3000000000001], [0.3, 1]]\n", "m");
  const Eigen::MatrixXd& m = rounded.covariance->matrix;
  EXPECT_EQ(m(0, 1), m(1, 0));
  EXPECT_NEAR(m(0, 1), DegToRad(0.30000000000005), 1e-15);
}

}  // namespace
}  // namespace armcal

namespace armcal {
namespace {

TEST(ThreadSafety, ConcurrentCalibrationsAndPointCovariancesMatchSerial) {
  std::string error;
  const auto serial = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, {}, &error);
  ASSERT_TRUE(serial) << error;
  const ProbeCovariance uncertainty(serial->model);
  std::vector<Eigen::Matrix3d> expected;
  for (const ReferencePoint& p : Seed().valid.points) {
    expected.push_back(uncertainty.Covariance(p.joints_rad.data()));
  }
  std::vector<std::optional<CalibrationResult>> results(3);
  std::vector<std::thread> threads;
  for (int t = 0; t < 3; ++t) {
    threads.emplace_back([&, t] {
      std::string e;
      results[t] = Calibrate(Seed().nominal, Seed().nominal, Seed().ident, {}, &e);
    });
  }
  std::vector<int> mismatches(2, 0);
  for (int t = 0; t < 2; ++t) {
    threads.emplace_back([&, t] {
      for (size_t i = 0; i < expected.size(); ++i) {
        const Eigen::Matrix3d c = uncertainty.Covariance(Seed().valid.points[i].joints_rad.data());
        mismatches[t] += c != expected[i];
      }
    });
  }
  for (std::thread& t : threads) t.join();
  for (const auto& r : results) {
    ASSERT_TRUE(r.has_value());
    for (size_t k = 0; k < r->parameters.size(); ++k) {
      EXPECT_EQ(r->parameters[k].estimate, serial->parameters[k].estimate);
      EXPECT_EQ(*r->parameters[k].stddev, *serial->parameters[k].stddev);
    }
  }
  EXPECT_EQ(mismatches, std::vector<int>(2, 0));
}

}  // namespace
}  // namespace armcal
