// The calibration problem: named parameter blocks, one residual triple per
// pose with an analytic Jacobian, and its own Levenberg–Marquardt solver.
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
// The Jacobian of the probe tip is analytic. With M_i, o_i the orientation
// and origin of frame i (frame 0 the base), z and x their axes, and t the tip,
//
//   ∂t/∂theta_i = z_{i-1} × (t − o_{i-1}),  ∂t/∂d_i = z_{i-1},
//   ∂t/∂a_i = x_i,  ∂t/∂alpha_i = x_i × (t − o_i),  ∂t/∂probe = M_N,
//
// and for an instrument frame ∂/∂t = R, ∂/∂δ = −R·[t_base + t]×. The joint
// readings' sines and cosines are computed once, so an evaluation needs no
// trigonometry per pose. Poses are processed in fixed chunks of
// kPosesPerChunk whose results are summed in chunk order: every output is
// identical, bit for bit, for any thread count. Large problems never form
// the m×p Jacobian: the solver accumulates the p×p normal equations
// (O(m·p²)), the analyses a streamed QR (TSQR: each chunk's R, merged in
// order), which is as exact as a QR of the whole Jacobian.
//
// Thread safety: const members may run concurrently; Solve and SetLoss
// modify the problem. Separate CalibrationProblem objects are independent.
//
//   armcal::CalibrationProblem problem(model, data, {});
//   Eigen::MatrixXd jacobian;  Eigen::VectorXd residuals;
//   problem.Evaluate(&jacobian, &residuals, 1);       // columns = counted
//   armcal::SolverSummary summary = problem.Solve(held, {});
#pragma once

#include <ceres/ceres.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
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

/// Robust loss applied per pose to the squared norm s of its whitened residual
/// triple (Ceres applies a block's loss to the block's squared norm):
/// Huber ρ(s) = s for s ≤ a², 2a√s − a² beyond; Cauchy ρ(s) = a²·log(1 + s/a²).
/// Lengths are not robustified.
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
BaseFrame FitBaseFrame(const ArmModel& model, const std::vector<ReferencePoint>& points);

/// The mean FK of each seat's touches (mm, base frame), by seat name.
std::map<std::string, Eigen::Vector3d> MeanSeatPositions(const ArmModel& model,
                                                         const std::vector<SeatTouch>& touches);

/// Levenberg–Marquardt settings of CalibrationProblem::Solve (Ceres's
/// trust-region rules: Jacobi-scaled damping, step-quality update).
struct SolverOptions {
  // Iterations (accepted or rejected steps) at most.
  int max_iterations = 200;
  // Convergence when |Δcost| ≤ function_tolerance·cost on an accepted step,
  // when max |gradient| ≤ gradient_tolerance, or when the step is smaller
  // than parameter_tolerance·(|x| + parameter_tolerance).
  double function_tolerance = 1e-15;
  double gradient_tolerance = 1e-15;
  double parameter_tolerance = 1e-13;
  // Trust-region radius at the start (1/damping of the scaled problem).
  double initial_trust_region_radius = 1e4;
  // Threads of each evaluation; the result does not depend on it.
  int num_threads = 1;
};

struct SolverSummary {
  int iterations = 0;            // steps tried, accepted or not
  int jacobian_evaluations = 0;  // passes over the poses with derivatives
  int residual_evaluations = 0;  // passes without
  // "CONVERGENCE", "NO_CONVERGENCE" (iteration limit) or "FAILURE".
  std::string termination = "NONE";
  std::string message;        // why it stopped, in words
  double initial_cost = 0.0;  // ½ Σ ρ(‖r‖²) (ρ = identity without a loss)
  double final_cost = 0.0;
  double time_s = 0.0;
  bool ok() const { return termination != "FAILURE"; }
};

