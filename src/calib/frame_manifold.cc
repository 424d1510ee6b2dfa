#include "armcal/calib/frame_manifold.h"

#include <cmath>

namespace armcal {
namespace {

// r = a ⊗ b for quaternions (w, x, y, z).
void Multiply(const double* a, const double* b, double* r) {
  r[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
  r[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
  r[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
  r[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
}

// ∂(q ⊗ Exp(ω))/∂ω at ω = 0, column k (4 values): ½·Q_L(q)·e_{k+1}.
void PlusColumn(const double* q, int axis, double* column) {
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  const double m[4][3] = {{-x, -y, -z}, {w, -z, y}, {z, w, -x}, {-y, x, w}};
  for (int r = 0; r < 4; ++r) column[r] = 0.5 * m[r][axis];
}

}  // namespace

BaseFrameRotationManifold::BaseFrameRotationManifold(std::array<bool, 3> free) {
  for (int k = 0; k < 3; ++k) {
    if (free[k]) axes_[tangent_size_++] = k;
  }
}

bool BaseFrameRotationManifold::Plus(const double* x, const double* delta,
                                     double* x_plus_delta) const {
  double omega[3] = {0, 0, 0};
  for (int k = 0; k < tangent_size_; ++k) omega[axes_[k]] = delta[k];
  const double angle = std::sqrt(omega[0] * omega[0] + omega[1] * omega[1] + omega[2] * omega[2]);
  double dq[4];
  if (angle < 1e-12) {
    dq[0] = 1.0;
    for (int k = 0; k < 3; ++k) dq[k + 1] = 0.5 * omega[k];
  } else {
    const double s = std::sin(0.5 * angle) / angle;
    dq[0] = std::cos(0.5 * angle);
    for (int k = 0; k < 3; ++k) dq[k + 1] = s * omega[k];
  }
  Multiply(x, dq, x_plus_delta);
  const double norm =
      std::sqrt(x_plus_delta[0] * x_plus_delta[0] + x_plus_delta[1] * x_plus_delta[1] +
                x_plus_delta[2] * x_plus_delta[2] + x_plus_delta[3] * x_plus_delta[3]);
  for (int k = 0; k < 4; ++k) x_plus_delta[k] /= norm;
  return true;
}

bool BaseFrameRotationManifold::PlusJacobian(const double* x, double* jacobian) const {
  // Row-major 4 × tangent.
  for (int k = 0; k < tangent_size_; ++k) {
    double column[4];
    PlusColumn(x, axes_[k], column);
    for (int r = 0; r < 4; ++r) jacobian[r * tangent_size_ + k] = column[r];
  }
  return true;
}

bool BaseFrameRotationManifold::Minus(const double* y, const double* x, double* y_minus_x) const {
  const double x_conjugate[4] = {x[0], -x[1], -x[2], -x[3]};
  double dq[4];
  Multiply(x_conjugate, y, dq);
  if (dq[0] < 0) {
    for (double& v : dq) v = -v;
  }
  const double v = std::sqrt(dq[1] * dq[1] + dq[2] * dq[2] + dq[3] * dq[3]);
  const double factor = v < 1e-12 ? 2.0 : 2.0 * std::atan2(v, dq[0]) / v;
  for (int k = 0; k < tangent_size_; ++k) y_minus_x[k] = factor * dq[axes_[k] + 1];
  return true;
}

bool BaseFrameRotationManifold::MinusJacobian(const double* x, double* jacobian) const {
  // The pseudo-inverse of PlusJacobian: its columns are orthogonal with norm
  // ½, so it is 4·PlusJacobianᵀ (tangent × 4, row-major).
  for (int k = 0; k < tangent_size_; ++k) {
    double column[4];
    PlusColumn(x, axes_[k], column);
    for (int c = 0; c < 4; ++c) jacobian[k * 4 + c] = 4.0 * column[c];
  }
  return true;
}

}  // namespace armcal
