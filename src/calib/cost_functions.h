// The residuals of a calibration (private to the library: the calibration
// problem's residual blocks): one small functor per observation type,
// each a few lines of templated code over the forward kinematics of
// forward_kinematics.h, differentiated by Ceres (ceres::AutoDiffCostFunction).
//
// With FK(q) the probe tip in the arm's base frame for the readings q and
// w = 1/σ the whitening of the observation (per axis):
//
//   reference point             r = w ⊙ (FK(q) − x)                   3 residuals
//   point in an instrument frame r = w ⊙ (R(ρ)·(FK(q) + t) − x)        3
//   seat touch                  r = w ⊙ (FK(q) − c)                   3
//   calibrated length           r = (‖c_A − c_B‖ − L) / σ_L           1
//
// Parameter blocks, in the order Ceres passes them: the N link blocks
// {theta_i, d_i, a_i, alpha_i[, beta_i]} (rad, mm, mm, rad[, rad]; the form
// of forward_kinematics.h, DH or MDH), the probe block {probe_x,
// probe_y, l} (mm), then the unit quaternion ρ = (w, x, y, z) and the
// translation t (mm, base frame) of the instrument frame, or the seat c (mm,
// base frame). A length takes the two seats.
//
// Each functor has a static Create(...) returning the ceres::CostFunction
// (COLMAP's and Ceres's examples do the same); the Create*Cost functions
// below choose the joint count N (1..kMaxJoints) at run time.
//
//   ceres::Problem problem;
//   problem.AddResidualBlock(
//       armcal::ReferencePointCost<6>::Create(form, q_rad, x_mm, inv_sigma), nullptr,
//       {link1, link2, link3, link4, link5, link6, probe});
//
// Thread safety: cost functions are immutable; Ceres may evaluate one from
// several threads at once.
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <ceres/rotation.h>

#include <Eigen/Core>
#include <tuple>
#include <type_traits>
#include <utility>

#include "armcal/kinematics/forward_kinematics.h"

namespace armcal {

namespace internal {

// Ceres calls a fixed-size functor as f(block_1, …, block_k, residuals). The
// scalar type of those pointers (double or a ceres::Jet):
template <typename... Args>
using ScalarOf =
    std::remove_const_t<std::remove_pointer_t<std::tuple_element_t<0, std::tuple<Args...>>>>;

// The last argument: the residuals.
template <typename... Args>
auto* ResidualsOf(Args... args) {
  return std::get<sizeof...(Args) - 1>(std::forward_as_tuple(args...));
}

// ceres::AutoDiffCostFunction<Functor, kResiduals, L (N times), 3, Extra...>.
template <typename Functor, int kResiduals, int N, int L, int... Extra>
struct ArmCostFunction {
  template <size_t... I>
  static auto Type(std::index_sequence<I...>)
      -> ceres::AutoDiffCostFunction<Functor, kResiduals, (static_cast<void>(I), L)...,
                                     kProbeBlockSize, Extra...>;
  using type = decltype(Type(std::make_index_sequence<N>()));
};

// The cost function of `functor` for link blocks of the functor's form: four
// entries, or five with beta.
template <typename Functor, int kResiduals, int N, int... Extra>
ceres::CostFunction* MakeArmCost(Functor* functor) {
  if (functor->form().beta) {
    return new typename ArmCostFunction<Functor, kResiduals, N, kBetaLinkBlockSize, Extra...>::type(
        functor);
  }
  return new
      typename ArmCostFunction<Functor, kResiduals, N, kLinkBlockSize, Extra...>::type(functor);
}

// Cost<N>::Create(args...) for the joint count known at run time.
template <template <int> class Cost, typename... Args>
ceres::CostFunction* CreateForJoints(int num_joints, const Args&... args) {
  switch (num_joints) {
    case 1:
      return Cost<1>::Create(args...);
    case 2:
      return Cost<2>::Create(args...);
    case 3:
      return Cost<3>::Create(args...);
    case 4:
      return Cost<4>::Create(args...);
    case 5:
      return Cost<5>::Create(args...);
    case 6:
      return Cost<6>::Create(args...);
    case 7:
      return Cost<7>::Create(args...);
    case 8:
      return Cost<8>::Create(args...);
    case 9:
      return Cost<9>::Create(args...);
    case 10:
      return Cost<10>::Create(args...);
    case 11:
      return Cost<11>::Create(args...);
    case 12:
      return Cost<12>::Create(args...);
    default:
      return nullptr;
  }
}

}  // namespace internal

/// A reference point measured in the arm's base frame.
template <int N>
class ReferencePointCost {
 public:
  ReferencePointCost(const LinkForm& form, const double* joints_rad,
                     const Eigen::Vector3d& position_mm, const Eigen::Vector3d& inv_sigma)
      : form_(form), position_(position_mm), inv_sigma_(inv_sigma) {
    for (int j = 0; j < N; ++j) joints_[j] = joints_rad[j];
  }

