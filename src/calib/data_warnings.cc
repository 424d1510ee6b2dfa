// What the poses say before anything is solved (see calibration.h).
#include <algorithm>
#include <cmath>
#include <map>

#include "armcal/io/number_format.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "calib/calibration.h"

namespace armcal::internal {
namespace {

// The question a data-to-model scale of about `ratio` asks, or "".
std::string UnitQuestion(double ratio) {
  const std::pair<double, const char*> units[] = {
      {1e-3, "are they in metres?"},
      {1.0 / 25.4, "are they in inches?"},
      {0.1, "are they in centimetres?"},
      {10.0, "is the model in centimetres?"},
      {25.4, "is the model in inches?"},
      {1e3, "is the model in metres, or are they in micrometres?"}};
  for (const auto& [scale, question] : units) {
    if (std::abs(std::log(ratio / scale)) < std::log(1.2)) return question;
  }
  return "";
}

double Median(std::vector<double> values) {
  std::nth_element(values.begin(), values.begin() + values.size() / 2, values.end());
  return values[values.size() / 2];
}

}  // namespace

bool JointMovesNothing(const ArmModel& model, int joint) {
  constexpr double kStep = 1e-6;  // rad
  for (const ReferencePoint& p : GenericPoses(model, 20, 11).points) {
    Eigen::VectorXd plus = p.joints_rad, minus = p.joints_rad;
    plus[joint - 1] += kStep;
    minus[joint - 1] -= kStep;
    const double speed_mm_per_rad =
        (ProbePosition(model, plus.data()) - ProbePosition(model, minus.data())).norm() /
        (2 * kStep);
    if (speed_mm_per_rad > 1e-6 * (1.0 + p.position_mm.norm())) return false;
  }
  return true;
}

std::string JointRangeWarnings(const Observations& data, double min_range_deg,
                               std::vector<std::string>* warnings) {
  std::string frozen;
  const int n = data.num_joints;
  const double min_range_rad = DegToRad(min_range_deg);
  for (int j = 0; j < n && data.num_poses() > 0; ++j) {
    // A reading further than the threshold from the first one (around the
    // circle) shows the joint travelled at least that far: most joints are
    // settled here, without sorting every reading.
    const double first =
        !data.points.empty() ? data.points[0].joints_rad[j] : data.seat_touches[0].joints_rad[j];
    auto moved = [&](const Eigen::VectorXd& q) {
      return std::abs(std::remainder(q[j] - first, 2.0 * kPi)) > min_range_rad;
    };
    if (std::any_of(data.points.begin(), data.points.end(),
                    [&](const ReferencePoint& p) { return moved(p.joints_rad); }) ||
        std::any_of(data.seat_touches.begin(), data.seat_touches.end(),
                    [&](const SeatTouch& t) { return moved(t.joints_rad); })) {
      continue;
    }
    std::vector<double> readings;
    readings.reserve(data.num_poses());
    for (const ReferencePoint& p : data.points) readings.push_back(p.joints_rad[j]);
    for (const SeatTouch& t : data.seat_touches) readings.push_back(t.joints_rad[j]);
    const double range_deg = RadToDeg(JointTravelRad(std::move(readings)));
    if (range_deg < min_range_deg) {
      const std::string w = "joint " + std::to_string(j + 1) + " barely moved (range " +
                            io::FormatPrintf("%.3g", range_deg) + " deg): theta" +
                            std::to_string(j + 1) + " and its neighbours are not observable";
      warnings->push_back(w);
      frozen += (frozen.empty() ? "" : "; ") + w;
    }
  }
  return frozen;
}

// Warnings where the data's sizes disagree grossly with the starting model's
// (a factor of 2 or more; a calibration corrects fractions of a percent):
// reference coordinates or calibrated lengths in metres or inches, or the
// model of another arm. The spread of the points about their centroid is
// compared, which no placement or instrument frame changes; lengths against
// the distances of the seats' touch centroids. Up to 1,000 points are
// sampled: a median needs no more.
void ScaleWarnings(const ArmModel& model, const Observations& data,
                   std::vector<std::string>* warnings) {
  // `what` (a sentence's start) and the ratio; the hint names a unit.
  auto say = [warnings](double ratio, const std::string& what) {
    if (!(ratio < 0.5 || ratio > 2.0)) return;
    const std::string question = UnitQuestion(ratio);
    warnings->push_back(what + ": " +
                        (question.empty()
                             ? "is the model the arm that measured them?"
                             : question + " Coordinates and lengths are in millimetres"));
  };
  const size_t step = std::max<size_t>(1, data.points.size() / 1000);
  std::vector<Eigen::Vector3d> measured, modelled;
  for (size_t i = 0; i < data.points.size(); i += step) {
    measured.push_back(data.points[i].position_mm);
    modelled.push_back(ProbePosition(model, data.points[i].joints_rad.data()));
  }
  auto spread = [](const std::vector<Eigen::Vector3d>& p) {
    Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
    for (const Eigen::Vector3d& x : p) centroid += x / p.size();
    std::vector<double> distances;
    for (const Eigen::Vector3d& x : p) distances.push_back((x - centroid).norm());
    return Median(distances);
  };
  if (measured.size() >= 3 && spread(modelled) > 1.0) {
    const double measured_mm = spread(measured), modelled_mm = spread(modelled);
    say(measured_mm / modelled_mm,
        "the reference points lie " + io::FormatPrintf("%.3g", measured_mm / modelled_mm) +
            " times as far from their centroid as the starting model puts them (median " +
            io::FormatPrintf("%.4g", measured_mm) + " against " +
            io::FormatPrintf("%.4g", modelled_mm) + " mm)");
  }
  if (!data.lengths.empty()) {
    std::map<std::string, std::pair<Eigen::Vector3d, int>> sums;
    for (const SeatTouch& t : data.seat_touches) {
      auto& [sum, count] = sums.try_emplace(t.seat, Eigen::Vector3d::Zero(), 0).first->second;
      if (count == 50) continue;  // enough for a centroid
      sum += ProbePosition(model, t.joints_rad.data());
      ++count;
    }
    std::vector<double> ratios;
    for (const ArtifactLength& l : data.lengths) {
      const auto a = sums.find(l.from), b = sums.find(l.to);
      if (a == sums.end() || b == sums.end()) continue;
      const double modelled_mm =
          (a->second.first / a->second.second - b->second.first / b->second.second).norm();
      if (modelled_mm > 1.0) ratios.push_back(l.length_mm / modelled_mm);
    }
    if (!ratios.empty()) {
      const double ratio = Median(ratios);
      say(ratio, "the calibrated lengths are " + io::FormatPrintf("%.3g", ratio) +
                     " times the starting model's distances of their seats (the median ratio)");
    }
  }
}

// Warnings naming the seats touched only once, and those touched only in one
// articulation (every joint that moves the probe within `min_range_deg` of
// the seat's first touch): either only locates its seat (three equations, three unknowns,
// repeated) and tells nothing of the arm but through the seat's lengths. A
// misspelt name in one row looks like the first; a touch repeated without
// moving the arm, or an arm with too few joints to reach a point in more
// than one way, like the second.
void SeatTouchWarnings(const ArmModel& model, const Observations& data, double min_range_deg,
                       std::vector<std::string>* warnings) {
  std::map<std::string, std::vector<const SeatTouch*>> touches_of;
  for (const SeatTouch& t : data.seat_touches) touches_of[t.seat].push_back(&t);
  if (touches_of.empty()) return;
  const double min_range_rad = DegToRad(min_range_deg);
  std::vector<int> moving;  // joints that move the probe (0-based)
  for (int j = 0; j < model.num_joints(); ++j) {
    if (!JointMovesNothing(model, j + 1)) moving.push_back(j);
  }
  auto line = [](const SeatTouch& t) {
    return t.source.line > 0 ? "line " + std::to_string(t.source.line) : std::string();
  };
  std::vector<std::string> once, one_articulation;
  for (const auto& [seat, touches] : touches_of) {
    const Eigen::VectorXd& first = touches[0]->joints_rad;
    const bool moved = std::any_of(touches.begin(), touches.end(), [&](const SeatTouch* t) {
      for (int j : moving) {
        if (std::abs(std::remainder(t->joints_rad[j] - first[j], 2.0 * kPi)) > min_range_rad) {
          return true;
        }
      }
      return false;
    });
    if (touches.size() == 1) {
      once.push_back(seat + (line(*touches[0]).empty() ? "" : " (" + line(*touches[0]) + ")"));
    } else if (!moved) {
      one_articulation.push_back(seat + " (" + std::to_string(touches.size()) + " touches" +
                                 (line(*touches[0]).empty() ? "" : " from " + line(*touches[0])) +
                                 ")");
    }
  }
  auto join = [](const std::vector<std::string>& items) {
    std::string list;
    for (size_t k = 0; k < items.size(); ++k) {
      list += (k == 0 ? "" : k + 1 == items.size() ? " and " : ", ") + items[k];
    }
    return list;
  };
  if (!once.empty()) {
    warnings->push_back(
        (once.size() == 1 ? "seat " + join(once) + " has" : "seats " + join(once) + " have") +
        " only one touch, which only locates the seat and tells nothing of the "
        "arm but through its lengths: touch each seat in several articulations "
        "(or is a seat name misspelt?)");
  }
  if (!one_articulation.empty()) {
    warnings->push_back(
        (one_articulation.size() == 1 ? "seat " + join(one_articulation) + " is"
                                      : "seats " + join(one_articulation) + " are each") +
        " touched in one articulation only (every joint that moves the probe within " +
        io::FormatPrintf("%.3g", min_range_deg) +
        "° of its first touch): repeated touches only locate the seat and tell nothing of the "
        "arm but through its lengths; touch each seat with the arm's joints turned differently "
        "(an arm with too few joints reaches a point in only a few ways)");
  }
}

}  // namespace armcal::internal
