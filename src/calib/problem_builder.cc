#include "armcal/calib/problem_builder.h"

#include <ceres/rotation.h>

#include <Eigen/SVD>
#include <tuple>
#include <type_traits>
#include <utility>

#include "armcal/calib/frame_manifold.h"
#include "cost_functions.h"
#include "armcal/kinematics/forward_kinematics.h"

namespace armcal {
namespace {

using internal::ForJoints;
using internal::LengthCost;
using internal::ReferencePointCost;
using internal::Wrap;

Eigen::Vector3d InverseSigma(const Eigen::Vector3d& sigma, bool has_sigma, double fallback) {
  if (has_sigma) return sigma.cwiseInverse();
  return Eigen::Vector3d::Constant(1.0 / fallback);
}

}  // namespace

ceres::CostFunction* CreateReferencePointCost(int n, const double* q,
                                              const Eigen::Vector3d& target,
                                              const Eigen::Vector3d& inv_sigma) {
  return ForJoints(n, [&](auto N) {
    return Wrap(new ReferencePointCost<N()>(q, target, inv_sigma), std::make_index_sequence<N()>());
  });
}

const char* LossTypeName(LossType type) {
  switch (type) {
    case LossType::kNone: return "none";
    case LossType::kHuber: return "huber";
    case LossType::kCauchy: return "cauchy";
  }
  return "?";
}

BaseFrame FitBaseFrame(const ArmModel& model, const std::vector<ReferencePoint>& points) {
  BaseFrame frame;
  if (points.empty()) return frame;
  Eigen::Vector3d mean_p = Eigen::Vector3d::Zero(), mean_x = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3d> p(points.size());
  for (size_t k = 0; k < points.size(); ++k) {
    p[k] = ProbePosition(model, points[k].joints_rad.data());
    mean_p += p[k];
    mean_x += points[k].position_mm;
  }
  mean_p /= points.size();
  mean_x /= points.size();
  Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
  for (size_t k = 0; k < points.size(); ++k) {
    h += (p[k] - mean_p) * (points[k].position_mm - mean_x).transpose();
  }
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(h, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0 ? -1.0 : 1.0;
  const Eigen::Matrix3d r = svd.matrixV() * d * svd.matrixU().transpose();
  frame.rotation = Eigen::Quaterniond(r).normalized();
  // x = R p + T  →  T = mean_x − R mean_p, and t = Rᵀ T in the base frame.
  frame.translation = r.transpose() * (mean_x - r * mean_p);
  return frame;
}

std::map<std::string, Eigen::Vector3d> MeanSeatPositions(const ArmModel& model,
                                                         const std::vector<SeatTouch>& touches) {
  std::map<std::string, Eigen::Vector3d> sum;
  std::map<std::string, int> count;
  for (const SeatTouch& t : touches) {
    auto [it, inserted] = sum.emplace(t.seat, Eigen::Vector3d::Zero());
    it->second += ProbePosition(model, t.joints_rad.data());
    ++count[t.seat];
  }
  for (auto& [name, s] : sum) s /= count[name];
  return sum;
}

CalibrationProblem::CalibrationProblem(const ArmModel& model, const Observations& data,
                                       const Options& options)
    : base_model_(model), options_(options) {
  base_model_.covariance.reset();
  const int n = model.num_joints();
  for (const DhLink& link : model.links) {
    blocks_.push_back(std::make_unique<Block>(
        Block{{link.theta, link.d, link.a, link.alpha}, ParameterKind::kTheta}));
  }
  probe_block_ = n;
  blocks_.push_back(std::make_unique<Block>(
      Block{{model.probe.x, model.probe.y, model.probe.l}, ParameterKind::kProbeL}));
  // Seats in order of first appearance.
  first_seat_block_ = static_cast<int>(blocks_.size());
  std::map<std::string, int> seat_block;
  const auto means = MeanSeatPositions(model, data.seat_touches);
  for (const SeatTouch& t : data.seat_touches) {
    if (seat_block.count(t.seat)) continue;
    seat_block[t.seat] = static_cast<int>(blocks_.size());
    seat_names_.push_back(t.seat);
    const auto given = options.initial_seats.find(t.seat);
    const Eigen::Vector3d c = given != options.initial_seats.end() ? given->second : means.at(t.seat);
    blocks_.push_back(std::make_unique<Block>(Block{{c[0], c[1], c[2]}, ParameterKind::kSeat}));
  }
  if (options.estimate_base_frame) {
    const Eigen::Quaterniond& q = options.initial_frame.rotation;
    const Eigen::Vector3d& t = options.initial_frame.translation;
    rotation_block_ = static_cast<int>(blocks_.size());
    blocks_.push_back(std::make_unique<Block>(
        Block{{q.w(), q.x(), q.y(), q.z()}, ParameterKind::kFrameRotation}));
    translation_block_ = static_cast<int>(blocks_.size());
    blocks_.push_back(
        std::make_unique<Block>(Block{{t[0], t[1], t[2]}, ParameterKind::kFrameTranslation}));
  }
  AddEntries(seat_names_);

  std::vector<int> arm_blocks;
  for (int b = 0; b <= n; ++b) arm_blocks.push_back(b);
  // A pose contributes three whitened residuals; its row and mean weight are
  // kept for the per-pose norms and the loss scale.
  auto add_pose = [this](ResidualSpec spec, const Eigen::Vector3d& w) {
    spec.inv_sigma_mean = w.mean();
    pose_rows_.push_back(num_residuals_);
    num_residuals_ += 3;
    residuals_.push_back(std::move(spec));
  };
  for (const ReferencePoint& point : data.points) {
    ResidualSpec spec;
    const Eigen::Vector3d w = InverseSigma(point.sigma_mm, point.has_sigma, options.default_sigma_mm);
    const double* q = point.joints_rad.data();
    spec.blocks = arm_blocks;
    if (options.estimate_base_frame) {
      spec.cost.reset(internal::CreateFramedReferencePointCost(n, q, point.position_mm, w));
      spec.blocks.push_back(rotation_block_);
      spec.blocks.push_back(translation_block_);
    } else {
      spec.cost.reset(CreateReferencePointCost(n, q, point.position_mm, w));
    }
    add_pose(std::move(spec), w);
  }
  for (const SeatTouch& touch : data.seat_touches) {
    ResidualSpec spec;
    const Eigen::Vector3d w = InverseSigma(touch.sigma_mm, touch.has_sigma, options.default_sigma_mm);
    const double* q = touch.joints_rad.data();
    spec.cost.reset(internal::CreateSeatTouchCost(n, q, w));
    spec.blocks = arm_blocks;
    spec.blocks.push_back(seat_block.at(touch.seat));
    add_pose(std::move(spec), w);
  }
  for (const ArtifactLength& length : data.lengths) {
    ResidualSpec spec;
    spec.cost.reset(new ceres::AutoDiffCostFunction<LengthCost, 1, 3, 3>(
        new LengthCost(length.length_mm, length.sigma_mm)));
    spec.blocks = {seat_block.at(length.from), seat_block.at(length.to)};
    spec.is_pose = false;
    num_residuals_ += 1;
    residuals_.push_back(std::move(spec));
  }
}

CalibrationProblem::~CalibrationProblem() = default;

void CalibrationProblem::AddEntries(const std::vector<std::string>& seat_names) {
  const int n = base_model_.num_joints();
  auto add = [this](ParameterEntry e) {
    if (e.counted) counted_.push_back(static_cast<int>(entries_.size()));
    entries_.push_back(std::move(e));
  };
  for (const ParameterId& id : KinematicParameters(n, true)) {
    ParameterEntry e;
    e.id = id;
    e.name = ParameterName(id);
    e.unit = IsAngle(id.kind) ? ParameterUnit::kRadian : ParameterUnit::kMillimetre;
    switch (id.kind) {
      case ParameterKind::kTheta: e.block = id.joint - 1; e.index = 0; break;
      case ParameterKind::kD: e.block = id.joint - 1; e.index = 1; break;
      case ParameterKind::kA: e.block = id.joint - 1; e.index = 2; break;
      case ParameterKind::kAlpha: e.block = id.joint - 1; e.index = 3; break;
      case ParameterKind::kProbeX: e.block = n; e.index = 0; break;
      case ParameterKind::kProbeY: e.block = n; e.index = 1; break;
      default: e.block = n; e.index = 2; break;  // l
    }
    const bool xy = id.kind == ParameterKind::kProbeX || id.kind == ParameterKind::kProbeY;
    e.counted = !xy || options_.count_probe_xy;
    add(e);
  }
  for (size_t s = 0; s < seat_names.size(); ++s) {
    const char* axis[3] = {"x", "y", "z"};
    for (int k = 0; k < 3; ++k) {
      ParameterEntry e;
      e.id = {ParameterKind::kSeat, static_cast<int>(s)};
      e.name = "seat_" + seat_names[s] + "_" + axis[k];
      e.block = first_seat_block_ + static_cast<int>(s);
      e.index = k;
      add(e);
    }
  }
  if (rotation_block_ >= 0) {
    for (int k = 0; k < 3; ++k) {
      ParameterEntry e;
      e.id = {ParameterKind::kFrameRotation, k};
      e.name = std::string("base_r") + "xyz"[k];
      e.unit = ParameterUnit::kRadian;
      e.block = rotation_block_;
      e.index = k;
      add(e);
    }
    for (int k = 0; k < 3; ++k) {
      ParameterEntry e;
      e.id = {ParameterKind::kFrameTranslation, k};
      e.name = std::string("base_t") + "xyz"[k];
      e.block = translation_block_;
      e.index = k;
      add(e);
    }
  }
}

int CalibrationProblem::Find(const std::string& name) const {
  for (size_t i = 0; i < entries_.size(); ++i) {
    if (entries_[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

std::vector<double*> CalibrationProblem::BlockPointers() const {
  std::vector<double*> pointers;
  for (const auto& b : blocks_) pointers.push_back(b->values.data());
  return pointers;
}

int CalibrationProblem::TangentSize(int block) const {
  return block == rotation_block_ ? 3 : static_cast<int>(blocks_[block]->values.size());
}

Eigen::VectorXd CalibrationProblem::CountedValues() const {
  Eigen::VectorXd values(counted_.size());
  for (size_t k = 0; k < counted_.size(); ++k) {
    const ParameterEntry& e = entries_[counted_[k]];
    values[k] = e.block == rotation_block_ ? 0.0 : blocks_[e.block]->values[e.index];
  }
  return values;
}

bool CalibrationProblem::AllFinite() const {
  for (const auto& b : blocks_) {
    for (double v : b->values) {
      if (!std::isfinite(v)) return false;
    }
  }
  return true;
}

ArmModel CalibrationProblem::CurrentModel() const {
  ArmModel model = base_model_;
  for (int i = 0; i < model.num_joints(); ++i) {
    const std::vector<double>& v = blocks_[i]->values;
    model.links[i] = {v[0], v[1], v[2], v[3]};
  }
  const std::vector<double>& probe = blocks_[probe_block_]->values;
  model.probe = {probe[0], probe[1], probe[2]};
  return model;
}

std::map<std::string, Eigen::Vector3d> CalibrationProblem::CurrentSeats() const {
  std::map<std::string, Eigen::Vector3d> seats;
  for (size_t s = 0; s < seat_names_.size(); ++s) {
    const std::vector<double>& v = blocks_[first_seat_block_ + s]->values;
    seats[seat_names_[s]] = {v[0], v[1], v[2]};
  }
  return seats;
}

BaseFrame CalibrationProblem::CurrentFrame() const {
  BaseFrame frame;
  if (rotation_block_ < 0) return frame;
  const std::vector<double>& q = blocks_[rotation_block_]->values;
  const std::vector<double>& t = blocks_[translation_block_]->values;
  frame.rotation = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized();
  frame.translation = {t[0], t[1], t[2]};
  return frame;
}

void CalibrationProblem::SetLoss(LossType type, double scale_mm) {
  loss_type_ = type;
  evaluation_problem_[0].reset();
  evaluation_problem_[1].reset();
  losses_.clear();
  if (type == LossType::kNone) return;
  for (const ResidualSpec& spec : residuals_) {
    if (!spec.is_pose) {
      losses_.emplace_back(nullptr);
      continue;
    }
    const double a = scale_mm * spec.inv_sigma_mean;
    if (type == LossType::kHuber) losses_.emplace_back(new ceres::HuberLoss(a));
    else losses_.emplace_back(new ceres::CauchyLoss(a));
  }
}

double CalibrationProblem::MeanSigmaMm() const {
  double sum = 0.0;
  int count = 0;
  for (const ResidualSpec& spec : residuals_) {
    if (!spec.is_pose) continue;
    sum += 1.0 / spec.inv_sigma_mean;
    ++count;
  }
  return count ? sum / count : 1.0;
}

std::vector<double> CalibrationProblem::PoseResidualNorms() const {
  Eigen::VectorXd r;
  Evaluate(nullptr, &r, 1);
  std::vector<double> norms(pose_rows_.size());
  for (size_t k = 0; k < norms.size(); ++k) norms[k] = r.segment<3>(pose_rows_[k]).norm();
  return norms;
}

std::unique_ptr<ceres::Problem> CalibrationProblem::BuildProblem(
    bool with_loss, const std::vector<bool>* held) const {
  ceres::Problem::Options problem_options;
  problem_options.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  auto problem = std::make_unique<ceres::Problem>(problem_options);
  const std::vector<double*> pointers = BlockPointers();
  // Which coordinates of each block are constant.
  std::vector<std::vector<bool>> constant(blocks_.size());
  for (size_t b = 0; b < blocks_.size(); ++b) constant[b].assign(TangentSize(b), false);
  for (const ParameterEntry& e : entries_) {
    if (!e.counted) constant[e.block][e.index] = true;
  }
  if (held) {
    for (size_t k = 0; k < counted_.size(); ++k) {
      if ((*held)[k]) {
        const ParameterEntry& e = entries_[counted_[k]];
        constant[e.block][e.index] = true;
      }
    }
  }
  for (size_t b = 0; b < blocks_.size(); ++b) {
    const int size = static_cast<int>(blocks_[b]->values.size());
    problem->AddParameterBlock(pointers[b], size);
    std::vector<int> fixed;
    for (int i = 0; i < TangentSize(b); ++i) {
      if (constant[b][i]) fixed.push_back(i);
    }
    if (static_cast<int>(b) == rotation_block_) {
      if (fixed.size() == 3) {
        problem->SetParameterBlockConstant(pointers[b]);
      } else {
        problem->SetManifold(pointers[b], new BaseFrameRotationManifold(
                                              {!constant[b][0], !constant[b][1], !constant[b][2]}));
      }
    } else if (static_cast<int>(fixed.size()) == size) {
      if (held) problem->SetParameterBlockConstant(pointers[b]);
      else problem->SetManifold(pointers[b], new ceres::SubsetManifold(size, fixed));
    } else if (!fixed.empty()) {
      problem->SetManifold(pointers[b], new ceres::SubsetManifold(size, fixed));
    }
  }
  for (size_t k = 0; k < residuals_.size(); ++k) {
    std::vector<double*> blocks;
    for (int b : residuals_[k].blocks) blocks.push_back(pointers[b]);
    ceres::LossFunction* loss = with_loss && !losses_.empty() ? losses_[k].get() : nullptr;
    problem->AddResidualBlock(residuals_[k].cost.get(), loss, blocks);
  }
  return problem;
}

void CalibrationProblem::Evaluate(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals,
                                  int num_threads) const {
  EvaluateImpl(jacobian, residuals, num_threads, false);
}

void CalibrationProblem::EvaluateRobust(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals,
                                        int num_threads) const {
  EvaluateImpl(jacobian, residuals, num_threads, true);
}

void CalibrationProblem::EvaluateImpl(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals,
                                      int num_threads, bool apply_loss) const {
  // Uncounted coordinates (probe_x/y unless freed) are constant: the
  // Jacobian has one tangent column per counted parameter.
  std::unique_ptr<ceres::Problem>& problem = evaluation_problem_[apply_loss ? 1 : 0];
  if (!problem) problem = BuildProblem(apply_loss, nullptr);
  ceres::Problem::EvaluateOptions options;
  options.parameter_blocks = BlockPointers();
  options.apply_loss_function = apply_loss;
  options.num_threads = num_threads;
  ceres::CRSMatrix crs;
  std::vector<double> r;
  double cost = 0.0;
  problem->Evaluate(options, &cost, residuals ? &r : nullptr, nullptr, jacobian ? &crs : nullptr);
  if (residuals) *residuals = Eigen::Map<Eigen::VectorXd>(r.data(), r.size());
  if (!jacobian) return;
  // Tangent column of each (block, tangent index) of the counted parameters,
  // in the order Ceres lays them out: block by block, free coordinates only.
  std::vector<std::vector<int>> column_of(blocks_.size());
  std::vector<std::vector<bool>> counted_coordinate(blocks_.size());
  for (size_t b = 0; b < blocks_.size(); ++b) counted_coordinate[b].assign(TangentSize(b), false);
  for (int k : counted_) counted_coordinate[entries_[k].block][entries_[k].index] = true;
  std::map<std::pair<int, int>, int> counted_column;  // (block, index) → column
  for (size_t k = 0; k < counted_.size(); ++k) {
    counted_column[{entries_[counted_[k]].block, entries_[counted_[k]].index}] = static_cast<int>(k);
  }
  std::vector<int> full_column;  // Ceres column → counted column
  for (size_t b = 0; b < blocks_.size(); ++b) {
    for (int i = 0; i < TangentSize(b); ++i) {
      if (counted_coordinate[b][i]) full_column.push_back(counted_column.at({static_cast<int>(b), i}));
    }
  }
  jacobian->setZero(crs.num_rows, counted_.size());
  for (int row = 0; row < crs.num_rows; ++row) {
    for (int i = crs.rows[row]; i < crs.rows[row + 1]; ++i) {
      const int col = full_column[crs.cols[i]];
      if (col >= 0) (*jacobian)(row, col) = crs.values[i];
    }
  }
}

void CalibrationProblem::Solve(const std::vector<bool>& held,
                               const ceres::Solver::Options& solver_options,
                               ceres::Solver::Summary* summary) {
  std::unique_ptr<ceres::Problem> problem = BuildMaskedProblem(held);
  ceres::Solve(solver_options, problem.get(), summary);
}

std::unique_ptr<ceres::Problem> CalibrationProblem::BuildMaskedProblem(
    const std::vector<bool>& held) const {
  return BuildProblem(true, &held);
}

}  // namespace armcal
