#include "armcal/calib/problem_builder.h"

#include <Eigen/Cholesky>
#include <Eigen/QR>
#include <Eigen/SVD>
#include <chrono>
#include <cmath>
#include <functional>

#include "armcal/calib/frame_manifold.h"
#include "armcal/kinematics/batch_kinematics.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "common/for_each_chunk.h"

namespace armcal {
namespace {

using internal::ForEachChunk;

Eigen::Vector3d InverseSigma(const Eigen::Vector3d& sigma, bool has_sigma, double fallback) {
  if (has_sigma) return sigma.cwiseInverse();
  return Eigen::Vector3d::Constant(1.0 / fallback);
}

inline void Cross(const double* a, const double* b, double* out) {
  out[0] = a[1] * b[2] - a[2] * b[1];
  out[1] = a[2] * b[0] - a[0] * b[2];
  out[2] = a[0] * b[1] - a[1] * b[0];
}

// ρ(s) and ρ'(s) of a pose's loss at its squared whitened norm s.
inline void Loss(LossType type, double a, double s, double* rho, double* rho1) {
  if (type == LossType::kHuber && s > a * a) {
    const double root = std::sqrt(s);
    *rho = 2.0 * a * root - a * a;
    *rho1 = a / root;
  } else if (type == LossType::kCauchy) {
    const double b = a * a;
    *rho = b * std::log1p(s / b);
    *rho1 = 1.0 / (1.0 + s / b);
  } else {
    *rho = s;
    *rho1 = 1.0;
  }
}

}  // namespace

// Parameter values prepared for an evaluation: the sines and cosines of the
// link angles, the frame's rotation matrix.
struct CalibrationProblem::Point {
  int n = 0;
  double cos_theta[kMaxJoints], sin_theta[kMaxJoints], cos_alpha[kMaxJoints], sin_alpha[kMaxJoints],
      a[kMaxJoints], d[kMaxJoints];
  double probe[3] = {0, 0, 0};
  bool framed = false;
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3d> seats;

  // From block values: links[i] = {theta, d, a, alpha}, probe = {x, y, l},
  // quaternion (w, x, y, z) and translation when framed.
  void Set(int num_joints, const double* const* links, const double* probe_block,
           const double* quaternion, const double* shift) {
    n = num_joints;
    for (int i = 0; i < n; ++i) {
      cos_theta[i] = std::cos(links[i][0]);
      sin_theta[i] = std::sin(links[i][0]);
      d[i] = links[i][1];
      a[i] = links[i][2];
      cos_alpha[i] = std::cos(links[i][3]);
      sin_alpha[i] = std::sin(links[i][3]);
    }
    for (int k = 0; k < 3; ++k) probe[k] = probe_block[k];
    framed = quaternion != nullptr;
    if (framed) {
      rotation = Eigen::Quaterniond(quaternion[0], quaternion[1], quaternion[2], quaternion[3])
                     .normalized()
                     .toRotationMatrix();
      translation = Eigen::Vector3d(shift[0], shift[1], shift[2]);
    }
  }

