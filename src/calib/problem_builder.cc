#include "armcal/calib/problem_builder.h"

#include <tuple>
#include <type_traits>
#include <utility>

#include "armcal/kinematics/forward_kinematics.h"

namespace armcal {
namespace {

// Residual of one reference point for an arm of N joints. Ceres calls it with
// N link blocks, the probe block and the residual pointer.
template <int N>
class ReferencePointCost {
 public:
  ReferencePointCost(const double* joints_rad, const Eigen::Vector3d& target,
                     const Eigen::Vector3d& inv_sigma)
      : target_(target), inv_sigma_(inv_sigma) {
    for (int j = 0; j < N; ++j) joints_[j] = joints_rad[j];
  }

  template <typename... Args>
  bool operator()(Args... args) const {
    static_assert(sizeof...(Args) == N + 2, "N links, probe, residual");
    using T = std::remove_const_t<
        std::remove_pointer_t<std::tuple_element_t<0, std::tuple<Args...>>>>;
    const T* blocks[N + 2] = {args...};
    T* residual = std::get<N + 1>(std::forward_as_tuple(args...));
    const Eigen::Matrix<T, 3, 1> p = ProbePosition<T>(blocks, blocks[N], joints_, N);
    for (int k = 0; k < 3; ++k) residual[k] = (p[k] - target_[k]) * inv_sigma_[k];
    return true;
  }

 private:
  double joints_[N];
  Eigen::Vector3d target_;
  Eigen::Vector3d inv_sigma_;
};

template <int N, size_t... I>
ceres::CostFunction* MakeCost(ReferencePointCost<N>* functor,
                              std::index_sequence<I...>) {
  return new ceres::AutoDiffCostFunction<ReferencePointCost<N>, 3,
                                         (static_cast<void>(I), kLinkBlockSize)...,
                                         kProbeBlockSize>(functor);
}

template <int N>
ceres::CostFunction* MakeCostFor(const double* q, const Eigen::Vector3d& target,
                                 const Eigen::Vector3d& inv_sigma) {
  return MakeCost<N>(new ReferencePointCost<N>(q, target, inv_sigma),
                     std::make_index_sequence<N>());
}

}  // namespace

ceres::CostFunction* CreateReferencePointCost(int num_joints,
                                              const double* q,
                                              const Eigen::Vector3d& target,
                                              const Eigen::Vector3d& inv_sigma) {
  switch (num_joints) {
    case 1: return MakeCostFor<1>(q, target, inv_sigma);
    case 2: return MakeCostFor<2>(q, target, inv_sigma);
    case 3: return MakeCostFor<3>(q, target, inv_sigma);
    case 4: return MakeCostFor<4>(q, target, inv_sigma);
    case 5: return MakeCostFor<5>(q, target, inv_sigma);
    case 6: return MakeCostFor<6>(q, target, inv_sigma);
    case 7: return MakeCostFor<7>(q, target, inv_sigma);
    case 8: return MakeCostFor<8>(q, target, inv_sigma);
    case 9: return MakeCostFor<9>(q, target, inv_sigma);
    case 10: return MakeCostFor<10>(q, target, inv_sigma);
    case 11: return MakeCostFor<11>(q, target, inv_sigma);
    case 12: return MakeCostFor<12>(q, target, inv_sigma);
    default: return nullptr;
  }
}

const char* LossTypeName(LossType type) {
  switch (type) {
    case LossType::kNone: return "none";
    case LossType::kHuber: return "huber";
    case LossType::kCauchy: return "cauchy";
  }
  return "?";
}

void CalibrationProblem::SetLoss(LossType type, double scale_mm) {
  loss_type_ = type;
  losses_.clear();
  if (type == LossType::kNone) return;
  for (const Whitening& w : whitening_) {
    const double a = scale_mm * w.inv_sigma.mean();
    if (type == LossType::kHuber) losses_.emplace_back(new ceres::HuberLoss(a));
    else losses_.emplace_back(new ceres::CauchyLoss(a));
  }
}

double CalibrationProblem::MeanSigmaMm() const {
  if (whitening_.empty()) return 1.0;
  double sum = 0.0;
  for (const Whitening& w : whitening_) sum += 1.0 / w.inv_sigma.mean();
  return sum / whitening_.size();
}

std::vector<double> CalibrationProblem::PoseResidualNorms() const {
  Eigen::VectorXd r;
  Evaluate(nullptr, &r, 1);
  std::vector<double> norms(targets_.size());
  for (size_t k = 0; k < norms.size(); ++k) norms[k] = r.segment<3>(3 * k).norm();
  return norms;
}

CalibrationProblem::CalibrationProblem(const ArmModel& model,
                                       const Observations& data,
                                       const Options& options)
    : base_model_(model) {
  for (const DhLink& link : model.links) {
    links_.push_back({link.theta, link.d, link.a, link.alpha});
  }
  probe_ = {model.probe.x, model.probe.y, model.probe.l};
  AddEntries(options);
  const int n = model.num_joints();
  for (const ReferencePoint& point : data.points) {
    std::array<double, kMaxJoints> q{};
    for (int j = 0; j < n; ++j) q[j] = point.joints_rad[j];
    Whitening w;
    const Eigen::Vector3d sigma =
        point.has_sigma ? point.sigma_mm
                        : Eigen::Vector3d::Constant(options.default_sigma_mm);
    w.inv_sigma = sigma.cwiseInverse();
    joints_.push_back(q);
    targets_.push_back(point.position_mm);
    whitening_.push_back(w);
    costs_.emplace_back(CreateReferencePointCost(n, q.data(), point.position_mm,
                                                 w.inv_sigma));
  }
}

CalibrationProblem::~CalibrationProblem() = default;

void CalibrationProblem::AddEntries(const Options& options) {
  const int n = base_model_.num_joints();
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
      case ParameterKind::kProbeL: e.block = n; e.index = 2; break;
    }
    const bool xy = id.kind == ParameterKind::kProbeX || id.kind == ParameterKind::kProbeY;
    e.counted = !xy || options.count_probe_xy;
    if (e.counted) counted_.push_back(static_cast<int>(entries_.size()));
    entries_.push_back(e);
  }
}

