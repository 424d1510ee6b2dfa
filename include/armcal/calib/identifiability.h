// Which parameters the data determine, and which combinations they cannot.
//
// For the m×p Jacobian J of the whitened residuals w.r.t. the counted
// parameters (seed eq. 11), columns are scaled to unit Euclidean norm,
//
//   Js = J · D⁻¹,   D = diag(‖J_1‖, …, ‖J_p‖),
//
// so that the rank does not depend on units (mm against rad). With the thin
// QR Js = Q·R (R is p×p, same singular values as Js; Eigen's
// HouseholderQR) and the SVD of R (Eigen's BDCSVD), the numerical rank is the
// number of singular values σ_i > τ·σ_1 (τ = rank_threshold, default 1e-8),
// the condition number σ_1/σ_r.
//
// Which parameters to hold: columns are taken greedily in a preference order;
// a column joins the independent set when the set's smallest singular value
// stays above τ·σ_1 (found by bisection over the order, since adding columns
// never raises the smallest singular value: a few SVDs per held column). Every column left out is
// *dependent*; for each such h, least squares R_S·β = R_h gives the unobservable direction
//
//   Δx_h = 1,   Δx_j = −β_j · D_h / D_j   (j in the independent set S),
//
// i.e. moving h and its partners this way leaves every residual unchanged
// (seed eq. 17: Δa6 = ±l·Δθ6). The choice is deterministic for a given order.
//
//   IdentifiabilityAnalysis a = AnalyzeJacobian(J, names, units, {});
//   std::vector<int> keep = SelectIndependent(a, order, {});
//
// Thread safety: pure functions of their arguments.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "armcal/calib/calibration_problem.h"

namespace armcal {

struct IdentifiabilityOptions {
  // Relative singular-value threshold τ: σ_i ≤ τ·σ_1 counts as zero.
  double rank_threshold = 1e-8;
  // A partner of a coupling is listed when its scaled coefficient is at least
  // this fraction of the largest one.
  double partner_threshold = 1e-3;

  bool IsValid(std::string* why) const;
};

/// One unobservable direction, anchored on the held parameter.
struct Coupling {
  std::string held;                   // the parameter held constant
  std::vector<std::string> partners;  // those that move with it
  std::vector<double> coefficients;   // Δpartner per unit Δheld (internal units)
  std::vector<std::string> units;     // of each coefficient, e.g. "mm/rad"
  /// Seed eq. (17) style: "Δa6 = -98.000 mm/rad · Δtheta6".
  std::string relation;
};

struct IdentifiabilityAnalysis {
  int num_parameters = 0;  // p
  int num_residuals = 0;   // m
  int rank = 0;
  double threshold = 0.0;
  std::vector<double> singular_values;  // of Js, descending
  double condition_number = 0.0;        // σ_1 / σ_rank
  Eigen::VectorXd column_norms;         // D
  Eigen::MatrixXd r;                    // R of Js = Q·R (p×p)
  std::vector<std::string> names;
  std::vector<ParameterUnit> units;
};

/// SVD analysis of J (columns named by `names`, units by `units`: one per
/// column, or none for an analysis that is not described). A J with NaN or
/// Inf has NaN singular values and condition number, and rank 0. Throws
/// std::invalid_argument for names or units of another count.
IdentifiabilityAnalysis AnalyzeJacobian(const Eigen::MatrixXd& jacobian,
                                        const std::vector<std::string>& names,
                                        const std::vector<ParameterUnit>& units,
                                        const IdentifiabilityOptions& options);

/// The same analysis from the R factor of J (JacobianFactor: RᵀR = JᵀJ),
/// which has J's column norms and singular values; for large m this avoids
/// the m×p matrix.
IdentifiabilityAnalysis AnalyzeFactor(const JacobianFactor& factor,
                                      const std::vector<std::string>& names,
                                      const std::vector<ParameterUnit>& units,
                                      const IdentifiabilityOptions& options);

/// Greedy independent subset of the columns in `order` (columns not in
/// `order` are never taken). Returns the taken columns in order.
/// Throws std::invalid_argument for a column beyond the analysis (as does
/// RelativeMinSingularValue).
std::vector<int> SelectIndependent(const IdentifiabilityAnalysis& analysis,
                                   const std::vector<int>& order);

/// The unobservable direction of dependent column `held` with respect to the
/// independent columns `independent`. Throws std::invalid_argument for an
/// analysis without names and units, or a column beyond it.
Coupling DescribeCoupling(const IdentifiabilityAnalysis& analysis, int held,
                          const std::vector<int>& independent,
                          const IdentifiabilityOptions& options);

/// The relation for people to read: each partner's term as in `relation`,
/// except seat coordinates, which are named by seat ("Δtheta1 moves the
/// positions of seats A, B, C"; the first eight seats and a count of the
/// rest): with many seats every held parameter has up to three terms per
/// seat, and `relation` (report.json) keeps them all.
std::string ReadableRelation(const Coupling& coupling);

/// Smallest singular value of the columns `subset`, relative to σ_1 of all.
double RelativeMinSingularValue(const IdentifiabilityAnalysis& analysis,
                                const std::vector<int>& subset);

}  // namespace armcal
