#include "armcal/plan/planner.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>

#include "armcal/calib/calibration_problem.h"
#include "armcal/calib/calibrator.h"
#include "armcal/calib/identifiability.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/sim/random.h"

namespace armcal {
namespace {

// Relative size of the ridge that keeps M invertible before the poses
// determine every parameter (a fraction of the mean information of one pose).
constexpr double kRidge = 1e-6;

std::string Format(const char* fmt, double value) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), fmt, value);
  return buffer;
}

// The probe points of `poses` as reference points of the calibration problem
// (noise-free, at the model's own FK; in the instrument `frame` when not
// null).
Observations AsPoints(const ArmModel& model, const std::vector<Eigen::VectorXd>& poses,
                      const BaseFrame* frame) {
  Observations data;
  data.num_joints = model.num_joints();
  data.points.reserve(poses.size());
  for (const Eigen::VectorXd& q : poses) {
    ReferencePoint p;
    p.joints_rad = q;
    p.position_mm = ProbePosition(model, q.data());
    if (frame) p.position_mm = frame->ToInstrument(p.position_mm);
    data.points.push_back(std::move(p));
  }
  return data;
}

// The calibration problem's options for the named parameters, with the
// instrument `frame` estimated from its value when not null.
CalibrationProblem::Options ProblemOptions(const std::vector<std::string>& names,
                                           const BaseFrame* frame, double sigma_mm) {
  CalibrationProblem::Options options;
  options.default_sigma_mm = sigma_mm;
  options.estimate_base_frame = frame != nullptr;
  if (frame) options.initial_frame = *frame;
  for (const std::string& name : names) {
    if (name == "probe_x" || name == "probe_y") options.count_probe_xy = true;
  }
  return options;
}

// For each name, its column in the problem's Jacobians (counted() order), or
// -1 for a name the problem does not count (a frame parameter without a
// frame): a zero column.
std::vector<Eigen::Index> ColumnsOf(const CalibrationProblem& problem,
                                    const std::vector<std::string>& names) {
  std::vector<Eigen::Index> columns;
  for (const std::string& name : names) {
    const int entry = problem.Find(name);
    const auto column = std::find(problem.counted().begin(), problem.counted().end(), entry) -
                        problem.counted().begin();
    columns.push_back(entry >= 0 && column < problem.num_counted() ? column : -1);
  }
  return columns;
}

// The columns `columns` of `matrix` (zero where -1).
Eigen::MatrixXd Columns(const Eigen::MatrixXd& matrix, const std::vector<Eigen::Index>& columns) {
  Eigen::MatrixXd out = Eigen::MatrixXd::Zero(matrix.rows(), columns.size());
  for (size_t k = 0; k < columns.size(); ++k) {
    if (columns[k] >= 0) out.col(k) = matrix.col(columns[k]);
  }
  return out;
}

// The Jacobian (3 rows per pose) of the poses' residuals whitened by
// sigma_mm w.r.t. the named parameters (columns in that order), by
// ceres::Problem::Evaluate of the calibration problem.
Eigen::MatrixXd JacobianOf(const ArmModel& model, const std::vector<Eigen::VectorXd>& poses,
                           const std::vector<std::string>& names, const BaseFrame* frame,
                           double sigma_mm) {
  if (poses.empty()) return Eigen::MatrixXd::Zero(0, names.size());
  const CalibrationProblem problem(model, AsPoints(model, poses, frame),
                                   ProblemOptions(names, frame, sigma_mm));
  Eigen::MatrixXd jacobian;
  problem.Evaluate(false, 1, &jacobian, nullptr);
  return Columns(jacobian, ColumnsOf(problem, names));
}