  // Probe tip (base frame) for the readings' cos/sin pairs; with `jacobian`
  // (column-major 3 × (4n+3)) also ∂tip/∂(theta_i, d_i, a_i, alpha_i, …,
  // probe_x, probe_y, l) by the formulas of the header.
  void Tip(const double* cos_sin, double* tip, double* jacobian) const {
    double x[3] = {1, 0, 0}, y[3] = {0, 1, 0}, z[3] = {0, 0, 1}, o[3] = {0, 0, 0};
    double z_before[kMaxJoints][3], o_before[kMaxJoints][3], x_axis[kMaxJoints][3],
        o_after[kMaxJoints][3];
    for (int i = 0; i < n; ++i) {
      const double cq = cos_sin[2 * i], sq = cos_sin[2 * i + 1];
      const double cp = cq * cos_theta[i] - sq * sin_theta[i];
      const double sp = sq * cos_theta[i] + cq * sin_theta[i];
      const double ca = cos_alpha[i], sa = sin_alpha[i];
      double xi[3], yt[3];
      for (int k = 0; k < 3; ++k) {
        z_before[i][k] = z[k];
        o_before[i][k] = o[k];
        xi[k] = cp * x[k] + sp * y[k];
        yt[k] = cp * y[k] - sp * x[k];
        o[k] += a[i] * xi[k] + d[i] * z[k];
      }
      for (int k = 0; k < 3; ++k) {
        const double zk = z[k];
        x[k] = xi[k];
        y[k] = ca * yt[k] + sa * zk;
        z[k] = ca * zk - sa * yt[k];
        x_axis[i][k] = xi[k];
        o_after[i][k] = o[k];
      }
    }
    for (int k = 0; k < 3; ++k) tip[k] = o[k] + probe[0] * x[k] + probe[1] * y[k] + probe[2] * z[k];
    if (!jacobian) return;
    for (int i = 0; i < n; ++i) {
      double* col = jacobian + 12 * i;
      double lever[3];
      for (int k = 0; k < 3; ++k) lever[k] = tip[k] - o_before[i][k];
      Cross(z_before[i], lever, col);                           // theta_i
      for (int k = 0; k < 3; ++k) col[3 + k] = z_before[i][k];  // d_i
      for (int k = 0; k < 3; ++k) col[6 + k] = x_axis[i][k];    // a_i
      for (int k = 0; k < 3; ++k) lever[k] = tip[k] - o_after[i][k];
      Cross(x_axis[i], lever, col + 9);  // alpha_i
    }
    double* probe_col = jacobian + 12 * n;
    for (int k = 0; k < 3; ++k) {
      probe_col[k] = x[k];
      probe_col[3 + k] = y[k];
      probe_col[6 + k] = z[k];
    }
  }
};

// Model − measurement (mm, unweighted) of a pose with probe tip `tip` (base
// frame): R·(tip + t) − x for a point in an instrument frame, tip − x for
// a point, tip − c_seat for a seat touch.
Eigen::Vector3d CalibrationProblem::PoseError(const Point& point, const Pose& pose,
                                              const double* tip) {
  const Eigen::Vector3d v(tip[0], tip[1], tip[2]);
  if (pose.seat >= 0) return v - point.seats[pose.seat];
  if (point.framed) return point.rotation * (v + point.translation) - pose.target;
  return v - pose.target;
}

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
  std::map<std::string, int> seat_index;
  const auto means = MeanSeatPositions(model, data.seat_touches);
  for (const SeatTouch& t : data.seat_touches) {
    if (seat_index.count(t.seat)) continue;
    seat_index[t.seat] = static_cast<int>(seat_names_.size());
    seat_names_.push_back(t.seat);
    const auto given = options.initial_seats.find(t.seat);
    const Eigen::Vector3d c =
        given != options.initial_seats.end() ? given->second : means.at(t.seat);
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

  // Pose data: whitening, targets and the readings' cos/sin pairs, computed
  // once for every evaluation to come.
  poses_.reserve(data.num_poses());
  // The readings go into the even slots of joint_cos_sin_ first and are
  // replaced by their cosines and sines below, in small batches: no
  // temporary arrays the size of the data (fresh memory costs page faults).
  joint_cos_sin_.reserve(static_cast<size_t>(2) * n * data.num_poses());
  auto add_pose = [&](const Eigen::VectorXd& q, const Eigen::Vector3d& inv_sigma, int seat,
                      const Eigen::Vector3d& target) {
    Pose pose;
    pose.cos_sin = static_cast<int>(joint_cos_sin_.size());
    pose.seat = seat;
    pose.target = target;
    pose.inv_sigma = inv_sigma;
    for (int j = 0; j < n; ++j) {
      joint_cos_sin_.push_back(q[j]);
      joint_cos_sin_.push_back(0.0);
    }
    poses_.push_back(pose);
    num_residuals_ += 3;
  };
  for (const ReferencePoint& point : data.points) {
    add_pose(point.joints_rad,
             InverseSigma(point.sigma_mm, point.has_sigma, options.default_sigma_mm), -1,
             point.position_mm);
  }
  for (const SeatTouch& touch : data.seat_touches) {
    add_pose(touch.joints_rad,
             InverseSigma(touch.sigma_mm, touch.has_sigma, options.default_sigma_mm),
             seat_index.at(touch.seat), Eigen::Vector3d::Zero());
  }
  {
    constexpr size_t kBatch = 256;  // 6 KB of stack: fresh stack pages cost page faults too
    double angles[kBatch], sines[kBatch], cosines[kBatch];
    const size_t count = joint_cos_sin_.size() / 2;
    for (size_t first = 0; first < count; first += kBatch) {
      const size_t m = std::min(kBatch, count - first);
      for (size_t i = 0; i < m; ++i) angles[i] = joint_cos_sin_[2 * (first + i)];
      SinCosBatch(angles, m, sines, cosines);
      for (size_t i = 0; i < m; ++i) {
        joint_cos_sin_[2 * (first + i)] = cosines[i];
        joint_cos_sin_[2 * (first + i) + 1] = sines[i];
      }
    }
  }
  for (const ArtifactLength& length : data.lengths) {
    lengths_.push_back({seat_index.at(length.from), seat_index.at(length.to), length.length_mm,
                        1.0 / length.sigma_mm});
    num_residuals_ += 1;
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
    // Link i is the block {theta_i, d_i, a_i, alpha_i}; the probe block
    // {probe_x, probe_y, l} follows the links.
    const bool probe = id.kind == ParameterKind::kProbeX || id.kind == ParameterKind::kProbeY ||
                       id.kind == ParameterKind::kProbeL;
    e.block = probe ? n : id.joint - 1;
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
      default:
        e.index = 2;
        break;  // a_i, l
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
  column_.resize(blocks_.size());
  for (size_t b = 0; b < blocks_.size(); ++b) column_[b].assign(TangentSize(b), -1);
  for (size_t k = 0; k < counted_.size(); ++k) {
    const ParameterEntry& e = entries_[counted_[k]];
    column_[e.block][e.index] = static_cast<int>(k);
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
  for (Pose& pose : poses_) {
    pose.loss_scale = type == LossType::kNone ? 0.0 : scale_mm * pose.inv_sigma.mean();
  }
}

double CalibrationProblem::MeanSigmaMm() const {
  double sum = 0.0;
  for (const Pose& pose : poses_) sum += 1.0 / pose.inv_sigma.mean();
  return poses_.empty() ? 1.0 : sum / poses_.size();
}

CalibrationProblem::Point CalibrationProblem::Prepare() const {
  Point point;
  const int n = base_model_.num_joints();
  const double* links[kMaxJoints];
  for (int i = 0; i < n; ++i) links[i] = blocks_[i]->values.data();
  const bool framed = rotation_block_ >= 0;
  point.Set(n, links, blocks_[probe_block_]->values.data(),
            framed ? blocks_[rotation_block_]->values.data() : nullptr,
            framed ? blocks_[translation_block_]->values.data() : nullptr);
  for (size_t s = 0; s < seat_names_.size(); ++s) {
    const std::vector<double>& v = blocks_[first_seat_block_ + s]->values;
    point.seats.emplace_back(v[0], v[1], v[2]);
  }
  return point;
}

int CalibrationProblem::num_chunks() const {
  const int pose_chunks = (num_pose_blocks() + kPosesPerChunk - 1) / kPosesPerChunk;
  return pose_chunks + (lengths_.empty() ? 0 : 1);
}

double CalibrationProblem::EvaluateRows(const Point& point, int begin, int end, bool apply_loss,
                                        double* r, Eigen::MatrixXd* j) const {
  double cost = 0.0;
  if (begin < 0) {  // the lengths
    for (size_t k = 0; k < lengths_.size(); ++k) {
      const Length& l = lengths_[k];
      const Eigen::Vector3d diff = point.seats[l.from] - point.seats[l.to];
      const double norm = diff.norm();
      r[k] = (norm - l.length_mm) * l.inv_sigma;
      cost += 0.5 * r[k] * r[k];
      if (!j) continue;
      const Eigen::Vector3d u = norm > 0.0 ? Eigen::Vector3d(diff / norm) : Eigen::Vector3d::Zero();
      for (int a = 0; a < 3; ++a) {
        const int from = column_[first_seat_block_ + l.from][a];
        const int to = column_[first_seat_block_ + l.to][a];
        if (from >= 0) (*j)(k, from) += u[a] * l.inv_sigma;
        if (to >= 0) (*j)(k, to) -= u[a] * l.inv_sigma;
      }
    }
    return cost;
  }
  const int n = point.n;
  const int arm_columns = 4 * n + 3;
  double dtip[3 * (4 * kMaxJoints + 3)];
  const bool apply = apply_loss && loss_type_ != LossType::kNone;
  for (int k = begin; k < end; ++k) {
    const Pose& pose = poses_[k];
    double tip[3];
    point.Tip(&joint_cos_sin_[pose.cos_sin], tip, j ? dtip : nullptr);
    double* res = r + 3 * (k - begin);
    const Eigen::Vector3d v = PoseError(point, pose, tip);
    for (int a = 0; a < 3; ++a) res[a] = v[a] * pose.inv_sigma[a];
    const double s = res[0] * res[0] + res[1] * res[1] + res[2] * res[2];
    double scale = 1.0;
    if (apply) {
      double rho, rho1;
      Loss(loss_type_, pose.loss_scale, s, &rho, &rho1);
      cost += 0.5 * rho;
      scale = std::sqrt(rho1);
      for (int a = 0; a < 3; ++a) res[a] *= scale;
    } else {
      cost += 0.5 * s;
    }
    if (!j) continue;
    const int row = 3 * (k - begin);
    // Whitening and loss scaling of each of the three rows.
    const double w[3] = {pose.inv_sigma[0] * scale, pose.inv_sigma[1] * scale,
                         pose.inv_sigma[2] * scale};
    auto put = [&](int column, const double* derivative) {
      if (column < 0) return;
      for (int a = 0; a < 3; ++a) (*j)(row + a, column) = derivative[a] * w[a];
    };
    if (point.framed && pose.seat < 0) {
      const Eigen::Matrix3d& rot = point.rotation;
      for (int c = 0; c < arm_columns; ++c) {
        const Eigen::Vector3d d = rot * Eigen::Map<const Eigen::Vector3d>(dtip + 3 * c);
        put(column_[c < 4 * n ? c / 4 : probe_block_][c < 4 * n ? c % 4 : c - 4 * n], d.data());
      }
      const Eigen::Vector3d base = Eigen::Vector3d(tip[0], tip[1], tip[2]) + point.translation;
      for (int axis = 0; axis < 3; ++axis) {
        const Eigen::Vector3d d_rotation = rot * Eigen::Vector3d::Unit(axis).cross(base);
        const Eigen::Vector3d d_translation = rot.col(axis);
        put(column_[rotation_block_][axis], d_rotation.data());
        put(column_[translation_block_][axis], d_translation.data());
      }
    } else {
      for (int c = 0; c < 4 * n; ++c) put(column_[c / 4][c % 4], dtip + 3 * c);
      for (int c = 0; c < 3; ++c) put(column_[probe_block_][c], dtip + 3 * (4 * n + c));
      if (pose.seat >= 0) {
        for (int axis = 0; axis < 3; ++axis) {
          const double d[3] = {axis == 0 ? -1.0 : 0.0, axis == 1 ? -1.0 : 0.0,
                               axis == 2 ? -1.0 : 0.0};
          put(column_[first_seat_block_ + pose.seat][axis], d);
        }
      }
    }
  }
  return cost;
}

void CalibrationProblem::EvaluateChunks(int num_threads, bool apply_loss, bool with_jacobian,
                                        const std::function<void(const ChunkRows&)>& use) const {
  const Point point = Prepare();
  const int pose_chunks = (num_pose_blocks() + kPosesPerChunk - 1) / kPosesPerChunk;
  ForEachChunk(num_chunks(), num_threads, [&](int c) {
    ChunkRows chunk;
    chunk.index = c;
    const bool lengths = c >= pose_chunks;
    const int begin = lengths ? -1 : c * kPosesPerChunk;
    const int end = lengths ? -1 : std::min(num_pose_blocks(), begin + kPosesPerChunk);
    chunk.first_row = lengths ? 3 * num_pose_blocks() : 3 * begin;
    const int rows = lengths ? static_cast<int>(lengths_.size()) : 3 * (end - begin);
    Eigen::MatrixXd j;
    if (with_jacobian) j.setZero(rows, num_counted());
    Eigen::VectorXd r(rows);
    chunk.cost =
        EvaluateRows(point, begin, end, apply_loss, r.data(), with_jacobian ? &j : nullptr);
    chunk.residuals = &r;
    chunk.jacobian = with_jacobian ? &j : nullptr;
    use(chunk);
  });
}

void CalibrationProblem::EvaluateDense(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals,
                                       int num_threads, bool apply_loss) const {
  Eigen::VectorXd r(num_residuals_);
  if (jacobian) jacobian->setZero(num_residuals_, num_counted());
  EvaluateChunks(num_threads, apply_loss, jacobian != nullptr, [&](const ChunkRows& chunk) {
    const int rows = static_cast<int>(chunk.residuals->size());
    r.segment(chunk.first_row, rows) = *chunk.residuals;
    if (jacobian) {
      jacobian->middleRows(chunk.first_row, rows) = *chunk.jacobian;
    }
  });
  if (residuals) *residuals = std::move(r);
}

void CalibrationProblem::Evaluate(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals,
                                  int num_threads) const {
  EvaluateDense(jacobian, residuals, num_threads, false);
}

void CalibrationProblem::EvaluateRobust(Eigen::MatrixXd* jacobian, Eigen::VectorXd* residuals,
                                        int num_threads) const {
  EvaluateDense(jacobian, residuals, num_threads, true);
}

double CalibrationProblem::Cost(int num_threads) const {
  std::vector<double> costs(num_chunks(), 0.0);
  EvaluateChunks(num_threads, true, false,
                 [&](const ChunkRows& chunk) { costs[chunk.index] = chunk.cost; });
  double cost = 0.0;
  for (double c : costs) cost += c;  // in chunk order: deterministic
  return cost;
}

std::vector<Eigen::Vector3d> CalibrationProblem::PoseErrors(int num_threads) const {
  const Point point = Prepare();
  std::vector<Eigen::Vector3d> errors(poses_.size());
  const int pose_chunks = (num_pose_blocks() + kPosesPerChunk - 1) / kPosesPerChunk;
  ForEachChunk(pose_chunks, num_threads, [&](int c) {
    const int end = std::min(num_pose_blocks(), (c + 1) * kPosesPerChunk);
    for (int k = c * kPosesPerChunk; k < end; ++k) {
      double tip[3];
      point.Tip(&joint_cos_sin_[poses_[k].cos_sin], tip, nullptr);
      errors[k] = PoseError(point, poses_[k], tip);
    }
  });
  return errors;
}

std::vector<double> CalibrationProblem::Values() const {
  std::vector<double> values;
  for (const auto& b : blocks_) values.insert(values.end(), b->values.begin(), b->values.end());
  return values;
}

std::vector<double> CalibrationProblem::PoseResidualNorms(int num_threads) const {
  Eigen::VectorXd r;
  EvaluateDense(nullptr, &r, num_threads, false);
  std::vector<double> norms(poses_.size());
  for (size_t k = 0; k < norms.size(); ++k) norms[k] = r.segment<3>(3 * k).norm();
  return norms;
}

void CalibrationProblem::NormalEquations(int num_threads, Eigen::MatrixXd* jtj,
                                         Eigen::VectorXd* jtr, double* cost) const {
  const int p = num_counted();
  const int count = num_chunks();
  std::vector<Eigen::MatrixXd> chunk_jtj(count);
  std::vector<Eigen::VectorXd> chunk_jtr(count);
  std::vector<double> chunk_cost(count, 0.0);
  EvaluateChunks(num_threads, true, true, [&](const ChunkRows& chunk) {
    const int c = chunk.index;
    chunk_cost[c] = chunk.cost;
    chunk_jtj[c].setZero(p, p);
    chunk_jtj[c].selfadjointView<Eigen::Lower>().rankUpdate(chunk.jacobian->transpose());
    chunk_jtr[c].noalias() = chunk.jacobian->transpose() * *chunk.residuals;
  });
  jtj->setZero(p, p);
  jtr->setZero(p);
  *cost = 0.0;
  for (int c = 0; c < count; ++c) {  // in chunk order: deterministic
    *jtj += chunk_jtj[c];
    *jtr += chunk_jtr[c];
    *cost += chunk_cost[c];
  }
  *jtj = jtj->selfadjointView<Eigen::Lower>();
}

JacobianFactor CalibrationProblem::Factor(bool apply_loss, int num_threads) const {
  const int p = num_counted();
  const int count = num_chunks();
  // Each chunk's R (p×p; fewer rows than p are padded with zeros).
  std::vector<Eigen::MatrixXd> chunk_r(count);
  // (In place: the chunk's Jacobian is not needed afterwards.)
  auto triangle = [p](Eigen::MatrixXd& a) {
    Eigen::MatrixXd r = Eigen::MatrixXd::Zero(p, p);
    if (a.rows() >= p) {
      const Eigen::HouseholderQR<Eigen::Ref<Eigen::MatrixXd>> qr(a);
      r = qr.matrixQR().topRows(p).triangularView<Eigen::Upper>();
    } else {
      r.topRows(a.rows()) = a;
    }
    return r;
  };
  EvaluateChunks(num_threads, apply_loss, true,
                 [&](const ChunkRows& chunk) { chunk_r[chunk.index] = triangle(*chunk.jacobian); });
  JacobianFactor factor;
  factor.num_rows = num_residuals_;
  factor.r = count > 0 ? chunk_r[0] : Eigen::MatrixXd::Zero(p, p);
  Eigen::MatrixXd stacked(2 * p, p);
  for (int c = 1; c < count; ++c) {  // merged in chunk order: deterministic
    stacked.topRows(p) = factor.r;
    stacked.bottomRows(p) = chunk_r[c];
    factor.r = triangle(stacked);
  }
  return factor;
}

void CalibrationProblem::ApplyStep(const std::vector<int>& free, const Eigen::VectorXd& step) {
  double omega[3] = {0, 0, 0};
  bool rotate = false;
  for (size_t k = 0; k < free.size(); ++k) {
    const ParameterEntry& e = entries_[counted_[free[k]]];
    if (e.block == rotation_block_) {
      omega[e.index] = step[k];
      rotate = true;
    } else {
      blocks_[e.block]->values[e.index] += step[k];
    }
  }
  if (rotate) {
    std::vector<double>& q = blocks_[rotation_block_]->values;
    double updated[4];
    BaseFrameRotationManifold().Plus(q.data(), omega, updated);
    q.assign(updated, updated + 4);
  }
}

SolverSummary CalibrationProblem::Solve(const std::vector<bool>& held,
                                        const SolverOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  SolverSummary summary;
  std::vector<int> free;
  for (int k = 0; k < num_counted(); ++k) {
    if (!held[k]) free.push_back(k);
  }
  const int q = static_cast<int>(free.size());
  auto finish = [&](const char* termination, const std::string& message) {
    summary.termination = termination;
    summary.message = message;
    summary.time_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return summary;
  };
  Eigen::MatrixXd jtj_all;
  Eigen::VectorXd jtr_all;
  double cost = 0.0;
  // The normal equations of the free columns at the current values.
  Eigen::MatrixXd normal(q, q);
  Eigen::VectorXd gradient(q);
  auto linearise = [&]() {
    NormalEquations(options.num_threads, &jtj_all, &jtr_all, &cost);
    ++summary.jacobian_evaluations;
    for (int a = 0; a < q; ++a) {
      gradient[a] = jtr_all[free[a]];
      for (int b = 0; b < q; ++b) normal(a, b) = jtj_all(free[a], free[b]);
    }
  };
  linearise();
  summary.initial_cost = summary.final_cost = cost;
  if (!std::isfinite(cost)) return finish("FAILURE", "the cost at the start is not finite");
  if (q == 0) return finish("CONVERGENCE", "no free parameters");
  double radius = options.initial_trust_region_radius;
  double decrease_factor = 2.0;
  std::vector<std::vector<double>> saved(blocks_.size());
  for (summary.iterations = 0; summary.iterations < options.max_iterations;) {
    if (cost == 0.0) return finish("CONVERGENCE", "zero cost");
    if (gradient.cwiseAbs().maxCoeff() <= options.gradient_tolerance) {
      return finish("CONVERGENCE", "gradient tolerance reached");
    }
    // Jacobi scaling, then (Ns + diag(Ns)/radius)·y = −gs (Ceres's LM step,
    // diagonal clamped to [1e-6, 1e32]).
    Eigen::VectorXd scale(q);
    for (int a = 0; a < q; ++a) scale[a] = 1.0 / (1.0 + std::sqrt(std::max(0.0, normal(a, a))));
    Eigen::MatrixXd lhs = scale.asDiagonal() * normal * scale.asDiagonal();
    for (int a = 0; a < q; ++a) {
      lhs(a, a) += std::min(std::max(lhs(a, a), 1e-6), 1e32) / radius;
    }
    const Eigen::VectorXd step =
        scale.cwiseProduct(lhs.ldlt().solve(-scale.cwiseProduct(gradient)));
    ++summary.iterations;
    const double predicted = -(gradient.dot(step) + 0.5 * step.dot(normal * step));
    if (!step.allFinite() || !(predicted > 0.0)) {
      radius /= decrease_factor;
      decrease_factor *= 2.0;
      if (radius < 1e-32) return finish("CONVERGENCE", "minimum trust region radius reached");
      continue;
    }
    double x_norm = 0.0;
    for (int k : free) {
      const ParameterEntry& e = entries_[counted_[k]];
      const double v = e.block == rotation_block_ ? 0.0 : blocks_[e.block]->values[e.index];
      x_norm += v * v;
    }
    if (step.norm() <=
        options.parameter_tolerance * (std::sqrt(x_norm) + options.parameter_tolerance)) {
      return finish("CONVERGENCE", "parameter tolerance reached");
    }
    for (size_t b = 0; b < blocks_.size(); ++b) saved[b] = blocks_[b]->values;
    ApplyStep(free, step);
    // The cost alone first: a rejected step costs no derivatives.
    const double trial = Cost(options.num_threads);
    ++summary.residual_evaluations;
    const double relative_decrease = (cost - trial) / predicted;
    if (std::isfinite(trial) && relative_decrease > 1e-3) {
      const double previous = cost;
      radius = std::min(
          1e16, radius / std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * relative_decrease - 1.0, 3)));
      decrease_factor = 2.0;
      linearise();
      summary.final_cost = cost;
      if (std::abs(previous - cost) <= options.function_tolerance * previous) {
        return finish("CONVERGENCE", "function tolerance reached");
      }
    } else {
      for (size_t b = 0; b < blocks_.size(); ++b) blocks_[b]->values = saved[b];
      radius /= decrease_factor;
      decrease_factor *= 2.0;
      if (radius < 1e-32) return finish("CONVERGENCE", "minimum trust region radius reached");
    }
  }
  return finish("NO_CONVERGENCE", "maximum number of iterations reached");
}

// One pose as a Ceres residual block, with the analytic Jacobian (ambient
// coordinates; the quaternion's through 4·J_tangent·PlusJacobianᵀ, whose
// product with PlusJacobian is J_tangent since PlusJacobianᵀ·PlusJacobian =
// I/4).
class PoseCostFunction final : public ceres::CostFunction {
 public:
  PoseCostFunction(const CalibrationProblem* problem, int pose) : problem_(problem), pose_(pose) {
    const int n = problem->base_model_.num_joints();
    set_num_residuals(3);
    for (int i = 0; i < n; ++i) mutable_parameter_block_sizes()->push_back(kLinkBlockSize);
    mutable_parameter_block_sizes()->push_back(kProbeBlockSize);
    const CalibrationProblem::Pose& p = problem->poses_[pose];
    if (p.seat >= 0) {
      mutable_parameter_block_sizes()->push_back(3);
    } else if (problem->rotation_block_ >= 0) {
      mutable_parameter_block_sizes()->push_back(4);
      mutable_parameter_block_sizes()->push_back(3);
    }
  }