  static ceres::CostFunction* Create(const LinkForm& form, const double* joints_rad,
                                     const Eigen::Vector3d& position_mm,
                                     const Eigen::Vector3d& inv_sigma) {
    return internal::MakeArmCost<ReferencePointCost, 3, N>(
        new ReferencePointCost(form, joints_rad, position_mm, inv_sigma));
  }
  const LinkForm& form() const { return form_; }

  // N link blocks, the probe block, the residuals.
  template <typename... Args>
  bool operator()(Args... args) const {
    static_assert(sizeof...(Args) == N + 2);
    using T = internal::ScalarOf<Args...>;
    const T* blocks[] = {args...};
    T* residuals = internal::ResidualsOf(args...);
    const Eigen::Matrix<T, 3, 1> tip = ProbePosition<T>(blocks, blocks[N], joints_, N, form_);
    for (int k = 0; k < 3; ++k) residuals[k] = (tip[k] - position_[k]) * inv_sigma_[k];
    return true;
  }

 private:
  LinkForm form_;
  double joints_[N];
  Eigen::Vector3d position_, inv_sigma_;
};

/// A reference point measured in an instrument's own frame (laser tracker):
/// p_instrument = R·(p_base + t).
template <int N>
class FramedReferencePointCost {
 public:
  FramedReferencePointCost(const LinkForm& form, const double* joints_rad,
                           const Eigen::Vector3d& position_mm, const Eigen::Vector3d& inv_sigma)
      : form_(form), position_(position_mm), inv_sigma_(inv_sigma) {
    for (int j = 0; j < N; ++j) joints_[j] = joints_rad[j];
  }

  static ceres::CostFunction* Create(const LinkForm& form, const double* joints_rad,
                                     const Eigen::Vector3d& position_mm,
                                     const Eigen::Vector3d& inv_sigma) {
    return internal::MakeArmCost<FramedReferencePointCost, 3, N, 4, 3>(
        new FramedReferencePointCost(form, joints_rad, position_mm, inv_sigma));
  }
  const LinkForm& form() const { return form_; }

  // N link blocks, the probe block, the rotation, the translation, the residuals.
  template <typename... Args>
  bool operator()(Args... args) const {
    static_assert(sizeof...(Args) == N + 4);
    using T = internal::ScalarOf<Args...>;
    const T* blocks[] = {args...};
    T* residuals = internal::ResidualsOf(args...);
    const Eigen::Matrix<T, 3, 1> tip = ProbePosition<T>(blocks, blocks[N], joints_, N, form_);
    const T* translation = blocks[N + 2];
    const T shifted[3] = {tip[0] + translation[0], tip[1] + translation[1],
                          tip[2] + translation[2]};
    T rotated[3];
    ceres::UnitQuaternionRotatePoint(blocks[N + 1], shifted, rotated);
    for (int k = 0; k < 3; ++k) residuals[k] = (rotated[k] - position_[k]) * inv_sigma_[k];
    return true;
  }

 private:
  LinkForm form_;
  double joints_[N];
  Eigen::Vector3d position_, inv_sigma_;
};

/// A touch of a seat (cone, nest) whose position c is a parameter.
template <int N>
class SeatTouchCost {
 public:
  SeatTouchCost(const LinkForm& form, const double* joints_rad, const Eigen::Vector3d& inv_sigma)
      : form_(form), inv_sigma_(inv_sigma) {
    for (int j = 0; j < N; ++j) joints_[j] = joints_rad[j];
  }

  static ceres::CostFunction* Create(const LinkForm& form, const double* joints_rad,
                                     const Eigen::Vector3d& inv_sigma) {
    return internal::MakeArmCost<SeatTouchCost, 3, N, 3>(
        new SeatTouchCost(form, joints_rad, inv_sigma));
  }
  const LinkForm& form() const { return form_; }

  // N link blocks, the probe block, the seat, the residuals.
  template <typename... Args>
  bool operator()(Args... args) const {
    static_assert(sizeof...(Args) == N + 3);
    using T = internal::ScalarOf<Args...>;
    const T* blocks[] = {args...};
    T* residuals = internal::ResidualsOf(args...);
    const Eigen::Matrix<T, 3, 1> tip = ProbePosition<T>(blocks, blocks[N], joints_, N, form_);
    const T* seat = blocks[N + 1];
    for (int k = 0; k < 3; ++k) residuals[k] = (tip[k] - seat[k]) * inv_sigma_[k];
    return true;
  }