// The information that observations already made give the named
// parameters: JᵀJ of their whitened residuals (σ from the file, else
// sigma_mm) at the nominal model, by the calibration problem's Factor, with
// the positions of the free seats (`seats`, prior precisions
// `seat_precision`) marginalised (Schur complement). A seat's position is
// unknown: its touches inform the arm only by how they differ, and by the
// lengths between seats.
Eigen::MatrixXd InformationOf(const ArmModel& model, const Observations& data,
                              const std::vector<std::string>& names,
                              const std::vector<std::string>& seats,
                              const std::vector<double>& seat_precision, const BaseFrame* frame,
                              double sigma_mm) {
  if (data.num_poses() == 0) return Eigen::MatrixXd::Zero(names.size(), names.size());
  const CalibrationProblem problem(model, data, ProblemOptions(names, frame, sigma_mm));
  const JacobianFactor factor = problem.Factor(false, 1);  // RᵀR = JᵀJ
  const Eigen::MatrixXd r_arm = Columns(factor.r, ColumnsOf(problem, names));
  const Eigen::MatrixXd information = r_arm.transpose() * r_arm;
  if (seats.empty()) return information;
  const Eigen::MatrixXd r_seats = Columns(factor.r, ColumnsOf(problem, seats));
  const Eigen::MatrixXd cross = r_arm.transpose() * r_seats;
  Eigen::MatrixXd seat_information = r_seats.transpose() * r_seats;
  seat_information.diagonal() +=
      Eigen::Map<const Eigen::VectorXd>(seat_precision.data(), seat_precision.size());
  // Positive definite: every seat is touched, each touch informs it fully.
  return information - cross * seat_information.ldlt().solve(cross.transpose());
}

bool Contains(const std::vector<std::string>& list, const std::string& name) {
  return std::find(list.begin(), list.end(), name) != list.end();
}

// M⁻¹ of a symmetric positive definite M, or nullopt.
std::optional<Eigen::MatrixXd> Inverse(const Eigen::MatrixXd& m) {
  const Eigen::LLT<Eigen::MatrixXd> llt(m);
  if (llt.info() != Eigen::Success) return std::nullopt;
  Eigen::MatrixXd inverse = llt.solve(Eigen::MatrixXd::Identity(m.rows(), m.cols()));
  if (!inverse.allFinite()) return std::nullopt;
  return inverse;
}

// The whitened rows of every candidate, grouped by axis: rows a·n … a·n+n−1
// of `all` are the residuals a of the n candidates (3n × q), so that one
// product serves every candidate and axis.
struct CandidateRows {
  explicit CandidateRows(const Eigen::MatrixXd& jacobian)
      : n(jacobian.rows() / 3), all(jacobian.rows(), jacobian.cols()) {
    for (Eigen::Index c = 0; c < n; ++c) {
      for (int a = 0; a < 3; ++a) all.row(a * n + c) = jacobian.row(3 * c + a);
    }
  }
  // J_c (3 × q) of candidate c.
  Eigen::Matrix<double, 3, Eigen::Dynamic> Of(Eigen::Index c) const {
    Eigen::Matrix<double, 3, Eigen::Dynamic> j(3, all.cols());
    for (int a = 0; a < 3; ++a) j.row(a) = all.row(a * n + c);
    return j;
  }
  // J_cᵀ·J_c of candidate c.
  Eigen::MatrixXd Information(Eigen::Index c) const {
    const auto j = Of(c);
    return j.transpose() * j;
  }
  Eigen::Index size() const { return n; }
  Eigen::Index n;
  Eigen::MatrixXd all;
};

// The criterion of planner.h: Value of an information matrix, and for every
// candidate how much adding it lowers the value (Gains, from M⁻¹).
class Criterion {
 public:
  // mean_information: m̄_kk, the mean diagonal of one candidate's JᵀJ;
  // workspace: A of the V-optimal criterion.
  Criterion(PlanCriterion kind, const Eigen::VectorXd& mean_information,
            const Eigen::MatrixXd& workspace)
      : kind_(kind), weight_(mean_information), workspace_(workspace) {}

  double Value(const Eigen::MatrixXd& m) const {
    if (kind_ == PlanCriterion::kD) {
      const Eigen::VectorXd d = weight_.cwiseSqrt().cwiseInverse();
      const Eigen::LLT<Eigen::MatrixXd> llt(d.asDiagonal() * m * d.asDiagonal());
      if (llt.info() != Eigen::Success) return INFINITY;
      return -2.0 * llt.matrixLLT().diagonal().array().log().sum();
    }
    const auto inverse = Inverse(m);
    if (!inverse) return INFINITY;
    return (*inverse * Weight()).trace();
  }

