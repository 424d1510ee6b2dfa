#include "armcal/eval/seat_statistics.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "armcal/calib/calibration_problem.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "common/joint_counts.h"

namespace armcal {

std::vector<SeatSpat> ComputeSpat(const ArmModel& model, const std::vector<SeatTouch>& touches) {
  internal::RequireJointCounts(touches, model, "ComputeSpat");
  std::map<std::string, std::vector<Eigen::Vector3d>> points;
  std::vector<std::string> order;
  for (const SeatTouch& t : touches) {
    if (!points.count(t.seat)) order.push_back(t.seat);
    points[t.seat].push_back(ProbePosition(model, t.joints_rad.data()));
  }
  std::vector<SeatSpat> out;
  for (const std::string& seat : order) {
    const std::vector<Eigen::Vector3d>& p = points[seat];
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const Eigen::Vector3d& x : p) mean += x;
    mean /= p.size();
    SeatSpat s;
    s.seat = seat;
    s.touches = static_cast<int>(p.size());
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(INFINITY), hi = -lo;
    double sum_sq = 0.0;
    for (const Eigen::Vector3d& x : p) {
      const Eigen::Vector3d d = x - mean;
      s.max_mm = std::max(s.max_mm, d.norm());
      sum_sq += d.squaredNorm();
      lo = lo.cwiseMin(d);
      hi = hi.cwiseMax(d);
    }
    s.two_rms_mm = 2.0 * std::sqrt(sum_sq / p.size());
    s.half_range_mm = 0.5 * (hi - lo);
    out.push_back(s);
  }
  return out;
}

double PooledTwoRms(const std::vector<SeatSpat>& spat) {
  double sum_sq = 0.0;
  int touches = 0;
  for (const SeatSpat& s : spat) {
    sum_sq += s.touches * (0.5 * s.two_rms_mm) * (0.5 * s.two_rms_mm);
    touches += s.touches;
  }
  return touches ? 2.0 * std::sqrt(sum_sq / touches) : 0.0;
}

LengthSummary ComputeLengthErrors(const ArmModel& model, const std::vector<SeatTouch>& touches,
                                  const std::vector<ArtifactLength>& lengths) {
  LengthSummary summary;
  const auto means = MeanSeatPositions(model, touches);
  double sum_sq = 0.0;
  for (const ArtifactLength& l : lengths) {
    LengthError e;
    e.from = l.from;
    e.to = l.to;
    e.measured_mm = l.length_mm;
    e.model_mm = (means.at(l.from) - means.at(l.to)).norm();
    e.error_mm = e.measured_mm - e.model_mm;
    summary.max_abs_mm = std::max(summary.max_abs_mm, std::abs(e.error_mm));
    sum_sq += e.error_mm * e.error_mm;
    summary.lengths.push_back(e);
  }
  if (!lengths.empty()) summary.rms_mm = std::sqrt(sum_sq / lengths.size());
  return summary;
}

std::vector<Eigen::Vector3d> AlignedPositionErrors(const ArmModel& model,
                                                   const std::vector<ReferencePoint>& points) {
  const BaseFrame frame = FitBaseFrame(model, points);  // checks the joint counts
  std::vector<Eigen::Vector3d> errors;
  for (const ReferencePoint& p : points) {
    errors.push_back(frame.ToInstrument(ProbePosition(model, p.joints_rad.data())) - p.position_mm);
  }
  return errors;
}

}  // namespace armcal
