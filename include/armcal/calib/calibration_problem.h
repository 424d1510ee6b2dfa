// The calibration as a ceres::Problem: named parameter blocks, one autodiff
// residual block per observation (src/calib/cost_functions.h), the mask as
// manifolds and constant blocks.
//
// Blocks: one of four per link {theta_i, d_i, a_i, alpha_i} (rad, mm, mm,
// rad), of five {…, beta_i} when the model has beta on some link (a link
// without it holds 0 there, constant; forward_kinematics.h); the probe {probe_x, probe_y, l} (mm);
// one of three per seat {seat_<id>_x, _y, _z} (mm, arm base frame); with an instrument frame, its
// rotation (unit quaternion on BaseFrameRotationManifold; tangent
// {base_rx, base_ry, base_rz}, rad) and translation {base_tx, base_ty,
// base_tz} (mm, base frame): p_instrument = R·(p_base + t).
//
// Residual blocks, each whitened by its σ (from the file, else
// Options::default_sigma_mm), in this order: the reference points, the seat
// touches (3 residuals each), the lengths (1 each). A robust loss, when set,
// is applied to each pose's block (ceres::HuberLoss / ceres::CauchyLoss on
// the block's squared norm); lengths are never robustified. Priors, when
// given, are residual blocks of their own: ceres::Solve minimises the data
// and the prior together, the analyses (Evaluate, Factor) see the data only.
//
// The registry maps every parameter name to (block, index); for the rotation
// the index is the tangent axis. The *counted* parameters are the 4N+1 of
// DESIGN.md §1 (and beta_i where given), probe_x/probe_y when freed, the
// seats and the frame. Every
// Jacobian this class returns has the counted parameters as columns, in
// counted() order (tangent space for the rotation).
//
// The mask: a held parameter is a constant coordinate of its block
// (ceres::SubsetManifold, or BaseFrameRotationManifold without that axis), a
// block with every coordinate held is constant (SetParameterBlockConstant).
// The problem rests with nothing held (only probe_x/probe_y when they are not
// counted); Solve and ScopedMask apply a mask for their duration.
//
//   armcal::CalibrationProblem problem(model, data, {});
//   armcal::JacobianFactor r = problem.Factor(/*apply_loss=*/false, 2);   // analyses
//   ceres::Solver::Summary summary = problem.Solve(held, solver_options);
//
// Thread safety: one thread at a time (Ceres's own threads work inside
// Evaluate, Factor and Solve). Separate problems are independent.
#pragma once

#include <ceres/ceres.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "armcal/data/observations.h"
#include "armcal/kinematics/arm_model.h"
#include "armcal/kinematics/parameters.h"

