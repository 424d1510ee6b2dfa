#include "armcal/eval/point_uncertainty.h"

#include <algorithm>
#include <cmath>

#include "armcal/calib/problem_builder.h"
#include "common/for_each_chunk.h"
#include "common/symmetrized.h"

namespace armcal {

std::vector<Eigen::Matrix3d> PointCovariances(const CalibrationResult& result,
                                              const std::vector<ReferencePoint>& poses,
                                              int num_threads) {
  std::vector<Eigen::Matrix3d> out;
  const CovarianceReport& cov = result.covariance;
  if (!cov.ok || poses.empty()) return out;
  CalibrationProblem::Options options;
  options.count_probe_xy =
      std::find(cov.names.begin(), cov.names.end(), "probe_x") != cov.names.end() ||
      std::find(cov.names.begin(), cov.names.end(), "probe_y") != cov.names.end();
  out.resize(poses.size());
  // In chunks, so that memory stays small however many poses there are; each
  // chunk fills its own slice of `out`. Small ones (≈ 1 MB of Jacobian): a
  // second thread's working memory is fresh pages, which are expensive.
  constexpr size_t kChunk = 1024;
  const int num_chunks = static_cast<int>((poses.size() + kChunk - 1) / kChunk);
  internal::ForEachChunk(num_chunks, num_threads, [&](int chunk) {
    const size_t first = static_cast<size_t>(chunk) * kChunk;
    const size_t last = std::min(poses.size(), first + kChunk);
    Observations data;
    data.num_joints = result.model.num_joints();
    data.points.reserve(last - first);
    for (size_t i = first; i < last; ++i) {
      ReferencePoint unweighted = poses[i];
      unweighted.has_sigma = false;  // the FK Jacobian itself, in mm
      data.points.push_back(std::move(unweighted));
    }
    const CalibrationProblem problem(result.model, data, options);
    Eigen::MatrixXd jacobian;
    problem.Evaluate(&jacobian, nullptr, 1);
    // The arm's parameters only: seats and an instrument frame do not move a
    // point expressed in the arm's base frame.
    std::vector<int> arm;
    for (size_t k = 0; k < cov.names.size(); ++k) {
      if (problem.Find(cov.names[k]) >= 0) arm.push_back(static_cast<int>(k));
    }
    Eigen::MatrixXd jf(jacobian.rows(), arm.size());
    Eigen::MatrixXd sub(arm.size(), arm.size());
    for (size_t a = 0; a < arm.size(); ++a) {
      const int entry = problem.Find(cov.names[arm[a]]);
      const auto column = std::find(problem.counted().begin(), problem.counted().end(), entry) -
                          problem.counted().begin();
      jf.col(a) = jacobian.col(column);
      for (size_t b = 0; b < arm.size(); ++b) sub(a, b) = cov.matrix(arm[a], arm[b]);
    }
    // C_i = J_i Σ J_iᵀ: one product J·Σ for the chunk, then 3×3 per pose.
    const Eigen::MatrixXd js = jf * sub;
    for (size_t i = 0; i < last - first; ++i) {
      out[first + i] = internal::Symmetrized(
          Eigen::Matrix3d(js.middleRows(3 * i, 3) * jf.middleRows(3 * i, 3).transpose()));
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

}  // namespace armcal
