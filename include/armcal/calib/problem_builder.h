// The calibration problem: named parameter blocks and one autodiff residual
// block per observation.
//
// Blocks: one of four per link {theta_i, d_i, a_i, alpha_i} (rad, mm, mm, rad)
// and the probe {probe_x, probe_y, l} (mm). A reference point contributes the
// three whitened residuals
//
//   r = (FK(q; params) − x) ./ σ,
//
// σ per axis from the file, else CalibrationProblem::Options::default_sigma_mm.
// The registry maps every parameter name to (block, index); the *counted*
// parameters are the 4N+1 of DESIGN.md §1 plus probe_x/probe_y when freed; the
// others are constants that no count, Jacobian or report includes.
//
//   armcal::CalibrationProblem problem(model, data, {});
//   Eigen::MatrixXd jacobian;  Eigen::VectorXd residuals;
//   problem.Evaluate(&jacobian, &residuals, 1);       // columns = counted
//   problem.Solve(held, solver_options, &summary);
//
// Thread safety: Solve and SetCountedValues mutate the problem; const methods
// (Evaluate, CurrentModel) may run concurrently with each other only.
#pragma once

#include <ceres/ceres.h>

#include <Eigen/Core>
#include <array>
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
enum class LossType { kNone, kHuber, kCauchy };
const char* LossTypeName(LossType type);

/// One scalar parameter of the problem.
struct ParameterEntry {
  std::string name;
  ParameterId id;
  ParameterUnit unit = ParameterUnit::kMillimetre;
  int block = 0;  // index into CalibrationProblem::blocks()
  int index = 0;  // position inside the block
  bool counted = true;
};

/// A per-axis weight for one residual triple.
struct Whitening {
  Eigen::Vector3d inv_sigma{1.0, 1.0, 1.0};
};

class CalibrationProblem {
 public:
  struct Options {
    // Make probe_x and probe_y counted parameters (they are constants of the
    // model otherwise).
    bool count_probe_xy = false;
    // σ (mm) of the rows that do not give one in the file.
    double default_sigma_mm = 1.0;
  };

  /// Copies the model's values into the problem's blocks. Only reference
  /// points are used; the caller rejects other observation types.
  CalibrationProblem(const ArmModel& model, const Observations& data,
                     const Options& options);
  ~CalibrationProblem();
  CalibrationProblem(const CalibrationProblem&) = delete;
  CalibrationProblem& operator=(const CalibrationProblem&) = delete;

  /// Every scalar parameter, counted or not, in canonical order.
  const std::vector<ParameterEntry>& entries() const { return entries_; }
  /// Indices into entries() of the counted parameters: the Jacobian columns.
  const std::vector<int>& counted() const { return counted_; }
  /// Index into entries() of `name`, or -1.
  int Find(const std::string& name) const;

  int num_residuals() const { return 3 * static_cast<int>(targets_.size()); }
  int num_counted() const { return static_cast<int>(counted_.size()); }

  /// Current values of the counted parameters (internal units) and back.
  Eigen::VectorXd CountedValues() const;
  void SetCountedValues(const Eigen::VectorXd& values);

  /// The model with the problem's current values.
  ArmModel CurrentModel() const;

  /// Whitened residuals and their Jacobian w.r.t. the counted parameters (in
  /// counted() order) at the current values, via ceres::Problem::Evaluate
  /// with an explicit block order. Either output may be null.
  void Evaluate(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals,
                int num_threads) const;

  /// Solves with held[k] (k over counted()) held constant: a SubsetManifold
  /// per partly held block, SetParameterBlockConstant for whole blocks.
  void Solve(const std::vector<bool>& held,
             const ceres::Solver::Options& solver_options,
             ceres::Solver::Summary* summary);

  /// Sets the loss of every pose; `scale_mm` is a in millimetres, converted
  /// per pose to whitened units by that pose's mean 1/σ. kNone removes it.
  void SetLoss(LossType type, double scale_mm);
  LossType loss_type() const { return loss_type_; }

  /// Mean over poses of the per-axis mean σ (mm): converts whitened norms to mm.
  double MeanSigmaMm() const;

  /// Norm of each pose's whitened residual triple at the current values.
  std::vector<double> PoseResidualNorms() const;

  /// Like Evaluate, with the loss applied to residuals and Jacobian (Ceres's
  /// corrected, down-weighted values).
  void EvaluateRobust(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals,
                      int num_threads) const;

  /// A ceres::Problem over this problem's values with that mask applied (for
  /// ceres::Covariance). It refers to this object's memory: keep it alive.
  std::unique_ptr<ceres::Problem> BuildMaskedProblem(const std::vector<bool>& held) const;

  /// The parameter blocks in canonical order (links, then probe).
  std::vector<double*> BlockPointers() const;

 private:
  void AddEntries(const Options& options);
  std::unique_ptr<ceres::Problem> BuildProblem(bool with_loss = true) const;
  void EvaluateImpl(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals, int num_threads,
                    bool apply_loss) const;

  ArmModel base_model_;
  std::vector<std::array<double, 4>> links_;
  std::array<double, 3> probe_{};
  std::vector<ParameterEntry> entries_;
  std::vector<int> counted_;
  std::vector<std::array<double, kMaxJoints>> joints_;
  std::vector<Eigen::Vector3d> targets_;
  std::vector<Whitening> whitening_;
  std::vector<std::unique_ptr<ceres::CostFunction>> costs_;
  LossType loss_type_ = LossType::kNone;
  std::vector<std::unique_ptr<ceres::LossFunction>> losses_;  // one per pose
};

/// The autodiff cost of one reference point for an arm of num_joints joints,
/// with parameter blocks (4, …, 4, 3). Owned by the caller.
ceres::CostFunction* CreateReferencePointCost(int num_joints,
                                              const double* joints_rad,
                                              const Eigen::Vector3d& target_mm,
                                              const Eigen::Vector3d& inv_sigma);

}  // namespace armcal
