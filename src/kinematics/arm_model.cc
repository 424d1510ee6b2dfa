#include "armcal/kinematics/arm_model.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <string>

#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"

namespace armcal {

const char* DhConventionName(DhConvention convention) {
  return convention == DhConvention::kModified ? "mdh" : "dh";
}

bool ArmModel::HasBeta() const {
  for (const DhLink& link : links) {
    if (link.has_beta) return true;
  }
  return false;
}

JointLimit ArmModel::LimitOf(int j) const {
  if (joint_limits.empty()) return {-kPi, kPi};
  return joint_limits.at(j);
}

std::vector<ParallelAxes> NearlyParallelAxesWithoutBeta(const ArmModel& model, double max_deg) {
  std::vector<ParallelAxes> found;
  const int shift = model.convention == DhConvention::kModified ? 1 : 0;
  for (int i = 1; i < model.num_joints(); ++i) {
    const int link = i + shift;
    if (model.links[link - 1].has_beta) continue;
    const double angle_deg = RadToDeg(std::abs(std::remainder(model.links[link - 1].alpha, kPi)));
    if (angle_deg <= max_deg) found.push_back({i, link, angle_deg});
  }
  return found;
}

bool ArmModel::AreJointReadings(const Eigen::VectorXd& q) const {
  return q.size() == num_joints() && std::all_of(q.begin(), q.end(), IsAngleRad);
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
        !std::isfinite(link.alpha) || !std::isfinite(link.beta)) {
      return fail("link " + std::to_string(i + 1) + " has a non-finite value");
    }
    if (!IsLengthMm(link.d) || !IsLengthMm(link.a)) {
      return fail("link " + std::to_string(i + 1) + " has a d or a not " + kLengthMmRange);
    }
    if (!IsAngleRad(link.theta) || !IsAngleRad(link.alpha) || !IsAngleRad(link.beta)) {
      return fail("link " + std::to_string(i + 1) + " has a theta, alpha or beta not " +
                  kAngleDegRange);
    }
    if (!link.has_beta && link.beta != 0.0) {
      return fail("link " + std::to_string(i + 1) + " has a beta value but no beta parameter");
    }
  }
  if (convention == DhConvention::kStandard && links.back().has_beta) {
    return fail(kBetaOnLastLink);
  }
  if (!std::isfinite(probe.x) || !std::isfinite(probe.y) || !std::isfinite(probe.l)) {
    return fail("the probe has a non-finite value");
  }
  if (!IsLengthMm(probe.x) || !IsLengthMm(probe.y) || !IsLengthMm(probe.l)) {
    return fail(std::string("the probe has an offset not ") + kLengthMmRange);
  }
  if (!joint_limits.empty()) {
    if (static_cast<int>(joint_limits.size()) != num_joints()) {
      return fail("joint_limits has " + std::to_string(joint_limits.size()) + " entries for " +
                  std::to_string(num_joints()) + " joints");
    }
    for (int i = 0; i < num_joints(); ++i) {
      const JointLimit& limit = joint_limits[i];
      if (!IsAngleRad(limit.min) || !IsAngleRad(limit.max) || !(limit.min < limit.max)) {
        return fail("joint " + std::to_string(i + 1) + " limits must be " + kAngleDegRange +
                    " with min < max");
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
  // The FK's blocks, copied: a pointer to one member of a struct may not
  // step to the next (cppcheck: objectIndex).
  double values[kBetaLinkBlockSize * kMaxJoints];
  const double* blocks[kMaxJoints];
  for (int i = 0; i < model.num_joints(); ++i) {
    const DhLink& link = model.links[i];
    double* block = &values[kBetaLinkBlockSize * i];
    block[0] = link.theta;
    block[1] = link.d;
    block[2] = link.a;
    block[3] = link.alpha;
    block[4] = link.beta;
    blocks[i] = block;
  }
  const double probe[kProbeBlockSize] = {model.probe.x, model.probe.y, model.probe.l};
  return ProbePosition<double>(blocks, probe, joint_rad, model.num_joints(), FormOf(model));
}

static_assert(offsetof(DhLink, d) == sizeof(double) && offsetof(DhLink, a) == 2 * sizeof(double) &&
                  offsetof(DhLink, alpha) == 3 * sizeof(double) &&
                  offsetof(DhLink, beta) == 4 * sizeof(double),
              "DhLink must start with the FK's link block");
static_assert(sizeof(ProbeOffset) == 3 * sizeof(double),
              "ProbeOffset must be laid out as the FK's probe block");

LinkForm FormOf(const ArmModel& model) { return {model.convention, model.HasBeta()}; }

Eigen::Matrix4d LinkTransform(const DhLink& link, double joint_rad, DhConvention convention) {
  const Eigen::AngleAxisd joint(joint_rad + link.theta, Eigen::Vector3d::UnitZ());
  const Eigen::AngleAxisd twist(link.alpha, Eigen::Vector3d::UnitX());
  const Eigen::AngleAxisd beta(link.beta, Eigen::Vector3d::UnitY());
  Eigen::Affine3d t;
  if (convention == DhConvention::kModified) {
    t = twist * beta * Eigen::Translation3d(link.a, 0.0, 0.0) * joint *
        Eigen::Translation3d(0.0, 0.0, link.d);
  } else {
    t = joint * Eigen::Translation3d(0.0, 0.0, link.d) * Eigen::Translation3d(link.a, 0.0, 0.0) *
        twist * beta;
  }
  return t.matrix();
}

}  // namespace armcal