  bool Evaluate(const double* const* parameters, double* residuals,
                double** jacobians) const override {
    const CalibrationProblem& problem = *problem_;
    const CalibrationProblem::Pose& pose = problem.poses_[pose_];
    const int n = problem.base_model_.num_joints();
    const bool framed = pose.seat < 0 && problem.rotation_block_ >= 0;
    CalibrationProblem::Point point;
    point.Set(n, parameters, parameters[n], framed ? parameters[n + 1] : nullptr,
              framed ? parameters[n + 2] : nullptr);
    double tip[3], dtip[3 * (4 * kMaxJoints + 3)];
    if (pose.seat >= 0) point.seats.assign(problem.seat_names_.size(), Eigen::Vector3d::Zero());
    if (pose.seat >= 0)
      point.seats[pose.seat] = Eigen::Map<const Eigen::Vector3d>(parameters[n + 1]);
    point.Tip(&problem.joint_cos_sin_[pose.cos_sin], tip, jacobians ? dtip : nullptr);
    const Eigen::Vector3d v = CalibrationProblem::PoseError(point, pose, tip);
    for (int a = 0; a < 3; ++a) residuals[a] = v[a] * pose.inv_sigma[a];
    if (!jacobians) return true;
    const Eigen::Matrix3d rot = framed ? point.rotation : Eigen::Matrix3d::Identity();
    auto row_major = [&](int block, int size, int column, const Eigen::Vector3d& d) {
      if (!jacobians[block]) return;
      for (int a = 0; a < 3; ++a) jacobians[block][a * size + column] = d[a] * pose.inv_sigma[a];
    };
    for (int c = 0; c < 4 * n + 3; ++c) {
      const Eigen::Vector3d d = rot * Eigen::Map<const Eigen::Vector3d>(dtip + 3 * c);
      if (c < 4 * n)
        row_major(c / 4, 4, c % 4, d);
      else
        row_major(n, 3, c - 4 * n, d);
    }
    if (pose.seat >= 0) {
      for (int axis = 0; axis < 3; ++axis) row_major(n + 1, 3, axis, -Eigen::Vector3d::Unit(axis));
    } else if (framed) {
      const Eigen::Vector3d base = Eigen::Vector3d(tip[0], tip[1], tip[2]) + point.translation;
      Eigen::Matrix3d tangent;
      for (int axis = 0; axis < 3; ++axis) {
        tangent.col(axis) = rot * Eigen::Vector3d::Unit(axis).cross(base);
        row_major(n + 2, 3, axis, rot.col(axis));
      }
      double plus[12];  // row-major 4×3
      BaseFrameRotationManifold().PlusJacobian(parameters[n + 1], plus);
      const Eigen::Map<const Eigen::Matrix<double, 4, 3, Eigen::RowMajor>> plus_jacobian(plus);
      const Eigen::Matrix<double, 3, 4> ambient = 4.0 * tangent * plus_jacobian.transpose();
      for (int c = 0; c < 4; ++c) row_major(n + 1, 4, c, ambient.col(c));
    }
    return true;
  }

