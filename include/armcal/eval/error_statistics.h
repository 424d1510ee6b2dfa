// Error statistics of a model against reference points: the seed's Tables 2
// and 4 per axis, plus 3-D statistics.
//
// For errors e_k = FK(q_k) − x_k (model minus reference, as in the seed):
//   max      the signed value of largest magnitude
//   sd       standard deviation with n − 1
//   mean     mean
//   mean_abs mean of |e|
// and for the 3-D lengths |e_k|: RMS, max and the 95th percentile (linear
// interpolation between order statistics, "type 7").
//
//   auto errors = armcal::PositionErrors(model, data.points);
//   armcal::ErrorStatistics stats = armcal::ComputeErrorStatistics(errors);
//
// Thread safety: pure functions; safe to call concurrently.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "armcal/data/observations.h"
#include "armcal/kinematics/arm_model.h"

namespace armcal {

struct AxisStatistics {
  double max = 0.0;  // signed, largest magnitude
  double sd = 0.0;   // n − 1
  double mean = 0.0;
  double mean_abs = 0.0;
};

struct ErrorStatistics {
  int count = 0;
  AxisStatistics axis[3];  // x, y, z
  double rms_3d = 0.0;     // √(mean |e|²)
  double max_3d = 0.0;
  double p95_3d = 0.0;
  /// (mean_abs_x + mean_abs_y + mean_abs_z) / 3.
  double MeanAbsAveraged() const {
    return (axis[0].mean_abs + axis[1].mean_abs + axis[2].mean_abs) / 3.0;
  }
};

/// FK(q) − x for every point (mm). Throws std::invalid_argument for a point
/// whose joint readings are not of the model's count.
std::vector<Eigen::Vector3d> PositionErrors(const ArmModel& model,
                                            const std::vector<ReferencePoint>& points);

ErrorStatistics ComputeErrorStatistics(const std::vector<Eigen::Vector3d>& errors);

/// p-quantile (0 ≤ p ≤ 1) of values by linear interpolation ("type 7"); 0
/// for no values, NaN for a p outside [0, 1].
double Quantile(std::vector<double> values, double p);

}  // namespace armcal
