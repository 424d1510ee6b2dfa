// Forward kinematics of seed eq. (2), templated on the scalar so that the same
// code serves double and ceres::Jet (automatic differentiation).
//
// The product T_1 ⋯ T_N · p is evaluated from the probe backwards,
//
//   p_N = (probe_x, probe_y, l);   p_{i-1} = T_i · p_i,
//   dh:   T_i · p = Rz(q_i + theta_i) · ( (a_i, 0, d_i) + Rx(alpha_i) · Ry(beta_i) · p )
//   mdh:  T_i · p = Rx(alpha_i) · Ry(beta_i) · ( (a_i, 0, 0) + Rz(q_i + theta_i) · (p + (0, 0,
//   d_i)) )
//
// which needs one sine/cosine pair per angle and no 4×4 products.
//
// Parameter layout: link i is a block of four, {theta_i, d_i, a_i, alpha_i}
// (rad, mm, mm, rad), or of five with beta_i (rad) last when the model has
// beta anywhere (LinkForm::beta; a link without it has 0 there, held); the
// probe block is {probe_x, probe_y, l} (mm).
//
//   const double* links[6] = {...};  double probe[3] = {0, 0, 98};
//   Eigen::Vector3d tip = armcal::ProbePosition<double>(links, probe, q, 6);
//
// Thread safety: pure functions; safe to call concurrently.
#pragma once

#include <Eigen/Core>
#include <cmath>

#include "armcal/kinematics/arm_model.h"

namespace armcal {

inline constexpr int kLinkBlockSize = 4;      // theta, d, a, alpha
inline constexpr int kBetaLinkBlockSize = 5;  // theta, d, a, alpha, beta
inline constexpr int kProbeBlockSize = 3;     // probe_x, probe_y, l

/// How the link blocks are read: the convention, and whether each block has
/// beta as its fifth entry.
struct LinkForm {
  DhConvention convention = DhConvention::kStandard;
  bool beta = false;
  int block_size() const { return beta ? kBetaLinkBlockSize : kLinkBlockSize; }
};

/// The form of a model's links: its convention, beta when any link has it.
LinkForm FormOf(const ArmModel& model);

/// Probe tip in the base frame (mm). link_blocks[i] points at the link
/// parameters of joint i+1 (form.block_size() of them); joint_rad holds the
/// N encoder readings (rad).
template <typename T>
Eigen::Matrix<T, 3, 1> ProbePosition(const T* const* link_blocks, const T* probe_block,
                                     const double* joint_rad, int num_joints,
                                     const LinkForm& form = {}) {
  using std::cos;
  using std::sin;
  T x = probe_block[0];
  T y = probe_block[1];
  T z = probe_block[2];
  // p ← Rx(alpha) · Ry(beta) · p.
  auto twist = [&](const T* link) {
    if (form.beta) {
      const T cb = cos(link[4]);
      const T sb = sin(link[4]);
      const T xb = cb * x + sb * z;
      z = cb * z - sb * x;
      x = xb;
    }
    const T ca = cos(link[3]);
    const T sa = sin(link[3]);
    const T ya = ca * y - sa * z;
    z = sa * y + ca * z;
    y = ya;
  };
  // p ← Rz(q + theta) · p.
  auto joint = [&](const T* link, double q) {
    const T phi = link[0] + q;
    const T cp = cos(phi);
    const T sp = sin(phi);
    const T xr = cp * x - sp * y;
    y = sp * x + cp * y;
    x = xr;
  };
  if (form.convention == DhConvention::kModified) {
    for (int i = num_joints - 1; i >= 0; --i) {
      const T* link = link_blocks[i];
      z += link[1];
      joint(link, joint_rad[i]);
      x += link[2];
      twist(link);
    }
  } else {
    for (int i = num_joints - 1; i >= 0; --i) {
      const T* link = link_blocks[i];
      twist(link);
      x += link[2];
      z += link[1];
      joint(link, joint_rad[i]);
    }
  }
  return Eigen::Matrix<T, 3, 1>(x, y, z);
}

/// Probe tip of an ArmModel for N joint readings in radians.
Eigen::Vector3d ProbePosition(const ArmModel& model, const double* joint_rad);

/// The 4×4 homogeneous transform T_i of one link and reading (the header of
/// arm_model.h), as a product of Eigen rotations and translations.
Eigen::Matrix4d LinkTransform(const DhLink& link, double joint_rad,
                              DhConvention convention = DhConvention::kStandard);

}  // namespace armcal