int CalibrationProblem::Find(const std::string& name) const {
  for (size_t i = 0; i < entries_.size(); ++i) {
    if (entries_[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

std::vector<double*> CalibrationProblem::BlockPointers() const {
  std::vector<double*> blocks;
  auto* self = const_cast<CalibrationProblem*>(this);
  for (auto& link : self->links_) blocks.push_back(link.data());
  blocks.push_back(self->probe_.data());
  return blocks;
}

Eigen::VectorXd CalibrationProblem::CountedValues() const {
  const std::vector<double*> blocks = BlockPointers();
  Eigen::VectorXd values(counted_.size());
  for (size_t k = 0; k < counted_.size(); ++k) {
    const ParameterEntry& e = entries_[counted_[k]];
    values[k] = blocks[e.block][e.index];
  }
  return values;
}

void CalibrationProblem::SetCountedValues(const Eigen::VectorXd& values) {
  const std::vector<double*> blocks = BlockPointers();
  for (size_t k = 0; k < counted_.size(); ++k) {
    const ParameterEntry& e = entries_[counted_[k]];
    blocks[e.block][e.index] = values[k];
  }
}

ArmModel CalibrationProblem::CurrentModel() const {
  ArmModel model = base_model_;
  for (size_t i = 0; i < links_.size(); ++i) {
    model.links[i] = {links_[i][0], links_[i][1], links_[i][2], links_[i][3]};
  }
  model.probe = {probe_[0], probe_[1], probe_[2]};
  return model;
}

std::unique_ptr<ceres::Problem> CalibrationProblem::BuildProblem(bool with_loss) const {
  ceres::Problem::Options problem_options;
  problem_options.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  auto problem = std::make_unique<ceres::Problem>(problem_options);
  const std::vector<double*> blocks = BlockPointers();
  for (size_t b = 0; b < links_.size(); ++b) {
    problem->AddParameterBlock(blocks[b], kLinkBlockSize);
  }
  problem->AddParameterBlock(blocks.back(), kProbeBlockSize);
  for (size_t k = 0; k < costs_.size(); ++k) {
    ceres::LossFunction* loss = with_loss && !losses_.empty() ? losses_[k].get() : nullptr;
    problem->AddResidualBlock(costs_[k].get(), loss, blocks);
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
  std::unique_ptr<ceres::Problem> problem = BuildProblem(apply_loss);
  ceres::Problem::EvaluateOptions options;
  options.parameter_blocks = BlockPointers();
  options.apply_loss_function = apply_loss;
  options.num_threads = num_threads;
  ceres::CRSMatrix crs;
  std::vector<double> r;
  double cost = 0.0;
  problem->Evaluate(options, &cost, residuals ? &r : nullptr, nullptr,
                    jacobian ? &crs : nullptr);
  if (residuals) *residuals = Eigen::Map<Eigen::VectorXd>(r.data(), r.size());
  if (!jacobian) return;
  // Column of each (block, index) in the full Jacobian, then keep counted.
  std::vector<int> block_offset;
  int offset = 0;
  for (size_t b = 0; b < links_.size(); ++b) {
    block_offset.push_back(offset);
    offset += kLinkBlockSize;
  }
  block_offset.push_back(offset);
  std::vector<int> column_of(offset + kProbeBlockSize, -1);
  for (size_t k = 0; k < counted_.size(); ++k) {
    const ParameterEntry& e = entries_[counted_[k]];
    column_of[block_offset[e.block] + e.index] = static_cast<int>(k);
  }
  jacobian->setZero(crs.num_rows, counted_.size());
  for (int row = 0; row < crs.num_rows; ++row) {
    for (int i = crs.rows[row]; i < crs.rows[row + 1]; ++i) {
      const int c = column_of[crs.cols[i]];
      if (c >= 0) (*jacobian)(row, c) = crs.values[i];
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
  std::unique_ptr<ceres::Problem> problem = BuildProblem();
  const std::vector<double*> blocks = BlockPointers();
  std::vector<std::vector<int>> constant(blocks.size());
  for (const ParameterEntry& e : entries_) {
    if (!e.counted) constant[e.block].push_back(e.index);
  }
  for (size_t k = 0; k < counted_.size(); ++k) {
    if (held[k]) {
      const ParameterEntry& e = entries_[counted_[k]];
      constant[e.block].push_back(e.index);
    }
  }
  for (size_t b = 0; b < blocks.size(); ++b) {
    const int size = problem->ParameterBlockSize(blocks[b]);
    if (static_cast<int>(constant[b].size()) == size) {
      problem->SetParameterBlockConstant(blocks[b]);
    } else if (!constant[b].empty()) {
      problem->SetManifold(blocks[b], new ceres::SubsetManifold(size, constant[b]));
    }
  }
  return problem;
}

}  // namespace armcal
