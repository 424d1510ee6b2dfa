#include "armcal/calib/covariance.h"

#include <ceres/covariance.h>

#include <algorithm>
#include <map>
#include <stdexcept>
#include <string>

#include "armcal/calib/identifiability.h"
#include "armcal/io/number_format.h"
#include "common/symmetrized.h"

namespace armcal {

const char* CovarianceMethodName(CovarianceMethod method) {
  return method == CovarianceMethod::kDenseQr ? "dense_qr" : "ceres_dense_svd";
}

namespace {

// The rows of the free columns: R of the (loss-corrected) Jacobian, then the
// priors' rows.
Eigen::MatrixXd FreeRows(const CalibrationProblem& problem, const std::vector<int>& free,
                         const CovarianceOptions& options, const JacobianFactor* given,
                         int* num_rows) {
  // With a robust loss, the corrected Jacobian: down-weighted poses count
  // less, as they do in the solve (and in ceres::Covariance).
  const JacobianFactor factor = given ? *given : problem.Factor(true, options.num_threads);
  const Eigen::MatrixXd& prior = options.prior_jacobian;
  Eigen::MatrixXd rf(factor.r.rows() + prior.rows(), free.size());
  for (size_t k = 0; k < free.size(); ++k) {
    rf.col(k).head(factor.r.rows()) = factor.r.col(free[k]);
    if (prior.rows() > 0) rf.col(k).tail(prior.rows()) = prior.col(free[k]);
  }
  *num_rows = factor.num_rows;
  return rf;
}

void DenseQr(const Eigen::MatrixXd& rf, int num_rows, const CovarianceOptions& options,
             CovarianceReport* report) {
  IdentifiabilityOptions analysis_options;
  analysis_options.rank_threshold = options.rank_threshold;
  const IdentifiabilityAnalysis a =
      AnalyzeFactor({rf, num_rows}, report->names, {}, analysis_options);
  const int q = static_cast<int>(rf.cols());
  if (a.rank < q) {
    report->failure = "the free parameters are rank deficient (rank " + std::to_string(a.rank) +
                      " of " + std::to_string(q) +
                      "): some combination of them is not determined by the data";
    return;
  }
  const Eigen::MatrixXd rinv =
      a.r.triangularView<Eigen::Upper>().solve(Eigen::MatrixXd::Identity(q, q));
  const Eigen::VectorXd dinv = a.column_norms.cwiseInverse();
  report->matrix =
      options.scale * dinv.asDiagonal() * (rinv * rinv.transpose()) * dinv.asDiagonal();
}

void CeresDenseSvd(CalibrationProblem& problem, const std::vector<bool>& held,
                   const std::vector<int>& free, const CovarianceOptions& options,
                   CovarianceReport* report) {
  const CalibrationProblem::ScopedMask mask(&problem, held);
  ceres::Problem& masked = problem.ceres_problem();
  // Tangent coordinates of each variable block, in block order: the free
  // coordinates of the block by ascending index, which is how SubsetManifold
  // and BaseFrameRotationManifold order them.
  std::vector<const double*> variable;
  std::map<std::pair<int, int>, int> tangent_row;  // (block, index) → row
  std::vector<std::vector<int>> free_indices(problem.BlockPointers().size());
  for (int k : free) {
    const ParameterEntry& e = problem.entries()[problem.counted()[k]];
    free_indices[e.block].push_back(e.index);
  }
  int rows = 0;
  for (size_t b = 0; b < free_indices.size(); ++b) {
    const double* block = problem.BlockPointers()[b];
    if (masked.IsParameterBlockConstant(block)) continue;
    variable.push_back(block);
    std::sort(free_indices[b].begin(), free_indices[b].end());
    for (int index : free_indices[b]) tangent_row[{static_cast<int>(b), index}] = rows++;
  }
  ceres::Covariance::Options covariance_options;
  covariance_options.algorithm_type = ceres::DENSE_SVD;
  covariance_options.null_space_rank = 0;
  covariance_options.num_threads = options.num_threads;
  ceres::Covariance covariance(covariance_options);
  if (!covariance.Compute(variable, &masked)) {
    report->failure =
        "ceres::Covariance (DENSE_SVD) could not invert JᵀJ: the free parameters are "
        "rank deficient or nearly so";
    return;
  }
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> tangent(rows, rows);
  if (!covariance.GetCovarianceMatrixInTangentSpace(variable, tangent.data())) {
    report->failure = "ceres::Covariance returned no covariance matrix";
    return;
  }
  const int q = static_cast<int>(free.size());
  std::vector<int> row_of(q);
  for (int k = 0; k < q; ++k) {
    const ParameterEntry& e = problem.entries()[problem.counted()[free[k]]];
    row_of[k] = tangent_row.at({e.block, e.index});
  }
  report->matrix.resize(q, q);
  for (int i = 0; i < q; ++i) {
    for (int j = 0; j < q; ++j) {
      report->matrix(i, j) = options.scale * tangent(row_of[i], row_of[j]);
    }
  }
}

}  // namespace

CovarianceReport EstimateCovariance(CalibrationProblem& problem, const std::vector<bool>& held,
                                    const CovarianceOptions& options,
                                    const JacobianFactor* factor) {
  // A caller's sizes that do not fit the problem would be read beyond.
  const int n = problem.num_counted();
  auto require = [](bool holds, const std::string& what) {
    if (!holds) throw std::invalid_argument("EstimateCovariance: " + what);
  };
  require(static_cast<int>(held.size()) == n, std::to_string(held.size()) + " held flags for " +
                                                  std::to_string(n) + " counted parameters");
  require(options.prior_jacobian.rows() == 0 || options.prior_jacobian.cols() == n,
          "prior_jacobian has " + std::to_string(options.prior_jacobian.cols()) + " columns for " +
              std::to_string(n) + " counted parameters");
  require(!factor || factor->r.cols() == n,
          "the factor has " + std::to_string(factor ? factor->r.cols() : 0) + " columns for " +
              std::to_string(n) + " counted parameters");
  require(options.num_threads >= 1,
          "num_threads must be at least 1" + io::GotValue(options.num_threads));
  require(options.rank_threshold > 0.0 && options.rank_threshold < 1.0,
          "rank_threshold must be in (0, 1)" + io::GotValue(options.rank_threshold));
  CovarianceReport report;
  report.method = CovarianceMethodName(options.method);
  report.scale = options.scale;
  std::vector<int> free;
  for (int k = 0; k < problem.num_counted(); ++k) {
    if (!held[k]) {
      free.push_back(k);
      report.names.push_back(problem.entries()[problem.counted()[k]].name);
    }
  }
  if (free.empty()) {
    report.failure = "no free parameters";
    return report;
  }
  if (!(options.scale > 0.0) || !std::isfinite(options.scale)) {
    report.failure = "the variance factor is not a positive finite number";
    return report;
  }
  int num_rows = 0;
  const Eigen::MatrixXd rows = FreeRows(problem, free, options, factor, &num_rows);
  if (options.method == CovarianceMethod::kDenseQr) {
    DenseQr(rows, num_rows, options, &report);
  } else {
    CeresDenseSvd(problem, held, free, options, &report);
  }
  if (report.failure.empty()) report.matrix = internal::Symmetrized(report.matrix);
  if (report.failure.empty() && !report.matrix.allFinite()) {
    report.failure = "the covariance is not finite";
  }
  report.ok = report.failure.empty();
  if (!report.ok) {
    report.matrix.resize(0, 0);
    return report;
  }
  // √VIF: Σ_jj·(JᵀJ)_jj/s², the column norms of R being those of J.
  report.sigma_inflation = (report.matrix.diagonal() / options.scale)
                               .cwiseSqrt()
                               .cwiseProduct(rows.colwise().norm().transpose());
  return report;
}

}  // namespace armcal
