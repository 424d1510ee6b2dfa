// Cost functors of the calibration problem (internal to src/calib): the
// templates behind problem_builder.cc, instantiated for 1..12 joints in
// cost_functions_*.cc so that the three families compile in parallel.
#pragma once

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Core>
#include <tuple>
#include <type_traits>
#include <utility>

#include "armcal/kinematics/forward_kinematics.h"

namespace armcal::internal {

// Functors are called by Ceres with N link blocks, the probe block, `Extra`
// further blocks and the residual pointer; Unpack gives them as an array.
template <typename... Args>
struct Unpacked {
  using T = std::remove_const_t<std::remove_pointer_t<std::tuple_element_t<0, std::tuple<Args...>>>>;
};

template <int N>
class ReferencePointCost {
 public:
  ReferencePointCost(const double* q, const Eigen::Vector3d& target, const Eigen::Vector3d& w)
      : target_(target), inv_sigma_(w) {
    for (int j = 0; j < N; ++j) joints_[j] = q[j];
  }
  template <typename... Args>
  bool operator()(Args... args) const {
    static_assert(sizeof...(Args) == N + 2, "N links, probe, residual");
    using T = typename Unpacked<Args...>::T;
    const T* blocks[N + 2] = {args...};
    T* residual = std::get<N + 1>(std::forward_as_tuple(args...));
    const Eigen::Matrix<T, 3, 1> p = ProbePosition<T>(blocks, blocks[N], joints_, N);
    for (int k = 0; k < 3; ++k) residual[k] = (p[k] - target_[k]) * inv_sigma_[k];
    return true;
  }

 private:
  double joints_[N];
  Eigen::Vector3d target_, inv_sigma_;
};

// Reference point in an instrument frame: R(q)·(FK + t) − x.
template <int N>
class FramedReferencePointCost {
 public:
  FramedReferencePointCost(const double* q, const Eigen::Vector3d& target,
                           const Eigen::Vector3d& w)
      : target_(target), inv_sigma_(w) {
    for (int j = 0; j < N; ++j) joints_[j] = q[j];
  }
  template <typename... Args>
  bool operator()(Args... args) const {
    static_assert(sizeof...(Args) == N + 4, "N links, probe, rotation, translation, residual");
    using T = typename Unpacked<Args...>::T;
    const T* blocks[N + 4] = {args...};
    T* residual = std::get<N + 3>(std::forward_as_tuple(args...));
    const Eigen::Matrix<T, 3, 1> p = ProbePosition<T>(blocks, blocks[N], joints_, N);
    const T shifted[3] = {p[0] + blocks[N + 2][0], p[1] + blocks[N + 2][1], p[2] + blocks[N + 2][2]};
    T rotated[3];
    ceres::UnitQuaternionRotatePoint(blocks[N + 1], shifted, rotated);
    for (int k = 0; k < 3; ++k) residual[k] = (rotated[k] - target_[k]) * inv_sigma_[k];
    return true;
  }

 private:
  double joints_[N];
  Eigen::Vector3d target_, inv_sigma_;
};

// Seat touch: FK(q) − c_seat.
template <int N>
class SeatTouchCost {
 public:
  SeatTouchCost(const double* q, const Eigen::Vector3d& w) : inv_sigma_(w) {
    for (int j = 0; j < N; ++j) joints_[j] = q[j];
  }
  template <typename... Args>
  bool operator()(Args... args) const {
    static_assert(sizeof...(Args) == N + 3, "N links, probe, seat, residual");
    using T = typename Unpacked<Args...>::T;
    const T* blocks[N + 3] = {args...};
    T* residual = std::get<N + 2>(std::forward_as_tuple(args...));
    const Eigen::Matrix<T, 3, 1> p = ProbePosition<T>(blocks, blocks[N], joints_, N);
    for (int k = 0; k < 3; ++k) residual[k] = (p[k] - blocks[N + 1][k]) * inv_sigma_[k];
    return true;
  }

 private:
  double joints_[N];
  Eigen::Vector3d inv_sigma_;
};

// Calibrated length: (|c_A − c_B| − L) / σ_L.
struct LengthCost {
  LengthCost(double length, double sigma) : length_(length), inv_sigma_(1.0 / sigma) {}
  template <typename T>
  bool operator()(const T* a, const T* b, T* residual) const {
    using std::sqrt;
    const T dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
    residual[0] = (sqrt(dx * dx + dy * dy + dz * dz) - length_) * inv_sigma_;
    return true;
  }
  double length_, inv_sigma_;
};

template <typename Functor, int... Extra, size_t... I>
ceres::CostFunction* Wrap(Functor* functor, std::index_sequence<I...>) {
  return new ceres::AutoDiffCostFunction<Functor, 3, (static_cast<void>(I), kLinkBlockSize)...,
                                         kProbeBlockSize, Extra...>(functor);
}

// Calls make.template operator()<N>() for the runtime joint count.
template <typename Make>
ceres::CostFunction* ForJoints(int n, Make&& make) {
  switch (n) {
    case 1: return make(std::integral_constant<int, 1>());
    case 2: return make(std::integral_constant<int, 2>());
    case 3: return make(std::integral_constant<int, 3>());
    case 4: return make(std::integral_constant<int, 4>());
    case 5: return make(std::integral_constant<int, 5>());
    case 6: return make(std::integral_constant<int, 6>());
    case 7: return make(std::integral_constant<int, 7>());
    case 8: return make(std::integral_constant<int, 8>());
    case 9: return make(std::integral_constant<int, 9>());
    case 10: return make(std::integral_constant<int, 10>());
    case 11: return make(std::integral_constant<int, 11>());
    case 12: return make(std::integral_constant<int, 12>());
    default: return nullptr;
  }
}


/// Factories, one translation unit each.
ceres::CostFunction* CreateFramedReferencePointCost(int num_joints, const double* q,
                                                    const Eigen::Vector3d& target,
                                                    const Eigen::Vector3d& inv_sigma);
ceres::CostFunction* CreateSeatTouchCost(int num_joints, const double* q,
                                         const Eigen::Vector3d& inv_sigma);

}  // namespace armcal::internal
