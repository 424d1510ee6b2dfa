// Covariance of the free parameters of a solved calibration problem.
//
//   Σ = s² · (JᵀJ + JpᵀJp)⁻¹
//
// where J is the Jacobian of the whitened residuals w.r.t. the free
// parameters (the tangent space of the mask) at the solution, Jp that of the
// priors' residuals (none without priors), and s² is the variance factor:
// Σr²/(m − p_eff) when the noise is estimated from the residuals, 1 when the
// stated σ is trusted (--noise_mm).
//
// Two methods give the same matrix (tested against each other):
//   kDenseQr       (default) the R factor of the Jacobian from
//                  ceres::Problem::Evaluate (CalibrationProblem::Factor), its
//                  free columns QR-factored again (Eigen), column-scaled,
//                  R⁻¹R⁻ᵀ unscaled: O(m·p²), JᵀJ is never formed;
//   kCeresDenseSvd ceres::Covariance with DENSE_SVD on the masked problem
//                  (null_space_rank 0: the mask leaves no null space).
// bench/covariance_bench.cc compares their speed.
//
// Failure (a rank-deficient free set, non-finite values, a Ceres failure) is
// reported in `failure`, never thrown: the calibration itself stands.
//
//   CovarianceOptions options;  options.scale = variance_factor;
//   CovarianceReport cov = EstimateCovariance(problem, held, options);
//   if (!cov.ok) warn(cov.failure);
//
// Thread safety: EstimateCovariance applies the mask to the problem for
// kCeresDenseSvd (and restores it): one thread at a time per problem.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "armcal/calib/calibration_problem.h"

namespace armcal {

enum class CovarianceMethod { kDenseQr, kCeresDenseSvd };
const char* CovarianceMethodName(CovarianceMethod method);

struct CovarianceOptions {
  CovarianceMethod method = CovarianceMethod::kDenseQr;
  // s², the factor applied to (JᵀJ)⁻¹.
  double scale = 1.0;
  // kDenseQr: rows appended to J (counted columns), the priors' residuals'
  // Jacobian (CalibrationProblem::PriorJacobian): Σ = s²·(JᵀJ + JpᵀJp)⁻¹, the
  // posterior covariance. kCeresDenseSvd takes them from the problem itself.
  Eigen::MatrixXd prior_jacobian;
  // Rank decision of the dense path (relative to σ_1 of the scaled Jacobian).
  double rank_threshold = 1e-8;
  int num_threads = 1;
};

struct CovarianceReport {
  bool ok = false;
  std::string failure;             // why not, when !ok
  std::string method;              // CovarianceMethodName
  std::vector<std::string> names;  // free parameters, in counted order
  Eigen::MatrixXd matrix;          // internal units (rad, mm); exactly symmetric
  double scale = 1.0;              // s²
  // Per free parameter, √(Σ_jj·(JᵀJ)_jj)/s: how many times its σ exceeds
  // the σ it would have if the other free parameters were known (the square
  // root of the variance inflation factor; 1 when its column is orthogonal
  // to the others'). Large where the data fix combinations of parameters
  // rather than each one.
  Eigen::VectorXd sigma_inflation;
};

/// held[k] over problem.counted(); the problem's current values are the
/// solution. `factor`, when given, is the R factor of the (loss-corrected)
/// Jacobian at these values, computed once by the caller for other uses.
/// Throws std::invalid_argument for `held`, options.prior_jacobian or
/// `factor` that are not of the problem's counted parameters, num_threads
/// below 1 or rank_threshold outside (0, 1).
CovarianceReport EstimateCovariance(CalibrationProblem& problem, const std::vector<bool>& held,
                                    const CovarianceOptions& options,
                                    const JacobianFactor* factor = nullptr);

}  // namespace armcal
