#include "armcal/kinematics/probe_covariance.h"

#include <ceres/jet.h>

#include <Eigen/Eigenvalues>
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

// The probe tip as Jets over every link and probe parameter (packed
// layout; kSize ≥ 4N + 3) whose derivative parts start as `seeds`' rows:
// by forward-mode automatic differentiation of the templated FK, the tip's
// derivative parts are then ∂FK/∂p · seeds.
template <int kSize>
Eigen::Matrix<double, 3, kSize> SeededJacobian(const ArmModel& model, const double* q,
                                               const Eigen::MatrixXd* seeds) {
  using Jet = ceres::Jet<double, kSize>;
  const int n = model.num_joints();
  Jet values[kSize];  // zero values and derivatives
  for (int i = 0; i < n; ++i) {
    values[4 * i].a = model.links[i].theta;
    values[4 * i + 1].a = model.links[i].d;
    values[4 * i + 2].a = model.links[i].a;
    values[4 * i + 3].a = model.links[i].alpha;
  }
  values[4 * n].a = model.probe.x;
  values[4 * n + 1].a = model.probe.y;
  values[4 * n + 2].a = model.probe.l;
  for (int k = 0; k < 4 * n + 3; ++k) {
    if (seeds) {
      values[k].v = seeds->row(k).transpose().head<kSize>();
    } else {
      values[k].v[k] = 1.0;
    }
  }
  const Jet* links[kMaxJoints];
  for (int i = 0; i < n; ++i) links[i] = &values[4 * i];
  const Eigen::Matrix<Jet, 3, 1> p = ProbePosition<Jet>(links, &values[4 * n], q, n);
  Eigen::Matrix<double, 3, kSize> j;
  for (int r = 0; r < 3; ++r) j.row(r) = p[r].v.transpose();
  return j;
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
  // A square root S (Σ = S·Sᵀ) from Σ's eigenvectors, each scaled by the
  // root of its eigenvalue (negative rounding noise taken as zero), in the
  // packed layout: zero rows for parameters Σ does not name.
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(model.covariance->matrix);
  const Eigen::MatrixXd root =
      eigen.eigenvectors() * eigen.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal();
  const int size = model.num_joints() <= 6 ? kSmallSize : kLargeSize;
  packed_root_ = Eigen::MatrixXd::Zero(size, size);
  for (size_t a = 0; a < packed_index_.size(); ++a) {
    packed_root_.row(packed_index_[a]).head(root.cols()) = root.row(a);
  }
}

Eigen::MatrixXd ProbeCovariance::Jacobian(const double* q) const {
  Eigen::MatrixXd full;
  if (model_.num_joints() <= 6) {
    full = SeededJacobian<kSmallSize>(model_, q, nullptr);
  } else {
    full = SeededJacobian<kLargeSize>(model_, q, nullptr);
  }
  Eigen::MatrixXd j(3, packed_index_.size());
  for (size_t k = 0; k < packed_index_.size(); ++k) j.col(k) = full.col(packed_index_[k]);
  return j;
}

Eigen::Matrix3d ProbeCovariance::Covariance(const double* q) const {
  // J·Σ·Jᵀ = (J·S)(J·S)ᵀ, with J·S the derivatives of the FK seeded by S.
  Eigen::Matrix3d c;
  if (model_.num_joints() <= 6) {
    const Eigen::Matrix<double, 3, kSmallSize> js =
        SeededJacobian<kSmallSize>(model_, q, &packed_root_);
    c = js.lazyProduct(js.transpose());
  } else {
    const Eigen::Matrix<double, 3, kLargeSize> js =
        SeededJacobian<kLargeSize>(model_, q, &packed_root_);
    c = js.lazyProduct(js.transpose());
  }
  return internal::Symmetrized(c);
}

}  // namespace armcal
