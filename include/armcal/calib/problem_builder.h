// The calibration problem: named parameter blocks and one autodiff residual
// block per observation.
//
// Blocks: one of four per link {theta_i, d_i, a_i, alpha_i} (rad, mm, mm,
// rad); the probe {probe_x, probe_y, l} (mm); one of three per seat
// {seat_<id>_x, _y, _z} (mm, arm base frame); with an instrument frame, its
// rotation (unit quaternion on BaseFrameRotationManifold; tangent
// {base_rx, base_ry, base_rz}, rad) and translation {base_tx, base_ty,
// base_tz} (mm, base frame): p_instrument = R·(p_base + t).
//
// Residuals, each whitened by its σ (from the file, else
// Options::default_sigma_mm):
//   reference point   (FK(q) − x) ./ σ              or (R·(FK(q) + t) − x) ./ σ
//   seat touch        (FK(q) − c_seat) ./ σ
//   length            (|c_A − c_B| − L) / σ_L
//
// The registry maps every parameter name to (block, index); for the rotation
// the index is the tangent axis. The *counted* parameters are the 4N+1 of
// DESIGN.md §1, probe_x/probe_y when freed, the seats and the frame; the
// Jacobian's columns are the counted parameters in tangent space.
//
// Thread safety: one thread at a time. (Evaluate caches the ceres::Problem
// it evaluates, so even const calls must not overlap; separate
// CalibrationProblem objects are independent.)
//
//   armcal::CalibrationProblem problem(model, data, {});
//   Eigen::MatrixXd jacobian;  Eigen::VectorXd residuals;
//   problem.Evaluate(&jacobian, &residuals, 1);       // columns = counted
//   problem.Solve(held, solver_options, &summary);
#pragma once

#include <ceres/ceres.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "armcal/data/observations.h"
#include "armcal/kinematics/arm_model.h"
#include "armcal/kinematics/parameters.h"

namespace armcal {

enum class ParameterUnit { kMillimetre, kRadian };

/// Robust loss applied per pose to the squared norm s of its whitened residual
/// triple (Ceres applies a block's loss to the block's squared norm):
/// Huber ρ(s) = s for s ≤ a², 2a√s − a² beyond; Cauchy ρ(s) = a²·log(1 + s/a²).
/// Lengths are not robustified.
enum class LossType { kNone, kHuber, kCauchy };
const char* LossTypeName(LossType type);

/// One scalar parameter of the problem.
struct ParameterEntry {
  std::string name;
  ParameterId id;   // kSeat / kFrame* for non-arm parameters
  ParameterUnit unit = ParameterUnit::kMillimetre;
  int block = 0;    // index into the problem's blocks
  int index = 0;    // position inside the block (tangent axis for the rotation)
  bool counted = true;
};

/// The rigid transform from the arm's base frame to an instrument's frame.
struct BaseFrame {
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();  // base frame, mm
  /// p_instrument = R·(p_base + t).
  Eigen::Vector3d ToInstrument(const Eigen::Vector3d& p) const {
    return rotation * (p + translation);
  }
};

/// Closed-form start for the frame: Kabsch/Horn on the model's FK of the
/// points against their measured positions (least squares, proper rotation).
BaseFrame FitBaseFrame(const ArmModel& model, const std::vector<ReferencePoint>& points);

/// The mean FK of each seat's touches (mm, base frame), by seat name.
std::map<std::string, Eigen::Vector3d> MeanSeatPositions(
    const ArmModel& model, const std::vector<SeatTouch>& touches);

class CalibrationProblem {
 public:
  struct Options {
    // Make probe_x and probe_y counted parameters (they are constants of the
    // model otherwise).
    bool count_probe_xy = false;
    // σ (mm) of the rows that do not give one in the file.
    double default_sigma_mm = 1.0;
    // Reference points are in an instrument frame whose transform is
    // estimated (base_*), starting from `initial_frame`.
    bool estimate_base_frame = false;
    BaseFrame initial_frame;
    // Starting seat positions; seats not listed start at their mean FK.
    std::map<std::string, Eigen::Vector3d> initial_seats;
  };

  /// Copies the model's values into the problem's blocks. Length
  /// observations must name seats that the touches contain (checked by the
  /// caller).
  CalibrationProblem(const ArmModel& model, const Observations& data, const Options& options);
  ~CalibrationProblem();
  CalibrationProblem(const CalibrationProblem&) = delete;
  CalibrationProblem& operator=(const CalibrationProblem&) = delete;

