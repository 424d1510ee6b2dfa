#include "armcal/eval/evaluation.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <string>

#include "../testing/seed_data.h"
#include "armcal/kinematics/forward_kinematics.h"

namespace armcal {
namespace {

using testing::Seed;
using testing::SeedData;

bool AnyWarningHas(const Evaluation& evaluation, const std::string& text) {
  for (const std::string& w : evaluation.warnings) {
    if (w.find(text) != std::string::npos) return true;
  }
  return false;
}

CalibrationResult CalibrateSeed() {
  std::string error;
  const std::optional<CalibrationResult> result =
      Calibrate(Seed().nominal, Seed().nominal, Seed().ident, {}, &error);
  EXPECT_TRUE(result) << error;
  return *result;
}

// The shipped data, judged through the library alone as armcal_calibrate
// judges them: the validation after calibration near its noise and its
// prediction, far below the starting model's, and nothing to warn of.
TEST(Evaluate, JudgesTheShippedCalibrationOnItsValidation) {
  const SeedData& s = Seed();
  const CalibrationResult result = CalibrateSeed();
  const Evaluation e = *Evaluate(s.nominal, result, s.ident, s.valid, {0.0, 2});
  ASSERT_TRUE(e.validation_before && e.validation_after);
  EXPECT_NEAR(e.validation_before->rms_3d, 1.627, 0.001);
  EXPECT_NEAR(e.validation_after->rms_3d, 0.0921, 0.0005);
  EXPECT_LT(e.identification_after.rms_3d, e.identification_before.rms_3d / 10.0);
  ASSERT_TRUE(e.validation_prediction);
  EXPECT_NEAR(e.validation_prediction->ratio, 0.95, 0.01);
  EXPECT_GT(e.validation_prediction->p_value, 0.5);
  EXPECT_FALSE(e.validation_prediction->aligned);
  EXPECT_FALSE(e.validation_judged_aligned);
  EXPECT_EQ(e.measurement_sigma_from, "the identification's sigma_mm");
  EXPECT_DOUBLE_EQ(e.measurement_sigma_mm, result.fit.sigma_mm);
  ASSERT_TRUE(e.point_uncertainty.ok);
  EXPECT_EQ(e.point_uncertainty.radius_mm.size(), s.valid.points.size());
  EXPECT_TRUE(e.warnings.empty()) << e.warnings.front();
  // Each pose's uncertainty is the same on any number of threads; the
  // prediction's sums over shares agree to rounding.
  const Evaluation one = *Evaluate(s.nominal, result, s.ident, s.valid, {0.0, 1});
  EXPECT_EQ(one.point_uncertainty.radius_mm, e.point_uncertainty.radius_mm);
  EXPECT_NEAR(one.validation_prediction->predicted_rms_mm,
              e.validation_prediction->predicted_rms_mm, 1e-12);
}

// A stated σ is the validation's too, and the prediction's σ is then exact.
TEST(Evaluate, AStatedNoiseIsTheValidationsSigma) {
  const SeedData& s = Seed();
  CalibrationOptions options;
  options.noise_mm = 0.05;
  std::string error;
  const std::optional<CalibrationResult> result =
      Calibrate(s.nominal, s.nominal, s.ident, options, &error);
  ASSERT_TRUE(result) << error;
  const Evaluation e = *Evaluate(s.nominal, *result, s.ident, s.valid, {options.noise_mm, 1});
  EXPECT_EQ(e.measurement_sigma_from, "--noise_mm");
  EXPECT_DOUBLE_EQ(e.measurement_sigma_mm, 0.05);
  ASSERT_TRUE(e.validation_prediction);
  EXPECT_TRUE(std::isinf(e.validation_prediction->sigma_dof));
}

// References in another frame than the arm's base: the figures as given say
// nothing of the calibration, the aligned ones judge it, and a warning says
// so; the aligned validation matches the base-frame one.
TEST(Evaluate, ReferencesInAnotherFrameAreJudgedAligned) {
  const SeedData& s = Seed();
  const CalibrationResult result = CalibrateSeed();
  Observations moved = s.valid;
  const Eigen::Matrix3d r =
      Eigen::AngleAxisd(0.5, Eigen::Vector3d(0.2, -0.3, 0.9).normalized()).toRotationMatrix();
  for (ReferencePoint& p : moved.points) {
    p.position_mm = r * p.position_mm + Eigen::Vector3d(1500.0, -700.0, 250.0);
  }
  const Evaluation e = *Evaluate(s.nominal, result, s.ident, moved, {0.0, 1});
  EXPECT_GT(e.validation_after->rms_3d, 100.0);
  ASSERT_TRUE(e.validation_after_aligned);
  EXPECT_LT(e.validation_after_aligned->rms_3d, 0.1);
  EXPECT_TRUE(e.validation_judged_aligned);
  ASSERT_TRUE(e.validation_prediction);
  EXPECT_TRUE(e.validation_prediction->aligned);
  EXPECT_LT(e.validation_prediction->ratio, 1.2);
  EXPECT_TRUE(AnyWarningHas(e, "the references are in another frame than the arm's base"));
  const Evaluation in_base = *Evaluate(s.nominal, result, s.ident, s.valid, {0.0, 1});
  EXPECT_NEAR(e.validation_after_aligned->rms_3d, in_base.validation_after_aligned->rms_3d, 1e-6);
}

// Without validation data: the identification errors, and the point
// uncertainty at the identification poses.
TEST(Evaluate, WithoutValidationJudgesTheIdentificationPoses) {
  const SeedData& s = Seed();
  const CalibrationResult result = CalibrateSeed();
  const Evaluation e = *Evaluate(s.nominal, result, s.ident, Observations{}, {0.0, 1});
  EXPECT_FALSE(e.validation_before || e.validation_after || e.validation_prediction);
  EXPECT_EQ(e.identification_errors_after.size(), s.ident.points.size());
  EXPECT_NEAR(e.identification_after.rms_3d, std::sqrt(3.0) * result.fit.rms_mm, 1e-9);
  EXPECT_EQ(e.point_uncertainty.radius_mm.size(), s.ident.points.size());
  EXPECT_TRUE(e.warnings.empty());
}

// A calibration that the validation shows to be worse than its starting
// model (here: judged against the start itself, whose errors are zero) is
// named, with what would help.
TEST(Evaluate, AValidationNoCloserThanTheStartIsNamed) {
  const SeedData& s = Seed();
  const CalibrationResult result = CalibrateSeed();
  Observations exact = s.valid;
  for (ReferencePoint& p : exact.points) {
    p.position_mm = ProbePosition(s.nominal, p.joints_rad.data());
  }
  const Evaluation e = *Evaluate(s.nominal, result, s.ident, exact, {0.0, 1});
  EXPECT_NEAR(e.validation_before->rms_3d, 0.0, 1e-9);
  EXPECT_TRUE(AnyWarningHas(e, "no closer to the references than the starting model"));
  EXPECT_TRUE(AnyWarningHas(e, "times what the calibration predicts"));
}

// Inputs that do not belong together are refused with the reason, before
// any of them is read out of bounds.
TEST(Evaluate, RefusesInputsThatDoNotBelongTogether) {
  const SeedData& s = Seed();
  const CalibrationResult result = CalibrateSeed();
  std::string error;
  Observations five_joints = s.valid;
  five_joints.num_joints = 5;
  for (ReferencePoint& p : five_joints.points) p.joints_rad.conservativeResize(5);
  EXPECT_FALSE(Evaluate(s.nominal, result, s.ident, five_joints, {}, &error));
  EXPECT_EQ(error, "validation: the poses have 5 joints, the model 6");

  Observations bad = s.valid;
  bad.points[7].position_mm.y() = NAN;
  EXPECT_FALSE(Evaluate(s.nominal, result, s.ident, bad, {}, &error));
  EXPECT_EQ(error.rfind("validation: " + bad.points[7].source.file + ":" +
                            std::to_string(bad.points[7].source.line) + ": a pose with",
                        0),
            0u)
      << error;

  Observations no_file = s.valid;
  no_file.points[0].source = {};
  no_file.points[0].joints_rad[2] = INFINITY;
  EXPECT_FALSE(Evaluate(s.nominal, result, s.ident, no_file, {}, &error));
  EXPECT_EQ(error.rfind("validation: observation: a pose with", 0), 0u) << error;

  Observations lengths = s.valid;
  lengths.lengths.push_back({});
  lengths.lengths.back().from = "A";
  lengths.lengths.back().to = "B";
  EXPECT_FALSE(Evaluate(s.nominal, result, s.ident, lengths, {}, &error));
  EXPECT_NE(error.find("names a seat that no pose touches"), std::string::npos) << error;

  ArmModel seven = s.nominal;
  seven.links.push_back(seven.links.back());
  seven.joint_limits.clear();
  EXPECT_FALSE(Evaluate(seven, result, s.ident, s.valid, {}, &error));
  EXPECT_EQ(error, "the starting model has 7 joints, the calibrated one 6");

  EXPECT_FALSE(Evaluate(s.nominal, result, s.ident, s.valid, {0.05, 1}, &error));
  EXPECT_EQ(error,
            "the calibration's noise was estimated: EvaluationOptions::noise_mm is its "
            "CalibrationOptions::noise_mm");

  EXPECT_TRUE(Evaluate(s.nominal, result, s.ident, s.valid, {}, &error));
}

}  // namespace
}  // namespace armcal
