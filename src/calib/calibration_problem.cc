#include "armcal/calib/calibration_problem.h"

#include <Eigen/QR>
#include <Eigen/SVD>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "armcal/calib/frame_manifold.h"
#include "armcal/io/number_format.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "calib/calibration.h"
#include "calib/cost_functions.h"
#include "common/joint_counts.h"

namespace armcal {
namespace {

Eigen::Vector3d InverseSigma(const Eigen::Vector3d& sigma, bool has_sigma, double fallback) {
  if (has_sigma) return sigma.cwiseInverse();
  return Eigen::Vector3d::Constant(1.0 / fallback);
}

}  // namespace

const char* LossTypeName(LossType type) {
  switch (type) {
    case LossType::kNone:
      return "none";
    case LossType::kHuber:
      return "huber";
    case LossType::kCauchy:
      return "cauchy";
  }
  return "?";
}

BaseFrame FitBaseFrame(const ArmModel& model, const std::vector<ReferencePoint>& points) {
  internal::RequireJointCounts(points, model, "FitBaseFrame");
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
  internal::RequireJointCounts(touches, model, "MeanSeatPositions");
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
  // What would index beyond a pose's readings (and, in AddResidualBlocks,
  // the seats' blocks): a caller's mistake (Calibrate and the planner
  // validate their data).
  internal::RequireJointCounts(data.points, model, "CalibrationProblem");
  internal::RequireJointCounts(data.seat_touches, model, "CalibrationProblem");
  base_model_.covariance.reset();
  // This object owns what the problem refers to: the problem would keep a
  // map of every cost and loss function it owns (about 70 bytes per pose).
  ceres::Problem::Options problem_options;
  problem_options.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_ = std::make_unique<ceres::Problem>(problem_options);
  AddBlocks(model, data);
  AddEntries();
  AddResidualBlocks(data);
  SetPriors(options.priors);
  ApplyMask(std::vector<bool>(counted_.size(), false));
}

CalibrationProblem::~CalibrationProblem() = default;

void CalibrationProblem::AddBlocks(const ArmModel& model, const Observations& data) {
  const bool beta = FormOf(model).beta;
  for (const DhLink& link : model.links) {
    blocks_.push_back({link.theta, link.d, link.a, link.alpha});
    if (beta) blocks_.back().push_back(link.beta);  // 0 and held where the link has none
  }
  probe_block_ = static_cast<int>(blocks_.size());
  blocks_.push_back({model.probe.x, model.probe.y, model.probe.l});
  // Seats in order of first appearance.
  first_seat_block_ = static_cast<int>(blocks_.size());
  const auto means = MeanSeatPositions(model, data.seat_touches);
  for (const SeatTouch& t : data.seat_touches) {
    if (std::find(seat_names_.begin(), seat_names_.end(), t.seat) != seat_names_.end()) continue;
    seat_names_.push_back(t.seat);
    const auto given = options_.initial_seats.find(t.seat);
    const Eigen::Vector3d c =
        given != options_.initial_seats.end() ? given->second : means.at(t.seat);
    blocks_.push_back({c[0], c[1], c[2]});
  }
  if (options_.estimate_base_frame) {
    const Eigen::Quaterniond& q = options_.initial_frame.rotation;
    const Eigen::Vector3d& t = options_.initial_frame.translation;
    rotation_block_ = static_cast<int>(blocks_.size());
    blocks_.push_back({q.w(), q.x(), q.y(), q.z()});
    translation_block_ = static_cast<int>(blocks_.size());
    blocks_.push_back({t[0], t[1], t[2]});
  }
  // blocks_ is complete: its elements' storage no longer moves.
  for (std::vector<double>& block : blocks_) {
    block_pointers_.push_back(block.data());
    problem_->AddParameterBlock(block.data(), static_cast<int>(block.size()));
  }
}

void CalibrationProblem::AddEntries() {
  auto add = [this](ParameterEntry e) {
    if (e.counted) counted_.push_back(static_cast<int>(entries_.size()));
    entries_.push_back(std::move(e));
  };
  for (const ParameterId& id : KinematicParameters(base_model_, true)) {
    ParameterEntry e;
    e.id = id;
    e.name = ParameterName(id);
    e.unit = IsAngle(id.kind) ? ParameterUnit::kRadian : ParameterUnit::kMillimetre;
    // Link i is the block {theta_i, d_i, a_i, alpha_i[, beta_i]}; the probe
    // block {probe_x, probe_y, l} follows the links.
    const bool xy = id.kind == ParameterKind::kProbeX || id.kind == ParameterKind::kProbeY;
    const bool probe = xy || id.kind == ParameterKind::kProbeL;
    e.block = probe ? probe_block_ : id.joint - 1;
    switch (id.kind) {
      case ParameterKind::kTheta:
      case ParameterKind::kProbeX:
        e.index = 0;
        break;
      case ParameterKind::kD:
      case ParameterKind::kProbeY:
        e.index = 1;
        break;
      case ParameterKind::kAlpha:
        e.index = 3;
        break;
      case ParameterKind::kBeta:
        e.index = 4;
        break;
      default:  // a_i, l
        e.index = 2;
        break;
    }
    e.counted = !xy || options_.count_probe_xy;
    add(e);
  }
  for (size_t s = 0; s < seat_names_.size(); ++s) {
    for (int k = 0; k < 3; ++k) {
      ParameterEntry e;
      e.id = {ParameterKind::kSeat, static_cast<int>(s)};
      e.name = "seat_" + seat_names_[s] + "_" + "xyz"[k];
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
  column_.resize(blocks_.size());
  for (size_t b = 0; b < blocks_.size(); ++b) column_[b].assign(TangentSize(b), -1);
  for (size_t k = 0; k < counted_.size(); ++k) {
    const ParameterEntry& e = entries_[counted_[k]];
    column_[e.block][e.index] = static_cast<int>(k);
  }
  for (const std::vector<int>& block : column_) {
    for (int column : block) {
      if (column >= 0) counted_column_.push_back(column);
    }
  }
}

void CalibrationProblem::AddResidualBlocks(const Observations& data) {
  const int n = base_model_.num_joints();
  const LinkForm form = FormOf(base_model_);
  const std::vector<double*>& b = block_pointers_;
  const std::vector<double*> arm(b.begin(), b.begin() + n + 1);  // links, probe
  poses_.reserve(data.num_poses());
  cost_functions_.reserve(data.num_poses() + data.lengths.size());
  residual_blocks_.reserve(data.num_poses() + data.lengths.size());
  auto add_pose = [&](ceres::CostFunction* cost, const Eigen::Vector3d& inv_sigma,
                      std::vector<double*> blocks) {
    Pose pose;
    pose.inv_sigma = inv_sigma;
    cost_functions_.emplace_back(cost);
    if (options_.robust_loss) {
      loss_functions_.push_back(
          std::make_unique<ceres::LossFunctionWrapper>(nullptr, ceres::TAKE_OWNERSHIP));
      pose.loss = loss_functions_.back().get();
    }
    residual_blocks_.push_back(problem_->AddResidualBlock(cost, pose.loss, blocks));
    poses_.push_back(pose);
    num_residuals_ += 3;
  };
  for (const ReferencePoint& point : data.points) {
    const Eigen::Vector3d w =
        InverseSigma(point.sigma_mm, point.has_sigma, options_.default_sigma_mm);
    const double* q = point.joints_rad.data();
    if (rotation_block_ >= 0) {
      std::vector<double*> blocks = arm;
      blocks.push_back(b[rotation_block_]);
      blocks.push_back(b[translation_block_]);
      add_pose(CreateFramedReferencePointCost(n, form, q, point.position_mm, w), w, blocks);
    } else {
      add_pose(CreateReferencePointCost(n, form, q, point.position_mm, w), w, arm);
    }
  }
  for (const SeatTouch& touch : data.seat_touches) {
    const Eigen::Vector3d w = InverseSigma(touch.sigma_mm, touch.has_sigma,
                                           options_.default_seat_touch_sigma_mm > 0.0
                                               ? options_.default_seat_touch_sigma_mm
                                               : options_.default_sigma_mm);
    const auto seat = std::find(seat_names_.begin(), seat_names_.end(), touch.seat);
    std::vector<double*> blocks = arm;
    blocks.push_back(b[first_seat_block_ + (seat - seat_names_.begin())]);
    add_pose(CreateSeatTouchCost(n, form, touch.joints_rad.data(), w), w, blocks);
  }
  auto seat_block = [&](const std::string& name) {
    const auto seat = std::find(seat_names_.begin(), seat_names_.end(), name);
    if (seat == seat_names_.end()) {
      throw std::invalid_argument("CalibrationProblem: a length names seat \"" + name +
                                  "\", which no pose touches");
    }
    return b[first_seat_block_ + (seat - seat_names_.begin())];
  };
  for (const ArtifactLength& length : data.lengths) {
    cost_functions_.emplace_back(LengthCost::Create(length.length_mm, length.sigma_mm));
    residual_blocks_.push_back(problem_->AddResidualBlock(
        cost_functions_.back().get(), nullptr, seat_block(length.from), seat_block(length.to)));
    num_residuals_ += 1;
  }
}

void CalibrationProblem::SetPriors(const ParameterPriors& priors) {
  if (!prior_blocks_.empty()) {
    throw std::logic_error("CalibrationProblem::SetPriors: the priors are set once");
  }
  for (const auto& [name, sigma] : priors.sigma) {
    if (!(sigma > 0.0) || !std::isfinite(sigma)) {
      throw std::invalid_argument("CalibrationProblem::SetPriors: the σ of " + name +
                                  " must be a finite number > 0" + io::GotValue(sigma));
    }
  }
  for (const auto& [name, center] : priors.center) {
    if (!std::isfinite(center)) {
      throw std::invalid_argument("CalibrationProblem::SetPriors: the centre of " + name +
                                  " is not finite");
    }
  }
  if (!priors.rotation_center.coeffs().allFinite() || !(priors.rotation_center.norm() > 0.0)) {
    throw std::invalid_argument("CalibrationProblem::SetPriors: rotation_center is no rotation");
  }
  options_.priors = priors;
  if (priors.empty()) return;
  for (size_t b = 0; b < blocks_.size(); ++b) {
    double inv_sigma[5] = {0, 0, 0, 0, 0};
    double center[5] = {0, 0, 0, 0, 0};
    bool any = false;
    for (size_t i = 0; i < column_[b].size(); ++i) {
      if (column_[b][i] < 0) continue;
      const std::string& name = entries_[counted_[column_[b][i]]].name;
      const auto sigma = priors.sigma.find(name);
      if (sigma == priors.sigma.end()) continue;
      inv_sigma[i] = 1.0 / sigma->second;
      any = true;
      const auto c = priors.center.find(name);
      center[i] = c != priors.center.end() ? c->second : blocks_[b][i];
    }
    if (!any) continue;
    ceres::CostFunction* cost = nullptr;
    if (static_cast<int>(b) == rotation_block_) {
      const Eigen::Quaterniond& q = priors.rotation_center;
      const double rotation[4] = {q.w(), q.x(), q.y(), q.z()};
      cost = RotationPriorCost::Create(rotation, inv_sigma, &prior_scale_);
    } else if (blocks_[b].size() == 5) {
      cost = PriorCost<5>::Create(center, inv_sigma, &prior_scale_);
    } else if (blocks_[b].size() == 4) {
      cost = PriorCost<4>::Create(center, inv_sigma, &prior_scale_);
    } else {
      cost = PriorCost<3>::Create(center, inv_sigma, &prior_scale_);
    }
    cost_functions_.emplace_back(cost);
    prior_blocks_.push_back(problem_->AddResidualBlock(cost, nullptr, block_pointers_[b]));
  }
}

Eigen::MatrixXd CalibrationProblem::PriorJacobian() const {
  if (prior_blocks_.empty()) return Eigen::MatrixXd(0, num_counted());
  ceres::Problem::EvaluateOptions options;
  options.parameter_blocks = block_pointers_;
  options.residual_blocks = prior_blocks_;
  ceres::CRSMatrix crs;
  problem_->Evaluate(options, nullptr, nullptr, nullptr, &crs);
  Eigen::MatrixXd jacobian(crs.num_rows, num_counted());
  CopyRows(crs, 0, crs.num_rows, jacobian);
  return jacobian;
}

int CalibrationProblem::Find(const std::string& name) const {
  for (size_t i = 0; i < entries_.size(); ++i) {
    if (entries_[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

int CalibrationProblem::TangentSize(int block) const {
  return block == rotation_block_ ? 3 : static_cast<int>(blocks_[block].size());
}

void CalibrationProblem::ApplyMask(const std::vector<bool>& held) {
  std::vector<std::unique_ptr<ceres::Manifold>> manifolds;
  for (size_t b = 0; b < blocks_.size(); ++b) {
    double* values = block_pointers_[b];
    std::vector<int> constant;
    std::array<bool, 3> free_axes{};
    for (int i = 0; i < TangentSize(b); ++i) {
      const int column = column_[b][i];
      const bool is_constant = column < 0 || held[column];
      if (is_constant) constant.push_back(i);
      if (i < 3) free_axes[i] = !is_constant;
    }
    const bool all_constant = static_cast<int>(constant.size()) == TangentSize(b);
    ceres::Manifold* manifold = nullptr;
    if (static_cast<int>(b) == rotation_block_) {
      // A held rotation is a constant block; its manifold keeps all axes.
      if (all_constant) free_axes = {true, true, true};
      manifolds.push_back(std::make_unique<BaseFrameRotationManifold>(free_axes));
      manifold = manifolds.back().get();
    } else if (!constant.empty() && !all_constant) {
      manifolds.push_back(
          std::make_unique<ceres::SubsetManifold>(static_cast<int>(blocks_[b].size()), constant));
      manifold = manifolds.back().get();
    }
    problem_->SetManifold(values, manifold);
    if (all_constant) {
      problem_->SetParameterBlockConstant(values);
    } else {
      problem_->SetParameterBlockVariable(values);
    }
  }
  manifolds_ = std::move(manifolds);  // the previous mask's are no longer referred to
}

CalibrationProblem::ScopedMask::ScopedMask(CalibrationProblem* problem,
                                           const std::vector<bool>& held)
    : problem_(problem) {
  if (held.size() != problem_->counted_.size()) {
    throw std::invalid_argument("CalibrationProblem: " + std::to_string(held.size()) +
                                " held flags for " + std::to_string(problem_->counted_.size()) +
                                " counted parameters");
  }
  problem_->ApplyMask(held);
}

CalibrationProblem::ScopedMask::~ScopedMask() {
  problem_->ApplyMask(std::vector<bool>(problem_->counted_.size(), false));
}

ArmModel CalibrationProblem::CurrentModel() const {
  ArmModel model = base_model_;
  for (int i = 0; i < model.num_joints(); ++i) {
    const std::vector<double>& v = blocks_[i];
    DhLink& link = model.links[i];
    link.theta = v[0];
    link.d = v[1];
    link.a = v[2];
    link.alpha = v[3];
    if (link.has_beta) link.beta = v[4];
  }
  const std::vector<double>& probe = blocks_[probe_block_];
  model.probe = {probe[0], probe[1], probe[2]};
  return model;
}

std::map<std::string, Eigen::Vector3d> CalibrationProblem::CurrentSeats() const {
  std::map<std::string, Eigen::Vector3d> seats;
  for (size_t s = 0; s < seat_names_.size(); ++s) {
    const std::vector<double>& v = blocks_[first_seat_block_ + s];
    seats[seat_names_[s]] = {v[0], v[1], v[2]};
  }
  return seats;
}

BaseFrame CalibrationProblem::CurrentFrame() const {
  BaseFrame frame;
  if (rotation_block_ < 0) return frame;
  const std::vector<double>& q = blocks_[rotation_block_];
  const std::vector<double>& t = blocks_[translation_block_];
  frame.rotation = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized();
  frame.translation = {t[0], t[1], t[2]};
  return frame;
}

std::vector<double> CalibrationProblem::Values() const {
  std::vector<double> values;
  for (const std::vector<double>& b : blocks_) values.insert(values.end(), b.begin(), b.end());
  return values;
}

void CalibrationProblem::SetValues(const std::vector<double>& values) {
  size_t count = 0;
  for (const std::vector<double>& b : blocks_) count += b.size();
  if (values.size() != count) {
    throw std::invalid_argument("CalibrationProblem::SetValues: " + std::to_string(values.size()) +
                                " values for " + std::to_string(count) + " block entries");
  }
  auto next = values.begin();
  for (std::vector<double>& b : blocks_) {
    std::copy(next, next + b.size(), b.begin());
    next += b.size();
  }
}

bool CalibrationProblem::AllFinite() const {
  for (const std::vector<double>& b : blocks_) {
    for (double v : b) {
      if (!std::isfinite(v)) return false;
    }
  }
  return true;
}

namespace {

// Ceres's evaluation CHECKs num_threads > 0 (an abort).
void RequireThreads(int num_threads) {
  if (num_threads < 1) {
    throw std::invalid_argument("CalibrationProblem: num_threads must be at least 1" +
                                io::GotValue(num_threads));
  }
}

}  // namespace

bool CalibrationProblem::EvaluateRange(size_t begin, size_t end, bool apply_loss, int num_threads,
                                       std::vector<double>* residuals,
                                       ceres::CRSMatrix* jacobian) const {
  return EvaluateBlocks({residual_blocks_.begin() + begin, residual_blocks_.begin() + end},
                        apply_loss, num_threads, residuals, jacobian);
}

bool CalibrationProblem::EvaluateBlocks(std::vector<ceres::ResidualBlockId> blocks, bool apply_loss,
                                        int num_threads, std::vector<double>* residuals,
                                        ceres::CRSMatrix* jacobian) const {
  RequireThreads(num_threads);
  ceres::Problem::EvaluateOptions options;
  options.parameter_blocks = block_pointers_;
  options.residual_blocks = std::move(blocks);
  options.apply_loss_function = apply_loss;
  options.num_threads = num_threads;
  return problem_->Evaluate(options, nullptr, residuals, nullptr, jacobian);
}

void CalibrationProblem::CopyRows(const ceres::CRSMatrix& jacobian, int first, int count,
                                  Eigen::Ref<Eigen::MatrixXd> rows) const {
  rows.setZero();
  for (int i = 0; i < count; ++i) {
    for (int k = jacobian.rows[first + i]; k < jacobian.rows[first + i + 1]; ++k) {
      rows(i, counted_column_[jacobian.cols[k]]) = jacobian.values[k];
    }
  }
}

void CalibrationProblem::Evaluate(bool apply_loss, int num_threads, Eigen::MatrixXd* jacobian,
                                  Eigen::VectorXd* residuals) const {
  std::vector<double> r;
  ceres::CRSMatrix crs;
  const bool ok = EvaluateRange(0, residual_blocks_.size(), apply_loss, num_threads, &r,
                                jacobian ? &crs : nullptr);
  // Ceres leaves the outputs unset when a value was not finite.
  if (!ok) r.assign(num_residuals_, std::numeric_limits<double>::quiet_NaN());
  if (residuals) *residuals = Eigen::Map<const Eigen::VectorXd>(r.data(), r.size());
  if (!jacobian) return;
  jacobian->resize(num_residuals_, num_counted());
  if (ok) {
    CopyRows(crs, 0, num_residuals_, *jacobian);
  } else {
    jacobian->setConstant(std::numeric_limits<double>::quiet_NaN());
  }
}

JacobianFactor CalibrationProblem::Factor(
    bool apply_loss, int num_threads, const std::function<bool(const JacobianFactor&)>& enough,
    const std::function<void(const JacobianRun&)>& visit) const {
  // Rows merged into R per QR: a few hundred kB, which stay in cache.
  constexpr int kRowsPerQr = 1024;
  const int p = num_counted();
  JacobianFactor factor;
  factor.num_rows = num_residuals_;
  factor.r = Eigen::MatrixXd::Zero(p, p);
  int rows = 0;
  Eigen::MatrixXd stacked(p + kRowsPerQr, p);
  ceres::CRSMatrix crs;
  // R of [R; the rows of crs], in order: the same R for any thread count.
  auto merge = [&](JacobianFactor* into) {
    for (int first = 0; first < crs.num_rows; first += kRowsPerQr) {
      const int count = std::min(kRowsPerQr, crs.num_rows - first);
      stacked.topRows(p) = into->r;
      CopyRows(crs, first, count, stacked.middleRows(p, count));
      Eigen::Ref<Eigen::MatrixXd> block = stacked.topRows(p + count);
      const Eigen::HouseholderQR<Eigen::Ref<Eigen::MatrixXd>> qr(block);
      into->r = qr.matrixQR().topRows(p).triangularView<Eigen::Upper>();
    }
  };
  // First a chunk's worth of poses spread over all of them, and every
  // length: poses recorded seat by seat, or place by place, have no short
  // prefix that sees every seat or the whole workspace (60,000 touches of
  // three seats: every chunk was needed). If the sample is not enough the
  // chunks follow in order, as if it had not been tried.
  if (enough && !visit && residual_blocks_.size() > kResidualBlocksPerChunk) {
    const size_t num_poses = poses_.size();
    const size_t num_lengths = residual_blocks_.size() - num_poses;
    const size_t room = kResidualBlocksPerChunk > num_lengths
                            ? kResidualBlocksPerChunk - num_lengths
                            : 1;  // many lengths: every one, and few poses
    const size_t stride = std::max<size_t>(1, (num_poses + room - 1) / room);
    std::vector<ceres::ResidualBlockId> sample;
    for (size_t k = 0; k < num_poses; k += stride) sample.push_back(residual_blocks_[k]);
    sample.insert(sample.end(), residual_blocks_.begin() + num_poses, residual_blocks_.end());
    JacobianFactor spread = factor;
    if (stride > 1 && EvaluateBlocks(std::move(sample), apply_loss, num_threads, nullptr, &crs)) {
      merge(&spread);
      spread.num_rows = crs.num_rows;
      if (enough(spread)) return spread;
    }
  }
  for (size_t begin = 0; begin < residual_blocks_.size(); begin += kResidualBlocksPerChunk) {
    const size_t end = std::min(residual_blocks_.size(), begin + kResidualBlocksPerChunk);
    if (!EvaluateRange(begin, end, apply_loss, num_threads, nullptr, &crs)) {
      factor.finite = false;
      continue;
    }
    merge(&factor);
    if (visit) VisitRuns(crs, begin, end, visit);
    rows += crs.num_rows;
    if (!enough || end == residual_blocks_.size() || !factor.finite) continue;
    JacobianFactor partial = factor;
    partial.num_rows = rows;
    if (enough(partial)) return partial;
  }
  return factor;
}

void CalibrationProblem::VisitRuns(const ceres::CRSMatrix& crs, size_t begin, size_t end,
                                   const std::function<void(const JacobianRun&)>& visit) const {
  auto rows_of = [&](size_t block) { return block < poses_.size() ? 3 : 1; };
  // Whether row i has the same (Ceres) columns as row `first`.
  auto same_columns = [&](int i, int first) {
    const int length = crs.rows[first + 1] - crs.rows[first];
    return crs.rows[i + 1] - crs.rows[i] == length &&
           std::equal(crs.cols.begin() + crs.rows[i], crs.cols.begin() + crs.rows[i + 1],
                      crs.cols.begin() + crs.rows[first]);
  };
  // Ceres writes every entry of the parameter blocks a residual block
  // depends on, so a block's own rows share their columns.
  std::vector<int> columns;
  int first_row = 0;
  for (size_t first = begin; first < end;) {
    size_t last = first + 1;
    int row = first_row + rows_of(first);
    for (; last < end && rows_of(last) == rows_of(first) && same_columns(row, first_row); ++last) {
      row += rows_of(last);
    }
    columns.clear();
    for (int k = crs.rows[first_row]; k < crs.rows[first_row + 1]; ++k) {
      columns.push_back(counted_column_[crs.cols[k]]);
    }
    // The run's values are consecutive in crs.values, row by row.
    visit({first, last - first, columns,
           Eigen::Map<const JacobianRun::RowMajorMatrix>(crs.values.data() + crs.rows[first_row],
                                                         row - first_row, columns.size())});
    first = last;
    first_row = row;
  }
}

bool CalibrationProblem::VisitJacobianRows(
    int num_threads, const std::function<void(const JacobianRun&)>& visit) const {
  ceres::CRSMatrix crs;
  for (size_t begin = 0; begin < residual_blocks_.size(); begin += kResidualBlocksPerChunk) {
    const size_t end = std::min(residual_blocks_.size(), begin + kResidualBlocksPerChunk);
    if (!EvaluateRange(begin, end, false, num_threads, nullptr, &crs)) return false;
    VisitRuns(crs, begin, end, visit);
  }
  return true;
}

double CalibrationProblem::Cost(int num_threads) const {
  RequireThreads(num_threads);
  ceres::Problem::EvaluateOptions options;
  options.parameter_blocks = block_pointers_;
  options.num_threads = num_threads;
  double cost = 0.0;
  if (!problem_->Evaluate(options, &cost, nullptr, nullptr, nullptr)) return INFINITY;
  return cost;
}

namespace {

// Residuals of another problem (or of its poses only) would be read beyond.
void RequireResiduals(const Eigen::VectorXd& residuals, int num_residuals, const char* function) {
  if (residuals.size() != num_residuals) {
    throw std::invalid_argument(std::string("CalibrationProblem::") + function + ": " +
                                std::to_string(residuals.size()) + " residuals for the problem's " +
                                std::to_string(num_residuals));
  }
}

}  // namespace

std::vector<double> CalibrationProblem::PoseResidualNorms(const Eigen::VectorXd& residuals) const {
  RequireResiduals(residuals, num_residuals_, "PoseResidualNorms");
  std::vector<double> norms(poses_.size());
  for (size_t k = 0; k < norms.size(); ++k) norms[k] = residuals.segment<3>(3 * k).norm();
  return norms;
}

std::vector<Eigen::Vector3d> CalibrationProblem::PoseErrors(
    const Eigen::VectorXd& residuals) const {
  RequireResiduals(residuals, num_residuals_, "PoseErrors");
  std::vector<Eigen::Vector3d> errors(poses_.size());
  for (size_t k = 0; k < errors.size(); ++k) {
    errors[k] = residuals.segment<3>(3 * k).cwiseQuotient(poses_[k].inv_sigma);
  }
  return errors;
}

void CalibrationProblem::SetLoss(LossType type, double scale_mm) {
  SetPoseLosses(type, scale_mm, "SetLoss", " mm",
                [scale_mm](const Pose& pose) { return scale_mm * pose.inv_sigma.mean(); });
}

void CalibrationProblem::SetLossInSigmas(LossType type, double scale) {
  SetPoseLosses(type, scale, "SetLossInSigmas", "", [scale](const Pose&) { return scale; });
}

void CalibrationProblem::SetPoseLosses(LossType type, double scale, const char* function,
                                       const char* unit,
                                       const std::function<double(const Pose&)>& pose_scale) {
  if (!options_.robust_loss) {
    throw std::logic_error(std::string("CalibrationProblem::") + function +
                           " needs Options::robust_loss");
  }
  // 0 is taken: the automatic scale of data that fit exactly.
  if (!(scale >= 0.0) || !std::isfinite(scale)) {
    throw std::invalid_argument(std::string("CalibrationProblem::") + function +
                                ": the scale must be a finite number ≥ 0" + unit +
                                io::GotValue(scale));
  }
  loss_type_ = type;
  for (Pose& pose : poses_) {
    const double a = pose_scale(pose);
    ceres::LossFunction* loss = nullptr;
    if (type == LossType::kHuber) loss = new ceres::HuberLoss(a);
    if (type == LossType::kCauchy) loss = new ceres::CauchyLoss(a);
    pose.loss->Reset(loss, ceres::TAKE_OWNERSHIP);
  }
}

Eigen::Vector3d CalibrationProblem::PoseLoss(size_t k, double s) const {
  Eigen::Vector3d rho(s, 1.0, 0.0);
  if (poses_.at(k).loss) poses_[k].loss->Evaluate(s, rho.data());
  return rho;
}

double CalibrationProblem::MeanSigmaMm(size_t first, size_t count) const {
  const size_t begin = std::min(first, poses_.size());
  const size_t end = begin + std::min(count, poses_.size() - begin);
  double sum = 0.0;
  for (size_t k = begin; k < end; ++k) sum += 1.0 / poses_[k].inv_sigma.mean();
  return end > begin ? sum / (end - begin) : 1.0;
}

ceres::Solver::Summary CalibrationProblem::Solve(const std::vector<bool>& held,
                                                 const ceres::Solver::Options& options) {
  ceres::Solver::Summary summary;
  // Refused as ceres::Solve refuses what Solver::Options::IsValid does not take.
  if (!internal::CeresTakes(options, &summary.message)) {
    summary.termination_type = ceres::FAILURE;
    return summary;
  }
  const ScopedMask mask(this, held);
  ceres::Solve(options, problem_.get(), &summary);
  return summary;
}

}  // namespace armcal