  /// Every scalar parameter, counted or not, in canonical order.
  const std::vector<ParameterEntry>& entries() const { return entries_; }
  /// Indices into entries() of the counted parameters: the Jacobian columns.
  const std::vector<int>& counted() const { return counted_; }
  /// Index into entries() of `name`, or -1.
  int Find(const std::string& name) const;

  int num_residuals() const { return num_residuals_; }
  int num_counted() const { return static_cast<int>(counted_.size()); }
  int num_pose_blocks() const { return static_cast<int>(pose_rows_.size()); }

  /// Current values of the counted parameters (internal units; 0 for the
  /// rotation's tangent axes) and whether every block value is finite.
  Eigen::VectorXd CountedValues() const;
  bool AllFinite() const;

  /// The model, seats and frame with the problem's current values.
  ArmModel CurrentModel() const;
  std::map<std::string, Eigen::Vector3d> CurrentSeats() const;
  BaseFrame CurrentFrame() const;
  const Options& options() const { return options_; }

  /// Whitened residuals and their Jacobian w.r.t. the counted parameters (in
  /// counted() order, tangent space) at the current values, via
  /// ceres::Problem::Evaluate with an explicit block order. Either output may
  /// be null.
  void Evaluate(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals, int num_threads) const;

  /// Like Evaluate, with the loss applied to residuals and Jacobian (Ceres's
  /// corrected, down-weighted values).
  void EvaluateRobust(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals,
                      int num_threads) const;

  /// Sets the loss of every pose; `scale_mm` is a in millimetres, converted
  /// per pose to whitened units by that pose's mean 1/σ. kNone removes it.
  void SetLoss(LossType type, double scale_mm);
  LossType loss_type() const { return loss_type_; }

  /// Mean over poses of the per-axis mean σ (mm): converts whitened norms to mm.
  double MeanSigmaMm() const;

  /// Norm of each pose's whitened residual triple at the current values, in
  /// the order reference points, then seat touches.
  std::vector<double> PoseResidualNorms() const;

  /// Solves with held[k] (k over counted()) held constant: a SubsetManifold
  /// per partly held block (a reduced BaseFrameRotationManifold for the
  /// rotation), SetParameterBlockConstant for whole blocks.
  void Solve(const std::vector<bool>& held, const ceres::Solver::Options& solver_options,
             ceres::Solver::Summary* summary);

  /// A ceres::Problem over this problem's values with that mask applied (for
  /// ceres::Covariance). It refers to this object's memory: keep it alive.
  std::unique_ptr<ceres::Problem> BuildMaskedProblem(const std::vector<bool>& held) const;

  /// The parameter blocks in canonical order (links, probe, seats, frame).
  std::vector<double*> BlockPointers() const;

 private:
  struct Block {
    std::vector<double> values;
    ParameterKind kind;
  };
  void AddEntries(const std::vector<std::string>& seat_names);
  std::unique_ptr<ceres::Problem> BuildProblem(bool with_loss,
                                               const std::vector<bool>* held) const;
  void EvaluateImpl(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals, int num_threads,
                    bool apply_loss) const;
  int TangentSize(int block) const;

  ArmModel base_model_;
  Options options_;
  std::vector<std::unique_ptr<Block>> blocks_;  // stable addresses
  int probe_block_ = 0, first_seat_block_ = 0, rotation_block_ = -1, translation_block_ = -1;
  std::vector<std::string> seat_names_;
  std::vector<ParameterEntry> entries_;
  std::vector<int> counted_;
  struct ResidualSpec {
    std::unique_ptr<ceres::CostFunction> cost;
    std::vector<int> blocks;        // indices into blocks_
    double inv_sigma_mean = 1.0;    // for the loss scale
    bool is_pose = true;            // robust loss applies
  };
  std::vector<ResidualSpec> residuals_;
  std::vector<int> pose_rows_;      // first residual row of each pose block
  int num_residuals_ = 0;
  LossType loss_type_ = LossType::kNone;
  std::vector<std::unique_ptr<ceres::LossFunction>> losses_;  // per residual spec
  // Unmasked problems for Evaluate (without, with the loss), built on first
  // use: building one costs as much as evaluating it.
  mutable std::unique_ptr<ceres::Problem> evaluation_problem_[2];
};

/// The autodiff cost of one reference point for an arm of num_joints joints,
/// with parameter blocks (4, …, 4, 3). Owned by the caller.
ceres::CostFunction* CreateReferencePointCost(int num_joints, const double* joints_rad,
                                              const Eigen::Vector3d& target_mm,
                                              const Eigen::Vector3d& inv_sigma);

}  // namespace armcal
