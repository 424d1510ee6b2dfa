#include "armcal/kinematics/probe_covariance.h"

#include <ceres/jet.h>

#include <stdexcept>

#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"
#include "common/symmetrized.h"

namespace armcal {
namespace {

// Packed layout: link i at 4i..4i+3 {theta, d, a, alpha}, then probe x, y, l.
int PackedIndex(const ParameterId& id, int num_joints) {
  switch (id.kind) {
    case ParameterKind::kTheta:
      return 4 * (id.joint - 1);
    case ParameterKind::kD:
      return 4 * (id.joint - 1) + 1;
    case ParameterKind::kA:
      return 4 * (id.joint - 1) + 2;
    case ParameterKind::kAlpha:
      return 4 * (id.joint - 1) + 3;
    case ParameterKind::kProbeX:
      return 4 * num_joints;
    case ParameterKind::kProbeY:
      return 4 * num_joints + 1;
    case ParameterKind::kProbeL:
      return 4 * num_joints + 2;
    default:
      break;
  }
  return -1;
}

// ∂FK/∂(every link and probe parameter, packed), by forward-mode automatic
// differentiation of the templated FK; kSize ≥ 4N + 3.
template <int kSize>
Eigen::Matrix<double, 3, kSize> FullJacobian(const ArmModel& model, const double* q) {
  using Jet = ceres::Jet<double, kSize>;
  const int n = model.num_joints();
  Jet values[kSize];
  for (int i = 0; i < n; ++i) {
    values[4 * i] = Jet(model.links[i].theta, 4 * i);
    values[4 * i + 1] = Jet(model.links[i].d, 4 * i + 1);
    values[4 * i + 2] = Jet(model.links[i].a, 4 * i + 2);
    values[4 * i + 3] = Jet(model.links[i].alpha, 4 * i + 3);
  }
  values[4 * n] = Jet(model.probe.x, 4 * n);
  values[4 * n + 1] = Jet(model.probe.y, 4 * n + 1);
  values[4 * n + 2] = Jet(model.probe.l, 4 * n + 2);
  const Jet* links[kMaxJoints];
  for (int i = 0; i < n; ++i) links[i] = &values[4 * i];
  const Eigen::Matrix<Jet, 3, 1> p = ProbePosition<Jet>(links, &values[4 * n], q, n);
  Eigen::Matrix<double, 3, kSize> j;
  for (int r = 0; r < 3; ++r) j.row(r) = p[r].v.transpose();
  return j;
}

// J Σ Jᵀ with Σ in the packed layout (zero rows and columns for parameters
// the covariance does not name): fixed-size products, no allocation.
template <int kSize>
Eigen::Matrix3d PackedCovariance(const ArmModel& model, const Eigen::MatrixXd& packed,
                                 const double* q) {
  const Eigen::Matrix<double, 3, kSize> j = FullJacobian<kSize>(model, q);
  const Eigen::Map<const Eigen::Matrix<double, kSize, kSize>> sigma(packed.data());
  return internal::Symmetrized(Eigen::Matrix3d(j * sigma * j.transpose()));
}

// The full layout's size for small arms (the seed's six joints), and for any.
constexpr int kSmallSize = 4 * 6 + 3;
constexpr int kLargeSize = 4 * kMaxJoints + 3;

}  // namespace

ProbeCovariance::ProbeCovariance(const ArmModel& model) : model_(model) {
  if (!model.covariance) {
    throw std::invalid_argument(
        "the model carries no covariance (use a calibrated_model.yaml written by "
        "armcal_calibrate)");
  }
  for (const std::string& name : model.covariance->names) {
    const auto id = ParseParameterName(name, model.num_joints());
    if (!id) throw std::invalid_argument("covariance names unknown parameter " + name);
    packed_index_.push_back(PackedIndex(*id, model.num_joints()));
  }
  covariance_ = model.covariance->matrix;
  const int size = model.num_joints() <= 6 ? kSmallSize : kLargeSize;
  packed_covariance_ = Eigen::MatrixXd::Zero(size, size);
  for (size_t a = 0; a < packed_index_.size(); ++a) {
    for (size_t b = 0; b < packed_index_.size(); ++b) {
      packed_covariance_(packed_index_[a], packed_index_[b]) = covariance_(a, b);
    }
  }
}

Eigen::MatrixXd ProbeCovariance::Jacobian(const double* q) const {
  Eigen::MatrixXd full;
  if (model_.num_joints() <= 6) {
    full = FullJacobian<kSmallSize>(model_, q);
  } else {
    full = FullJacobian<kLargeSize>(model_, q);
  }
  Eigen::MatrixXd j(3, packed_index_.size());
  for (size_t k = 0; k < packed_index_.size(); ++k) j.col(k) = full.col(packed_index_[k]);
  return j;
}

Eigen::Matrix3d ProbeCovariance::Covariance(const double* q) const {
  if (model_.num_joints() <= 6) return PackedCovariance<kSmallSize>(model_, packed_covariance_, q);
  return PackedCovariance<kLargeSize>(model_, packed_covariance_, q);
}

}  // namespace armcal
