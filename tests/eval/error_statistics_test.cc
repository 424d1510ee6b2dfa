#include "armcal/eval/error_statistics.h"

#include <gtest/gtest.h>

#include <cmath>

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
}

}  // namespace
}  // namespace armcal
