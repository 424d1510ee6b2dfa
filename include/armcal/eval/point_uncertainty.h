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

}  // namespace armcal