  // Every candidate's rows times M⁻¹ (and G = M⁻¹·Λ·M⁻¹): the products
  // its gain needs, kept current as poses join and leave M.
  using Pairs = std::array<std::array<Eigen::ArrayXd, 3>, 3>;  // entries a ≤ b, per candidate
  struct Scan {
    Eigen::MatrixXd p, g;
    Eigen::MatrixXd u, t;  // R·P, R·G (3n × q, grouped by axis as R)
    Pairs s, k;            // S and K of every candidate (Gains)
  };
  // The scan of M, P = M⁻¹, into *scan (its buffers are reused).
  void Prepare(const Eigen::MatrixXd& p, const CandidateRows& rows, Scan* out) const {
    Scan& scan = *out;
    const Eigen::Index n = rows.n;
    scan.p = p;
    scan.u.noalias() = rows.all * p;
    if (kind_ != PlanCriterion::kD) {
      scan.g = p * Weight() * p;
      scan.t.noalias() = rows.all * scan.g;
    }
    for (int a = 0; a < 3; ++a) {
      for (int b = a; b < 3; ++b) {
        const auto rows_b = rows.all.middleRows(b * n, n);
        scan.s[a][b] = RowDots(scan.u.middleRows(a * n, n), rows_b) + (a == b ? 1.0 : 0.0);
        if (kind_ != PlanCriterion::kD) scan.k[a][b] = RowDots(scan.t.middleRows(a * n, n), rows_b);
      }
    }
  }

  // For every candidate c: the decrease of Value when its rows J_c join M.
  // −log det falls by log det(S), S = I + J_c·P·J_cᵀ; trace(P·Λ) falls by
  // trace(S⁻¹·K), K = J_c·P·Λ·P·J_cᵀ (Woodbury). All candidates at once:
  // products of the scan, then the 3×3 algebra on columns of numbers.
  Eigen::ArrayXd Gains(const Scan& scan) const { return FromPairs(scan.s, scan.k); }

  // The same for M without chosen candidate `without`.
  Eigen::ArrayXd GainsWithout(const Scan& scan, const CandidateRows& rows,
                              Eigen::Index without) const {
    Pairs s = scan.s, k = scan.k;
    ChangePairs(ChangeOf(scan, rows, without, -1.0), rows.n, &s, &k);
    return FromPairs(s, k);
  }

  // *scan after candidate c joins (sign +1) or leaves (−1) M: a rank-3
  // update, a few times cheaper than Prepare. Rounding accumulates: Prepare
  // afresh now and then.
  void Update(const CandidateRows& rows, Eigen::Index c, double sign, Scan* scan) const {
    const Change change = ChangeOf(*scan, rows, c, sign);
    ChangePairs(change, rows.n, &scan->s, &scan->k);
    const auto z = change.zh.leftCols<3>();
    const auto v = change.vy.leftCols<3>();
    const Eigen::MatrixXd czt = change.c * z.transpose();
    if (kind_ != PlanCriterion::kD) {
      // G' = G − z·C·hᵀ − h·C·zᵀ + z·CEC·zᵀ, and R·G' by the same terms.
      const auto h = change.zh.rightCols<3>();
      const auto y = change.vy.rightCols<3>();
      const Eigen::MatrixXd cht_cecz = change.c * h.transpose() - change.cec * z.transpose();
      scan->g.noalias() -= z * cht_cecz;
      scan->g.noalias() -= h * czt;
      scan->t.noalias() -= v * cht_cecz;
      scan->t.noalias() -= y * czt;
    }
    scan->u.noalias() -= v * czt;
    scan->p.noalias() -= z * czt;
  }

