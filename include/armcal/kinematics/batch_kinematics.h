// Probe positions of many poses at once, vectorised across poses.
//
// Poses are processed in blocks of kLanes (8): the block's joint readings are
// transposed to structure-of-arrays, and every step of the backward recursion
// of forward_kinematics.h runs across the lanes, including sine and cosine:
// Cody–Waite reduction by π/2 in three parts (fdlibm's constants; exact for
// |x| < 2^20·π/2) and fdlibm's degree-13/14 kernels on [−π/4, π/4], about
// 1 ulp. The compiler vectorises these loops; the function is built for
// AVX-512, AVX2 and baseline x86-64 and the best is chosen at run time.
// Readings with |q + theta| > 1e5 rad (or not finite) send their block to the
// scalar path. Results agree with ProbePosition() to 1e-9 mm (tested).
//
// No allocation per call or per pose; cos/sin of the twists are computed once
// per model.
//
// Thread safety: a BatchKinematics is immutable after construction; any
// number of threads may call its const methods at once.
//
//   armcal::BatchKinematics fk(model);
//   std::vector<double> joints(n * model.num_joints());    // radians, row-major
//   std::vector<double> tips(n * 3);                        // mm, row-major
//   fk.ProbePositions(joints.data(), n, tips.data());
#pragma once

#include <cstddef>
#include <vector>

#include "armcal/kinematics/arm_model.h"

namespace armcal {

class BatchKinematics {
 public:
  static constexpr int kLanes = 8;

  explicit BatchKinematics(const ArmModel& model);

  int num_joints() const { return num_joints_; }

  /// joints_rad: num_poses × N readings (row-major); positions_mm: num_poses
  /// × 3 (row-major), written.
  void ProbePositions(const double* joints_rad, size_t num_poses, double* positions_mm) const;

 private:
  ArmModel model_;
  int num_joints_ = 0;
  double theta_[kMaxJoints], d_[kMaxJoints], a_[kMaxJoints];
  double cos_alpha_[kMaxJoints], sin_alpha_[kMaxJoints];
};

/// Sine and cosine of n values with the kernels above (any |x| < 1e5).
void SinCosBatch(const double* x, size_t n, double* sin_out, double* cos_out);

}  // namespace armcal
