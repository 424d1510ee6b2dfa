// Robust losses and outliers on the seed data (docs/ROBUSTNESS.md).
#include <gtest/gtest.h>

#include <cstdio>

#include "../testing/seed_data.h"
#include "../testing/test_arms.h"
#include "armcal/calib/calibrator.h"
#include "armcal/eval/error_statistics.h"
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
    std::vector<bool> corrupted(data.points.size(), false);
    for (int k = 0; k < 3;) {
      const int i = static_cast<int>(rng.Uniform() * data.points.size());
      if (corrupted[i]) continue;
      corrupted[i] = true;
      Eigen::Vector3d dir(rng.Normal(), rng.Normal(), rng.Normal());
      data.points[i].position_mm += rng.Uniform(2.0, 10.0) * dir.normalized();
      ++k;
    }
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
      if (m == 2) {  // outlier lists, with the Cauchy fit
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

}  // namespace
}  // namespace armcal