 private:
  // Candidate c's rows J_c joining (sign +1) or leaving (−1) M, by
  // Woodbury: with z = P·J_cᵀ and C = (sign·I + J_c·z)⁻¹, P' = P − z·C·zᵀ,
  // and every product of the scan changes by terms in v = R·z and y = R·h,
  // h = G·J_cᵀ (3n × 3 each: one product of R with six columns, none with
  // a q × q matrix).
  struct Change {
    Eigen::MatrixXd zh;      // [z, h] (q × 6; q × 3 for D)
    Eigen::MatrixXd vy;      // R·[z, h]
    Eigen::Matrix3d c, cec;  // C, and C·E·C with E = zᵀ·Λ·z = J_c·h
  };
  Change ChangeOf(const Scan& scan, const CandidateRows& rows, Eigen::Index c, double sign) const {
    const bool trace = kind_ != PlanCriterion::kD;
    const Eigen::Matrix<double, 3, Eigen::Dynamic> jc = rows.Of(c);
    Change change;
    change.zh.resize(jc.cols(), trace ? 6 : 3);
    change.zh.leftCols<3>().noalias() = scan.p * jc.transpose();
    change.c = (sign * Eigen::Matrix3d::Identity() + jc * change.zh.leftCols<3>()).inverse();
    if (trace) {
      change.zh.rightCols<3>().noalias() = scan.g * jc.transpose();
      change.cec = change.c * (jc * change.zh.rightCols<3>()) * change.c;
    }
    change.vy.noalias() = rows.all * change.zh;
    return change;
  }
  // S' = S − V·C·Vᵀ and K' = K − V·C·Yᵀ − Y·C·Vᵀ + V·CEC·Vᵀ, with V and Y
  // candidate c's rows of v and y.
  void ChangePairs(const Change& change, Eigen::Index n, Pairs* s, Pairs* k) const {
    const bool trace = kind_ != PlanCriterion::kD;
    auto v = [&](int a) { return change.vy.block(a * n, 0, n, 3); };
    auto y = [&](int a) { return change.vy.block(a * n, 3, n, 3); };
    for (int a = 0; a < 3; ++a) {
      const Eigen::MatrixXd vc = v(a) * change.c;
      Eigen::MatrixXd yc, vcec;
      if (trace) {
        yc = y(a) * change.c;
        vcec = v(a) * change.cec;
      }
      for (int b = a; b < 3; ++b) {
        (*s)[a][b] -= RowDots(vc, v(b));
        if (trace) (*k)[a][b] += RowDots(vcec, v(b)) - RowDots(vc, y(b)) - RowDots(yc, v(b));
      }
    }
  }

  // Row c of x times row c of y, every c. Column by column: contiguous,
  // vectorised (a rowwise() reduction of the column-major product strides
  // across it).
  static Eigen::ArrayXd RowDots(const Eigen::Ref<const Eigen::MatrixXd>& x,
                                const Eigen::Ref<const Eigen::MatrixXd>& y) {
    Eigen::ArrayXd out = Eigen::ArrayXd::Zero(x.rows());
    for (Eigen::Index j = 0; j < x.cols(); ++j) out += x.col(j).array() * y.col(j).array();
    return out;
  }

  // log det S (D), or trace(S⁻¹K) = Σ adj(S)_ab·K_ab / det S (A, V).
  Eigen::ArrayXd FromPairs(const Pairs& s, const Pairs& k) const {
    const Eigen::ArrayXd adj00 = s[1][1] * s[2][2] - s[1][2] * s[1][2];
    const Eigen::ArrayXd adj11 = s[0][0] * s[2][2] - s[0][2] * s[0][2];
    const Eigen::ArrayXd adj22 = s[0][0] * s[1][1] - s[0][1] * s[0][1];
    const Eigen::ArrayXd adj01 = s[0][2] * s[1][2] - s[0][1] * s[2][2];
    const Eigen::ArrayXd adj02 = s[0][1] * s[1][2] - s[0][2] * s[1][1];
    const Eigen::ArrayXd adj12 = s[0][1] * s[0][2] - s[0][0] * s[1][2];
    const Eigen::ArrayXd det = s[0][0] * adj00 + s[0][1] * adj01 + s[0][2] * adj02;
    if (kind_ == PlanCriterion::kD) return det.log();
    return (adj00 * k[0][0] + adj11 * k[1][1] + adj22 * k[2][2] +
            2.0 * (adj01 * k[0][1] + adj02 * k[0][2] + adj12 * k[1][2])) /
           det;
  }

  // Λ of the trace criteria: diag(m̄) (A: the scaled variances) or A (V).
  Eigen::MatrixXd Weight() const {
    if (kind_ == PlanCriterion::kA) return weight_.asDiagonal();
    return workspace_;
  }

  PlanCriterion kind_;
  Eigen::VectorXd weight_;
  Eigen::MatrixXd workspace_;
};

// The information of the chosen candidates on top of `base`.
Eigen::MatrixXd Information(const Eigen::MatrixXd& base, const CandidateRows& rows,
                            const std::vector<int>& chosen) {
  Eigen::MatrixXd m = base;
  for (int c : chosen) m += rows.Information(c);
  return m;
}

// The candidate of highest gain among those `allowed`; ties to the lower index.
int Best(const Eigen::ArrayXd& gains, const std::vector<bool>& allowed) {
  int best = -1;
  for (Eigen::Index c = 0; c < gains.size(); ++c) {
    if (allowed[c] && std::isfinite(gains[c]) && (best < 0 || gains[c] > gains[best])) {
      best = static_cast<int>(c);
    }
  }
  return best;
}

