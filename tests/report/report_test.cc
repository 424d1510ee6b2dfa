#include "armcal/report/report.h"

#include <gtest/gtest.h>

#include <stdexcept>

#include "../testing/test_arms.h"

namespace armcal::report {
namespace {

// A report built in code without its model or result is refused by every
// writer: each read through the null pointer.
TEST(Report, WritersRefuseAReportWithoutItsModelOrResult) {
  const ArmModel nominal = testing::SevenJointArm();
  const CalibrationResult result;
  CalibrationReport missing_result;
  missing_result.nominal = &nominal;
  CalibrationReport missing_model;
  missing_model.result = &result;
  for (const CalibrationReport* report : {&missing_result, &missing_model}) {
    EXPECT_THROW(JsonReport(*report), std::invalid_argument);
    EXPECT_THROW(ConsoleReport(*report), std::invalid_argument);
    EXPECT_THROW(HtmlReport(*report), std::invalid_argument);
    EXPECT_THROW(AllWarnings(*report), std::invalid_argument);
  }
}

}  // namespace
}  // namespace armcal::report
