#include "armcal/eval/point_uncertainty.h"

#include <Eigen/QR>
#include <algorithm>
#include <cmath>

#include "armcal/calib/calibration_problem.h"
#include "armcal/eval/seat_statistics.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"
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

std::vector<double> FramedPointVariances(const CalibrationResult& result,
                                         const std::vector<ReferencePoint>& poses,
                                         int num_threads) {
  const CovarianceReport& cov = result.covariance;
  if (!cov.ok || !result.model.covariance || !result.base_frame || poses.empty()) return {};
  // Columns of J_x (before R, which leaves the trace unchanged): the arm's
  // parameters in the order of ProbeCovariance's Jacobian, then the frame's.
  std::vector<int> index;
  for (const std::string& name : result.model.covariance->names) {
    index.push_back(std::find(cov.names.begin(), cov.names.end(), name) - cov.names.begin());
  }
  const int num_arm = static_cast<int>(index.size());
  std::vector<std::pair<ParameterKind, int>> frame;  // kind, axis
  for (size_t k = 0; k < cov.names.size(); ++k) {
    const auto kind = CalibrationParameterKind(cov.names[k], result.model);
    if (!kind || IsArmParameter(*kind) || *kind == ParameterKind::kSeat) continue;
    index.push_back(static_cast<int>(k));
    frame.push_back({*kind, cov.names[k].back() - 'x'});
  }
  const int q = static_cast<int>(index.size());
  Eigen::MatrixXd sigma(q, q);
  for (int i = 0; i < q; ++i) {
    for (int j = 0; j < q; ++j) sigma(i, j) = cov.matrix(index[i], index[j]);
  }
  const ProbeCovariance arm(result.model);
  const Eigen::Vector3d& t = result.base_frame->translation;
  std::vector<double> out(poses.size());
  internal::ForEachShare(poses.size(), std::max(1, num_threads), [&](size_t begin, size_t end) {
    Eigen::MatrixXd jacobian(3, q);
    for (size_t k = begin; k < end; ++k) {
      const double* joints = poses[k].joints_rad.data();
      jacobian.leftCols(num_arm) = arm.Jacobian(joints);
      const Eigen::Vector3d v = ProbePosition(result.model, joints) + t;
      for (size_t f = 0; f < frame.size(); ++f) {
        const Eigen::Vector3d axis = Eigen::Vector3d::Unit(frame[f].second);
        // R·Exp(δ)·v: ∂/∂δ_k = R·(e_k × v); a translation moves v itself.
        jacobian.col(num_arm + f) =
            frame[f].first == ParameterKind::kFrameRotation ? axis.cross(v) : axis;
      }
      out[k] = std::max(0.0, (jacobian * sigma * jacobian.transpose()).trace());
    }
  });
  return out;
}

PredictionCheck CheckPrediction(const std::vector<Eigen::Vector3d>& errors,
                                const std::vector<double>& model_variance_mm2,
                                const std::vector<Eigen::Vector3d>& measurement_sigma_mm) {
  PredictionCheck check;
  double observed = 0.0, predicted = 0.0;
  for (size_t k = 0; k < errors.size(); ++k) {
    observed += errors[k].squaredNorm();
    predicted += model_variance_mm2[k] + measurement_sigma_mm[k].squaredNorm();
  }
  check.observed_rms_mm = std::sqrt(observed / errors.size());
  check.predicted_rms_mm = std::sqrt(predicted / errors.size());
  check.ratio = check.observed_rms_mm / check.predicted_rms_mm;
  return check;
}

PredictionCheck CheckAlignedPrediction(const CalibrationResult& result,
                                       const std::vector<ReferencePoint>& poses,
                                       const std::vector<Eigen::Vector3d>& measurement_sigma_mm,
                                       int num_threads) {
  const size_t n = poses.size();
  if (!result.covariance.ok || !result.model.covariance || n < kMinAlignedPoints) return {};
  const BaseFrame frame = FitBaseFrame(result.model, poses);
  const Eigen::Matrix3d rotation = frame.rotation.toRotationMatrix();
  std::vector<Eigen::Vector3d> aligned(n);
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  double observed = 0.0;
  for (size_t k = 0; k < n; ++k) {
    aligned[k] = frame.ToInstrument(ProbePosition(result.model, poses[k].joints_rad.data()));
    mean += aligned[k] / static_cast<double>(n);
    observed += (aligned[k] - poses[k].position_mm).squaredNorm();
  }
  // Per share: Σ trace J_k·Σ·J_kᵀ + trace D_k, A, GᵀG and Σ G_kᵀ·D_k·G_k.
  const ProbeCovariance arm(result.model);
  const Eigen::MatrixXd& sigma = result.model.covariance->matrix;
  const int p = static_cast<int>(sigma.rows());
  struct Sums {
    double traces = 0.0;
    Eigen::MatrixXd a;
    Eigen::Matrix<double, 6, 6> gtg = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 6> noise = Eigen::Matrix<double, 6, 6>::Zero();
  };
  const size_t shares = std::min(n, static_cast<size_t>(std::max(1, num_threads)));
  std::vector<Sums> sums(shares);
  // One share per thread, each summed on its own, then in share order.
  internal::ForEachShare(shares, static_cast<int>(shares), [&](size_t share, size_t) {
    Sums& s = sums[share];
    s.a = Eigen::MatrixXd::Zero(6, p);
    Eigen::Matrix<double, 3, 6> g;
    g.leftCols<3>().setIdentity();
    for (size_t k = share * n / shares; k < (share + 1) * n / shares; ++k) {
      const Eigen::MatrixXd j = rotation * arm.Jacobian(poses[k].joints_rad.data());
      const Eigen::Vector3d v = aligned[k] - mean;
      // ω × v = −[v]×·ω: the alignment's small rotation about ū.
      g.rightCols<3>() << 0, v.z(), -v.y(), -v.z(), 0, v.x(), v.y(), -v.x(), 0;
      const Eigen::Matrix3d d = measurement_sigma_mm[k].cwiseAbs2().asDiagonal();
      s.traces += (j * sigma * j.transpose()).trace() + d.trace();
      s.a += g.transpose() * j;
      s.gtg += g.transpose() * g;
      s.noise += g.transpose() * d * g;
    }
  });
  Sums total = sums[0];
  for (size_t t = 1; t < shares; ++t) {
    total.traces += sums[t].traces;
    total.a += sums[t].a;
    total.gtg += sums[t].gtg;
    total.noise += sums[t].noise;
  }
  // (GᵀG)⁺: points on one line leave the rotation about it open, and it
  // moves none of them.
  const Eigen::Matrix<double, 6, 6> h = total.gtg.completeOrthogonalDecomposition().pseudoInverse();
  const double absorbed = (h * (total.a * sigma * total.a.transpose() + total.noise)).trace();
  PredictionCheck check;
  check.aligned = true;
  check.observed_rms_mm = std::sqrt(observed / n);
  check.predicted_rms_mm = std::sqrt(std::max(0.0, total.traces - absorbed) / n);
  check.ratio = check.observed_rms_mm / check.predicted_rms_mm;
  return check;
}

}  // namespace armcal
