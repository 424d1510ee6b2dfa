#include "armcal/kinematics/parameters.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <stdexcept>

namespace armcal {
namespace {

double* Slot(ArmModel* model, const ParameterId& id) {
  if (id.kind == ParameterKind::kSeat || id.kind == ParameterKind::kFrameRotation ||
      id.kind == ParameterKind::kFrameTranslation) {
    throw std::invalid_argument("seat and frame parameters are not part of the arm model");
  }
  switch (id.kind) {
    case ParameterKind::kProbeL:
      return &model->probe.l;
    case ParameterKind::kProbeX:
      return &model->probe.x;
    case ParameterKind::kProbeY:
      return &model->probe.y;
    default:
      break;
  }
  if (id.joint < 1 || id.joint > model->num_joints()) {
    throw std::out_of_range("parameter " + ParameterName(id) + " is outside the model's joints");
  }
  DhLink& link = model->links[id.joint - 1];
  switch (id.kind) {
    case ParameterKind::kTheta:
      return &link.theta;
    case ParameterKind::kD:
      return &link.d;
    case ParameterKind::kA:
      return &link.a;
    case ParameterKind::kBeta:
      if (!link.has_beta) {
        throw std::invalid_argument("link " + std::to_string(id.joint) + " has no beta");
      }
      return &link.beta;
    default:
      return &link.alpha;
  }
}

}  // namespace

std::string ParameterName(const ParameterId& id) {
  const std::string j = std::to_string(id.joint);
  switch (id.kind) {
    case ParameterKind::kTheta:
      return "theta" + j;
    case ParameterKind::kD:
      return "d" + j;
    case ParameterKind::kA:
      return "a" + j;
    case ParameterKind::kAlpha:
      return "alpha" + j;
    case ParameterKind::kBeta:
      return "beta" + j;
    case ParameterKind::kProbeL:
      return "l";
    case ParameterKind::kProbeX:
      return "probe_x";
    case ParameterKind::kProbeY:
      return "probe_y";
    default:
      break;
  }
  return "?";
}

std::optional<ParameterId> ParseParameterName(const std::string& name, const ArmModel& model) {
  const int num_joints = model.num_joints();
  if (name == "l") return ParameterId{ParameterKind::kProbeL, 0};
  if (name == "probe_x") return ParameterId{ParameterKind::kProbeX, 0};
  if (name == "probe_y") return ParameterId{ParameterKind::kProbeY, 0};
  static const std::pair<const char*, ParameterKind> kPrefixes[] = {
      {"theta", ParameterKind::kTheta},
      {"alpha", ParameterKind::kAlpha},
      {"beta", ParameterKind::kBeta},
      {"d", ParameterKind::kD},
      {"a", ParameterKind::kA}};
  for (const auto& [prefix, kind] : kPrefixes) {
    const std::string p(prefix);
    if (name.size() <= p.size() || name.compare(0, p.size(), p) != 0) continue;
    const std::string digits = name.substr(p.size());
    if (digits.size() > 2 || digits[0] == '0') continue;
    bool all_digits = true;
    for (char c : digits) all_digits = all_digits && c >= '0' && c <= '9';
    if (!all_digits) continue;
    const int joint = std::atoi(digits.c_str());
    if (joint < 1 || joint > num_joints) continue;
    if (kind == ParameterKind::kBeta && !model.links[joint - 1].has_beta) continue;
    return ParameterId{kind, joint};
  }
  return std::nullopt;
}

std::string ParameterNamesHelp(const ArmModel& model) {
  std::string help =
      "theta<i>, d<i>, a<i>, alpha<i> for i = 1.." + std::to_string(model.num_joints());
  std::string betas;
  for (int j = 1; j <= model.num_joints(); ++j) {
    if (model.links[j - 1].has_beta) betas += (betas.empty() ? "" : ", ") + std::to_string(j);
  }
  if (!betas.empty()) help += ", beta<i> for i = " + betas;
  return help + ", l, probe_x, probe_y";
}

std::optional<ParameterKind> CalibrationParameterKind(const std::string& name,
                                                      const ArmModel& model) {
  if (const auto id = ParseParameterName(name, model)) return id->kind;
  const bool axis =
      !name.empty() && (name.back() == 'x' || name.back() == 'y' || name.back() == 'z');
  if (name.size() > 7 && name.compare(0, 5, "seat_") == 0 && name[name.size() - 2] == '_' && axis) {
    return ParameterKind::kSeat;  // seat_<id>_x|y|z, id not empty
  }
  if (name.size() == 7 && name.compare(0, 6, "base_r") == 0 && axis) {
    return ParameterKind::kFrameRotation;
  }
  if (name.size() == 7 && name.compare(0, 6, "base_t") == 0 && axis) {
    return ParameterKind::kFrameTranslation;
  }
  return std::nullopt;
}

bool IsAngle(ParameterKind kind) {
  return kind == ParameterKind::kTheta || kind == ParameterKind::kAlpha ||
         kind == ParameterKind::kBeta || kind == ParameterKind::kFrameRotation;
}

bool IsArmParameter(ParameterKind kind) {
  return kind != ParameterKind::kSeat && kind != ParameterKind::kFrameRotation &&
         kind != ParameterKind::kFrameTranslation;
}

const char* FileUnit(ParameterKind kind) { return IsAngle(kind) ? "deg" : "mm"; }

double FileUnitChange(ParameterKind kind, double from, double to) {
  return IsAngle(kind) ? std::remainder(to - from, 360.0) : to - from;
}

double ToFileUnits(ParameterKind kind, double internal_value) {
  return IsAngle(kind) ? RadToDeg(internal_value) : internal_value;
}

double FromFileUnits(ParameterKind kind, double file_value) {
  return IsAngle(kind) ? DegToRad(file_value) : file_value;
}

std::vector<ParameterId> KinematicParameters(const ArmModel& model, bool include_probe_xy) {
  std::vector<ParameterId> ids;
  for (int j = 1; j <= model.num_joints(); ++j) {
    for (ParameterKind kind :
         {ParameterKind::kTheta, ParameterKind::kD, ParameterKind::kA, ParameterKind::kAlpha}) {
      ids.push_back({kind, j});
    }
    if (model.links[j - 1].has_beta) ids.push_back({ParameterKind::kBeta, j});
  }
  ids.push_back({ParameterKind::kProbeL, 0});
  if (include_probe_xy) {
    ids.push_back({ParameterKind::kProbeX, 0});
    ids.push_back({ParameterKind::kProbeY, 0});
  }
  return ids;
}

std::vector<ParameterId> KinematicParameters(int num_joints, bool include_probe_xy) {
  ArmModel arm;
  arm.links.resize(num_joints);
  return KinematicParameters(arm, include_probe_xy);
}

double GetParameter(const ArmModel& model, const ParameterId& id) {
  return *Slot(const_cast<ArmModel*>(&model), id);
}

void SetParameter(ArmModel* model, const ParameterId& id, double value) {
  *Slot(model, id) = value;
}

double JointTravelRad(std::vector<double> readings_rad) {
  if (readings_rad.size() < 2) return 0.0;
  for (double& q : readings_rad) q = std::remainder(q, 2.0 * kPi);  // [−π, π]
  std::sort(readings_rad.begin(), readings_rad.end());
  // The circle less its largest empty arc (the one across ±π included).
  double largest_gap = readings_rad.front() + 2.0 * kPi - readings_rad.back();
  for (size_t i = 1; i < readings_rad.size(); ++i) {
    largest_gap = std::max(largest_gap, readings_rad[i] - readings_rad[i - 1]);
  }
  return std::max(0.0, 2.0 * kPi - largest_gap);
}

}  // namespace armcal
