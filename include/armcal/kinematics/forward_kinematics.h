// Forward kinematics of seed eq. (2), templated on the scalar so that the same
// code serves double and ceres::Jet (automatic differentiation).
//
// The product T_1 ⋯ T_N · p is evaluated from the probe backwards,
//
//   p_N = (probe_x, probe_y, l);   p_{i-1} = T_i · p_i,
//   T_i · p = Rz(q_i + theta_i) · ( (a_i, 0, d_i) + Rx(alpha_i) · p ),
//
// which needs one sine/cosine pair per angle and no 4×4 products.
//
// Parameter layout: link i is a block of four, {theta_i, d_i, a_i, alpha_i}
// (rad, mm, mm, rad); the probe block is {probe_x, probe_y, l} (mm).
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

inline constexpr int kLinkBlockSize = 4;   // theta, d, a, alpha
inline constexpr int kProbeBlockSize = 3;  // probe_x, probe_y, l

/// Probe tip in the base frame (mm). link_blocks[i] points at the four link
/// parameters of joint i+1; joint_rad holds the N encoder readings (rad).
template <typename T>
Eigen::Matrix<T, 3, 1> ProbePosition(const T* const* link_blocks, const T* probe_block,
                                     const double* joint_rad, int num_joints) {
  using std::cos;
  using std::sin;
  T x = probe_block[0];
  T y = probe_block[1];
  T z = probe_block[2];
  for (int i = num_joints - 1; i >= 0; --i) {
    const T* link = link_blocks[i];
    const T ca = cos(link[3]);
    const T sa = sin(link[3]);
    // Rx(alpha) · p, then the translation (a, 0, d).
    const T x1 = x + link[2];
    const T y1 = ca * y - sa * z;
    const T z1 = sa * y + ca * z + link[1];
    // Rz(q + theta).
    const T phi = link[0] + joint_rad[i];
    const T cp = cos(phi);
    const T sp = sin(phi);
    x = cp * x1 - sp * y1;
    y = sp * x1 + cp * y1;
    z = z1;
  }
  return Eigen::Matrix<T, 3, 1>(x, y, z);
}

/// Probe tip of an ArmModel for N joint readings in radians.
Eigen::Vector3d ProbePosition(const ArmModel& model, const double* joint_rad);

/// The 4×4 homogeneous transform of seed eq. (1) for one link and reading.
Eigen::Matrix4d LinkTransform(const DhLink& link, double joint_rad);

}  // namespace armcal
