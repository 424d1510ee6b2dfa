#include "armcal/eval/error_statistics.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "armcal/eval/point_uncertainty.h"

namespace armcal {
namespace {

TEST(ErrorStatistics, SeedTableDefinitions) {
  const std::vector<Eigen::Vector3d> errors = {
      {1.0, -2.0, 0.0}, {-3.0, 1.0, 0.5}, {2.0, 1.0, -0.5}, {0.0, 0.0, 0.0}};
  const ErrorStatistics s = ComputeErrorStatistics(errors);
  EXPECT_EQ(s.count, 4);
  EXPECT_DOUBLE_EQ(s.axis[0].max, -3.0);  // signed, largest magnitude
  EXPECT_DOUBLE_EQ(s.axis[1].max, -2.0);
  EXPECT_DOUBLE_EQ(s.axis[0].mean, 0.0);
  EXPECT_DOUBLE_EQ(s.axis[0].mean_abs, 1.5);
  // SD with n − 1: x = {1, -3, 2, 0}, mean 0, Σx² = 14 → √(14/3).
  EXPECT_DOUBLE_EQ(s.axis[0].sd, std::sqrt(14.0 / 3.0));
  const double n0 = std::sqrt(5.0), n1 = std::sqrt(10.25), n2 = std::sqrt(5.25);
  EXPECT_DOUBLE_EQ(s.max_3d, n1);
  EXPECT_DOUBLE_EQ(s.rms_3d, std::sqrt((5.0 + 10.25 + 5.25) / 4.0));
  // Type-7 95th percentile of {0, n0, n2, n1}: h = 2.85 → n2 + 0.85 (n1 − n2).
  EXPECT_NEAR(s.p95_3d, n2 + 0.85 * (n1 - n2), 1e-12);
  (void)n0;
}

TEST(ErrorStatistics, EmptyAndSingle) {
  EXPECT_EQ(ComputeErrorStatistics({}).count, 0);
  const ErrorStatistics one = ComputeErrorStatistics({{1, 2, 3}});
  EXPECT_EQ(one.axis[2].sd, 0.0);
  EXPECT_EQ(one.axis[2].max, 3.0);
}

TEST(ErrorStatistics, Quantile) {
  EXPECT_DOUBLE_EQ(Quantile({3, 1, 2}, 0.5), 2.0);
  EXPECT_DOUBLE_EQ(Quantile({1, 2}, 0.25), 1.25);
  EXPECT_DOUBLE_EQ(Quantile({7}, 0.95), 7.0);
  EXPECT_DOUBLE_EQ(Quantile({5, 1, 4, 2, 3}, 1.0), 5.0);
  EXPECT_DOUBLE_EQ(Quantile({5, 1, 4, 2, 3}, 0.0), 1.0);
  EXPECT_EQ(Quantile({}, 0.5), 0.0);
  // Outside [0, 1] the index ran past the values.
  EXPECT_TRUE(std::isnan(Quantile({1, 2, 3}, 2.0)));
  EXPECT_TRUE(std::isnan(Quantile({1, 2, 3}, -0.5)));
  EXPECT_TRUE(std::isnan(Quantile({1, 2, 3}, std::nan(""))));
}

// Against the definition on the sorted values: random sizes (with ties),
// every quantile the reports use and a few more.
TEST(ErrorStatistics, QuantileEqualsInterpolationOfTheSortedValues) {
  std::mt19937_64 rng(5);
  for (int trial = 0; trial < 300; ++trial) {
    std::vector<double> values(1 + rng() % 500);
    for (double& v : values) v = static_cast<double>(rng() % 50) * 0.25;  // ties
    std::vector<double> sorted = values;
    std::sort(sorted.begin(), sorted.end());
    for (const double p : {0.0, 0.05, 0.5, 0.9, 0.95, 0.99, 1.0}) {
      const double h = p * (sorted.size() - 1);
      const size_t lo = static_cast<size_t>(std::floor(h));
      const size_t hi = std::min(lo + 1, sorted.size() - 1);
      const double expected = sorted[lo] + (h - lo) * (sorted[hi] - sorted[lo]);
      EXPECT_DOUBLE_EQ(Quantile(values, p), expected) << values.size() << " values, p " << p;
    }
  }
}

// The chance of a validation ratio at least this large: χ²(k)/k with σ
// stated, F(k, ν') with σ estimated (values from scipy.stats).
TEST(PredictionCheck, PValueOfTheRatio) {
  EXPECT_NEAR(PredictionPValue(2.0, 1.0, INFINITY), 0.04550026389635857, 1e-12);
  EXPECT_NEAR(PredictionPValue(2.0, 3.0, 10.0), 0.04134768103608254, 1e-12);
  EXPECT_NEAR(PredictionPValue(2.6, 2.1, 77.0), 0.001676217527241947, 1e-12);
  EXPECT_NEAR(PredictionPValue(2.5, 2.5, 1e9), 0.0007683432887873612, 1e-12);  // as χ²
  EXPECT_TRUE(std::isnan(PredictionPValue(2.0, 0.0, INFINITY)));
  EXPECT_TRUE(std::isnan(PredictionPValue(NAN, 3.0, INFINITY)));
  // Noise at 300 poses: a ratio of 1.1 is already beyond chance; one
  // direction of parameter error: a ratio of 2.5 is not.
  EXPECT_LT(PredictionPValue(1.1, 900.0, INFINITY), 1e-4);
  EXPECT_GT(PredictionPValue(2.5, 1.0, INFINITY), kPredictionAlpha);
  PredictionCheck check;
  check.ratio = 2.5;
  check.p_value = 0.012;
  EXPECT_FALSE(PredictionContradicted(check));  // chance explains it
  check.p_value = 0.004;
  EXPECT_TRUE(PredictionContradicted(check));
  check.p_value = NAN;
  EXPECT_TRUE(PredictionContradicted(check));  // no p value explains nothing
  check.ratio = 1.5;
  check.p_value = 1e-9;
  EXPECT_FALSE(PredictionContradicted(check));  // beyond chance, yet within twice
}

}  // namespace
}  // namespace armcal