namespace armcal {

enum class ParameterUnit { kMillimetre, kRadian };

/// The robust loss of each pose: Huber ρ(s) = s for s ≤ a², 2a√s − a²
/// beyond; Cauchy ρ(s) = a²·log(1 + s/a²), s the squared norm of the pose's
/// whitened residuals (ceres::HuberLoss, ceres::CauchyLoss).
enum class LossType { kNone, kHuber, kCauchy };
const char* LossTypeName(LossType type);

/// One scalar parameter of the problem.
struct ParameterEntry {
  std::string name;
  ParameterId id;  // kSeat / kFrame* for non-arm parameters
  ParameterUnit unit = ParameterUnit::kMillimetre;
  int block = 0;  // index into the problem's blocks
  int index = 0;  // position inside the block (tangent axis for the rotation)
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
/// This and MeanSeatPositions throw std::invalid_argument for a pose whose
/// joint readings are not of the model's count.
BaseFrame FitBaseFrame(const ArmModel& model, const std::vector<ReferencePoint>& points);

/// The mean FK of each seat's touches (mm, base frame), by seat name.
std::map<std::string, Eigen::Vector3d> MeanSeatPositions(const ArmModel& model,
                                                         const std::vector<SeatTouch>& touches);

/// Consecutive residual blocks [first, first + count) of one kind (poses of
/// three rows, lengths of one) whose Jacobian rows depend on the same
/// counted columns: the points, a seat's touches. `rows` views Ceres's
/// storage, valid during CalibrationProblem::VisitJacobianRows's call.
struct JacobianRun {
  using RowMajorMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  size_t first = 0, count = 0;
  const std::vector<int>& columns;        // counted columns, in order
  Eigen::Map<const RowMajorMatrix> rows;  // rows × columns, the blocks' rows in order
};

/// The R factor of the m×p Jacobian (QᵀJ = R, p×p upper triangular; with
/// m < p the missing rows are zero): the same singular values, column norms
/// and RᵀR = JᵀJ as J, without keeping J.
struct JacobianFactor {
  Eigen::MatrixXd r;
  int num_rows = 0;    // m
  bool finite = true;  // false when a residual or derivative was not finite
};

/// A prior on some counted parameters (maximum a posteriori): each pulled
/// towards its center with weight 1/σ by a residual (x − center)/σ.
struct ParameterPriors {
  std::map<std::string, double> sigma;   // by parameter name (internal units, > 0)
  std::map<std::string, double> center;  // of the linear ones (every name but base_r*)
  Eigen::Quaterniond rotation_center = Eigen::Quaterniond::Identity();  // for base_r*
  bool empty() const { return sigma.empty(); }
};

class CalibrationProblem {
 public:
  struct Options {
    // Make probe_x and probe_y counted parameters (they are constants of the
    // model otherwise).
    bool count_probe_xy = false;
    // σ (mm) of the rows that do not give one in the file; of the seat
    // touches, default_seat_touch_sigma_mm when > 0.
    double default_sigma_mm = 1.0;
    double default_seat_touch_sigma_mm = 0.0;
    // Reference points are in an instrument frame whose transform is
    // estimated (base_*), starting from `initial_frame`.
    bool estimate_base_frame = false;
    BaseFrame initial_frame;
    // Starting seat positions; seats not listed start at their mean FK.
    std::map<std::string, Eigen::Vector3d> initial_seats;
    // Give every pose a ceres::LossFunctionWrapper, so that SetLoss can set
    // and change its loss later (Ceres cannot add one to an existing block).
    bool robust_loss = false;
    // Priors (see SetPriors), added at construction.
    ParameterPriors priors;
  };

  /// Residual blocks per ceres::Problem::Evaluate call of Factor(): memory
  /// stays flat however many poses there are (about 18 MB at most). Large,
  /// because each call also walks every block of the problem.
  static constexpr int kResidualBlocksPerChunk = 8192;

  /// Copies the model's values into the problem's blocks. Throws
  /// std::invalid_argument for a pose without model.num_joints() readings or
  /// a length naming a seat that no touch has (ValidateObservations checks
  /// these and the values).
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
  int num_poses() const { return static_cast<int>(poses_.size()); }

  /// The model, seats and frame with the problem's current values.
  ArmModel CurrentModel() const;
  std::map<std::string, Eigen::Vector3d> CurrentSeats() const;
  BaseFrame CurrentFrame() const;
  /// Every block value, concatenated (to tell whether the values changed).
  std::vector<double> Values() const;
  /// Sets every block value from what Values() returned (to go back to
  /// them); throws std::invalid_argument for another count.
  void SetValues(const std::vector<double>& values);
  bool AllFinite() const;
  const Options& options() const { return options_; }

  /// The parameter blocks in canonical order (links, probe, seats, frame):
  /// the order of every Evaluate call.
  const std::vector<double*>& BlockPointers() const { return block_pointers_; }
  /// The problem itself, for ceres::Covariance and cross-checks.
  ceres::Problem& ceres_problem() { return *problem_; }

  /// Evaluate, Factor, VisitJacobianRows and Cost throw
  /// std::invalid_argument for num_threads below 1 (Ceres would abort).
  ///
  /// Whitened residuals (m) and their Jacobian (m × counted) at the current
  /// values by ceres::Problem::Evaluate, with or without the loss (Ceres's
  /// corrected residuals and Jacobian). Either output may be null. The dense
  /// Jacobian is for small problems and tests; analyses use Factor().
  void Evaluate(bool apply_loss, int num_threads, Eigen::MatrixXd* jacobian,
                Eigen::VectorXd* residuals) const;