/// The R factor of the m×p Jacobian (QᵀJ = R, p×p upper triangular; with
/// m < p the missing rows are zero), without forming J.
struct JacobianFactor {
  Eigen::MatrixXd r;
  int num_rows = 0;  // m
};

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

  /// Poses per chunk of an evaluation (the unit of parallel work).
  static constexpr int kPosesPerChunk = 512;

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
  int num_pose_blocks() const { return static_cast<int>(poses_.size()); }

  /// Current values of the counted parameters (internal units; 0 for the
  /// rotation's tangent axes) and whether every block value is finite.
  Eigen::VectorXd CountedValues() const;
  bool AllFinite() const;

  /// The model, seats and frame with the problem's current values.
  ArmModel CurrentModel() const;
  std::map<std::string, Eigen::Vector3d> CurrentSeats() const;
  BaseFrame CurrentFrame() const;
  const Options& options() const { return options_; }

  /// Whitened residuals (m) and their dense Jacobian (m × counted, tangent
  /// space) at the current values. Either output may be null. The dense
  /// Jacobian is for small problems and tests; large ones use Factor().
  void Evaluate(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals, int num_threads) const;

  /// Like Evaluate, with the loss applied (Ceres's corrector: residual and
  /// Jacobian of a pose scaled by √ρ'(‖r‖²); Huber and Cauchy have ρ'' ≤ 0).
  void EvaluateRobust(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals, int num_threads) const;

  /// The R factor of the (loss-corrected when `apply_loss`) Jacobian by
  /// streamed QR: same singular values and RᵀR = JᵀJ as a QR of J.
  JacobianFactor Factor(bool apply_loss, int num_threads) const;

  /// The normal equations of the loss-corrected problem at the current
  /// values, accumulated chunk by chunk without forming J: JᵀJ (p×p, all
  /// counted columns), Jᵀr and the cost. One "Jacobian evaluation".
  void NormalEquations(int num_threads, Eigen::MatrixXd* jtj, Eigen::VectorXd* jtr,
                       double* cost) const;

  /// ½ Σ ρ(‖r_pose‖²) + ½ Σ r_length² at the current values.
  double Cost(int num_threads) const;

  /// Sets the loss of every pose; `scale_mm` is a in millimetres, converted
  /// per pose to whitened units by that pose's mean 1/σ. kNone removes it.
  void SetLoss(LossType type, double scale_mm);
  LossType loss_type() const { return loss_type_; }

  /// Mean over poses of the per-axis mean σ (mm): converts whitened norms to mm.
  double MeanSigmaMm() const;

  /// Norm of each pose's whitened residual triple at the current values, in
  /// the order reference points, then seat touches.
  std::vector<double> PoseResidualNorms(int num_threads = 1) const;

  /// Model − measurement (mm, unweighted) of every pose at the current
  /// values: R·(FK + t) − x, FK − x or FK − c_seat; points, then touches.
  std::vector<Eigen::Vector3d> PoseErrors(int num_threads = 1) const;

  /// Every block value, concatenated (to tell whether the values changed).
  std::vector<double> Values() const;

  /// Levenberg–Marquardt from the current values with held[k] (k over
  /// counted()) constant, on the normal equations accumulated chunk by
  /// chunk; the values are left at the best point found.
  SolverSummary Solve(const std::vector<bool>& held, const SolverOptions& options);

  /// The same problem as a ceres::Problem (one residual block per pose with
  /// the analytic Jacobian, the loss as a ceres::LossFunction, the mask as
  /// SubsetManifold / BaseFrameRotationManifold / constant blocks), for
  /// ceres::Covariance and cross-checks. It refers to this object's memory:
  /// keep it alive.
  std::unique_ptr<ceres::Problem> BuildMaskedProblem(const std::vector<bool>& held) const;

  /// The parameter blocks in canonical order (links, probe, seats, frame).
  std::vector<double*> BlockPointers() const;

  /// Internal: one pose's data, public for the Ceres adapter.
  struct Pose {
    int cos_sin = 0;            // offset into joint_cos_sin_ (2N values)
    int seat = -1;              // seat index for a touch, -1 for a point
    Eigen::Vector3d target;     // measured position (points)
    Eigen::Vector3d inv_sigma;  // whitening
    double loss_scale = 0.0;    // a in whitened units (0: no loss)
  };
  struct Length {
    int from = 0, to = 0;  // seat indices
    double length_mm = 0.0, inv_sigma = 1.0;
  };

 private:
  struct Block {
    std::vector<double> values;
    ParameterKind kind;
  };
  struct Point;  // parameter values prepared for an evaluation
  void AddEntries(const std::vector<std::string>& seat_names);
  int TangentSize(int block) const;
  Point Prepare() const;
  static Eigen::Vector3d PoseError(const Point& point, const Pose& pose, const double* tip);
  // Rows of poses [begin, end) (3 per pose) or of the lengths (begin < 0):
  // residuals into r, Jacobian (counted columns) into j when not null;
  // returns the cost of those rows.
  double EvaluateRows(const Point& point, int begin, int end, bool apply_loss, double* r,
                      Eigen::MatrixXd* j) const;
  int num_chunks() const;
  // One chunk's rows (poses [c·kPosesPerChunk, …), or the lengths last).
  struct ChunkRows {
    int index = 0, first_row = 0;
    const Eigen::VectorXd* residuals = nullptr;
    Eigen::MatrixXd* jacobian = nullptr;  // null unless requested
    double cost = 0.0;
  };
  // Evaluates every chunk on num_threads threads and hands it to `use`
  // (concurrently: `use` writes only chunk-indexed outputs).
  void EvaluateChunks(int num_threads, bool apply_loss, bool with_jacobian,
                      const std::function<void(const ChunkRows&)>& use) const;
  void EvaluateDense(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals, int num_threads,
                     bool apply_loss) const;
  void ApplyStep(const std::vector<int>& free, const Eigen::VectorXd& step);

  ArmModel base_model_;
  Options options_;
  std::vector<std::unique_ptr<Block>> blocks_;  // stable addresses
  int probe_block_ = 0, first_seat_block_ = 0, rotation_block_ = -1, translation_block_ = -1;
  std::vector<std::string> seat_names_;
  std::vector<ParameterEntry> entries_;
  std::vector<int> counted_;
  // column_[block][index]: the counted column of a coordinate, or -1.
  std::vector<std::vector<int>> column_;
  std::vector<Pose> poses_;            // points, then seat touches
  std::vector<double> joint_cos_sin_;  // cos q_1, sin q_1, … per pose
  std::vector<Length> lengths_;
  int num_residuals_ = 0;
  LossType loss_type_ = LossType::kNone;

  friend class PoseCostFunction;
};

}  // namespace armcal
