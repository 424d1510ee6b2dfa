#include "armcal/kinematics/batch_kinematics.h"

#include <cmath>
#include <cstring>

#include "armcal/kinematics/forward_kinematics.h"

namespace armcal {
namespace {

constexpr int L = BatchKinematics::kLanes;
constexpr double kLargeAngle = 1e5;

// fdlibm: π/2 in three 33-bit parts, 2/π, and the sin/cos kernels.
constexpr double kTwoOverPi = 6.36619772367581382433e-01;
constexpr double kPio2_1 = 1.57079632673412561417e+00;
constexpr double kPio2_2 = 6.07710050630396597660e-11;
constexpr double kPio2_3 = 2.02226624871116645580e-21;
constexpr double S1 = -1.66666666666666324348e-01, S2 = 8.33333333332248946124e-03,
                 S3 = -1.98412698298579493134e-04, S4 = 2.75573137070700676789e-06,
                 S5 = -2.50507602534068634195e-08, S6 = 1.58969099521155010221e-10;
constexpr double C1 = 4.16666666666666019037e-02, C2 = -1.38888888888741095749e-03,
                 C3 = 2.48015872894767294178e-05, C4 = -2.75573143513906633035e-07,
                 C5 = 2.08757232129817482790e-09, C6 = -1.13596475577881948265e-11;

// One lane; written branch-free so that loops over lanes vectorise.
inline void SinCosLane(double x, double* s_out, double* c_out) {
  const double n = std::nearbyint(x * kTwoOverPi);
  const double r = ((x - n * kPio2_1) - n * kPio2_2) - n * kPio2_3;
  const double z = r * r;
  const double sin_r = r + r * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))));
  const double cos_r =
      1.0 - 0.5 * z + z * z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6)))));
  const int q = static_cast<int>(n) & 3;
  const double s = (q & 1) ? cos_r : sin_r;
  const double c = (q & 1) ? sin_r : cos_r;
  *s_out = (q & 2) ? -s : s;
  *c_out = ((q + 1) & 2) ? -c : c;
}

}  // namespace

BatchKinematics::BatchKinematics(const ArmModel& model)
    : model_(model), num_joints_(model.num_joints()) {
  for (int i = 0; i < num_joints_; ++i) {
    theta_[i] = model.links[i].theta;
    d_[i] = model.links[i].d;
    a_[i] = model.links[i].a;
    cos_alpha_[i] = std::cos(model.links[i].alpha);
    sin_alpha_[i] = std::sin(model.links[i].alpha);
  }
}

__attribute__((target_clones("avx512f", "avx2", "default"))) void SinCosBatch(const double* x,
                                                                              size_t n,
                                                                              double* sin_out,
                                                                              double* cos_out) {
  for (size_t i = 0; i < n; ++i) SinCosLane(x[i], &sin_out[i], &cos_out[i]);
}

__attribute__((target_clones("avx512f", "avx2", "default"))) void BatchKinematics::ProbePositions(
    const double* joints_rad, size_t num_poses, double* positions_mm) const {
  const int nj = num_joints_;
  alignas(64) double phi[kMaxJoints][L];
  alignas(64) double sp[L], cp[L], x[L], y[L], z[L];
  for (size_t start = 0; start < num_poses; start += L) {
    const size_t count = num_poses - start < static_cast<size_t>(L) ? num_poses - start : L;
    // Transpose the block; pad a short last block with its first pose.
    bool large = false;
    for (int lane = 0; lane < L; ++lane) {
      const double* q = joints_rad + (start + (lane < static_cast<int>(count) ? lane : 0)) * nj;
      for (int i = 0; i < nj; ++i) {
        phi[i][lane] = q[i] + theta_[i];
        large |= !(std::abs(phi[i][lane]) <= kLargeAngle);
      }
    }
    if (large) {
      for (size_t k = 0; k < count; ++k) {
        const Eigen::Vector3d p = ProbePosition(model_, joints_rad + (start + k) * nj);
        for (int c = 0; c < 3; ++c) positions_mm[(start + k) * 3 + c] = p[c];
      }
      continue;
    }
    for (int lane = 0; lane < L; ++lane) {
      x[lane] = model_.probe.x;
      y[lane] = model_.probe.y;
      z[lane] = model_.probe.l;
    }
    for (int i = nj - 1; i >= 0; --i) {
      const double ca = cos_alpha_[i], sa = sin_alpha_[i], a = a_[i], d = d_[i];
      for (int lane = 0; lane < L; ++lane) SinCosLane(phi[i][lane], &sp[lane], &cp[lane]);
      for (int lane = 0; lane < L; ++lane) {
        const double x1 = x[lane] + a;
        const double y1 = ca * y[lane] - sa * z[lane];
        const double z1 = sa * y[lane] + ca * z[lane] + d;
        x[lane] = cp[lane] * x1 - sp[lane] * y1;
        y[lane] = sp[lane] * x1 + cp[lane] * y1;
        z[lane] = z1;
      }
    }
    for (size_t lane = 0; lane < count; ++lane) {
      double* out = positions_mm + (start + lane) * 3;
      out[0] = x[lane];
      out[1] = y[lane];
      out[2] = z[lane];
    }
  }
}

}  // namespace armcal
