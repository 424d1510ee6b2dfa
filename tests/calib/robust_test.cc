// Robust losses and outliers on the seed data (docs/ROBUSTNESS.md).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "../testing/seed_data.h"
#include "../testing/test_arms.h"
#include "armcal/calib/calibrator.h"
#include "armcal/eval/error_statistics.h"
#include "armcal/eval/evaluation.h"
#include "armcal/io/model_io.h"
#include "armcal/io/pose_csv.h"

namespace armcal {
namespace {

using testing::SourcePath;

using testing::Seed;

double ValidationError(const CalibrationOptions& options, const Observations& data,
                       CalibrationResult* out = nullptr) {
  std::string error;
  const auto r = Calibrate(Seed().nominal, Seed().nominal, data, options, &error);
  EXPECT_TRUE(r) << error;
  if (!r) return 1e9;
  if (out) *out = *r;
  return ComputeErrorStatistics(PositionErrors(r->model, Seed().valid.points)).MeanAbsAveraged();
}

// Gives `count` distinct poses a gross error of 2–10 mm in a random
// direction; true for each pose so corrupted.
std::vector<bool> AddGrossErrors(int count, Observations* data, sim::Rng* rng) {
  std::vector<bool> corrupted(data->points.size(), false);
  for (int k = 0; k < count;) {
    const int i = static_cast<int>(rng->Uniform() * data->points.size());
    if (corrupted[i]) continue;
    corrupted[i] = true;
    Eigen::Vector3d dir(rng->Normal(), rng->Normal(), rng->Normal());
    data->points[i].position_mm += rng->Uniform(2.0, 10.0) * dir.normalized();
    ++k;
  }
  return corrupted;
}

// 3 of 50 poses (6 %) get a gross error of 2–10 mm in a random direction.
TEST(Robust, GrossErrorsOnSixPercentOfThePoses) {
  const double clean = ValidationError({}, Seed().ident);
  sim::Rng rng(2024);
  double worst[4] = {0, 0, 0, 0};
  double sum[4] = {0, 0, 0, 0};
  int corrupted_found = 0, corrupted_total = 0, clean_flagged = 0, clean_total = 0;
  const int draws = 20;
  for (int draw = 0; draw < draws; ++draw) {
    Observations data = Seed().ident;
    const std::vector<bool> corrupted = AddGrossErrors(3, &data, &rng);
    CalibrationOptions plain, huber, cauchy, reject;
    huber.loss = LossType::kHuber;
    cauchy.loss = LossType::kCauchy;
    reject.reject_outliers = true;
    const CalibrationOptions* all[4] = {&plain, &huber, &cauchy, &reject};
    for (int m = 0; m < 4; ++m) {
      CalibrationResult r;
      const double ratio = ValidationError(*all[m], data, &r) / clean;
      worst[m] = std::max(worst[m], ratio);
      sum[m] += ratio;
      if (m == 2) {                                // outlier lists, with the Cauchy fit
        EXPECT_FALSE(r.robust.scale_under_huber);  // 150 residuals for 23 parameters
        for (const std::string& w : r.warnings)
          EXPECT_EQ(w.find("per parameter"), std::string::npos);
        std::vector<bool> listed(data.points.size(), false);
        for (const OutlierReport& o : r.robust.outliers) listed[o.index] = true;
        for (size_t i = 0; i < data.points.size(); ++i) {
          if (corrupted[i]) {
            ++corrupted_total;
            corrupted_found += listed[i];
          } else {
            ++clean_total;
            clean_flagged += listed[i];
          }
        }
      }
    }
  }
  const char* names[4] = {"none", "huber", "cauchy", "reject"};
  for (int m = 0; m < 4; ++m) {
    std::printf("%-7s mean %.4f worst %.4f × clean\n", names[m], sum[m] / draws, worst[m]);
  }
  std::printf("corrupted listed %d/%d, clean listed %d/%d\n", corrupted_found, corrupted_total,
              clean_flagged, clean_total);
  EXPECT_GT(sum[0] / draws, 1.5);   // plain least squares is spoiled
  EXPECT_LT(sum[1] / draws, 1.15);  // Huber within 15 %
  EXPECT_LT(sum[2] / draws, 1.05);  // Cauchy within 5 %
  EXPECT_LT(sum[3] / draws, 1.05);  // rejection within 5 %
  EXPECT_GE(corrupted_found, 0.9 * corrupted_total);
  EXPECT_LT(clean_flagged, 0.05 * clean_total);
}

TEST(Robust, CleanDataAreLeftAlone) {
  CalibrationOptions cauchy;
  cauchy.loss = LossType::kCauchy;
  CalibrationResult r;
  const double clean = ValidationError({}, Seed().ident);
  EXPECT_NEAR(ValidationError(cauchy, Seed().ident, &r), clean, 0.05 * clean);
  EXPECT_LE(r.robust.outliers.size(), 1u);
  EXPECT_GT(r.robust.scale_iterations, 0);
  EXPECT_NEAR(r.robust.robust_sigma_mm, 0.05, 0.015);
}

TEST(Robust, RejectionReportsAndKeepsTheRank) {
  Observations data = Seed().ident;
  data.points[7].position_mm += Eigen::Vector3d(5, 0, 0);
  data.points[7].id = "slipped";
  CalibrationOptions reject;
  reject.reject_outliers = true;
  CalibrationResult r;
  ValidationError(reject, data, &r);
  ASSERT_EQ(r.robust.outliers.size(), 1u);
  EXPECT_EQ(r.robust.outliers[0].id, "slipped");
  EXPECT_TRUE(r.robust.outliers[0].rejected);
  EXPECT_GT(r.robust.outliers[0].normalized_residual, 20);
  EXPECT_EQ(r.robust.num_rejected, 1);
  EXPECT_EQ(r.fit.num_poses, 49);
  EXPECT_EQ(r.identifiability.num_free, 23);
  // Listed and kept, the warning says how many clean poses chance lists.
  CalibrationResult listed;
  ValidationError({}, data, &listed);
  ASSERT_FALSE(listed.robust.outliers.empty());  // the pulled fit lists neighbours too
  bool warned = false;
  for (const std::string& w : listed.warnings) {
    warned |= w.find(
                  " (normalised residual > 4; clean data would put 0.0567 of the 50 poses "
                  "there by chance): line ") != std::string::npos;
  }
  EXPECT_TRUE(warned);
  // Unmasked, the free set is dependent from the start (rank 23 of 25): the
  // rejection is judged by what it leaves undetermined, which is nothing more.
  reject.auto_mask = false;
  std::string error;
  const auto unmasked = Calibrate(Seed().nominal, Seed().nominal, data, reject, &error);
  ASSERT_TRUE(unmasked) << error;
  EXPECT_EQ(unmasked->robust.num_rejected, 1);
  EXPECT_EQ(unmasked->identifiability.num_free, 25);
  EXPECT_FALSE(unmasked->covariance.ok);
  for (const std::string& w : unmasked->warnings) {
    EXPECT_EQ(w.find("nearly dependent"), std::string::npos) << w;  // the covariance says it
  }
}

// The identifiability is reported where the robust estimates are, not at
// the least-squares solution that the gross errors pulled: the coupling
// Δa6 = −l·Δtheta6 has the final l for its coefficient.
TEST(Robust, IdentifiabilityIsReportedAtTheRobustSolution) {
  Observations data = Seed().ident;
  for (int i = 0; i < 50; i += 5) data.points[i].position_mm.z() += 20.0;
  CalibrationOptions cauchy, reject;
  cauchy.loss = LossType::kCauchy;
  reject.reject_outliers = true;
  for (const CalibrationOptions* options : {&cauchy, &reject}) {
    CalibrationResult r;
    ValidationError(*options, data, &r);
    EXPECT_EQ(r.robust.outliers.size(), 10u);
    const double l = r.model.probe.l;
    EXPECT_NEAR(l, Seed().table3.probe.l, 0.05);
    bool found = false;
    for (const CouplingReport& c : r.identifiability.couplings) {
      if (c.coupling.held != "theta6") continue;
      ASSERT_EQ(c.coupling.partners, std::vector<std::string>{"a6"});
      EXPECT_NEAR(c.coupling.coefficients[0], -l, 1e-6 * l);
      found = true;
    }
    EXPECT_TRUE(found);
  }
}

// With 20 of the seed's 50 poses 2–10 mm off (40 %), Huber's fit fails, and
// with it a scale taken from it; Cauchy with its own iterated scale keeps the
// validation near the clean data's.
TEST(Robust, CauchyWithstandsFortyPercentOfGrossErrors) {
  const double clean = ValidationError({}, Seed().ident);
  sim::Rng rng(40);
  double worst_cauchy = 0.0, worst_huber = 0.0;
  for (int draw = 0; draw < 5; ++draw) {
    Observations data = Seed().ident;
    AddGrossErrors(20, &data, &rng);
    CalibrationOptions huber, cauchy;
    huber.loss = LossType::kHuber;
    cauchy.loss = LossType::kCauchy;
    worst_cauchy = std::max(worst_cauchy, ValidationError(cauchy, data) / clean);
    worst_huber = std::max(worst_huber, ValidationError(huber, data) / clean);
  }
  std::printf("40 %% gross errors, worst of 5: cauchy %.3f, huber %.3f × clean\n", worst_cauchy,
              worst_huber);
  EXPECT_LT(worst_cauchy, 1.2);
  EXPECT_GT(worst_huber, 1.5);  // what a scale from Huber's fit would start from
}

// With few poses for its parameters, Cauchy's redescending loss could settle
// on a subset of clean poses that it fitted the better the smaller its
// iterated scale got, and stated errors far too small. With fewer than 4
// residuals per free parameter its scale now settles under Huber's loss
// first (with more, as on 50 poses of the seed arm, it iterates its own). A 5-joint arm (mdh, a
// twist of 58.7°), 15 poses for 17 free parameters, σ = 0.005 mm, 30 draws: the validation's ratio
// of observed to predicted errors, squared and averaged, as for least squares.
TEST(Robust, CauchyOnFewPosesStatesItsUncertaintyAsLeastSquaresDoes) {
  const ArmModel nominal = io::ParseModel(R"(name: five
convention: mdh
links:
  - {theta: 122.4105, d: 0, a: 0, alpha: -90}
  - {theta: 0, d: -392.103, a: 530.675, alpha: -90}
  - {theta: 0, d: 0, a: -134.057, alpha: 58.715}
  - {theta: 0, d: 0, a: 0, alpha: 90}
  - {theta: 0, d: 105.144, a: 0, alpha: -90}
probe: {l: 284.033}
joint_limits_deg:
  - [-55.65, 162.92]
  - [-150.98, 131.32]
  - [-65.13, 97.44]
  - [-52.84, 84.03]
  - [-28.66, 58.84]
)",
                                          "five.yaml");
  sim::Rng rng(2011);
  const ArmModel truth = testing::Perturbed(nominal, 0.3, 0.05, &rng);
  const Observations validation = testing::SimulateObservations(truth, 200, 0.005, 9000);
  double mean_square[2] = {0, 0};
  double lowest_sigma_ratio = INFINITY;  // Cauchy's σ̂ over least squares'
  const int draws = 30;
  for (int draw = 0; draw < draws; ++draw) {
    const Observations data = testing::SimulateObservations(truth, 15, 0.005, 500 + draw);
    double sigma[2] = {0, 0};
    for (int m = 0; m < 2; ++m) {
      CalibrationOptions options;
      options.loss = m == 0 ? LossType::kNone : LossType::kCauchy;
      std::string error;
      const auto r = Calibrate(nominal, nominal, data, options, &error);
      ASSERT_TRUE(r) << error;
      const auto e = Evaluate(nominal, *r, data, validation, {}, &error);
      ASSERT_TRUE(e && e->validation_prediction) << error;
      EXPECT_EQ(r->robust.scale_under_huber, m == 1);  // 45 residuals for 17 parameters
      bool few_residuals_named = false;
      for (const std::string& w : r->warnings) {
        few_residuals_named |=
            w.rfind("cauchy loss on 45 residuals for 17 free parameters", 0) == 0;
      }
      EXPECT_EQ(few_residuals_named, m == 1);
      mean_square[m] += std::pow(e->validation_prediction->ratio, 2) / draws;
      sigma[m] = r->fit.sigma_mm;
    }
    lowest_sigma_ratio = std::min(lowest_sigma_ratio, sigma[1] / sigma[0]);
  }
  std::printf("mean ratio² none %.3f cauchy %.3f; lowest σ̂ ratio %.3f\n", mean_square[0],
              mean_square[1], lowest_sigma_ratio);
  EXPECT_LT(mean_square[1], 1.2 * mean_square[0]);
  EXPECT_GT(lowest_sigma_ratio, 0.6);
}

// Clean simulated data from a perturbed seed arm (σ = 0.05 mm), draw by
// draw; with `gross_mm` > 0 the first pose of each draw is that far off in
// a random direction. Counts the poses each loss lists as outliers: the
// gross one (found) and the others (clean).
struct ListedPoses {
  int found = 0, clean = 0, clean_total = 0;
  double expected = 0.0;  // the reports' sum of outliers_expected_by_chance
};
ListedPoses ListOutliers(LossType loss, int poses, int draws, double gross_mm) {
  sim::Rng rng(77);
  ListedPoses listed;
  for (int draw = 0; draw < draws; ++draw) {
    const ArmModel truth = testing::Perturbed(Seed().nominal, 0.3, 0.05, &rng);
    Observations data = testing::SimulateObservations(truth, poses, 0.05, 700 + draw);
    if (gross_mm > 0.0) {
      const Eigen::Vector3d dir(rng.Normal(), rng.Normal(), rng.Normal());
      data.points[0].position_mm += gross_mm * dir.normalized();
    }
    CalibrationOptions options;
    options.loss = loss;
    std::string error;
    const auto r = Calibrate(Seed().nominal, Seed().nominal, data, options, &error);
    EXPECT_TRUE(r) << error;
    if (!r) continue;
    for (const OutlierReport& o : r->robust.outliers) {
      (o.index == 0 && gross_mm > 0.0 ? listed.found : listed.clean) += 1;
    }
    listed.clean_total += poses - (gross_mm > 0.0);
    listed.expected += r->robust.outliers_expected_by_chance;
    EXPECT_EQ(r->robust.num_poses_judged, poses);
  }
  return listed;
}

// Each pose's residual is studentised by its own leverage, so a clean
// pose's norm over σ is distributed as that of 3 standard normals whatever
// its share of the fit, and the 4σ list names about 0.11 % of clean poses.
// Over 200 draws of 30 poses: least squares listed 9 of 6000, Cauchy 13 (2
// to 3 % below σ, its median residual leaves its robust σ a little small);
// with the mean correction √(m/(m − p)) instead, 1 and 30.
TEST(Robust, CleanPosesAreListedNearTheNominalRate) {
  const ListedPoses none = ListOutliers(LossType::kNone, 30, 200, 0.0);
  const ListedPoses cauchy = ListOutliers(LossType::kCauchy, 30, 200, 0.0);
  std::printf("clean poses listed: none %d, cauchy %d of %d\n", none.clean, cauchy.clean,
              none.clean_total);
  EXPECT_GE(none.clean, 3);  // not blind: 0.11 % of 6000 is 6.6
  EXPECT_LE(none.clean, 15);
  EXPECT_LE(cauchy.clean, 20);
  // What the reports (and the outlier warning) say chance lists: 6000 ·
  // P(χ²₃ > 16).
  EXPECT_NEAR(none.expected, 6000 * 1.1339e-3, 0.01);
  EXPECT_NEAR(cauchy.expected, none.expected, 1e-9);
}

// In a large clean set the 4σ list names clean poses at its 0.11 % rate:
// the warning says that chance lists as many, where a robust loss was
// advised before; one gross error among them still gets the advice.
TEST(Robust, ALongListOfCleanPosesIsCalledChance) {
  sim::Rng rng(5);
  const ArmModel truth = testing::Perturbed(Seed().nominal, 0.3, 0.05, &rng);
  Observations data = testing::SimulateObservations(truth, 4000, 0.05, 42);
  auto outlier_warning = [](const CalibrationResult& r) {
    for (const std::string& w : r.warnings) {
      if (w.find("normalised residual > 4; clean data would put 4.536 of the 4000 poses") !=
          std::string::npos) {
        return w;
      }
    }
    return std::string();
  };
  std::string error;
  const auto clean = Calibrate(Seed().nominal, Seed().nominal, data, {}, &error);
  ASSERT_TRUE(clean) << error;
  ASSERT_GE(clean->robust.outliers.size(), 2u);
  EXPECT_NE(outlier_warning(*clean).find("as many as chance lists, none far beyond: no sign of a "
                                         "gross error"),
            std::string::npos)
      << outlier_warning(*clean);
  data.points[100].position_mm.x() += 1.0;  // 20σ
  const auto gross = Calibrate(Seed().nominal, Seed().nominal, data, {}, &error);
  ASSERT_TRUE(gross) << error;
  EXPECT_NE(outlier_warning(*gross).find("; consider --loss=cauchy or --reject_outliers"),
            std::string::npos)
      << outlier_warning(*gross);
}

// Least squares absorbs part of a pose's error in the parameters that pose
// moves most; studentised, a 0.35 mm (7σ) error in one of 20 poses was
// listed in 156 of 200 draws, against 76 with the mean correction.
TEST(Robust, StudentisedResidualsFindAGrossErrorTheFitAbsorbs) {
  const ListedPoses none = ListOutliers(LossType::kNone, 20, 200, 0.35);
  std::printf("0.35 mm error listed in %d of 200 draws; clean poses listed %d of %d\n", none.found,
              none.clean, none.clean_total);
  EXPECT_GE(none.found, 130);
  EXPECT_LE(none.clean, 20);
}

// σ̂ comes from the poses the outlier list leaves, and that list takes the
// largest clean ones too (0.11 % at 4σ). Their squares, divided by
// fit.trim_consistency, estimate what all the poses' squares do: the
// variance factor of the inliers over that of every pose (the same noise,
// so their ratio scatters far less than either) averaged 0.9994 over 6
// draws of 20,000 clean poses, and 0.9937 without the correction, which
// made the χ² test of such sets fail as "the stated σ is too pessimistic"
// in 6 of 20.
TEST(Robust, TheVarianceOfTheInliersIsNotBiasedByTheListsTrim) {
  sim::Rng rng(31);
  const int draws = 6;
  double ratio_sum = 0.0, uncorrected_sum = 0.0;
  for (int draw = 0; draw < draws; ++draw) {
    const ArmModel truth = testing::Perturbed(Seed().nominal, 0.3, 0.05, &rng);
    const Observations data = testing::SimulateObservations(truth, 20000, 0.05, 900 + draw);
    CalibrationOptions options;
    options.noise_mm = 0.05;
    std::string error;
    const auto r = Calibrate(Seed().nominal, Seed().nominal, data, options, &error);
    ASSERT_TRUE(r) << error;
    EXPECT_NEAR(r->fit.trim_consistency, 0.994283, 1e-6);
    EXPECT_GT(r->robust.outliers.size(), 0u);
    const double every_pose = r->fit.sum_squares / r->fit.residual_dof;
    ratio_sum += r->fit.variance_factor / every_pose;
    uncorrected_sum += r->fit.variance_factor * r->fit.trim_consistency / every_pose;
  }
  std::printf(
      "inliers' variance factor over every pose's, %d draws of 20,000 poses: %.4f "
      "(uncorrected %.4f)\n",
      draws, ratio_sum / draws, uncorrected_sum / draws);
  EXPECT_NEAR(ratio_sum / draws, 1.0, 0.0025);
}

}  // namespace
}  // namespace armcal
