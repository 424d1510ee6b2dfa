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
#include <cmath>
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
/// for any count). Empty without a covariance. These functions and the
/// checks below throw std::invalid_argument for a pose whose joint readings
/// are not of the model's count, and the checks for a measurement_sigma_mm
/// of another length than their poses (touches).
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

/// Validation errors against what the calibration predicts for them. At
/// pose k the error e_k = model − reference is, linearised, J_k·δ + ε_k:
/// δ ~ N(0, Σ) the parameters' error (Σ their covariance, J_k = ∂x_k/∂p the
/// point's Jacobian) and ε_k ~ N(0, D_k) the reference's noise (D_k =
/// diag σ_k², per axis, mm²). Judged after a best-fit rigid alignment (for
/// seat touches, which leave the arm's placement open, and references in
/// another frame), the errors are P·e, P = I − G·(GᵀG)⁺·Gᵀ with G_k = [I,
/// −[u_k − ū]×] (u_k the aligned model point, ū their mean): the alignment
/// absorbs what a rigid motion explains; otherwise P = I. With C = P·(J·Σ·Jᵀ
/// + D)·P and Q = Σ_k |(P·e)_k|² over the n poses,
///
///   observed  = √(Q/n),   predicted = √(E Q / n) = √(trace C / n),
///   ratio     = observed / predicted,
///   var Q     = 2·trace C²,   k = (trace C)² / trace C²,
///
/// so that Q ≈ (trace C/k)·χ²(k) (Satterthwaite): k counts the independent
/// directions the errors vary in. Noise at many poses gives k near 3n; a
/// prediction made mostly of the parameters' error, one draw of δ seen at
/// every pose, gives k near the few directions of δ that move the points
/// most, and then a ratio of 2 is not rare (from 32 seat touches of a
/// 4-joint arm, one calibration in 40 reached 2.5). Where σ̂ (fit.sigma_mm,
/// on ν residual degrees of freedom) scales Σ and the σ_k not given per
/// pose, the prediction is itself uncertain: a share s of trace C scales with
/// σ̂², which is χ²(ν)/ν distributed, so the prediction is as if on ν' = ν/s²
/// degrees of freedom and ratio² ≈ F(k, ν') (χ²(k)/k with σ stated, ν' = ∞;
/// fewer where the σ_k are a kind's own, PredictionCheckOptions::
/// noise_sigma_dof).
/// `p_value` is the chance of a ratio at least this large.
///
///   PredictionCheckOptions o;
///   o.aligned = true;                        // seat touches
///   o.sigma_dof = result.fit.inlier_dof;     // σ estimated
///   PredictionCheck c = CheckPrediction(result, validation, sigmas, o);
///   if (PredictionContradicted(c)) ...       // more than chance explains
struct PredictionCheck {
  double observed_rms_mm = 0.0;
  double predicted_rms_mm = 0.0;
  double ratio = 0.0;           // observed / predicted
  bool aligned = false;         // after a best-fit rigid alignment
  double effective_dof = NAN;   // k
  double sigma_dof = INFINITY;  // ν', the prediction's own degrees of freedom
  double p_value = NAN;         // P(ratio this large or larger | the model is right)
};

struct PredictionCheckOptions {
  // Judge the errors after a best-fit rigid alignment of the model's points
  // onto the references (AlignedPositionErrors), with the arm's parameters
  // (an instrument frame is replaced by the alignment). Otherwise the errors
  // as given: in the base frame, or with CalibrationResult::base_frame in
  // the instrument's, where the frame's uncertainty and its correlation with
  // the arm's parameters count (the columns of FramedPointVariances).
  bool aligned = false;
  // ν, the degrees of freedom of σ̂ where σ̂ scaled the covariance and the
  // measurement σ of every pose without its own (ReferencePoint::has_sigma);
  // infinity when σ was stated (--noise_mm).
  double sigma_dof = INFINITY;
  // ν_n, the degrees of freedom of the measurement σ of the poses without
  // their own where it is not σ̂ but a kind's σ from part of σ̂'s residuals
  // (FitReport::sigma_points_dof, …); NaN: σ̂'s, ν. With shares s_m of
  // trace C that σ̂ scales (the parameters' part) and s_n that the kind's σ
  // does, 1/ν' = (s_m² + 2·s_m·s_n)/ν + s_n²/ν_n (ν/(s_m + s_n)² at ν_n = ν).
  double noise_sigma_dof = NAN;
  // The same values for a given count; different counts agree to rounding
  // (shares are summed).
  int num_threads = 1;
};