// M and its scan, kept current by rank-3 updates, and prepared afresh
// every kUpdatesPerPrepare changes so that rounding cannot accumulate.
class Design {
 public:
  static constexpr int kUpdatesPerPrepare = 8;
  Design(const Criterion& criterion, const CandidateRows& rows, Eigen::MatrixXd m)
      : criterion_(criterion), rows_(rows), m_(std::move(m)) {}

  // Makes the scan that of M; false if M is not invertible.
  bool Current() {
    if (updates_ < kUpdatesPerPrepare) return true;
    const auto p = Inverse(m_);
    if (!p) return false;
    criterion_.Prepare(*p, rows_, &scan_);
    updates_ = 0;
    return true;
  }
  // Candidate c joins (sign +1) or leaves (−1) M.
  void Change(int c, double sign) {
    m_ += sign * rows_.Information(c);
    if (++updates_ < kUpdatesPerPrepare) criterion_.Update(rows_, c, sign, &scan_);
  }
  const Criterion::Scan& scan() const { return scan_; }

 private:
  const Criterion& criterion_;
  const CandidateRows& rows_;
  Eigen::MatrixXd m_;
  Criterion::Scan scan_;
  int updates_ = kUpdatesPerPrepare;  // prepare first
};

// Greedy: `count` of the allowed candidates, each lowering the criterion of
// `start` plus those before it the most.
std::vector<int> Greedy(const Criterion& criterion, const Eigen::MatrixXd& start,
                        const CandidateRows& rows, std::vector<bool> allowed, int count) {
  std::vector<int> chosen;
  Design design(criterion, rows, start);
  for (int step = 0; step < count && design.Current(); ++step) {
    const int best = Best(criterion.Gains(design.scan()), allowed);
    if (best < 0) break;
    chosen.push_back(best);
    allowed[best] = false;
    design.Change(best, +1.0);
  }
  return chosen;
}

}  // namespace

const char* PlanCriterionName(PlanCriterion criterion) {
  switch (criterion) {
    case PlanCriterion::kD:
      return "d";
    case PlanCriterion::kA:
      return "a";
    case PlanCriterion::kV:
      return "v";
  }
  return "?";
}

bool PlanOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (num_poses < 1) return fail("num_poses must be at least 1");
  if (!(noise_mm > 0.0) || !std::isfinite(noise_mm)) return fail("noise_mm must be a σ > 0 mm");
  if (num_workspace_poses < 1) return fail("num_workspace_poses must be at least 1");
  if (max_exchange_passes < 0) return fail("max_exchange_passes must be ≥ 0");
  if (!(min_joint_range_deg >= 0.0)) return fail("min_joint_range_deg must be ≥ 0");
  if (!(prior_length_mm >= 0.0) || !(prior_angle_rad >= 0.0) || !std::isfinite(prior_length_mm) ||
      !std::isfinite(prior_angle_rad)) {
    return fail("prior σ must be a finite number > 0 (0: the model's)");
  }
  return true;
}

std::string PlanSummary::BriefReport() const {
  return "armcal_plan: " + std::to_string(greedy_steps) + " greedy steps, " +
         std::to_string(exchange_passes) + " exchange passes, " + std::to_string(swaps) +
         " swaps, " + Format("%.3f", time_s) + " s";
}

std::vector<Eigen::VectorXd> RandomCandidates(const ArmModel& model, int count, uint64_t seed) {
  sim::Rng rng(seed);
  std::vector<Eigen::VectorXd> poses(std::max(0, count), Eigen::VectorXd(model.num_joints()));
  for (Eigen::VectorXd& q : poses) {
    for (int j = 0; j < model.num_joints(); ++j) {
      const JointLimit limit = model.LimitOf(j);
      q[j] = rng.Uniform(limit.min, limit.max);
    }
  }
  return poses;
}

