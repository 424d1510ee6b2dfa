// Predicted uncertainty of probe points from the parameter covariance.
//
// For a pose q, with J_q the 3×p Jacobian of FK(q) w.r.t. the free arm
// parameters (automatic differentiation, probe_covariance.h) and Σ their
// covariance,
//
//   Σ_p(q) = J_q · Σ · J_qᵀ   (3×3, mm²),
//
// reported as the per-axis 1-σ values √Σ_p(i,i) and the 3-D 1-σ radius
// √trace Σ_p. It is the uncertainty the calibration itself leaves in a
// measured point, not the arm's repeatability.
//
//   PointUncertainty u = PredictPointUncertainty(result, validation.points);
//   double worst = u.max_radius_mm;
//
// Thread safety: pure functions of their arguments; safe to call concurrently.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "armcal/calib/calibrator.h"

namespace armcal {

struct PointUncertainty {
  bool ok = false;                        // false without a covariance
  std::vector<Eigen::Vector3d> sigma_mm;  // per pose, per axis
  std::vector<double> radius_mm;          // per pose, √trace
  double mean_radius_mm = 0.0;
  double max_radius_mm = 0.0;
  Eigen::Vector3d mean_sigma_mm = Eigen::Vector3d::Zero();
};

/// The 3×3 covariance (mm²) of the probe point of every pose, each exactly
/// symmetric: ProbeCovariance of the calibrated model (which carries the
/// arm's part of the covariance), on `num_threads` threads (the same values
/// for any count). Empty without a covariance.
std::vector<Eigen::Matrix3d> PointCovariances(const CalibrationResult& result,
                                              const std::vector<ReferencePoint>& poses,
                                              int num_threads = 1);

PointUncertainty PredictPointUncertainty(const CalibrationResult& result,
                                         const std::vector<ReferencePoint>& poses,
                                         int num_threads = 1);

/// With an instrument frame (result.base_frame): trace of the covariance
/// (mm²) of each pose's point in the instrument's frame, x = R·(p + t), from
/// the arm's parameters, the frame's and their correlation (J_x·Σ·J_xᵀ, J_x =
/// R·[∂p/∂arm, −[p + t]× for each free rotation axis, I for each free
/// translation], the rotation's tangent on the right as in
/// BaseFrameRotationManifold). Empty without a covariance or a frame.
std::vector<double> FramedPointVariances(const CalibrationResult& result,
                                         const std::vector<ReferencePoint>& poses,
                                         int num_threads = 1);

/// Errors e_i = model − reference at poses with a predicted uncertainty
/// against what that and the measurement noise predict:
///
///   observed  = √(mean |e_i|²),
///   predicted = √(mean (v_i + σ_x,i² + σ_y,i² + σ_z,i²)),
///
/// with v_i the model's variance at pose i (trace Σ_p, mm²), the expectation
/// of observed² when the model is right and the references carry noise σ_i
/// (per axis, mm). A ratio near 1 says the reported
/// uncertainties hold at these poses; well above 1, the errors have a cause
/// that neither shows.
struct PredictionCheck {
  double observed_rms_mm = 0.0;
  double predicted_rms_mm = 0.0;
  double ratio = 0.0;    // observed / predicted
  bool aligned = false;  // after a best-fit rigid alignment (CheckAlignedPrediction)
};
/// A ratio above this is named in a warning: at two, the errors' variance
/// is four times the predicted one, far beyond its scatter.
constexpr double kPredictionRatioLimit = 2.0;
/// `errors`, `model_variance_mm2` and `measurement_sigma_mm` have one entry
/// per pose (at least one).
PredictionCheck CheckPrediction(const std::vector<Eigen::Vector3d>& errors,
                                const std::vector<double>& model_variance_mm2,
                                const std::vector<Eigen::Vector3d>& measurement_sigma_mm);

/// The same check of the errors after a best-fit rigid alignment of the
/// model's points onto the references (AlignedPositionErrors): for seat
/// touches, which leave the arm's placement open, and references in another
/// frame. The alignment absorbs whatever part of the model's error and of the
/// noise a rigid motion explains, so the prediction is of the projected
/// errors. Linearised, with G_k = [I, −[u_k − ū]×] (u_k the aligned model
/// point, ū their mean), e = J·δ + ε (δ ~ N(0, Σ), ε_k ~ N(0, D_k)) and
/// P = I − G·(GᵀG)⁺·Gᵀ:
///
///   E Σ_k |(P·e)_k|² = Σ_k (trace J_k·Σ·J_kᵀ + trace D_k)
///                      − trace((GᵀG)⁺·(A·Σ·Aᵀ + Σ_k G_kᵀ·D_k·G_k)),   A = Σ_k G_kᵀ·J_k,
///
/// J_k = R·∂FK(q_k)/∂(arm parameters). `measurement_sigma_mm` has one entry
/// per pose; zeros (no check) without a covariance or with fewer than three
/// poses. The same values for a given `num_threads` (different counts agree
/// to rounding: shares are summed).
PredictionCheck CheckAlignedPrediction(const CalibrationResult& result,
                                       const std::vector<ReferencePoint>& poses,
                                       const std::vector<Eigen::Vector3d>& measurement_sigma_mm,
                                       int num_threads = 1);

}  // namespace armcal