 private:
  const CalibrationProblem* problem_;
  int pose_;
};

namespace {

// Calibrated length (|c_A − c_B| − L) / σ_L.
class LengthCostFunction final : public ceres::SizedCostFunction<1, 3, 3> {
 public:
  LengthCostFunction(double length_mm, double inv_sigma)
      : length_mm_(length_mm), inv_sigma_(inv_sigma) {}
  bool Evaluate(const double* const* parameters, double* residuals,
                double** jacobians) const override {
    const Eigen::Vector3d diff = Eigen::Map<const Eigen::Vector3d>(parameters[0]) -
                                 Eigen::Map<const Eigen::Vector3d>(parameters[1]);
    const double norm = diff.norm();
    residuals[0] = (norm - length_mm_) * inv_sigma_;
    if (!jacobians) return true;
    const Eigen::Vector3d u = norm > 0.0 ? Eigen::Vector3d(diff / norm) : Eigen::Vector3d::Zero();
    for (int a = 0; a < 3; ++a) {
      if (jacobians[0]) jacobians[0][a] = u[a] * inv_sigma_;
      if (jacobians[1]) jacobians[1][a] = -u[a] * inv_sigma_;
    }
    return true;
  }

 private:
  double length_mm_, inv_sigma_;
};

}  // namespace

std::unique_ptr<ceres::Problem> CalibrationProblem::BuildMaskedProblem(
    const std::vector<bool>& held) const {
  auto problem = std::make_unique<ceres::Problem>();
  const std::vector<double*> pointers = BlockPointers();
  for (size_t b = 0; b < blocks_.size(); ++b) {
    const int size = static_cast<int>(blocks_[b]->values.size());
    problem->AddParameterBlock(pointers[b], size);
    std::vector<int> fixed;
    std::array<bool, 3> free_axes{};
    for (int i = 0; i < TangentSize(b); ++i) {
      const int column = column_[b][i];
      const bool constant = column < 0 || held[column];
      if (constant) fixed.push_back(i);
      if (i < 3) free_axes[i] = !constant;
    }
    if (static_cast<int>(fixed.size()) == TangentSize(b)) {
      problem->SetParameterBlockConstant(pointers[b]);
    } else if (static_cast<int>(b) == rotation_block_) {
      problem->SetManifold(pointers[b], new BaseFrameRotationManifold(free_axes));
    } else if (!fixed.empty()) {
      problem->SetManifold(pointers[b], new ceres::SubsetManifold(size, fixed));
    }
  }
  const int n = base_model_.num_joints();
  for (size_t k = 0; k < poses_.size(); ++k) {
    std::vector<double*> blocks(pointers.begin(), pointers.begin() + n + 1);
    if (poses_[k].seat >= 0) {
      blocks.push_back(pointers[first_seat_block_ + poses_[k].seat]);
    } else if (rotation_block_ >= 0) {
      blocks.push_back(pointers[rotation_block_]);
      blocks.push_back(pointers[translation_block_]);
    }
    ceres::LossFunction* loss = nullptr;
    if (loss_type_ == LossType::kHuber) loss = new ceres::HuberLoss(poses_[k].loss_scale);
    if (loss_type_ == LossType::kCauchy) loss = new ceres::CauchyLoss(poses_[k].loss_scale);
    problem->AddResidualBlock(new PoseCostFunction(this, static_cast<int>(k)), loss, blocks);
  }
  for (const Length& l : lengths_) {
    problem->AddResidualBlock(new LengthCostFunction(l.length_mm, l.inv_sigma), nullptr,
                              pointers[first_seat_block_ + l.from],
                              pointers[first_seat_block_ + l.to]);
  }
  return problem;
}

}  // namespace armcal