std::optional<PlanResult> PlanPoses(const ArmModel& model,
                                    const std::vector<Eigen::VectorXd>& candidates,
                                    const PlanOptions& options, std::string* error) {
  const auto start = std::chrono::steady_clock::now();
  auto fail = [error](const std::string& message) -> std::optional<PlanResult> {
    if (error) *error = message;
    return std::nullopt;
  };
  std::string why;
  if (!options.IsValid(&why)) return fail(why);
  if (!model.IsValid(&why)) return fail("model: " + why);
  if (static_cast<int>(candidates.size()) < options.num_poses) {
    return fail("--num_poses=" + std::to_string(options.num_poses) + " is more than the " +
                std::to_string(candidates.size()) + " candidate poses");
  }
  const int n = model.num_joints();
  auto invalid = [n](const Eigen::VectorXd& q, const std::string& what) {
    return q.size() != n || !q.allFinite() ? what + " with " + std::to_string(q.size()) +
                                                 " readings or a non-finite one, for a model of " +
                                                 std::to_string(n) + " joints"
                                           : std::string();
  };
  for (const Eigen::VectorXd& q : candidates) {
    if (const std::string e = invalid(q, "a candidate pose"); !e.empty()) return fail(e);
  }
  Observations existing = options.existing;
  if (existing.num_poses() > 0 && existing.num_joints != n) {
    return fail("the existing poses have " + std::to_string(existing.num_joints) +
                " joints, the model " + std::to_string(n));
  }
  std::vector<ReferencePoint> measured;  // existing points with positions
  for (const ReferencePoint& p : existing.points) {
    if (const std::string e = invalid(p.joints_rad, "an existing pose"); !e.empty()) return fail(e);
    if (p.position_mm.allFinite()) measured.push_back(p);
  }
  // The instrument's frame: where Calibrate will start, fitted to the
  // existing points measured in it; else the arm's base frame (then the
  // frame's predictions are for an instrument there, the arm's for any).
  std::optional<BaseFrame> frame;
  if (options.estimate_base_frame) {
    frame = measured.size() >= 3 ? FitBaseFrame(model, measured) : BaseFrame();
  }
  const BaseFrame* instrument = frame ? &*frame : nullptr;
  // The existing observations at the model's FK: their measured values do
  // not count (AnalyzeStructure checks the rest).
  for (ReferencePoint& p : existing.points) {
    p.position_mm = ProbePosition(model, p.joints_rad.data());
    if (frame) p.position_mm = frame->ToInstrument(p.position_mm);
  }
  for (const SeatTouch& t : existing.seat_touches) {
    if (const std::string e = invalid(t.joints_rad, "an existing seat touch"); !e.empty()) {
      return fail(e);
    }
  }

  // The same structural analysis and mask as Calibrate, for the existing
  // observations with reference points added (it checks the observations).
  CalibrationOptions calibration;
  calibration.fix = options.fix;
  calibration.free = options.free;
  calibration.estimate_base_frame = options.estimate_base_frame;
  calibration.use_model_prior = options.use_model_prior;
  calibration.prior_length_mm = options.prior_length_mm;
  calibration.prior_angle_rad = options.prior_angle_rad;
  const std::vector<Eigen::VectorXd> few(
      candidates.begin(), candidates.begin() + std::min<size_t>(3, candidates.size()));
  Observations combined = AsPoints(model, few, instrument);
  combined.points.insert(combined.points.end(), existing.points.begin(), existing.points.end());
  combined.seat_touches = existing.seat_touches;
  combined.lengths = existing.lengths;
  const auto mask = AnalyzeStructure(model, combined, calibration, error);
  if (!mask) return std::nullopt;
  PlanResult result;
  result.criterion = options.criterion;
  result.held = mask->held;
  result.warnings = mask->warnings;
  std::vector<double> prior_precision;  // 1/σ² per free parameter, internal units
  std::vector<std::string> seats;       // the free seat coordinates, marginalised
  std::vector<double> seat_precision;
  for (size_t c = 0; c < mask->parameters.size(); ++c) {
    const std::string& name = mask->parameters[c];
    if (Contains(mask->held, name)) continue;
    const auto kind = CalibrationParameterKind(name, model);
    const double sigma = mask->prior_sigma[c];
    const double precision = sigma > 0.0 ? 1.0 / (sigma * sigma) : 0.0;
    if (kind == ParameterKind::kSeat) {
      seats.push_back(name);
      seat_precision.push_back(precision);
      continue;
    }
    result.parameters.push_back(name);
    result.units.push_back(kind ? FileUnit(*kind) : "mm");
    result.prior_sigma.push_back(kind ? ToFileUnits(*kind, sigma) : sigma);
    prior_precision.push_back(precision);
  }
  const std::vector<std::string>& names = result.parameters;
  const int q = static_cast<int>(names.size());
  if (q == 0) {
    return fail(
        "every parameter is held (--fix and the couplings): the calibration will "
        "estimate nothing, so there is nothing to plan for");
  }

  // Whitened rows of every candidate; the existing observations'
  // information; the workspace's unwhitened JᵀJ w.r.t. the arm's parameters
  // (frame columns zero).
  const Eigen::MatrixXd candidate_jacobian =
      JacobianOf(model, candidates, names, instrument, options.noise_mm);
  const CandidateRows rows(candidate_jacobian);
  const Eigen::MatrixXd existing_information =
      InformationOf(model, existing, names, seats, seat_precision, instrument, options.noise_mm);
  if (!existing_information.allFinite()) {
    const SourceLocation& from =
        existing.points.empty() ? existing.seat_touches[0].source : existing.points[0].source;
    return fail((from.file.empty() ? "" : from.file + ": ") +
                "the information of the existing poses is not finite: is a σ far too small?");
  }
  const Eigen::MatrixXd workspace_rows =
      JacobianOf(model, RandomCandidates(model, options.num_workspace_poses, 2 * options.seed + 1),
                 names, nullptr, 1.0);
  const Eigen::MatrixXd workspace =
      workspace_rows.transpose() * workspace_rows / options.num_workspace_poses;
  const Eigen::VectorXd mean_information = candidate_jacobian.colwise().squaredNorm().transpose() /
                                           static_cast<double>(candidates.size());
  const Eigen::MatrixXd base =
      existing_information +
      Eigen::MatrixXd(Eigen::Map<const Eigen::VectorXd>(prior_precision.data(), q).asDiagonal());

  // What the candidates cannot do.
  for (int j = 0; j < n; ++j) {
    double lo = INFINITY, hi = -INFINITY;
    for (const Eigen::VectorXd& c : candidates) {
      lo = std::min(lo, c[j]);
      hi = std::max(hi, c[j]);
    }
    if (RadToDeg(hi - lo) < options.min_joint_range_deg) {
      result.warnings.push_back("no candidate moves joint " + std::to_string(j + 1) +
                                " more than " + Format("%g", options.min_joint_range_deg) + "°");
    }
  }
  {
    std::vector<ParameterUnit> units;
    for (const std::string& name : names) {
      const auto kind = CalibrationParameterKind(name, model);
      units.push_back(kind && IsAngle(*kind) ? ParameterUnit::kRadian : ParameterUnit::kMillimetre);
    }
    const IdentifiabilityAnalysis all = AnalyzeJacobian(candidate_jacobian, names, units, {});
    std::vector<int> order(q);
    for (int k = 0; k < q; ++k) order[k] = k;
    const std::vector<int> determined = SelectIndependent(all, order);
    for (int k = 0; k < q; ++k) {
      if (std::find(determined.begin(), determined.end(), k) == determined.end()) {
        result.warnings.push_back("the candidates cannot determine " + names[k] +
                                  ": no plan from them will");
      }
    }
  }

  // Greedy from the existing poses (with a ridge), exchange, reorder.
  const Criterion criterion(options.criterion, mean_information, workspace);
  const Eigen::MatrixXd ridge = base + Eigen::MatrixXd(kRidge * mean_information.asDiagonal());
  std::vector<bool> allowed(candidates.size(), true);
  std::vector<int> chosen = Greedy(criterion, ridge, rows, allowed, options.num_poses);
  result.summary.greedy_steps = static_cast<int>(chosen.size());
  if (static_cast<int>(chosen.size()) < options.num_poses) {
    return fail("could not plan " + std::to_string(options.num_poses) +
                " poses: the candidates' information is not finite (is noise_mm far too small or "
                "large?)");
  }
  for (int c : chosen) allowed[c] = false;
  Design design(criterion, rows, Information(ridge, rows, chosen));
  for (int pass = 0; pass < options.max_exchange_passes; ++pass) {
    ++result.summary.exchange_passes;
    bool improved = false;
    for (int& pose : chosen) {
      if (!design.Current()) break;
      const Eigen::ArrayXd gains = criterion.GainsWithout(design.scan(), rows, pose);
      const int best = Best(gains, allowed);
      // Swap only for a clear improvement: rounding must not cycle.
      if (best < 0 || !(gains[best] > gains[pose] + 1e-9 * std::abs(gains[pose]) + 1e-15)) {
        continue;
      }
      design.Change(pose, -1.0);
      design.Change(best, +1.0);
      allowed[pose] = true;
      allowed[best] = false;
      pose = best;
      ++result.summary.swaps;
      improved = true;
    }
    if (!improved) break;
  }
  {
    Eigen::MatrixXd chosen_jacobian(3 * chosen.size(), q);
    for (size_t k = 0; k < chosen.size(); ++k) {
      chosen_jacobian.middleRows<3>(3 * k) = candidate_jacobian.middleRows<3>(3 * chosen[k]);
    }
    const std::vector<int> order =
        Greedy(criterion, ridge, CandidateRows(chosen_jacobian),
               std::vector<bool>(chosen.size(), true), options.num_poses);
    for (int k : order) result.poses.push_back(chosen[k]);
  }

  // The predictions: the plan, as many random candidates, the existing poses.
  // (structurally: false when the poses' kinds cannot determine every free
  // parameter, whatever M's rounding says.)
  auto predict = [&](const std::vector<int>& poses, bool structurally = true) {
    PlanPrediction prediction;
    prediction.num_poses = static_cast<int>(poses.size());
    const Eigen::MatrixXd information = Information(base, rows, poses);
    const auto covariance = structurally ? Inverse(information) : std::nullopt;
    prediction.determined = covariance.has_value();
    if (!covariance) {
      prediction.criterion = INFINITY;
      prediction.point_rms_mm = INFINITY;
      prediction.condition_number = INFINITY;
      return prediction;
    }
    prediction.criterion = criterion.Value(information);
    for (int k = 0; k < q; ++k) {
      const auto kind = CalibrationParameterKind(names[k], model);
      const double sd = std::sqrt((*covariance)(k, k));
      prediction.stddev.push_back(kind ? ToFileUnits(*kind, sd) : sd);
    }
    prediction.point_rms_mm = std::sqrt(std::max(0.0, (*covariance * workspace).trace()));
    const Eigen::VectorXd d = information.diagonal().cwiseSqrt().cwiseInverse();
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(
        d.asDiagonal() * information * d.asDiagonal(), Eigen::EigenvaluesOnly);
    const Eigen::VectorXd& values = eigen.eigenvalues();
    prediction.condition_number =
        values[0] > 0.0 ? std::sqrt(values[values.size() - 1] / values[0]) : INFINITY;
    return prediction;
  };
  result.plan = predict(result.poses);
  std::vector<int> shuffled(candidates.size());
  for (size_t k = 0; k < shuffled.size(); ++k) shuffled[k] = static_cast<int>(k);
  sim::Rng rng(2 * options.seed + 2);
  for (size_t k = shuffled.size() - 1; k > 0; --k) {  // Fisher–Yates
    std::swap(shuffled[k], shuffled[static_cast<size_t>(rng.Uniform() * (k + 1)) % (k + 1)]);
  }
  shuffled.resize(options.num_poses);
  result.random = predict(shuffled);
  if (existing.num_poses() > 0) {
    // Alone, the existing observations may be of kinds that cannot determine
    // the plan's parameters (seat touches: theta1, d1, and the scale without
    // a length): Calibrate's structural analysis of them says.
    std::string why;
    const auto alone = AnalyzeStructure(model, existing, calibration, &why);
    std::string missing;
    for (const std::string& name : names) {
      if (alone && (Contains(alone->held, name) || !Contains(alone->parameters, name))) {
        missing += (missing.empty() ? "" : ", ") + name;
      }
    }
    if (!alone) {
      result.warnings.push_back("the existing observations alone cannot be calibrated: " + why);
    } else if (!missing.empty()) {
      result.warnings.push_back("the existing observations alone cannot determine " + missing +
                                " (a calibration from them would hold these)");
    }
    result.existing = predict({}, alone && missing.empty());
  }
  if (frame && measured.size() < 3) {
    result.warnings.push_back(
        "the instrument's placement is not known from measured existing points: the "
        "standard errors of base_* are for an instrument at the arm's base frame (those of the "
        "arm hold wherever it stands)");
  }
  if (!result.plan.determined) {
    result.warnings.push_back(
        "the planned poses do not determine every free parameter: plan more poses, or give "
        "candidates that move every joint");
  }
  result.summary.time_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace armcal
