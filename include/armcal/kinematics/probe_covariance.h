// The 3×3 covariance of a probe point from the parameter covariance that a
// calibrated model carries (ArmModel::covariance):
//
//   Σ_p(q) = J(q) · Σ · J(q)ᵀ = (J·S)(J·S)ᵀ,   J = ∂FK(q)/∂(Σ's parameters),
//
// with J·S by automatic differentiation of the same FK code (ceres::Jet),
// the Jets seeded with a square root S of Σ (Σ = S·Sᵀ) instead of the unit
// vectors: the same cost as J alone, and no 3×p·p×p product per point.
//
// Thread safety: immutable after construction; const methods may be called
// from any number of threads at once.
//
//   armcal::ProbeCovariance uncertainty(calibrated);   // needs a covariance
//   Eigen::Matrix3d cov = uncertainty.Covariance(q);    // mm²
//   Eigen::Vector3d sigma = cov.diagonal().cwiseSqrt();
#pragma once

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "armcal/kinematics/arm_model.h"

namespace armcal {

class ProbeCovariance {
 public:
  /// Throws std::invalid_argument when the model has no covariance or names
  /// a parameter it does not have.
  explicit ProbeCovariance(const ArmModel& model);

  /// Covariance (mm²) of the probe tip for N joint readings (rad); exactly
  /// symmetric.
  Eigen::Matrix3d Covariance(const double* joints_rad) const;

  /// ∂FK/∂p for the covariance's parameters (3 × p, mm per internal unit).
  Eigen::MatrixXd Jacobian(const double* joints_rad) const;

 private:
  // The FK's link and probe parameters as Jets seeded by a square root of
  // Σ, set up once (probe_covariance.cc).
  struct SeededParameters;

  ArmModel model_;
  std::vector<int> packed_index_;  // covariance parameter → packed FK index
  std::shared_ptr<const SeededParameters> seeded_;
};

}  // namespace armcal