  /// The R factor of the (loss-corrected when `apply_loss`) Jacobian:
  /// kResidualBlocksPerChunk residual blocks per ceres::Problem::Evaluate,
  /// their rows merged into R a thousand at a time by Householder QR
  /// (Eigen), in order: the same R, up to rounding, as a QR of the whole J,
  /// and the same bits for every thread count. `enough`, when given, sees
  /// first, on problems of more than one chunk and without `visit`, the R
  /// of a chunk's worth of poses spread evenly over all of them (every k-th)
  /// with every length, then the R of the rows so far after each chunk:
  /// true stops there (num_rows counts the rows merged). `visit`, when given, sees the rows
  /// merged, run by run as VisitJacobianRows gives them (loss-corrected
  /// with `apply_loss`), so that a caller who needs J as well as R
  /// evaluates it once.
  JacobianFactor Factor(bool apply_loss, int num_threads,
                        const std::function<bool(const JacobianFactor&)>& enough = {},
                        const std::function<void(const JacobianRun&)>& visit = {}) const;

  /// The Jacobian rows (without the loss) of every residual block at the
  /// current values, in Evaluate's order, run by run (JacobianRun),
  /// kResidualBlocksPerChunk blocks per ceres::Problem::Evaluate so that
  /// memory stays flat. False, after the finite chunks, when a value was
  /// not finite.
  bool VisitJacobianRows(int num_threads,
                         const std::function<void(const JacobianRun&)>& visit) const;

  /// ½ Σ ρ(‖r_pose‖²) + ½ Σ r_length² + ½ Σ r_prior², the solver's
  /// objective, at the current values.
  double Cost(int num_threads) const;

  /// From whitened residuals without the loss (Evaluate's, in its order):
  /// the norm of each pose's residuals, and each pose's model − measurement
  /// (mm, unweighted: R·(FK + t) − x, FK − x or FK − c_seat); points first,
  /// then seat touches. Throw std::invalid_argument for residuals of
  /// another count than num_residuals().
  std::vector<double> PoseResidualNorms(const Eigen::VectorXd& residuals) const;
  std::vector<Eigen::Vector3d> PoseErrors(const Eigen::VectorXd& residuals) const;

  /// Sets the loss of every pose (Options::robust_loss must be set, else
  /// std::logic_error); `scale_mm` is a in millimetres (finite, ≥ 0, else
  /// std::invalid_argument), converted per pose to whitened units by that
  /// pose's mean 1/σ. kNone removes it.
  void SetLoss(LossType type, double scale_mm);
  /// The same with a in units of each pose's own σ (a whitened norm, alike
  /// for every pose): the scale a spread of whitened residuals gives.
  void SetLossInSigmas(LossType type, double scale);
  LossType loss_type() const { return loss_type_; }
  /// ρ(s), ρ′(s), ρ″(s) of pose k's loss at s, the squared norm of its
  /// whitened residuals ({s, 1, 0} without a loss).
  Eigen::Vector3d PoseLoss(size_t k, double s) const;

  /// Mean over poses of the per-axis mean σ (mm): converts whitened norms to
  /// mm; over poses [first, first + count) of the poses' order (points, then
  /// seat touches) when given.
  double MeanSigmaMm(size_t first = 0, size_t count = SIZE_MAX) const;

  /// Adds the priors: one residual block per parameter block with a prior,
  /// w ⊙ (x − center) over the block's coordinates (w = 1/σ, 0 where there
  /// is none; for the rotation, w ⊙ Log(center⁻¹ ⊗ q) on the base axes).
  /// Names the problem does not have are left out. At most once (else
  /// std::logic_error); σ must be finite and > 0, the centres finite (else
  /// std::invalid_argument).
  void SetPriors(const ParameterPriors& priors);

  /// Multiplies every prior residual by `scale` (1 at construction): the
  /// prior's weight relative to the data, ŝ when the data's σ is the
  /// variance factor ŝ² times the stated one (docs/CALIBRATION.md).
  void SetPriorScale(double scale) { prior_scale_ = scale; }
  double prior_scale() const { return prior_scale_; }
  bool has_priors() const { return !prior_blocks_.empty(); }

  /// The prior residuals' Jacobian (counted columns; rows of the blocks with
  /// priors, zero rows where a coordinate has none) at the current values,
  /// with the current scale. Empty without priors.
  Eigen::MatrixXd PriorJacobian() const;

