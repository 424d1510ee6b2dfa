#include "armcal/eval/point_uncertainty.h"

#include <algorithm>
#include <cmath>

#include "armcal/kinematics/probe_covariance.h"
#include "common/parallel.h"

namespace armcal {

std::vector<Eigen::Matrix3d> PointCovariances(const CalibrationResult& result,
                                              const std::vector<ReferencePoint>& poses,
                                              int num_threads) {
  // The calibrated model carries the covariance of the arm's parameters:
  // seats and an instrument frame do not move a point in the base frame.
  if (!result.covariance.ok || !result.model.covariance || poses.empty()) return {};
  const ProbeCovariance uncertainty(result.model);
  std::vector<Eigen::Matrix3d> out(poses.size());
  internal::ForEachShare(poses.size(), std::max(1, num_threads), [&](size_t begin, size_t end) {
    for (size_t k = begin; k < end; ++k) {
      out[k] = uncertainty.Covariance(poses[k].joints_rad.data());
    }
  });
  return out;
}

PointUncertainty PredictPointUncertainty(const CalibrationResult& result,
                                         const std::vector<ReferencePoint>& poses,
                                         int num_threads) {
  PointUncertainty u;
  const std::vector<Eigen::Matrix3d> covariances = PointCovariances(result, poses, num_threads);
  if (covariances.empty()) return u;
  u.ok = true;
  for (const Eigen::Matrix3d& c : covariances) {
    const Eigen::Vector3d sigma = c.diagonal().cwiseMax(0.0).cwiseSqrt();
    const double radius = std::sqrt(std::max(0.0, c.trace()));
    u.sigma_mm.push_back(sigma);
    u.radius_mm.push_back(radius);
    u.mean_radius_mm += radius;
    u.mean_sigma_mm += sigma;
    u.max_radius_mm = std::max(u.max_radius_mm, radius);
  }
  u.mean_radius_mm /= covariances.size();
  u.mean_sigma_mm /= static_cast<double>(covariances.size());
  return u;
}

PredictionCheck CheckPrediction(const std::vector<Eigen::Vector3d>& errors,
                                const PointUncertainty& u,
                                const std::vector<Eigen::Vector3d>& measurement_sigma_mm) {
  PredictionCheck check;
  double observed = 0.0, predicted = 0.0;
  for (size_t k = 0; k < errors.size(); ++k) {
    observed += errors[k].squaredNorm();
    predicted += u.radius_mm[k] * u.radius_mm[k] + measurement_sigma_mm[k].squaredNorm();
  }
  check.observed_rms_mm = std::sqrt(observed / errors.size());
  check.predicted_rms_mm = std::sqrt(predicted / errors.size());
  check.ratio = check.observed_rms_mm / check.predicted_rms_mm;
  return check;
}

}  // namespace armcal