/// `measurement_sigma_mm` has one entry per pose. Zeros (no check) without a
/// covariance, without poses, or aligned with fewer than kMinAlignedPoints.
PredictionCheck CheckPrediction(const CalibrationResult& result,
                                const std::vector<ReferencePoint>& poses,
                                const std::vector<Eigen::Vector3d>& measurement_sigma_mm,
                                const PredictionCheckOptions& options = {});

/// The same check of seat touches' spread (SPAT): at touch k of seat i the
/// deviation d_k = p_k − p̄_i from the mean of the seat's touches is, with
/// e_k = J_k·δ + ε_k (J_k the arm's Jacobian, ε_k the touch's noise), the
/// centred P·e: P removes each seat's mean. So Q = Σ_k |d_k|², and C =
/// P·(J·Σ·Jᵀ + D)·P holds K = Σ_k J̃_kᵀ·J̃_k (J̃_k = J_k − J̄_i) and the noise's
/// (1 − 1/n_i) share per touch. `observed_rms_mm` = √(Q/n) over the n
/// touches (twice it is the pooled SPAT 2·RMS), `predicted_rms_mm`, `ratio`,
/// `effective_dof`, `sigma_dof` and `p_value` as above; `options.aligned`
/// is ignored (a rigid motion moves no deviation's length). A seat touched
/// once deviates by nothing and counts so. Zeros (no check) without a
/// covariance or touches.
PredictionCheck CheckSpatPrediction(const CalibrationResult& result,
                                    const std::vector<SeatTouch>& touches,
                                    const std::vector<Eigen::Vector3d>& measurement_sigma_mm,
                                    const PredictionCheckOptions& options = {});

/// The same check of calibrated lengths between seats that the calibration
/// did not use (a ball bar between validation seats): e_j = L_j − |m_A −
/// m_B| with m_s the mean of seat s's touches moves by −u_jᵀ·(δm_A − δm_B) +
/// ε_L (u_j the unit chord, δm_s = J̄_s·δ + the mean of the touches' noise,
/// ε_L the length's σ); C is the m×m covariance of the m lengths' errors
/// (two lengths that share a seat share its noise). Every length's seats
/// must be among the touches'. Zeros (no check) without a covariance,
/// lengths or touches.
PredictionCheck CheckLengthPrediction(const CalibrationResult& result,
                                      const std::vector<SeatTouch>& touches,
                                      const std::vector<Eigen::Vector3d>& measurement_sigma_mm,
                                      const std::vector<ArtifactLength>& lengths,
                                      const PredictionCheckOptions& options = {});

/// P(X ≥ ratio²) for X ~ F(k, ν'), or χ²(k)/k where ν' is infinite (above
/// 1e7 too); NaN unless k > 0.
double PredictionPValue(double ratio, double effective_dof, double sigma_dof);
/// P(X ≤ ratio²), the same X: the chance of a ratio this small or smaller
/// (computed directly: 1 − PredictionPValue loses a small one's digits).
double PredictionLowerPValue(double ratio, double effective_dof, double sigma_dof);

/// A ratio above this is named in a warning unless chance gives it with
/// probability kPredictionAlpha or more (a p value that could not be
/// computed, NaN, explains nothing): the errors' variance is then four times
/// the predicted one and chance does not explain it.
constexpr double kPredictionRatioLimit = 2.0;
constexpr double kPredictionAlpha = 0.01;
inline bool PredictionContradicted(const PredictionCheck& check) {
  return check.ratio > kPredictionRatioLimit && !(check.p_value >= kPredictionAlpha);
}
/// The other side: a ratio below 1/kPredictionRatioLimit that chance gives
/// with probability below kPredictionAlpha. The prediction is then four
/// times the errors' variance: the validation measured less noisily than
/// assumed (noise-free simulated points taken to scatter as the
/// identification's), or the stated noise overstates it.
inline bool PredictionOverstated(const PredictionCheck& check) {
  return check.ratio < 1.0 / kPredictionRatioLimit &&
         !(PredictionLowerPValue(check.ratio, check.effective_dof, check.sigma_dof) >=
           kPredictionAlpha);
}

}  // namespace armcal