  /// ceres::Solve from the current values with held[k] (k over counted())
  /// constant; the values are left at the solution. Options on which Ceres
  /// 2.1 would abort (CalibrationOptions::solver) are refused as ceres::Solve
  /// refuses invalid ones: termination FAILURE and the reason in message.
  /// Throws std::invalid_argument for `held` of another size.
  ceres::Solver::Summary Solve(const std::vector<bool>& held,
                               const ceres::Solver::Options& options);

  /// Applies the mask held[k] (k over counted()) to the blocks while alive,
  /// and the resting mask again when destroyed. Throws
  /// std::invalid_argument for `held` of another size.
  class ScopedMask {
   public:
    ScopedMask(CalibrationProblem* problem, const std::vector<bool>& held);
    ~ScopedMask();
    ScopedMask(const ScopedMask&) = delete;
    ScopedMask& operator=(const ScopedMask&) = delete;

   private:
    CalibrationProblem* problem_;
  };

 private:
  struct Pose {
    Eigen::Vector3d inv_sigma;
    ceres::LossFunctionWrapper* loss = nullptr;  // in loss_functions_
  };
  // Each pose's loss of `type` with a = pose_scale(pose), whitened; for
  // SetLoss and SetLossInSigmas (`function`), which check `scale` (in `unit`).
  void SetPoseLosses(LossType type, double scale, const char* function, const char* unit,
                     const std::function<double(const Pose&)>& pose_scale);
  void AddBlocks(const ArmModel& model, const Observations& data);
  void AddEntries();
  void AddResidualBlocks(const Observations& data);

  int TangentSize(int block) const;
  void ApplyMask(const std::vector<bool>& held);
  // ceres::Problem::Evaluate of residual blocks [begin, end): residuals, and
  // the Jacobian (Ceres's columns) when `jacobian` is given. False when a
  // value was not finite (Ceres then leaves the outputs unset).
  bool EvaluateRange(size_t begin, size_t end, bool apply_loss, int num_threads,
                     std::vector<double>* residuals, ceres::CRSMatrix* jacobian) const;
  // The same for the residual blocks `blocks`, in their order.
  bool EvaluateBlocks(std::vector<ceres::ResidualBlockId> blocks, bool apply_loss, int num_threads,
                      std::vector<double>* residuals, ceres::CRSMatrix* jacobian) const;
  // The runs of the blocks [begin, end), whose Jacobian is `jacobian`.
  void VisitRuns(const ceres::CRSMatrix& jacobian, size_t begin, size_t end,
                 const std::function<void(const JacobianRun&)>& visit) const;
  // Rows [first, first + count) of `jacobian` with counted() columns, dense.
  void CopyRows(const ceres::CRSMatrix& jacobian, int first, int count,
                Eigen::Ref<Eigen::MatrixXd> rows) const;

  ArmModel base_model_;
  Options options_;
  std::vector<std::vector<double>> blocks_;  // values; each block's storage never moves
  std::vector<double*> block_pointers_;
  int probe_block_ = 0, first_seat_block_ = 0, rotation_block_ = -1, translation_block_ = -1;
  std::vector<std::string> seat_names_;
  std::vector<ParameterEntry> entries_;
  std::vector<int> counted_;
  // column_[block][index]: the counted column of a block coordinate, or -1.
  std::vector<std::vector<int>> column_;
  // The counted column of each of Ceres's Jacobian columns at rest (the
  // tangent coordinates of the blocks in order; l comes before probe_x/y
  // in counted() order).
  std::vector<int> counted_column_;
  std::vector<Pose> poses_;                              // points, then seat touches
  std::vector<ceres::ResidualBlockId> residual_blocks_;  // poses, then lengths
  std::vector<ceres::ResidualBlockId> prior_blocks_;     // not in residual_blocks_
  double prior_scale_ = 1.0;                             // read by the prior cost functions
  int num_residuals_ = 0;
  LossType loss_type_ = LossType::kNone;
  // What the problem refers to and does not own; declared before problem_,
  // so destroyed after it. manifolds_ are the current mask's.
  std::vector<std::unique_ptr<ceres::CostFunction>> cost_functions_;
  std::vector<std::unique_ptr<ceres::LossFunctionWrapper>> loss_functions_;
  std::vector<std::unique_ptr<ceres::Manifold>> manifolds_;
  std::unique_ptr<ceres::Problem> problem_;
};

}  // namespace armcal