 private:
  LinkForm form_;
  double joints_[N];
  Eigen::Vector3d inv_sigma_;
};

/// A calibrated length between two seats (ball bar).
class LengthCost {
 public:
  LengthCost(double length_mm, double sigma_mm) : length_(length_mm), inv_sigma_(1.0 / sigma_mm) {}

  static ceres::CostFunction* Create(double length_mm, double sigma_mm) {
    return new ceres::AutoDiffCostFunction<LengthCost, 1, 3, 3>(
        new LengthCost(length_mm, sigma_mm));
  }

  template <typename T>
  bool operator()(const T* from, const T* to, T* residual) const {
    using std::sqrt;
    const T dx = from[0] - to[0], dy = from[1] - to[1], dz = from[2] - to[2];
    residual[0] = (sqrt(dx * dx + dy * dy + dz * dz) - length_) * inv_sigma_;
    return true;
  }

 private:
  double length_, inv_sigma_;
};

/// A prior on a block of K coordinates: r = scale · w ⊙ (x − center), with
/// w = 1/σ per coordinate (0 where there is none). `scale` is read at each
/// evaluation (CalibrationProblem::SetPriorScale).
template <int K>
class PriorCost {
 public:
  PriorCost(const double* center, const double* inv_sigma, const double* scale) : scale_(scale) {
    for (int k = 0; k < K; ++k) {
      center_[k] = center[k];
      inv_sigma_[k] = inv_sigma[k];
    }
  }

  static ceres::CostFunction* Create(const double* center, const double* inv_sigma,
                                     const double* scale) {
    return new ceres::AutoDiffCostFunction<PriorCost, K, K>(
        new PriorCost(center, inv_sigma, scale));
  }

  template <typename T>
  bool operator()(const T* x, T* residuals) const {
    for (int k = 0; k < K; ++k) residuals[k] = (x[k] - center_[k]) * (inv_sigma_[k] * *scale_);
    return true;
  }

 private:
  double center_[K], inv_sigma_[K];
  const double* scale_;
};

/// A prior on the instrument frame's rotation q (unit quaternion w, x, y, z):
/// r = scale · w ⊙ ω with ω the rotation vector of center⁻¹ ⊗ q, the
/// tangent of BaseFrameRotationManifold (rotations about the base axes).
class RotationPriorCost {
 public:
  RotationPriorCost(const double* center, const double* inv_sigma, const double* scale)
      : scale_(scale) {
    center_inverse_[0] = center[0];
    for (int k = 1; k < 4; ++k) center_inverse_[k] = -center[k];
    for (int k = 0; k < 3; ++k) inv_sigma_[k] = inv_sigma[k];
  }

  static ceres::CostFunction* Create(const double* center, const double* inv_sigma,
                                     const double* scale) {
    return new ceres::AutoDiffCostFunction<RotationPriorCost, 3, 4>(
        new RotationPriorCost(center, inv_sigma, scale));
  }

  template <typename T>
  bool operator()(const T* q, T* residuals) const {
    const T inverse[4] = {T(center_inverse_[0]), T(center_inverse_[1]), T(center_inverse_[2]),
                          T(center_inverse_[3])};
    T change[4], omega[3];
    ceres::QuaternionProduct(inverse, q, change);
    ceres::QuaternionToAngleAxis(change, omega);
    for (int k = 0; k < 3; ++k) residuals[k] = omega[k] * (inv_sigma_[k] * *scale_);
    return true;
  }

 private:
  double center_inverse_[4], inv_sigma_[3];
  const double* scale_;
};

/// The functors above for a joint count known only at run time (1 ≤
/// num_joints ≤ kMaxJoints; nullptr otherwise). `joints_rad` holds
/// num_joints readings; the link blocks have form.block_size() entries.
ceres::CostFunction* CreateReferencePointCost(int num_joints, const LinkForm& form,
                                              const double* joints_rad,
                                              const Eigen::Vector3d& position_mm,
                                              const Eigen::Vector3d& inv_sigma);
ceres::CostFunction* CreateFramedReferencePointCost(int num_joints, const LinkForm& form,
                                                    const double* joints_rad,
                                                    const Eigen::Vector3d& position_mm,
                                                    const Eigen::Vector3d& inv_sigma);
ceres::CostFunction* CreateSeatTouchCost(int num_joints, const LinkForm& form,
                                         const double* joints_rad,
                                         const Eigen::Vector3d& inv_sigma);

}  // namespace armcal
