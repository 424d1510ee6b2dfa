// The rotation of an instrument frame as a Ceres manifold.
//
// A unit quaternion q = (w, x, y, z) maps arm-base coordinates to instrument
// coordinates, p_instrument = R(q)·(p_base + t). The tangent is a rotation
// vector in the *base* frame, applied on the right:
//
//   Plus(q, δ) = q ⊗ Exp(E·δ),   Exp(ω) = (cos(|ω|/2), sin(|ω|/2)·ω/|ω|),
//
// so that the tangent axes are the arm's own: a rotation about base z is the
// same motion as a change of theta1, and the report can name that coupling
// (theta1 ↔ base_rz) whatever the frame's orientation. E selects the free
// axes (held ones are dropped from the tangent), which is how the
// identifiability mask holds a single rotation axis.
//
// Thread safety: immutable; shareable.
#pragma once

#include <ceres/manifold.h>

#include <array>

namespace armcal {

class BaseFrameRotationManifold final : public ceres::Manifold {
 public:
  /// free[k]: rotation about base axis k (x, y, z) is a parameter.
  explicit BaseFrameRotationManifold(std::array<bool, 3> free = {true, true, true});

  int AmbientSize() const override { return 4; }
  int TangentSize() const override { return tangent_size_; }
  bool Plus(const double* x, const double* delta, double* x_plus_delta) const override;
  bool PlusJacobian(const double* x, double* jacobian) const override;
  bool Minus(const double* y, const double* x, double* y_minus_x) const override;
  bool MinusJacobian(const double* x, double* jacobian) const override;

 private:
  std::array<int, 3> axes_{};  // tangent coordinate k acts on axis axes_[k]
  int tangent_size_ = 0;
};

}  // namespace armcal
