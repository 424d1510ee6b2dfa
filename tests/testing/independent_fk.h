// An implementation of seed eq. (1)–(2) and of Gauss–Newton least squares
// written independently of the library, for tests to check against.
#pragma once

#include <Eigen/Dense>
#include <cmath>
#include <vector>

#include "armcal/data/observations.h"
#include "armcal/kinematics/arm_model.h"

namespace armcal::testing {

// Seed eq. (1), entry by entry.
inline Eigen::Matrix4d SeedEquation1(double theta, double d, double a, double alpha) {
  const double ct = std::cos(theta), st = std::sin(theta);
  const double ca = std::cos(alpha), sa = std::sin(alpha);
  Eigen::Matrix4d t;
  t << ct, -st * ca, st * sa, a * ct,  //
      st, ct * ca, -ct * sa, a * st,   //
      0, sa, ca, d,                    //
      0, 0, 0, 1;
  return t;
}

// Elementary homogeneous transforms, entry by entry.
inline Eigen::Matrix4d Rx(double t) {
  Eigen::Matrix4d m;
  m << 1, 0, 0, 0, 0, std::cos(t), -std::sin(t), 0, 0, std::sin(t), std::cos(t), 0, 0, 0, 0, 1;
  return m;
}
inline Eigen::Matrix4d Ry(double t) {
  Eigen::Matrix4d m;
  m << std::cos(t), 0, std::sin(t), 0, 0, 1, 0, 0, -std::sin(t), 0, std::cos(t), 0, 0, 0, 0, 1;
  return m;
}
inline Eigen::Matrix4d Rz(double t) {
  Eigen::Matrix4d m;
  m << std::cos(t), -std::sin(t), 0, 0, std::sin(t), std::cos(t), 0, 0, 0, 0, 1, 0, 0, 0, 0, 1;
  return m;
}
inline Eigen::Matrix4d Trans(double x, double y, double z) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.col(3) << x, y, z, 1;
  return m;
}

// The probe tip by the model header's products, literally: dh
// Rz·Tz·Tx·Rx·Ry, mdh Rx·Ry·Tx·Rz·Tz (beta is 0 on links without it).
inline Eigen::Vector3d ByLiteralProduct(const ArmModel& arm, const double* q) {
  Eigen::Matrix4d t = Eigen::Matrix4d::Identity();
  for (int i = 0; i < arm.num_joints(); ++i) {
    const DhLink& l = arm.links[i];
    if (arm.convention == DhConvention::kModified) {
      t = t * Rx(l.alpha) * Ry(l.beta) * Trans(l.a, 0, 0) * Rz(q[i] + l.theta) * Trans(0, 0, l.d);
    } else {
      t = t * Rz(q[i] + l.theta) * Trans(0, 0, l.d) * Trans(l.a, 0, 0) * Rx(l.alpha) * Ry(l.beta);
    }
  }
  return (t * Eigen::Vector4d(arm.probe.x, arm.probe.y, arm.probe.l, 1.0)).head<3>();
}

// Parameters packed as {theta_i, d_i, a_i, alpha_i} per joint, then l.
inline Eigen::VectorXd Pack(const ArmModel& arm) {
  const int n = arm.num_joints();
  Eigen::VectorXd x(4 * n + 1);
  for (int i = 0; i < n; ++i) {
    x.segment<4>(4 * i) << arm.links[i].theta, arm.links[i].d, arm.links[i].a, arm.links[i].alpha;
  }
  x[4 * n] = arm.probe.l;
  return x;
}

// Seed eq. (2) with probe (0, 0, l).
inline Eigen::Vector3d IndependentFk(const Eigen::VectorXd& x, const Eigen::VectorXd& q) {
  const int n = static_cast<int>(q.size());
  Eigen::Matrix4d t = Eigen::Matrix4d::Identity();
  for (int i = 0; i < n; ++i) {
    t = t * SeedEquation1(q[i] + x[4 * i], x[4 * i + 1], x[4 * i + 2], x[4 * i + 3]);
  }
  return (t * Eigen::Vector4d(0, 0, x[4 * n], 1)).head<3>();
}

inline Eigen::VectorXd Residuals(const Eigen::VectorXd& x,
                                 const std::vector<ReferencePoint>& points) {
  Eigen::VectorXd r(3 * points.size());
  for (size_t k = 0; k < points.size(); ++k) {
    r.segment<3>(3 * k) = IndependentFk(x, points[k].joints_rad) - points[k].position_mm;
  }
  return r;
}

// Central finite-difference Jacobian w.r.t. the columns `free`.
inline Eigen::MatrixXd FiniteDifferenceJacobian(const Eigen::VectorXd& x,
                                                const std::vector<ReferencePoint>& points,
                                                const std::vector<int>& free) {
  Eigen::MatrixXd j(3 * points.size(), free.size());
  for (size_t c = 0; c < free.size(); ++c) {
    Eigen::VectorXd plus = x, minus = x;
    const double h = 1e-6 * std::max(1.0, std::abs(x[free[c]]));
    plus[free[c]] += h;
    minus[free[c]] -= h;
    j.col(c) = (Residuals(plus, points) - Residuals(minus, points)) / (2 * h);
  }
  return j;
}

// Gauss–Newton on the `free` columns from x0.
inline Eigen::VectorXd GaussNewton(Eigen::VectorXd x, const std::vector<ReferencePoint>& points,
                                   const std::vector<int>& free, int iterations = 30) {
  for (int it = 0; it < iterations; ++it) {
    const Eigen::MatrixXd j = FiniteDifferenceJacobian(x, points, free);
    const Eigen::VectorXd step = j.colPivHouseholderQr().solve(-Residuals(x, points));
    for (size_t c = 0; c < free.size(); ++c) x[free[c]] += step[c];
    if (step.norm() < 1e-12) break;
  }
  return x;
}

}  // namespace armcal::testing
