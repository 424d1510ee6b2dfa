#include "armcal/eval/point_uncertainty.h"

#include <algorithm>
#include <cmath>

#include "armcal/kinematics/probe_covariance.h"

namespace armcal {

std::vector<Eigen::Matrix3d> PointCovariances(const CalibrationResult& result,
                                              const std::vector<ReferencePoint>& poses) {
  std::vector<Eigen::Matrix3d> out;
  // The calibrated model carries the covariance of the arm's parameters:
  // seats and an instrument frame do not move a point in the base frame.
  if (!result.covariance.ok || !result.model.covariance || poses.empty()) return out;
  const ProbeCovariance uncertainty(result.model);
  out.reserve(poses.size());
  for (const ReferencePoint& pose : poses) {
    out.push_back(uncertainty.Covariance(pose.joints_rad.data()));
  }
  return out;
}

PointUncertainty PredictPointUncertainty(const CalibrationResult& result,
                                         const std::vector<ReferencePoint>& poses) {
  PointUncertainty u;
  const std::vector<Eigen::Matrix3d> covariances = PointCovariances(result, poses);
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

}  // namespace armcal
