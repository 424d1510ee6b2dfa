#include "armcal/eval/point_uncertainty.h"

#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>

#include "armcal/calib/calibration_problem.h"
#include "armcal/calib/distributions.h"
#include "armcal/eval/seat_statistics.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/kinematics/probe_covariance.h"
#include "common/joint_counts.h"
#include "common/parallel.h"

namespace armcal {
namespace {

// The checks take one σ per pose (touch): another count would read beyond
// the vector.
void RequireOneSigmaPerPose(size_t num_sigmas, size_t num_poses, const char* function) {
  if (num_sigmas != num_poses) {
    throw std::invalid_argument(std::string(function) + ": " + std::to_string(num_sigmas) +
                                " measurement σ for " + std::to_string(num_poses) + " poses");
  }
}

}  // namespace

std::vector<Eigen::Matrix3d> PointCovariances(const CalibrationResult& result,
                                              const std::vector<ReferencePoint>& poses,
                                              int num_threads) {
  // The calibrated model carries the covariance of the arm's parameters:
  // seats and an instrument frame do not move a point in the base frame.
  internal::RequireJointCounts(poses, result.model, "PointCovariances");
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

namespace {

// The Jacobian of a point in the instrument's frame, x = R·(p + t), with
// respect to the arm's free parameters (none where each is held) and the
// frame's, and the covariance of those columns.
class FramedJacobian {
 public:
  explicit FramedJacobian(const CalibrationResult& result)
      : model_(result.model),
        rotation_(result.base_frame->rotation.toRotationMatrix()),
        translation_(result.base_frame->translation) {
    const CovarianceReport& cov = result.covariance;
    std::vector<int> index;
    if (result.model.covariance) {
      arm_.emplace(result.model);
      for (const std::string& name : result.model.covariance->names) {
        index.push_back(std::find(cov.names.begin(), cov.names.end(), name) - cov.names.begin());
      }
    }
    num_arm_ = static_cast<int>(index.size());
    for (size_t k = 0; k < cov.names.size(); ++k) {
      const auto kind = CalibrationParameterKind(cov.names[k], result.model);
      if (!kind || IsArmParameter(*kind) || *kind == ParameterKind::kSeat) continue;
      index.push_back(static_cast<int>(k));
      frame_.push_back({*kind, cov.names[k].back() - 'x'});
    }
    const int q = static_cast<int>(index.size());
    covariance_.resize(q, q);
    for (int i = 0; i < q; ++i) {
      for (int j = 0; j < q; ++j) covariance_(i, j) = cov.matrix(index[i], index[j]);
    }
  }
  const Eigen::MatrixXd& covariance() const { return covariance_; }
  Eigen::MatrixXd Jacobian(const double* joints) const {
    Eigen::MatrixXd jacobian(3, covariance_.cols());
    if (arm_) jacobian.leftCols(num_arm_) = arm_->Jacobian(joints);
    const Eigen::Vector3d v = ProbePosition(model_, joints) + translation_;
    for (size_t f = 0; f < frame_.size(); ++f) {
      const Eigen::Vector3d axis = Eigen::Vector3d::Unit(frame_[f].second);
      // R·Exp(δ)·v: ∂/∂δ_k = R·(e_k × v); a translation moves v itself.
      jacobian.col(num_arm_ + f) =
          frame_[f].first == ParameterKind::kFrameRotation ? axis.cross(v) : axis;
    }
    return rotation_ * jacobian;
  }

 private:
  std::optional<ProbeCovariance> arm_;
  const ArmModel& model_;
  Eigen::Matrix3d rotation_;
  Eigen::Vector3d translation_;
  int num_arm_ = 0;
  std::vector<std::pair<ParameterKind, int>> frame_;  // kind, axis
  Eigen::MatrixXd covariance_;
};

using Matrix6d = Eigen::Matrix<double, 6, 6>;

// The sums over poses that trace C and trace C² need (point_uncertainty.h),
// with D_k = diag d_k; the G terms only for an alignment.
struct ErrorMoments {
  explicit ErrorMoments(int q)
      : m(Eigen::MatrixXd::Zero(q, q)), a(Eigen::MatrixXd::Zero(6, q)), b(a) {}
  double model = 0.0;          // Σ trace J_k·Σ·J_kᵀ
  double noise = 0.0;          // Σ trace D_k
  double noise_scaled = 0.0;   // the same over the poses whose σ is σ̂
  double model_noise = 0.0;    // Σ trace J_k·Σ·J_kᵀ·D_k
  double noise_squared = 0.0;  // Σ trace D_k²
  Eigen::MatrixXd m;           // Σ J_kᵀ·J_k
  Eigen::MatrixXd a, b;        // Σ G_kᵀ·J_k, Σ G_kᵀ·D_k·J_k
  Matrix6d gtg = Matrix6d::Zero(), n = Matrix6d::Zero(), n_scaled = Matrix6d::Zero(),
           n2 = Matrix6d::Zero();  // Σ G_kᵀ·G_k, G_kᵀ·D_k·G_k (all, σ̂'s), G_kᵀ·D_k²·G_k

  void Add(const Eigen::MatrixXd& j, const Eigen::MatrixXd& sigma, const Eigen::Vector3d& d,
           bool scaled, const Eigen::Matrix<double, 3, 6>* g) {
    // Coefficient-wise products: for 3 rows, faster than Eigen's blocked ones.
    const Eigen::Matrix3d c = j.lazyProduct(sigma).lazyProduct(j.transpose());
    model += c.trace();
    noise += d.sum();
    noise_scaled += scaled ? d.sum() : 0.0;
    model_noise += c.diagonal().dot(d);
    noise_squared += d.squaredNorm();
    m.noalias() += j.transpose().lazyProduct(j);
    if (!g) return;
    a.noalias() += g->transpose() * j;
    b.noalias() += g->transpose() * d.asDiagonal() * j;
    gtg.noalias() += g->transpose() * *g;
    const Matrix6d gdg = g->transpose() * d.asDiagonal() * *g;
    n += gdg;
    if (scaled) n_scaled += gdg;
    n2.noalias() += g->transpose() * d.cwiseAbs2().asDiagonal() * *g;
  }
  void Merge(const ErrorMoments& o) {
    model += o.model;
    noise += o.noise;
    noise_scaled += o.noise_scaled;
    model_noise += o.model_noise;
    noise_squared += o.noise_squared;
    m += o.m;
    a += o.a;
    b += o.b;
    gtg += o.gtg;
    n += o.n;
    n_scaled += o.n_scaled;
    n2 += o.n2;
  }
};

// The check from Q = `observed` over n terms, trace C = `mean`, trace C² =
// `square` and the parts of trace C that the fit's σ scales: the
// parameters' (`model_scaled`) and the noise of the poses without their own
// σ (`noise_scaled`).
PredictionCheck FromMoments(double observed, size_t n, double mean, double square,
                            double model_scaled, double noise_scaled,
                            const PredictionCheckOptions& options) {
  PredictionCheck check;
  check.observed_rms_mm = std::sqrt(observed / n);
  check.predicted_rms_mm = std::sqrt(std::max(0.0, mean) / n);
  check.ratio = check.observed_rms_mm / check.predicted_rms_mm;
  if (!(mean > 0.0) || !(square > 0.0)) return check;
  check.effective_dof = mean * mean / square;
  const double nu = options.sigma_dof;
  const double nu_noise = options.noise_sigma_dof > 0.0 ? options.noise_sigma_dof : nu;
  const double s_model = std::clamp(model_scaled / mean, 0.0, 1.0);
  const double s_noise = std::clamp(noise_scaled / mean, 0.0, 1.0 - s_model);
  // Var(Ĉ)/C² = 2/ν' from σ̂² ~ χ²(ν)/ν and the kind's σ², whose residuals
  // are part of σ̂'s: Cov = 2/ν (point_uncertainty.h).
  const double inverse =
      (s_model * s_model + 2.0 * s_model * s_noise) / nu + s_noise * s_noise / nu_noise;
  check.sigma_dof = std::isfinite(nu) && inverse > 0.0 ? 1.0 / inverse : INFINITY;
  check.p_value = PredictionPValue(check.ratio, check.effective_dof, check.sigma_dof);
  return check;
}

// trace C, trace C² and the share of trace C that σ̂ scales, from the sums;
// h = (GᵀG)⁺ (zero without an alignment) and H = G·h·Gᵀ, so that P = I − H:
//   trace C  = Σ trace J·Σ·Jᵀ − trace h·A·Σ·Aᵀ + Σ trace D − trace h·N,
//   trace C² = trace (Σ·K)² + 2·(Σ trace J·Σ·Jᵀ·D − 2·trace h·B·Σ·Aᵀ
//              + trace h·N·h·A·Σ·Aᵀ) + Σ trace D² − 2·trace h·N₂ + trace (h·N)²,
// K = JᵀP·J = M − Aᵀ·h·A.
PredictionCheck Finish(const ErrorMoments& s, const Eigen::MatrixXd& sigma, const Matrix6d& h,
                       double observed, size_t n, const PredictionCheckOptions& options) {
  const Eigen::MatrixXd as = s.a * sigma;
  const Matrix6d asa = as * s.a.transpose();
  const double model = s.model - (h * asa).trace();
  const double mean = model + s.noise - (h * s.n).trace();
  const Eigen::MatrixXd sk = sigma * (s.m - s.a.transpose() * h * s.a);
  const Matrix6d hn = h * s.n;
  const double cross =
      s.model_noise - 2.0 * (h * s.b * as.transpose()).trace() + (hn * h * asa).trace();
  const double square = sk.cwiseProduct(sk.transpose()).sum() + 2.0 * cross + s.noise_squared -
                        2.0 * (h * s.n2).trace() + (hn * hn).trace();
  return FromMoments(observed, n, mean, square, model, s.noise_scaled - (h * s.n_scaled).trace(),
                     options);
}

}  // namespace

std::vector<double> FramedPointVariances(const CalibrationResult& result,
                                         const std::vector<ReferencePoint>& poses,
                                         int num_threads) {
  internal::RequireJointCounts(poses, result.model, "FramedPointVariances");
  if (!result.covariance.ok || !result.base_frame || poses.empty()) return {};
  const FramedJacobian framed(result);
  std::vector<double> out(poses.size());
  internal::ForEachShare(poses.size(), std::max(1, num_threads), [&](size_t begin, size_t end) {
    for (size_t k = begin; k < end; ++k) {
      const Eigen::MatrixXd j = framed.Jacobian(poses[k].joints_rad.data());
      out[k] = std::max(0.0, (j * framed.covariance() * j.transpose()).trace());
    }
  });
  return out;
}

double PredictionPValue(double ratio, double effective_dof, double sigma_dof) {
  if (!(effective_dof > 0.0) || std::isnan(ratio)) return NAN;
  if (!(sigma_dof <= 1e7)) return ChiSquareUpperTail(effective_dof * ratio * ratio, effective_dof);
  return FUpperTail(ratio * ratio, effective_dof, sigma_dof);
}

double PredictionLowerPValue(double ratio, double effective_dof, double sigma_dof) {
  if (!(effective_dof > 0.0) || std::isnan(ratio)) return NAN;
  if (!(sigma_dof <= 1e7)) return ChiSquareLowerTail(effective_dof * ratio * ratio, effective_dof);
  return FLowerTail(ratio * ratio, effective_dof, sigma_dof);
}

PredictionCheck CheckPrediction(const CalibrationResult& result,
                                const std::vector<ReferencePoint>& poses,
                                const std::vector<Eigen::Vector3d>& measurement_sigma_mm,
                                const PredictionCheckOptions& options) {
  const size_t n = poses.size();
  internal::RequireJointCounts(poses, result.model, "CheckPrediction");
  RequireOneSigmaPerPose(measurement_sigma_mm.size(), n, "CheckPrediction");
  if (!result.covariance.ok || n == 0 || (options.aligned && n < kMinAlignedPoints)) return {};
  // The model's points in the references' frame, and the Jacobian there
  // (no columns where every parameter of the arm is held: the noise alone).
  std::optional<ProbeCovariance> arm;
  if (result.model.covariance) arm.emplace(result.model);
  std::optional<FramedJacobian> framed;
  BaseFrame frame;
  if (options.aligned) {
    frame = FitBaseFrame(result.model, poses);
  } else if (result.base_frame) {
    frame = *result.base_frame;
    framed.emplace(result);
  }
  const Eigen::Matrix3d rotation = frame.rotation.toRotationMatrix();
  const Eigen::MatrixXd sigma = framed ? framed->covariance()
                                : arm  ? result.model.covariance->matrix
                                       : Eigen::MatrixXd(0, 0);
  std::vector<Eigen::Vector3d> points(n);
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  double observed = 0.0;
  for (size_t k = 0; k < n; ++k) {
    points[k] = frame.ToInstrument(ProbePosition(result.model, poses[k].joints_rad.data()));
    mean += points[k] / static_cast<double>(n);
    observed += (points[k] - poses[k].position_mm).squaredNorm();
  }
  const bool scaled_model = std::isfinite(options.sigma_dof);
  const size_t shares = std::min(n, static_cast<size_t>(std::max(1, options.num_threads)));
  std::vector<ErrorMoments> sums(shares, ErrorMoments(static_cast<int>(sigma.rows())));
  // One share per thread, each summed on its own, then in share order.
  internal::ForEachShare(shares, static_cast<int>(shares), [&](size_t share, size_t) {
    Eigen::Matrix<double, 3, 6> g;
    g.leftCols<3>().setIdentity();
    for (size_t k = share * n / shares; k < (share + 1) * n / shares; ++k) {
      const double* joints = poses[k].joints_rad.data();
      const Eigen::MatrixXd j = framed ? framed->Jacobian(joints)
                                : arm  ? Eigen::MatrixXd(rotation * arm->Jacobian(joints))
                                       : Eigen::MatrixXd(3, 0);
      const Eigen::Vector3d v = points[k] - mean;
      // ω × v = −[v]×·ω: the alignment's small rotation about ū.
      g.rightCols<3>() << 0, v.z(), -v.y(), -v.z(), 0, v.x(), v.y(), -v.x(), 0;
      sums[share].Add(j, sigma, measurement_sigma_mm[k].cwiseAbs2(),
                      scaled_model && !poses[k].has_sigma, options.aligned ? &g : nullptr);
    }
  });
  for (size_t t = 1; t < shares; ++t) sums[0].Merge(sums[t]);
  // (GᵀG)⁺: points on one line leave the rotation about it open, and it
  // moves none of them.
  const Matrix6d h = options.aligned
                         ? Matrix6d(sums[0].gtg.completeOrthogonalDecomposition().pseudoInverse())
                         : Matrix6d::Zero();
  PredictionCheck check = Finish(sums[0], sigma, h, observed, n, options);
  check.aligned = options.aligned;
  return check;
}

PredictionCheck CheckSpatPrediction(const CalibrationResult& result,
                                    const std::vector<SeatTouch>& touches,
                                    const std::vector<Eigen::Vector3d>& measurement_sigma_mm,
                                    const PredictionCheckOptions& options) {
  const size_t n = touches.size();
  internal::RequireJointCounts(touches, result.model, "CheckSpatPrediction");
  RequireOneSigmaPerPose(measurement_sigma_mm.size(), n, "CheckSpatPrediction");
  if (!result.covariance.ok || n == 0) return {};
  std::optional<ProbeCovariance> arm;
  if (result.model.covariance) arm.emplace(result.model);
  const Eigen::MatrixXd sigma = arm ? result.model.covariance->matrix : Eigen::MatrixXd(0, 0);
  const int q = static_cast<int>(sigma.rows());
  // Each seat's touches: their points, Jacobians and noise, then centred.
  std::map<std::string, std::vector<size_t>> seats;
  for (size_t k = 0; k < n; ++k) seats[touches[k].seat].push_back(k);
  std::vector<Eigen::Vector3d> points(n);
  std::vector<Eigen::MatrixXd> jacobians(n);
  internal::ForEachShare(n, std::max(1, options.num_threads), [&](size_t begin, size_t end) {
    for (size_t k = begin; k < end; ++k) {
      const double* joints = touches[k].joints_rad.data();
      points[k] = ProbePosition(result.model, joints);
      jacobians[k] = arm ? arm->Jacobian(joints) : Eigen::MatrixXd(3, 0);
    }
  });
  const bool scaled_model = std::isfinite(options.sigma_dof);
  ErrorMoments s(q);
  double observed = 0.0;
  for (const auto& [name, members] : seats) {
    const double count = static_cast<double>(members.size());
    Eigen::Vector3d mean = Eigen::Vector3d::Zero(), sum_d = Eigen::Vector3d::Zero();
    Eigen::MatrixXd mean_jacobian = Eigen::MatrixXd::Zero(3, q);
    double trace_d = 0.0, trace_d_scaled = 0.0, trace_d2 = 0.0;
    for (size_t k : members) {
      mean += points[k] / count;
      mean_jacobian += jacobians[k] / count;
      const Eigen::Vector3d d = measurement_sigma_mm[k].cwiseAbs2();
      sum_d += d;
      trace_d += d.sum();
      trace_d_scaled += scaled_model && !touches[k].has_sigma ? d.sum() : 0.0;
      trace_d2 += d.squaredNorm();
    }
    for (size_t k : members) {
      observed += (points[k] - mean).squaredNorm();
      const Eigen::MatrixXd centred = jacobians[k] - mean_jacobian;
      const Eigen::Matrix3d c = centred * sigma * centred.transpose();
      const Eigen::Vector3d d = measurement_sigma_mm[k].cwiseAbs2();
      s.model += c.trace();
      s.model_noise += c.diagonal().dot(d);
      s.m.noalias() += centred.transpose() * centred;
    }
    // trace P·D and trace (P·D)² within the seat, P = I − 11ᵀ/n (per axis).
    s.noise += trace_d * (1.0 - 1.0 / count);
    s.noise_scaled += trace_d_scaled * (1.0 - 1.0 / count);
    s.noise_squared += trace_d2 * (1.0 - 2.0 / count) + sum_d.squaredNorm() / (count * count);
  }
  return Finish(s, sigma, Matrix6d::Zero(), observed, n, options);
}

PredictionCheck CheckLengthPrediction(const CalibrationResult& result,
                                      const std::vector<SeatTouch>& touches,
                                      const std::vector<Eigen::Vector3d>& measurement_sigma_mm,
                                      const std::vector<ArtifactLength>& lengths,
                                      const PredictionCheckOptions& options) {
  const size_t m = lengths.size();
  internal::RequireJointCounts(touches, result.model, "CheckLengthPrediction");
  RequireOneSigmaPerPose(measurement_sigma_mm.size(), touches.size(), "CheckLengthPrediction");
  if (!result.covariance.ok || m == 0 || touches.empty()) return {};
  std::optional<ProbeCovariance> arm;
  if (result.model.covariance) arm.emplace(result.model);
  const Eigen::MatrixXd sigma = arm ? result.model.covariance->matrix : Eigen::MatrixXd(0, 0);
  const int q = static_cast<int>(sigma.rows());
  const bool scaled_model = std::isfinite(options.sigma_dof);
  // Each seat's mean point, mean Jacobian and the variance of its mean's
  // noise, Σ_k D_k/n² (all, and σ̂'s part).
  struct Seat {
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    Eigen::MatrixXd jacobian;
    Eigen::Vector3d noise = Eigen::Vector3d::Zero(), noise_scaled = Eigen::Vector3d::Zero();
    int count = 0;
  };
  std::map<std::string, Seat> seats;
  for (size_t k = 0; k < touches.size(); ++k) ++seats[touches[k].seat].count;
  for (size_t k = 0; k < touches.size(); ++k) {
    Seat& seat = seats[touches[k].seat];
    const double n = seat.count;
    const double* joints = touches[k].joints_rad.data();
    if (seat.jacobian.size() == 0) seat.jacobian = Eigen::MatrixXd::Zero(3, q);
    seat.mean += ProbePosition(result.model, joints) / n;
    if (arm) seat.jacobian += arm->Jacobian(joints) / n;
    const Eigen::Vector3d d = measurement_sigma_mm[k].cwiseAbs2() / (n * n);
    seat.noise += d;
    if (scaled_model && !touches[k].has_sigma) seat.noise_scaled += d;
  }
  // e_j = L_j − |m_A − m_B| moves by −u_jᵀ·(δm_A − δm_B) + ε_L: its row of
  // the parameters' Jacobian, and each seat's share of its noise.
  Eigen::MatrixXd g(m, q);
  std::vector<std::pair<const Seat*, const Seat*>> ends;
  std::vector<Eigen::Vector3d> directions;
  double observed = 0.0;
  for (size_t j = 0; j < m; ++j) {
    const Seat& a = seats.at(lengths[j].from);
    const Seat& b = seats.at(lengths[j].to);
    const Eigen::Vector3d chord = a.mean - b.mean;
    const Eigen::Vector3d u = chord.normalized();
    g.row(j) = (u.transpose() * (a.jacobian - b.jacobian));
    observed += std::pow(lengths[j].length_mm - chord.norm(), 2);
    ends.push_back({&a, &b});
    directions.push_back(u);
  }
  const Eigen::MatrixXd model = g * sigma * g.transpose();
  Eigen::MatrixXd noise = Eigen::MatrixXd::Zero(m, m), scaled = noise;
  for (size_t j = 0; j < m; ++j) {
    noise(j, j) += lengths[j].sigma_mm * lengths[j].sigma_mm;
    for (size_t l = 0; l < m; ++l) {
      // A seat at an end of both lengths: +1 where it is at the same end.
      for (const Seat* s : {ends[j].first, ends[j].second}) {
        const double sj = s == ends[j].first ? 1.0 : -1.0;
        if (s != ends[l].first && s != ends[l].second) continue;
        const double sl = s == ends[l].first ? 1.0 : -1.0;
        const Eigen::Vector3d& uj = directions[j];
        const Eigen::Vector3d& ul = directions[l];
        noise(j, l) += sj * sl * uj.dot(s->noise.cwiseProduct(ul));
        scaled(j, l) += sj * sl * uj.dot(s->noise_scaled.cwiseProduct(ul));
      }
    }
  }
  const Eigen::MatrixXd c = model + noise;
  return FromMoments(observed, m, c.trace(), c.cwiseProduct(c).sum(), model.trace(), scaled.trace(),
                     options);
}

}  // namespace armcal
