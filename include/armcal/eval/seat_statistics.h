// Evaluation for data without reference coordinates in the arm's frame:
// single-point articulation (SPAT) per seat, calibrated-length errors, and
// reference-point errors after a best-fit rigid alignment.
//
// These follow the spirit of ASME B89.4.22 and ISO 10360-12 (single-point
// articulation, length measurement) but are not a certified test.
//
//   SPAT of a seat: with p_k = FK(q_k) of its touches and p̄ their mean,
//   d_k = p_k − p̄: max |d_k|, 2·RMS = 2·√(mean |d_k|²), and per axis
//   (max d − min d)/2.
//   Length error: e = L_measured − |p̄_A − p̄_B|.
//   Aligned error: FK(q) − x after the rigid transform that best maps the
//   model's points onto the references (Kabsch).
//
// Each throws std::invalid_argument for a pose whose joint readings are not
// of the model's count.
//
// Thread safety: pure functions.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "armcal/data/observations.h"
#include "armcal/eval/error_statistics.h"
#include "armcal/kinematics/arm_model.h"

namespace armcal {

struct SeatSpat {
  std::string seat;
  int touches = 0;
  double max_mm = 0.0;                                      // max |d|
  double two_rms_mm = 0.0;                                  // 2·RMS |d|
  Eigen::Vector3d half_range_mm = Eigen::Vector3d::Zero();  // (max − min)/2 per axis
};

std::vector<SeatSpat> ComputeSpat(const ArmModel& model, const std::vector<SeatTouch>& touches);

/// 2·√(mean |d|²) over every touch of every seat (0 without touches).
double PooledTwoRms(const std::vector<SeatSpat>& spat);

struct LengthError {
  std::string from, to;
  double measured_mm = 0.0;
  double model_mm = 0.0;  // |p̄_A − p̄_B| of the model
  double error_mm = 0.0;  // measured − model
};

struct LengthSummary {
  std::vector<LengthError> lengths;
  double max_abs_mm = 0.0;
  double rms_mm = 0.0;
};

LengthSummary ComputeLengthErrors(const ArmModel& model, const std::vector<SeatTouch>& touches,
                                  const std::vector<ArtifactLength>& lengths);

/// Points a best-fit rigid alignment needs to say anything: it has six
/// degrees of freedom, so it fits one point exactly and of two keeps only
/// their distance.
constexpr size_t kMinAlignedPoints = 3;

/// FK(q) − x after the best rigid alignment of the model's points onto x
/// (zeros, or nearly, for fewer than kMinAlignedPoints points).
std::vector<Eigen::Vector3d> AlignedPositionErrors(const ArmModel& model,
                                                   const std::vector<ReferencePoint>& points);

}  // namespace armcal
