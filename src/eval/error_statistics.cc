#include "armcal/eval/error_statistics.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "armcal/kinematics/batch_kinematics.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "common/joint_counts.h"

namespace armcal {

std::vector<Eigen::Vector3d> PositionErrors(const ArmModel& model,
                                            const std::vector<ReferencePoint>& points) {
  // Vectorised FK in chunks (BatchKinematics agrees with ProbePosition to
  // 1e-9 mm).
  internal::RequireJointCounts(points, model, "PositionErrors");
  std::vector<Eigen::Vector3d> errors(points.size());
  const BatchKinematics fk(model);
  const int n = model.num_joints();
  // No larger than the data: fresh pages are expensive on small runs.
  const size_t chunk = std::min<size_t>(4096, points.size());
  std::vector<double> joints(chunk * n), positions(chunk * 3);
  for (size_t first = 0; first < points.size(); first += chunk) {
    const size_t count = std::min(chunk, points.size() - first);
    for (size_t i = 0; i < count; ++i) {
      for (int j = 0; j < n; ++j) joints[i * n + j] = points[first + i].joints_rad[j];
    }
    fk.ProbePositions(joints.data(), count, positions.data());
    for (size_t i = 0; i < count; ++i) {
      errors[first + i] =
          Eigen::Vector3d(positions[3 * i], positions[3 * i + 1], positions[3 * i + 2]) -
          points[first + i].position_mm;
    }
  }
  return errors;
}

double Quantile(std::vector<double> values, double p) {
  if (values.empty()) return 0.0;
  // Outside [0, 1] h would index beyond the values.
  if (!(p >= 0.0 && p <= 1.0)) return std::numeric_limits<double>::quiet_NaN();
  // The two order statistics around h in O(n), not a sort (100,000 poses:
  // 7 ms → 1 ms).
  const double h = p * (values.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(h));
  std::nth_element(values.begin(), values.begin() + lo, values.end());
  const double low = values[lo];
  if (lo + 1 >= values.size()) return low;
  const double high = *std::min_element(values.begin() + lo + 1, values.end());
  return low + (h - lo) * (high - low);
}

ErrorStatistics ComputeErrorStatistics(const std::vector<Eigen::Vector3d>& errors) {
  ErrorStatistics stats;
  const int n = static_cast<int>(errors.size());
  stats.count = n;
  if (n == 0) return stats;
  for (int k = 0; k < 3; ++k) {
    AxisStatistics& a = stats.axis[k];
    double sum = 0.0, sum_abs = 0.0;
    for (const Eigen::Vector3d& e : errors) {
      sum += e[k];
      sum_abs += std::abs(e[k]);
      if (std::abs(e[k]) > std::abs(a.max)) a.max = e[k];
    }
    a.mean = sum / n;
    a.mean_abs = sum_abs / n;
    double ss = 0.0;
    for (const Eigen::Vector3d& e : errors) ss += (e[k] - a.mean) * (e[k] - a.mean);
    a.sd = n > 1 ? std::sqrt(ss / (n - 1)) : 0.0;
  }
  std::vector<double> lengths;
  lengths.reserve(errors.size());
  double sum_sq = 0.0;
  for (const Eigen::Vector3d& e : errors) {
    lengths.push_back(e.norm());
    sum_sq += e.squaredNorm();
    stats.max_3d = std::max(stats.max_3d, e.norm());
  }
  stats.rms_3d = std::sqrt(sum_sq / n);
  stats.p95_3d = Quantile(lengths, 0.95);
  return stats;
}

}  // namespace armcal
