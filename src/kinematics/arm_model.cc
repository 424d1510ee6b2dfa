#include "armcal/kinematics/arm_model.h"

#include <Eigen/Geometry>
#include <cmath>
#include <string>

#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"

namespace armcal {

JointLimit ArmModel::LimitOf(int j) const {
  if (joint_limits.empty()) return {-kPi, kPi};
  return joint_limits.at(j);
}

bool ArmModel::IsValid(std::string* why) const {
  auto fail = [why](const std::string& message) {
    if (why) *why = message;
    return false;
  };
  if (links.empty() || num_joints() > kMaxJoints) {
    return fail("a model needs 1 to " + std::to_string(kMaxJoints) + " links, this one has " +
                std::to_string(links.size()));
  }
  for (int i = 0; i < num_joints(); ++i) {
    const DhLink& link = links[i];
    if (!std::isfinite(link.theta) || !std::isfinite(link.d) || !std::isfinite(link.a) ||
        !std::isfinite(link.alpha)) {
      return fail("link " + std::to_string(i + 1) + " has a non-finite value");
    }
  }
  if (!std::isfinite(probe.x) || !std::isfinite(probe.y) || !std::isfinite(probe.l)) {
    return fail("the probe has a non-finite value");
  }
  if (!joint_limits.empty()) {
    if (static_cast<int>(joint_limits.size()) != num_joints()) {
      return fail("joint_limits has " + std::to_string(joint_limits.size()) + " entries for " +
                  std::to_string(num_joints()) + " joints");
    }
    for (int i = 0; i < num_joints(); ++i) {
      const JointLimit& limit = joint_limits[i];
      if (!std::isfinite(limit.min) || !std::isfinite(limit.max) || !(limit.min < limit.max)) {
        return fail("joint " + std::to_string(i + 1) + " limits must be finite with min < max");
      }
    }
  }
  if (prior) {
    auto valid = [](const std::optional<double>& sigma) {
      return !sigma || (std::isfinite(*sigma) && *sigma > 0.0);
    };
    if (!valid(prior->length_mm) || !valid(prior->angle_rad)) {
      return fail("a prior's σ must be a finite number > 0");
    }
    for (const ParameterPrior::Entry& e : prior->parameters) {
      if (!valid(e.sigma)) return fail("the prior of " + e.name + " must be a finite number > 0");
    }
  }
  return true;
}

Eigen::Vector3d ProbePosition(const ArmModel& model, const double* joint_rad) {
  const double* blocks[kMaxJoints];
  for (int i = 0; i < model.num_joints(); ++i) {
    blocks[i] = &model.links[i].theta;  // DhLink is {theta, d, a, alpha}
  }
  return ProbePosition<double>(blocks, &model.probe.x, joint_rad, model.num_joints());
}

static_assert(sizeof(DhLink) == 4 * sizeof(double),
              "DhLink must be laid out as the FK's block of four");
static_assert(sizeof(ProbeOffset) == 3 * sizeof(double),
              "ProbeOffset must be laid out as the FK's probe block");

Eigen::Matrix4d LinkTransform(const DhLink& link, double joint_rad) {
  Eigen::Affine3d t = Eigen::AngleAxisd(joint_rad + link.theta, Eigen::Vector3d::UnitZ()) *
                      Eigen::Translation3d(0.0, 0.0, link.d) *
                      Eigen::Translation3d(link.a, 0.0, 0.0) *
                      Eigen::AngleAxisd(link.alpha, Eigen::Vector3d::UnitX());
  return t.matrix();
}

}  // namespace armcal
