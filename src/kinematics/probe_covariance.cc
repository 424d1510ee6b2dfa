#include "armcal/kinematics/probe_covariance.h"

#include <ceres/jet.h>

#include <Eigen/Eigenvalues>
#include <stdexcept>

#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"
#include "common/symmetrized.h"

namespace armcal {
namespace {

// Packed layout: link i at s·i .. s·i + s − 1 {theta, d, a, alpha[, beta]}
// (s = the form's block size), then probe x, y, l.
int PackedIndex(const ParameterId& id, int num_joints, int s) {
  switch (id.kind) {
    case ParameterKind::kTheta:
      return s * (id.joint - 1);
    case ParameterKind::kD:
      return s * (id.joint - 1) + 1;
    case ParameterKind::kA:
      return s * (id.joint - 1) + 2;
    case ParameterKind::kAlpha:
      return s * (id.joint - 1) + 3;
    case ParameterKind::kBeta:
      return s * (id.joint - 1) + 4;
    case ParameterKind::kProbeX:
      return s * num_joints;
    case ParameterKind::kProbeY:
      return s * num_joints + 1;
    case ParameterKind::kProbeL:
      return s * num_joints + 2;
    default:
      break;
  }
  return -1;
}

template <int kSize>
using Jets = std::vector<ceres::Jet<double, kSize>>;

// The link and probe parameters as Jets (packed layout; kSize ≥ s·N + 3),
// their derivative parts the columns of `seeds_t`, or unit vectors without.
template <int kSize>
Jets<kSize> MakeSeededParameters(const ArmModel& model, const Eigen::MatrixXd* seeds_t) {
  const int n = model.num_joints();
  const int s = FormOf(model).block_size();
  Jets<kSize> values(kSize);  // zero values and derivatives
  for (int i = 0; i < n; ++i) {
    const DhLink& link = model.links[i];
    const double link_values[] = {link.theta, link.d, link.a, link.alpha, link.beta};
    for (int k = 0; k < s; ++k) values[s * i + k].a = link_values[k];
  }
  values[s * n].a = model.probe.x;
  values[s * n + 1].a = model.probe.y;
  values[s * n + 2].a = model.probe.l;
  for (int k = 0; k < s * n + 3; ++k) {
    if (seeds_t) {
      values[k].v = seeds_t->col(k).head<kSize>();
    } else {
      values[k].v[k] = 1.0;
    }
  }
  return values;
}

// The probe tip's derivative parts with the seeded parameters: by
// forward-mode automatic differentiation of the templated FK, ∂FK/∂p times
// the seeds.
template <int kSize>
Eigen::Matrix<double, 3, kSize> SeededJacobian(const ArmModel& model, const Jets<kSize>& values,
                                               const double* q) {
  using Jet = ceres::Jet<double, kSize>;
  const int n = model.num_joints();
  const LinkForm form = FormOf(model);
  const int s = form.block_size();
  const Jet* links[kMaxJoints];
  for (int i = 0; i < n; ++i) links[i] = &values[s * i];
  const Eigen::Matrix<Jet, 3, 1> p = ProbePosition<Jet>(links, &values[s * n], q, n, form);
  Eigen::Matrix<double, 3, kSize> j;
  for (int r = 0; r < 3; ++r) j.row(r) = p[r].v.transpose();
  return j;
}

// The full layout's size for small arms (the seed's six joints), and for any.
constexpr int kSmallSize = kLinkBlockSize * 6 + kProbeBlockSize;
constexpr int kLargeSize = kBetaLinkBlockSize * kMaxJoints + kProbeBlockSize;

bool IsSmall(const ArmModel& model) {
  return FormOf(model).block_size() * model.num_joints() + kProbeBlockSize <= kSmallSize;
}

}  // namespace

// Seeded by Sᵀ's columns, in the small layout or the large one: they do not
// depend on the joints, and setting up a Jet per parameter for every point
// cost as much as the FK itself.
struct ProbeCovariance::SeededParameters {
  Jets<kSmallSize> small;
  Jets<kLargeSize> large;
};

ProbeCovariance::ProbeCovariance(const ArmModel& model) : model_(model) {
  if (!model.covariance) {
    throw std::invalid_argument(
        "the model carries no covariance (use a calibrated_model.yaml written by "
        "armcal_calibrate)");
  }
  for (const std::string& name : model.covariance->names) {
    const auto id = ParseParameterName(name, model);
    if (!id) throw std::invalid_argument("covariance names unknown parameter " + name);
    packed_index_.push_back(PackedIndex(*id, model.num_joints(), FormOf(model).block_size()));
  }
  // A square root S (Σ = S·Sᵀ) from Σ's eigenvectors, each scaled by the
  // root of its eigenvalue (negative rounding noise taken as zero), in the
  // packed layout: zero rows for parameters Σ does not name.
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(model.covariance->matrix);
  const Eigen::MatrixXd root =
      eigen.eigenvectors() * eigen.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal();
  const int size = IsSmall(model) ? kSmallSize : kLargeSize;
  Eigen::MatrixXd packed_root_t = Eigen::MatrixXd::Zero(size, size);  // Sᵀ, packed columns
  for (size_t a = 0; a < packed_index_.size(); ++a) {
    packed_root_t.col(packed_index_[a]).head(root.cols()) = root.row(a).transpose();
  }
  auto seeded = std::make_shared<SeededParameters>();
  if (IsSmall(model)) {
    seeded->small = MakeSeededParameters<kSmallSize>(model, &packed_root_t);
  } else {
    seeded->large = MakeSeededParameters<kLargeSize>(model, &packed_root_t);
  }
  seeded_ = std::move(seeded);
}

Eigen::MatrixXd ProbeCovariance::Jacobian(const double* q) const {
  Eigen::MatrixXd full;
  if (IsSmall(model_)) {
    full = SeededJacobian<kSmallSize>(model_, MakeSeededParameters<kSmallSize>(model_, nullptr), q);
  } else {
    full = SeededJacobian<kLargeSize>(model_, MakeSeededParameters<kLargeSize>(model_, nullptr), q);
  }
  Eigen::MatrixXd j(3, packed_index_.size());
  for (size_t k = 0; k < packed_index_.size(); ++k) j.col(k) = full.col(packed_index_[k]);
  return j;
}

Eigen::Matrix3d ProbeCovariance::Covariance(const double* q) const {
  // J·Σ·Jᵀ = (J·S)(J·S)ᵀ, with J·S the derivatives of the FK seeded by S.
  Eigen::Matrix3d c;
  if (!seeded_->small.empty()) {
    const Eigen::Matrix<double, 3, kSmallSize> js =
        SeededJacobian<kSmallSize>(model_, seeded_->small, q);
    c = js.lazyProduct(js.transpose());
  } else {
    const Eigen::Matrix<double, 3, kLargeSize> js =
        SeededJacobian<kLargeSize>(model_, seeded_->large, q);
    c = js.lazyProduct(js.transpose());
  }
  return internal::Symmetrized(c);
}

}  // namespace armcal
