#include "armcal/plan/planner.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <map>
#include <numeric>
#include <set>
#include <stdexcept>

#include "armcal/calib/calibration_problem.h"
#include "armcal/calib/calibrator.h"
#include "armcal/calib/identifiability.h"
#include "armcal/io/artifacts.h"
#include "armcal/io/number_format.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/sim/inverse_kinematics.h"
#include "armcal/sim/random.h"
#include "common/parallel.h"

namespace armcal {
namespace {

// Relative size of the ridge that keeps M invertible before the poses
// determine every parameter (a fraction of the mean information of one pose).
constexpr double kRidge = 1e-6;

// The candidates as observations of the calibration problem: reference
// points (noise-free, at the model's own FK; in the instrument `frame` when
// not null) and seat touches (the seat where the model puts the probe).
Observations AsObservations(const ArmModel& model, const std::vector<PlanCandidate>& candidates,
                            const BaseFrame* frame) {
  Observations data;
  data.num_joints = model.num_joints();
  for (const PlanCandidate& c : candidates) {
    if (!c.seat.empty()) {
      SeatTouch t;
      t.joints_rad = c.joints_rad;
      t.seat = c.seat;
      data.seat_touches.push_back(std::move(t));
      continue;
    }
    ReferencePoint p;
    p.joints_rad = c.joints_rad;
    p.position_mm = ProbePosition(model, c.joints_rad.data());
    if (frame) p.position_mm = frame->ToInstrument(p.position_mm);
    data.points.push_back(std::move(p));
  }
  return data;
}

std::vector<PlanCandidate> AsCandidates(const std::vector<Eigen::VectorXd>& poses) {
  std::vector<PlanCandidate> candidates(poses.size());
  for (size_t k = 0; k < poses.size(); ++k) candidates[k].joints_rad = poses[k];
  return candidates;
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

// The Jacobian (3 rows per candidate, in their order) of the candidates'
// residuals whitened by sigma_mm w.r.t. the named parameters (columns in
// that order; a seat's coordinates among them), by ceres::Problem::Evaluate
// of the calibration problem.
Eigen::MatrixXd JacobianOf(const ArmModel& model, const std::vector<PlanCandidate>& candidates,
                           const std::vector<std::string>& names, const BaseFrame* frame,
                           double sigma_mm) {
  if (candidates.empty()) return Eigen::MatrixXd::Zero(0, names.size());
  const Observations data = AsObservations(model, candidates, frame);
  const CalibrationProblem problem(model, data, ProblemOptions(names, frame, sigma_mm));
  Eigen::MatrixXd jacobian;
  problem.Evaluate(false, 1, &jacobian, nullptr);
  Eigen::MatrixXd columns = Columns(jacobian, ColumnsOf(problem, names));
  if (data.seat_touches.empty()) return columns;
  // The problem's rows are the points', then the touches'.
  Eigen::MatrixXd ordered(columns.rows(), columns.cols());
  Eigen::Index point = 0, touch = static_cast<Eigen::Index>(data.points.size());
  for (size_t c = 0; c < candidates.size(); ++c) {
    const Eigen::Index from = candidates[c].seat.empty() ? point++ : touch++;
    ordered.middleRows<3>(3 * c) = columns.middleRows<3>(3 * from);
  }
  return ordered;
}

// The whitened rows (R, RᵀR = JᵀJ) of the observations already made,
// w.r.t. the named parameters (a seat's coordinates among them): σ from the
// file, else sigma_mm, at the nominal model, by the calibration problem's
// Factor. A length may join a seat that only candidates touch: a touch
// among `candidates` places it, and its rows are left out.
Eigen::MatrixXd FactorOf(const ArmModel& model, const Observations& existing,
                         const std::vector<PlanCandidate>& candidates,
                         const std::vector<std::string>& names, const BaseFrame* frame,
                         double sigma_mm) {
  if (existing.num_poses() == 0 && existing.lengths.empty()) {
    return Eigen::MatrixXd::Zero(0, names.size());
  }
  Observations data = existing;
  std::set<std::string> touched = TouchedSeats(data.seat_touches);
  std::vector<PlanCandidate> placing;  // a touch of each seat only candidates touch
  for (const ArtifactLength& length : data.lengths) {
    for (const std::string& seat : {length.from, length.to}) {
      if (touched.count(seat)) continue;
      const auto touch = std::find_if(candidates.begin(), candidates.end(),
                                      [&](const PlanCandidate& c) { return c.seat == seat; });
      if (touch == candidates.end()) continue;  // AnalyzeStructure has refused it
      placing.push_back(*touch);
      touched.insert(seat);
    }
  }
  const Observations placed = AsObservations(model, placing, frame);
  data.seat_touches.insert(data.seat_touches.end(), placed.seat_touches.begin(),
                           placed.seat_touches.end());
  const CalibrationProblem problem(model, data, ProblemOptions(names, frame, sigma_mm));
  if (placing.empty()) return Columns(problem.Factor(false, 1).r, ColumnsOf(problem, names));
  // The problem's rows: the points', the touches' (the placing ones last),
  // the lengths'.
  Eigen::MatrixXd jacobian;
  problem.Evaluate(false, 1, &jacobian, nullptr);
  const Eigen::MatrixXd columns = Columns(jacobian, ColumnsOf(problem, names));
  const Eigen::Index kept = 3 * static_cast<Eigen::Index>(existing.num_poses());
  const Eigen::Index lengths = static_cast<Eigen::Index>(data.lengths.size());
  Eigen::MatrixXd rows(kept + lengths, columns.cols());
  rows << columns.topRows(kept), columns.bottomRows(lengths);
  return rows;
}

// The lengths between two seats of `touched` (armcal_calibrate refuses the
// others).
std::vector<ArtifactLength> LengthsBetween(const std::vector<ArtifactLength>& lengths,
                                           const std::set<std::string>& touched) {
  std::vector<ArtifactLength> between;
  for (const ArtifactLength& l : lengths) {
    if (touched.count(l.from) && touched.count(l.to)) between.push_back(l);
  }
  return between;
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

// Whether M determines every parameter: the smallest eigenvalue of M with
// unit diagonal above 1e-12 (each parameter's σ then at most 10⁶ times the
// σ it would have if the others were known). M holds J's singular values
// squared, so a singular M shows rounding, 1e-16, where armcal_calibrate's
// rank threshold (1e-8 on J's) would look. Cholesky pivots are no such test:
// 5 poses (15 equations) for 17 parameters factored with no pivot below
// 1.5e-11, and 11 poses for 34 with one of 1e-16.
bool DeterminesEveryParameter(const Eigen::MatrixXd& m) {
  if (!(m.diagonal().array() > 0.0).all()) return false;
  const Eigen::VectorXd d = m.diagonal().cwiseSqrt().cwiseInverse();
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(d.asDiagonal() * m * d.asDiagonal(),
                                                             Eigen::EigenvaluesOnly);
  return eigen.info() == Eigen::Success && eigen.eigenvalues()[0] > 1e-12;
}

// The whitened rows of every candidate, grouped by axis: rows a·n … a·n+n−1
// of `all` are the residuals a of the n candidates (3n × q), so that one
// product serves every candidate and axis; and the seat each touches.
struct CandidateRows {
  // seat: per candidate, the first of its seat's columns after the arm's
  // (Criterion), −1 for a point.
  CandidateRows(const Eigen::MatrixXd& jacobian, std::vector<int> seat)
      : n(jacobian.rows() / 3), all(jacobian.rows(), jacobian.cols()), seat(std::move(seat)) {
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
  std::vector<int> seat;
};

// The criterion of planner.h: Value of an information matrix, and for every
// candidate how much adding it lowers the value (Gains, from M⁻¹).
class Criterion {
 public:
  // mean_information: m̄_kk, the mean diagonal of one candidate's JᵀJ;
  // workspace: A of the V-optimal criterion; num_arm: the columns of the
  // arm's parameters, the first (the rest: seat coordinates, 3 per seat).
  Criterion(PlanCriterion kind, const Eigen::VectorXd& mean_information,
            const Eigen::MatrixXd& workspace, Eigen::Index num_arm)
      : kind_(kind), weight_(mean_information), workspace_(workspace), num_arm_(num_arm) {
    weight_.tail(weight_.size() - num_arm_).setZero();  // the seats' variances do not count
  }

  PlanCriterion kind() const { return kind_; }

  double Value(const Eigen::MatrixXd& m) const {
    if (kind_ == PlanCriterion::kD) {
      // log det of the arm's Schur complement = log det M − log det M_ss.
      const Eigen::VectorXd d = Scaling();
      const Eigen::MatrixXd scaled = d.asDiagonal() * m * d.asDiagonal();
      const Eigen::LLT<Eigen::MatrixXd> llt(scaled);
      if (llt.info() != Eigen::Success) return INFINITY;
      double value = -2.0 * llt.matrixLLT().diagonal().array().log().sum();
      if (const Eigen::Index k = m.rows() - num_arm_; k > 0) {
        const Eigen::LLT<Eigen::MatrixXd> seats(scaled.bottomRightCorner(k, k));
        if (seats.info() != Eigen::Success) return INFINITY;
        value += 2.0 * seats.matrixLLT().diagonal().array().log().sum();
      }
      return value;
    }
    const auto inverse = Inverse(m);
    if (!inverse) return INFINITY;
    return (*inverse * Weight()).trace();
  }

  // D: Gains counts the growth of log det M, the seats' own block M_ss
  // too; this subtracts, per seat touch, how much log det M_ss grows,
  // log det(I + J_s·(M_ss)⁻¹_s·J_sᵀ) (J_s: its seat block, the same for every
  // touch at the planned σ), so that a gain is the arm's alone.
  // With sign −1, for Losses: a touch leaving M shrinks log det M_ss by
  // −log det(I − J_s·(M_ss)⁻¹_s·J_sᵀ), which its loss gives back.
  void SubtractSeatGrowth(const Eigen::MatrixXd& m, const CandidateRows& rows,
                          Eigen::ArrayXd* gains, double sign = 1.0) const {
    const Eigen::Index k = m.rows() - num_arm_;
    if (kind_ != PlanCriterion::kD || k == 0) return;
    const Eigen::MatrixXd inverse =
        m.bottomRightCorner(k, k).ldlt().solve(Eigen::MatrixXd::Identity(k, k));
    std::vector<double> growth(k, NAN);  // per seat, at its first column
    for (Eigen::Index c = 0; c < rows.n; ++c) {
      const int s = rows.seat[c];
      if (s < 0) continue;
      if (std::isnan(growth[s])) {
        const Eigen::Matrix3d j = rows.Of(c).middleCols<3>(num_arm_ + s);
        growth[s] = sign * std::log((Eigen::Matrix3d::Identity() +
                                     sign * j * inverse.block<3, 3>(s, s) * j.transpose())
                                        .determinant());
      }
      (*gains)[c] -= growth[s];
    }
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

  // For every candidate c in M: the increase of Value when its rows leave
  // M. With I − J_c·P·J_cᵀ = 2I − S: −log det M rises by −log det(2I − S),
  // trace(P·Λ) by trace((2I − S)⁻¹·K) (Woodbury).
  Eigen::ArrayXd Losses(const Scan& scan) const {
    Pairs s = scan.s;
    for (int a = 0; a < 3; ++a) {
      for (int b = a; b < 3; ++b) s[a][b] = (a == b ? 2.0 : 0.0) - s[a][b];
    }
    const Eigen::ArrayXd change = FromPairs(s, scan.k);
    return kind_ == PlanCriterion::kD ? Eigen::ArrayXd(-change) : change;
  }

  // For every candidate c: the decrease of Value when c takes the place of
  // p, a candidate in M (M' = M + J_cᵀJ_c − J_pᵀJ_p). c joins first (as in
  // Gains: S_c, K_c), then p leaves M + J_cᵀJ_c: with X = J_c·P·J_pᵀ and
  // Y = J_c·G·J_pᵀ, I − J_p·P_c·J_pᵀ = L = 2I − S_p + Xᵀ·S_c⁻¹·X, so −log det
  // falls by log det S_c + log det L and trace(P·Λ) by trace(S_c⁻¹·K_c) −
  // trace(L⁻¹·K′), K′ = K_p − Xᵀ·S_c⁻¹·Y − Yᵀ·S_c⁻¹·X + Xᵀ·S_c⁻¹·K_c·S_c⁻¹·X
  // (Woodbury). Every step inverts a matrix at least as well determined as M:
  // through M without p, nearly singular where p alone determines a
  // direction (a plan of barely more equations than parameters), the
  // rounding swamped the gains and the exchanges made such plans worse.
  Eigen::ArrayXd SwapGains(const Scan& scan, const CandidateRows& rows, Eigen::Index p) const {
    const bool trace = kind_ != PlanCriterion::kD;
    // Row a·n + c of vy: row a of J_c times [z, h] of p (its C is not used).
    const Eigen::MatrixXd vy = ChangeOf(scan, rows, p, +1.0).vy;
    const Eigen::Index n = rows.n;
    auto x = [&](int a, int j) { return vy.col(j).segment(a * n, n).array(); };
    auto y = [&](int a, int j) { return vy.col(3 + j).segment(a * n, n).array(); };
    auto sym = [](const Pairs& m, int a, int b) -> const Eigen::ArrayXd& {
      return a <= b ? m[a][b] : m[b][a];
    };
    Eigen::ArrayXd det;
    Pairs s_inv = Adjugate(scan.s, &det);
    Pairs sx, ksx;  // S_c⁻¹·X and K_c·S_c⁻¹·X, every entry
    for (int a = 0; a < 3; ++a) {
      for (int b = a; b < 3; ++b) s_inv[a][b] /= det;
    }
    for (int a = 0; a < 3; ++a) {
      for (int j = 0; j < 3; ++j) {
        sx[a][j] =
            sym(s_inv, a, 0) * x(0, j) + sym(s_inv, a, 1) * x(1, j) + sym(s_inv, a, 2) * x(2, j);
      }
    }
    if (trace) {
      for (int a = 0; a < 3; ++a) {
        for (int j = 0; j < 3; ++j) {
          ksx[a][j] = sym(scan.k, a, 0) * sx[0][j] + sym(scan.k, a, 1) * sx[1][j] +
                      sym(scan.k, a, 2) * sx[2][j];
        }
      }
    }
    Pairs l, k_after;
    for (int i = 0; i < 3; ++i) {
      for (int j = i; j < 3; ++j) {
        l[i][j] = Eigen::ArrayXd::Constant(n, (i == j ? 2.0 : 0.0) - scan.s[i][j][p]);
        if (trace) k_after[i][j] = Eigen::ArrayXd::Constant(n, scan.k[i][j][p]);
        for (int a = 0; a < 3; ++a) {
          l[i][j] += x(a, i) * sx[a][j];
          if (trace) k_after[i][j] += sx[a][i] * (ksx[a][j] - y(a, j)) - sx[a][j] * y(a, i);
        }
      }
    }
    const Eigen::ArrayXd joined = FromPairs(scan.s, scan.k), left = FromPairs(l, k_after);
    return trace ? Eigen::ArrayXd(joined - left) : Eigen::ArrayXd(joined + left);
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

  // The adjugate of every candidate's symmetric S (entries a ≤ b), and *det.
  static Pairs Adjugate(const Pairs& s, Eigen::ArrayXd* det) {
    Pairs adj;
    adj[0][0] = s[1][1] * s[2][2] - s[1][2] * s[1][2];
    adj[1][1] = s[0][0] * s[2][2] - s[0][2] * s[0][2];
    adj[2][2] = s[0][0] * s[1][1] - s[0][1] * s[0][1];
    adj[0][1] = s[0][2] * s[1][2] - s[0][1] * s[2][2];
    adj[0][2] = s[0][1] * s[1][2] - s[0][2] * s[1][1];
    adj[1][2] = s[0][1] * s[0][2] - s[0][0] * s[1][2];
    *det = s[0][0] * adj[0][0] + s[0][1] * adj[0][1] + s[0][2] * adj[0][2];
    return adj;
  }

  // log det S (D), or trace(S⁻¹K) = Σ adj(S)_ab·K_ab / det S (A, V).
  Eigen::ArrayXd FromPairs(const Pairs& s, const Pairs& k) const {
    Eigen::ArrayXd det;
    const Pairs adj = Adjugate(s, &det);
    if (kind_ == PlanCriterion::kD) return det.log();
    return (adj[0][0] * k[0][0] + adj[1][1] * k[1][1] + adj[2][2] * k[2][2] +
            2.0 * (adj[0][1] * k[0][1] + adj[0][2] * k[0][2] + adj[1][2] * k[1][2])) /
           det;
  }

  // Λ of the trace criteria: diag(m̄) (A: the scaled variances) or A (V).
  Eigen::MatrixXd Weight() const {
    if (kind_ == PlanCriterion::kA) return weight_.asDiagonal();
    return workspace_;
  }
  // D of the D criterion: 1/√m̄_kk (1 where no candidate informs column k).
  Eigen::VectorXd Scaling() const {
    Eigen::VectorXd d(weight_.size());
    for (Eigen::Index k = 0; k < d.size(); ++k) {
      d[k] = k < num_arm_ && weight_[k] > 0.0 ? 1.0 / std::sqrt(weight_[k]) : 1.0;
    }
    return d;
  }

  PlanCriterion kind_;
  Eigen::VectorXd weight_;
  Eigen::MatrixXd workspace_;
  Eigen::Index num_arm_;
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
  // Criterion::Gains of M (after Current()).
  Eigen::ArrayXd Gains() const {
    Eigen::ArrayXd gains = criterion_.Gains(scan_);
    criterion_.SubtractSeatGrowth(m_, rows_, &gains);
    return gains;
  }
  // Criterion::Losses of M (after Current()): of the candidates in M.
  Eigen::ArrayXd Losses() const {
    Eigen::ArrayXd losses = criterion_.Losses(scan_);
    criterion_.SubtractSeatGrowth(m_, rows_, &losses, -1.0);
    return losses;
  }
  // How much more than its own a swap's gain must be (rounding must not
  // cycle): 1e-9 of the criterion's value (A, V), or of det M (D: a
  // difference of log det).
  double SwapTolerance() const {
    return 1e-9 * (criterion_.kind() == PlanCriterion::kD ? 1.0 : std::abs(criterion_.Value(m_)));
  }
  // Criterion::SwapGains of chosen candidate p (after Current()). D: each
  // less its seat's growth in M without p, a constant apart from the arm's
  // gain, so that gains compare with p's own (its place kept).
  Eigen::ArrayXd SwapGains(int p) const {
    Eigen::ArrayXd gains = criterion_.SwapGains(scan_, rows_, p);
    criterion_.SubtractSeatGrowth(m_ - rows_.Information(p), rows_, &gains);
    return gains;
  }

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
    const int best = Best(design.Gains(), allowed);
    if (best < 0) break;
    chosen.push_back(best);
    allowed[best] = false;
    design.Change(best, +1.0);
  }
  return chosen;
}

// The order to measure all of `rows`: the reverse of taking them from
// `start` plus all, one at a time, each the one whose loss raises the
// criterion least. (Unlike a greedy order it sees that a seat's first touch
// is worth nothing alone: taking away the second last touch of a seat costs
// little once its last one is gone.)
std::vector<int> BackwardOrder(const Criterion& criterion, const Eigen::MatrixXd& start,
                               const CandidateRows& rows) {
  std::vector<int> all(rows.size());
  std::iota(all.begin(), all.end(), 0);
  std::vector<bool> in(rows.size(), true);
  Design design(criterion, rows, Information(start, rows, all));
  std::vector<int> order;
  while (order.size() < all.size() && design.Current()) {
    const Eigen::ArrayXd losses = -design.Losses();
    const int least = Best(losses, in);
    if (least < 0) break;
    order.push_back(least);
    in[least] = false;
    design.Change(least, -1.0);
  }
  for (int c : all) {
    if (in[c]) order.push_back(c);  // (M singular: in their own order)
  }
  std::reverse(order.begin(), order.end());
  return order;
}

// The kinds of observation, the seats touched and the lengths of `data`:
// what Calibrate's structural analysis depends on.
std::string Signature(const Observations& data) {
  const std::set<std::string> seats = TouchedSeats(data.seat_touches);
  std::string key = data.points.empty() ? "-" : "points";
  for (const std::string& seat : seats) key += "|" + seat;
  for (const ArtifactLength& l : data.lengths) key += "|" + l.from + "~" + l.to;
  return key;
}

// One plan: PlanPoses's state, and its steps in the order it calls them.
class Planning {
 public:
  Planning(const ArmModel& model, const std::vector<PlanCandidate>& candidates,
           const PlanOptions& options)
      : model_(model),
        candidates_(candidates),
        options_(options),
        n_(model.num_joints()),
        existing_(options.existing) {}

  // The options, model, candidates and existing observations, which are then
  // put at the model's FK (in the instrument's frame, fitted to the existing
  // points measured in it).
  bool CheckInputs(std::string* error);
  // The same structural analysis and mask as Calibrate: the free parameters
  // and the columns (the arm's, then the seats' free coordinates).
  bool AnalyzeStructure(std::string* error);
  // The candidates' whitened rows, the existing observations' information,
  // the workspace's, and the base M starts from.
  bool ComputeInformation(std::string* error);
  void WarnWhatTheCandidatesCannotDo();
  // Greedy from the existing poses (with a ridge), exchange, order.
  bool Select(std::string* error);
  // The predictions: the plan, its first k rows, as many random candidates,
  // the existing poses alone.
  void Predict();
  void WarnAboutThePlan();
  PlanResult TakeResult() { return std::move(result_); }

 private:
  bool Fail(std::string* error, const std::string& message) const {
    if (error) *error = message;
    return false;
  }
  // Why readings q (of `what`) are not this model's, or "".
  std::string InvalidReadings(const Eigen::VectorXd& q, const std::string& what) const;
  const BaseFrame* Instrument() const { return frame_ ? &*frame_ : nullptr; }
  // The seats that the existing observations and `poses` touch.
  std::set<std::string> TouchedBy(const std::vector<int>& poses) const;
  // The base of poses that touch the seats `touched`.
  const Eigen::MatrixXd& BaseFor(const std::set<std::string>& touched);
  // The prediction of M = BaseFor(touched) + `rows_information` (of the
  // `num_poses` poses that touch the seats `touched`); `structurally`:
  // false when the poses' kinds cannot determine every free parameter,
  // whatever M's rounding says.
  PlanPrediction PredictFrom(const Eigen::MatrixXd& rows_information,
                             const std::set<std::string>& touched, int num_poses,
                             bool structurally);
  PlanPrediction PredictOf(const std::vector<int>& poses, bool structurally = true);
  // Calibrate's structural analysis of the existing observations and
  // `poses`: `missing`, the free parameters it would hold, "" when none;
  // false when it refuses them.
  bool HeldOf(const std::vector<int>& poses, std::string* missing, std::string* why);
  bool Determined(const std::vector<int>& poses);

  const ArmModel& model_;
  const std::vector<PlanCandidate>& candidates_;
  const PlanOptions& options_;
  const int n_;
  Observations existing_;
  std::vector<ReferencePoint> measured_;  // existing points with positions
  std::optional<BaseFrame> frame_;
  CalibrationOptions calibration_;
  Observations combined_;  // a few candidates and the existing observations
  PlanResult result_;
  std::vector<double> prior_precision_;        // 1/σ² per column, internal units
  std::vector<std::string> seat_coordinates_;  // the free ones: columns after the arm's
  std::vector<std::string> columns_;
  int q_ = 0, q_all_ = 0;  // the arm's columns, all columns
  // Per candidate, the first of its seat's three columns after the arm's, −1
  // for a point.
  std::vector<int> seat_of_;
  bool plans_touches_ = false;
  Eigen::MatrixXd candidate_jacobian_, existing_factor_, existing_information_, workspace_, base_,
      ridge_;
  Eigen::VectorXd mean_information_;  // m̄_kk: the mean diagonal of one candidate's JᵀJ
  std::optional<CandidateRows> rows_;
  std::optional<Criterion> criterion_;
  std::map<std::set<std::string>, Eigen::MatrixXd> bases_;  // BaseFor, per touched set
  struct Analysis {
    bool accepted;
    std::string missing, why;
  };
  std::map<std::string, Analysis> analysed_;  // HeldOf, per signature
};

std::string Planning::InvalidReadings(const Eigen::VectorXd& q, const std::string& what) const {
  return !model_.AreJointReadings(q)
             ? what + " with " + std::to_string(q.size()) + " readings or one not " +
                   kAngleDegRange + ", for a model of " + std::to_string(n_) + " joints"
             : std::string();
}

bool Planning::CheckInputs(std::string* error) {
  std::string why;
  if (!options_.IsValid(&why)) return Fail(error, why);
  if (!model_.IsValid(&why)) return Fail(error, "model: " + why);
  if (static_cast<int>(candidates_.size()) < options_.num_poses) {
    return Fail(error, "--num_poses=" + std::to_string(options_.num_poses) + " is more than the " +
                           std::to_string(candidates_.size()) + " candidate poses");
  }
  for (const PlanCandidate& c : candidates_) {
    if (const std::string e = InvalidReadings(c.joints_rad, "a candidate pose"); !e.empty()) {
      return Fail(error, e);
    }
  }
  std::set<std::string> seats = TouchedSeats(existing_.seat_touches);
  for (const PlanCandidate& c : candidates_) {
    if (!c.seat.empty()) seats.insert(c.seat);
  }
  if (seats.size() > kMaxPlanSeats) {
    return Fail(error, "the candidates and existing poses touch " + std::to_string(seats.size()) +
                           " seats: a plan takes at most " + std::to_string(kMaxPlanSeats) +
                           " (its criterion is dense in their coordinates: 50 take seconds, 100 "
                           "up to a minute and a half)");
  }
  if (existing_.num_poses() > 0 && existing_.num_joints != n_) {
    return Fail(error, "the existing poses have " + std::to_string(existing_.num_joints) +
                           " joints, the model " + std::to_string(n_));
  }
  for (const ReferencePoint& p : existing_.points) {
    if (const std::string e = InvalidReadings(p.joints_rad, "an existing pose"); !e.empty()) {
      return Fail(error, e);
    }
    if (p.position_mm.allFinite()) measured_.push_back(p);
  }
  // The instrument's frame: where Calibrate will start, fitted to the
  // existing points measured in it; else the arm's base frame (then the
  // frame's predictions are for an instrument there, the arm's for any).
  if (options_.estimate_base_frame) {
    frame_ = measured_.size() >= 3 ? FitBaseFrame(model_, measured_) : BaseFrame();
  }
  // The existing observations at the model's FK: their measured values do
  // not count (AnalyzeStructure checks the rest).
  for (ReferencePoint& p : existing_.points) {
    p.position_mm = ProbePosition(model_, p.joints_rad.data());
    if (frame_) p.position_mm = frame_->ToInstrument(p.position_mm);
  }
  for (const SeatTouch& t : existing_.seat_touches) {
    if (const std::string e = InvalidReadings(t.joints_rad, "an existing seat touch"); !e.empty()) {
      return Fail(error, e);
    }
  }
  return true;
}

bool Planning::AnalyzeStructure(std::string* error) {
  // For the existing observations with reference points added (it checks
  // the observations).
  calibration_.fix = options_.fix;
  calibration_.free = options_.free;
  calibration_.estimate_base_frame = options_.estimate_base_frame;
  calibration_.use_model_prior = options_.use_model_prior;
  calibration_.prior_length_mm = options_.prior_length_mm;
  calibration_.prior_angle_rad = options_.prior_angle_rad;
  // (The analysis is generic: a few candidates of each kind show it.)
  std::vector<PlanCandidate> few;
  {
    std::map<std::string, int> taken;  // per seat ("": points)
    for (const PlanCandidate& c : candidates_) {
      if (taken[c.seat]++ < 3) few.push_back(c);
    }
  }
  combined_ = AsObservations(model_, few, Instrument());
  combined_.points.insert(combined_.points.end(), existing_.points.begin(), existing_.points.end());
  combined_.seat_touches.insert(combined_.seat_touches.end(), existing_.seat_touches.begin(),
                                existing_.seat_touches.end());
  combined_.lengths = existing_.lengths;
  const auto mask = armcal::AnalyzeStructure(model_, combined_, calibration_, error);
  if (!mask) return false;
  result_.criterion = options_.criterion;
  result_.held = mask->held;
  result_.warnings = mask->warnings;
  std::vector<double> seat_precision;
  for (size_t c = 0; c < mask->parameters.size(); ++c) {
    const std::string& name = mask->parameters[c];
    if (Contains(mask->held, name)) continue;
    const auto kind = CalibrationParameterKind(name, model_);
    const double sigma = mask->prior_sigma[c];
    const double precision = sigma > 0.0 ? 1.0 / (sigma * sigma) : 0.0;
    if (kind == ParameterKind::kSeat) {
      seat_coordinates_.push_back(name);
      seat_precision.push_back(precision);
      continue;
    }
    result_.parameters.push_back(name);
    result_.units.push_back(kind ? FileUnit(*kind) : "mm");
    result_.prior_sigma.push_back(kind ? ToFileUnits(*kind, sigma) : sigma);
    prior_precision_.push_back(precision);
  }
  prior_precision_.insert(prior_precision_.end(), seat_precision.begin(), seat_precision.end());
  q_ = static_cast<int>(result_.parameters.size());
  if (q_ == 0) {
    return Fail(error,
                "every parameter is held (--fix and the couplings): the calibration will "
                "estimate nothing, so there is nothing to plan for");
  }
  columns_ = result_.parameters;
  columns_.insert(columns_.end(), seat_coordinates_.begin(), seat_coordinates_.end());
  q_all_ = static_cast<int>(columns_.size());
  seat_of_.assign(candidates_.size(), -1);
  for (size_t c = 0; c < candidates_.size(); ++c) {
    if (candidates_[c].seat.empty()) continue;
    const std::string seat = "seat_" + candidates_[c].seat + "_";
    const size_t x = std::find(seat_coordinates_.begin(), seat_coordinates_.end(), seat + "x") -
                     seat_coordinates_.begin();
    if (x + 2 >= seat_coordinates_.size() || seat_coordinates_[x + 1] != seat + "y" ||
        seat_coordinates_[x + 2] != seat + "z") {
      return Fail(error, "--fix holds a coordinate of seat " + candidates_[c].seat +
                             ": the plan is for touches of seats whose coordinates are all free");
    }
    seat_of_[c] = static_cast<int>(x);
  }
  plans_touches_ = std::any_of(seat_of_.begin(), seat_of_.end(), [](int s) { return s >= 0; });
  analysed_[Signature(combined_)] = {true, "", ""};  // the mask's own
  return true;
}

bool Planning::ComputeInformation(std::string* error) {
  // The workspace's JᵀJ is unwhitened and w.r.t. the arm's parameters (frame
  // and seat columns zero).
  candidate_jacobian_ = JacobianOf(model_, candidates_, columns_, Instrument(), options_.noise_mm);
  rows_.emplace(candidate_jacobian_, seat_of_);
  existing_factor_ =
      FactorOf(model_, existing_, candidates_, columns_, Instrument(), options_.noise_mm);
  existing_information_ = existing_factor_.transpose() * existing_factor_;
  if (!existing_information_.allFinite()) {
    const SourceLocation& from = !existing_.points.empty() ? existing_.points[0].source
                                 : !existing_.seat_touches.empty()
                                     ? existing_.seat_touches[0].source
                                     : existing_.lengths[0].source;
    return Fail(error, (from.file.empty() ? "" : from.file + ": ") +
                           "the information of the existing poses is not finite: is a σ far "
                           "too small?");
  }
  const Eigen::MatrixXd workspace_rows = JacobianOf(
      model_,
      AsCandidates(RandomCandidates(model_, options_.num_workspace_poses, 2 * options_.seed + 1)),
      columns_, nullptr, 1.0);
  workspace_ = workspace_rows.transpose() * workspace_rows / options_.num_workspace_poses;
  mean_information_ = candidate_jacobian_.colwise().squaredNorm().transpose() /
                      static_cast<double>(candidates_.size());
  base_ = existing_information_ +
          Eigen::MatrixXd(
              Eigen::Map<const Eigen::VectorXd>(prior_precision_.data(), q_all_).asDiagonal());
  return true;
}

void Planning::WarnWhatTheCandidatesCannotDo() {
  for (int j = 0; j < n_; ++j) {
    std::vector<double> readings;
    readings.reserve(candidates_.size());
    for (const PlanCandidate& c : candidates_) readings.push_back(c.joints_rad[j]);
    if (RadToDeg(JointTravelRad(std::move(readings))) < options_.min_joint_range_deg) {
      result_.warnings.push_back("no candidate moves joint " + std::to_string(j + 1) +
                                 " more than " +
                                 io::FormatPrintf("%g", options_.min_joint_range_deg) + "°");
    }
  }
  // With the existing observations (their lengths fix the scale of
  // touches), the seats' coordinates first (they absorb what touches
  // cannot tell the arm).
  std::vector<ParameterUnit> units;
  for (const std::string& name : columns_) {
    const auto kind = CalibrationParameterKind(name, model_);
    units.push_back(kind && IsAngle(*kind) ? ParameterUnit::kRadian : ParameterUnit::kMillimetre);
  }
  Eigen::MatrixXd stacked(candidate_jacobian_.rows() + existing_factor_.rows(), q_all_);
  stacked << candidate_jacobian_, existing_factor_;
  const IdentifiabilityAnalysis all = AnalyzeJacobian(stacked, columns_, units, {});
  std::vector<int> order;
  for (int k = q_; k < q_all_; ++k) order.push_back(k);
  for (int k = 0; k < q_; ++k) order.push_back(k);
  const std::vector<int> determined = SelectIndependent(all, order);
  for (int k = 0; k < q_; ++k) {
    if (std::find(determined.begin(), determined.end(), k) == determined.end()) {
      result_.warnings.push_back("the candidates cannot determine " + result_.parameters[k] +
                                 ": no plan from them will");
    }
  }
}

bool Planning::Select(std::string* error) {
  const CandidateRows& rows = *rows_;
  criterion_.emplace(options_.criterion, mean_information_, workspace_, q_);
  const Criterion& criterion = *criterion_;
  ridge_ = base_ + Eigen::MatrixXd(kRidge * mean_information_.asDiagonal());
  // Greedy steps see one pose ahead, but a seat's first touch is worth
  // nothing alone (its position absorbs it), nor a length until both its
  // seats are touched: the greedy steps count each seat as touched once
  // already, at no articulation (a precision of 1/σ² on its coordinates),
  // so that they take seats up. The exchanges judge by the criterion itself.
  Eigen::MatrixXd greedy_start = ridge_;
  greedy_start.diagonal().tail(q_all_ - q_).array() +=
      1.0 / (options_.noise_mm * options_.noise_mm);
  std::vector<bool> allowed(candidates_.size(), true);
  std::vector<int> chosen = Greedy(criterion, greedy_start, rows, allowed, options_.num_poses);
  result_.summary.greedy_steps = static_cast<int>(chosen.size());
  if (static_cast<int>(chosen.size()) < options_.num_poses) {
    return Fail(error, "could not plan " + std::to_string(options_.num_poses) +
                           " poses: the candidates' information is not finite (is noise_mm far "
                           "too small or large?)");
  }
  for (int c : chosen) allowed[c] = false;
  Design design(criterion, rows, Information(ridge_, rows, chosen));
  for (int pass = 0; pass < options_.max_exchange_passes; ++pass) {
    ++result_.summary.exchange_passes;
    bool improved = false;
    for (int& pose : chosen) {
      if (!design.Current()) break;
      const Eigen::ArrayXd gains = design.SwapGains(pose);
      const int best = Best(gains, allowed);
      if (best < 0 || !(gains[best] > gains[pose] + design.SwapTolerance())) {
        continue;
      }
      // best joins before pose leaves: M without pose is nearly singular
      // where pose alone determines a direction, and the scan's rank-3
      // update through it would lose every digit (as SwapGains says).
      design.Change(best, +1.0);
      design.Change(pose, -1.0);
      allowed[pose] = true;
      allowed[best] = false;
      pose = best;
      ++result_.summary.swaps;
      improved = true;
    }
    if (!improved) break;
  }
  Eigen::MatrixXd chosen_jacobian(3 * chosen.size(), q_all_);
  std::vector<int> chosen_seat;
  for (size_t k = 0; k < chosen.size(); ++k) {
    chosen_jacobian.middleRows<3>(3 * k) = candidate_jacobian_.middleRows<3>(3 * chosen[k]);
    chosen_seat.push_back(seat_of_[chosen[k]]);
  }
  const std::vector<int> order =
      BackwardOrder(criterion, ridge_, CandidateRows(chosen_jacobian, chosen_seat));
  for (int k : order) result_.poses.push_back(chosen[k]);
  return true;
}

std::set<std::string> Planning::TouchedBy(const std::vector<int>& poses) const {
  std::set<std::string> touched = TouchedSeats(existing_.seat_touches);
  for (int c : poses) {
    if (!candidates_[c].seat.empty()) touched.insert(candidates_[c].seat);
  }
  return touched;
}

// A seat that no pose touches is free to satisfy any length to it, so that
// the length tells the arm nothing (armcal_calibrate refuses it): the
// existing information without such lengths.
const Eigen::MatrixXd& Planning::BaseFor(const std::set<std::string>& touched) {
  auto known = bases_.find(touched);
  if (known != bases_.end()) return known->second;
  Observations kept = existing_;
  kept.lengths = LengthsBetween(existing_.lengths, touched);
  Eigen::MatrixXd kept_base = base_;
  if (kept.lengths.size() != existing_.lengths.size()) {
    const Eigen::MatrixXd factor =
        FactorOf(model_, kept, candidates_, columns_, Instrument(), options_.noise_mm);
    kept_base = base_ - existing_information_ + factor.transpose() * factor;
  }
  return bases_.emplace(touched, std::move(kept_base)).first->second;
}

PlanPrediction Planning::PredictFrom(const Eigen::MatrixXd& rows_information,
                                     const std::set<std::string>& touched, int num_poses,
                                     bool structurally) {
  PlanPrediction prediction;
  prediction.num_poses = num_poses;
  Eigen::MatrixXd information = BaseFor(touched) + rows_information;
  // An untouched seat's block (its prior alone, if any) becomes I, which
  // leaves the arm's block of M⁻¹ as it is.
  for (size_t k = 0; k < seat_coordinates_.size(); ++k) {
    const std::string& name = seat_coordinates_[k];  // seat_<id>_x|y|z
    if (touched.count(name.substr(5, name.size() - 7))) continue;
    information.row(q_ + k).setZero();
    information.col(q_ + k).setZero();
    information(q_ + k, q_ + k) = 1.0;
  }
  const auto covariance =
      structurally && DeterminesEveryParameter(information) ? Inverse(information) : std::nullopt;
  prediction.determined = covariance.has_value();
  if (!covariance) {
    prediction.criterion = INFINITY;
    prediction.point_rms_mm = INFINITY;
    prediction.condition_number = INFINITY;
    return prediction;
  }
  prediction.criterion = criterion_->Value(information);
  for (int k = 0; k < q_; ++k) {
    const auto kind = CalibrationParameterKind(result_.parameters[k], model_);
    const double sd = std::sqrt((*covariance)(k, k));
    prediction.stddev.push_back(kind ? ToFileUnits(*kind, sd) : sd);
    prediction.sigma_inflation.push_back(std::sqrt((*covariance)(k, k) * information(k, k)));
  }
  prediction.point_rms_mm = std::sqrt(std::max(0.0, (*covariance * workspace_).trace()));
  // The arm's information: M itself, or with seats its Schur complement.
  const Eigen::MatrixXd arm =
      q_ == q_all_ ? information : Eigen::MatrixXd(covariance->topLeftCorner(q_, q_).inverse());
  const Eigen::VectorXd d = arm.diagonal().cwiseSqrt().cwiseInverse();
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(d.asDiagonal() * arm * d.asDiagonal(),
                                                             Eigen::EigenvaluesOnly);
  const Eigen::VectorXd& values = eigen.eigenvalues();
  prediction.condition_number =
      values[0] > 0.0 ? std::sqrt(values[values.size() - 1] / values[0]) : INFINITY;
  return prediction;
}

PlanPrediction Planning::PredictOf(const std::vector<int>& poses, bool structurally) {
  return PredictFrom(Information(Eigen::MatrixXd::Zero(q_all_, q_all_), *rows_, poses),
                     TouchedBy(poses), static_cast<int>(poses.size()), structurally);
}

// With seat touches planned, which seats the poses touch decides what they
// determine (a length counts only between touched seats; armcal_calibrate
// refuses one to an untouched seat), for the existing observations alone
// too. The analysis is generic (calibrator.h): it depends on the kinds of
// observation, the seats touched and the lengths, not on the articulations,
// so each such signature is analysed once.
bool Planning::HeldOf(const std::vector<int>& poses, std::string* missing, std::string* why) {
  Observations data = existing_;
  data.num_joints = n_;
  std::vector<PlanCandidate> chosen;
  for (int c : poses) chosen.push_back(candidates_[c]);
  const Observations planned = AsObservations(model_, chosen, Instrument());
  data.points.insert(data.points.end(), planned.points.begin(), planned.points.end());
  data.seat_touches.insert(data.seat_touches.end(), planned.seat_touches.begin(),
                           planned.seat_touches.end());
  data.lengths = LengthsBetween(existing_.lengths, TouchedSeats(data.seat_touches));
  const std::string key = Signature(data);
  auto known = analysed_.find(key);
  if (known == analysed_.end()) {
    Analysis analysis{false, "", ""};
    if (const auto mask = armcal::AnalyzeStructure(model_, data, calibration_, &analysis.why)) {
      analysis.accepted = true;
      for (const std::string& name : result_.parameters) {
        if (Contains(mask->held, name) || !Contains(mask->parameters, name)) {
          analysis.missing += (analysis.missing.empty() ? "" : ", ") + name;
        }
      }
    }
    known = analysed_.emplace(key, analysis).first;
  }
  *missing = known->second.missing;
  if (why) *why = known->second.why;
  return known->second.accepted;
}

bool Planning::Determined(const std::vector<int>& poses) {
  std::string missing;
  return !plans_touches_ || (HeldOf(poses, &missing, nullptr) && missing.empty());
}

void Planning::Predict() {
  result_.plan = PredictOf(result_.poses, Determined(result_.poses));
  // What stopping early buys: the first k rows of the plan, k = 1….
  {
    Eigen::MatrixXd information = Eigen::MatrixXd::Zero(q_all_, q_all_);
    std::set<std::string> touched = TouchedBy({});
    std::vector<int> first;
    bool any_point = false, structurally = false;
    for (int c : result_.poses) {
      information += rows_->Information(c);
      first.push_back(c);
      const size_t before = touched.size();
      const bool had_point = any_point;
      if (candidates_[c].seat.empty()) {
        any_point = true;
      } else {
        touched.insert(candidates_[c].seat);
      }
      // (The structural answer changes only with the kinds and seats.)
      if (first.size() == 1 || touched.size() != before || any_point != had_point) {
        structurally = Determined(first);
      }
      result_.prefix_point_rms_mm.push_back(
          PredictFrom(information, touched, static_cast<int>(first.size()), structurally)
              .point_rms_mm);
    }
  }
  std::vector<int> shuffled(candidates_.size());
  for (size_t k = 0; k < shuffled.size(); ++k) shuffled[k] = static_cast<int>(k);
  sim::Rng rng(2 * options_.seed + 2);
  for (size_t k = shuffled.size() - 1; k > 0; --k) {  // Fisher–Yates
    std::swap(shuffled[k], shuffled[static_cast<size_t>(rng.Uniform() * (k + 1)) % (k + 1)]);
  }
  shuffled.resize(options_.num_poses);
  result_.random = PredictOf(shuffled, Determined(shuffled));
  if (existing_.num_poses() > 0) {
    // Alone, the existing observations may be of kinds that cannot determine
    // the plan's parameters (seat touches: theta1, d1, and the scale without
    // a length).
    std::string why, missing;
    const bool alone = HeldOf({}, &missing, &why);
    if (!alone) {
      result_.warnings.push_back("the existing observations alone cannot be calibrated: " + why);
    } else if (!missing.empty()) {
      result_.warnings.push_back("the existing observations alone cannot determine " + missing +
                                 " (a calibration from them would hold these)");
    }
    result_.existing = PredictOf({}, alone && missing.empty());
  }
}

void Planning::WarnAboutThePlan() {
  if (frame_ && measured_.size() < 3) {
    result_.warnings.push_back(
        "the instrument's placement is not known from measured existing points: the "
        "standard errors of base_* are for an instrument at the arm's base frame (those of the "
        "arm hold wherever it stands)");
  }
  if (plans_touches_) {
    const std::set<std::string> touched = TouchedBy(result_.poses);
    for (const ArtifactLength& l : existing_.lengths) {
      for (const std::string& seat : {l.from, l.to}) {
        if (touched.count(seat)) continue;
        result_.warnings.push_back(
            "the plan touches no seat " + seat + ": the length " + l.from + "–" + l.to +
            " cannot count (leave it out of armcal_calibrate's "
            "--artifacts, which refuses a length to a seat no pose touches)");
        break;
      }
    }
  }
  if (!result_.plan.determined) {
    std::string missing;
    result_.warnings.push_back(
        "the planned poses do not determine every free parameter" +
        (plans_touches_ && HeldOf(result_.poses, &missing, nullptr) && !missing.empty()
             ? " (" + missing + ": touch more seats, or seats with a length between them)"
             : std::string()) +
        ": plan more poses, or give candidates that move every joint");
  }
  if (result_.plan.determined && options_.sigma_inflation_limit > 0.0) {
    std::string weak;
    for (int k = 0; k < q_; ++k) {
      const double inflation = result_.plan.sigma_inflation[k];
      const auto kind = CalibrationParameterKind(result_.parameters[k], model_);
      if (!kind || !IsArmParameter(*kind) || result_.prior_sigma[k] > 0.0 ||
          !(inflation > options_.sigma_inflation_limit)) {
        continue;
      }
      weak += (weak.empty() ? "" : ", ") + result_.parameters[k] + " (" +
              io::FormatPrintf("%.3g", inflation) + "×)";
    }
    if (!weak.empty()) {
      result_.warnings.push_back(
          "the planned poses leave weakly determined: " + weak +
          ": each σ that many times the σ it would have if the other parameters were known "
          "(the data would fix combinations of them, not their values); give candidates that "
          "move the joints further, or priors");
    }
  }
  if (options_.near_parallel_deg > 0.0) {
    // Before measuring is the time to add beta: a plan then determines it.
    for (const auto& [axis, link, angle_deg] :
         NearlyParallelAxesWithoutBeta(model_, options_.near_parallel_deg)) {
      // Unless beta would be coupled too: then no data of these kinds can
      // tell the tilt (axis i + 1 carrying only the probe, on it).
      ArmModel with_beta = model_;
      with_beta.links[link - 1].has_beta = true;
      with_beta.links[link - 1].beta = 0.0;
      const auto beta_mask = armcal::AnalyzeStructure(with_beta, combined_, calibration_, nullptr);
      const std::string beta = "beta" + std::to_string(link);
      if (beta_mask && std::count(beta_mask->held.begin(), beta_mask->held.end(), beta) > 0) {
        continue;
      }
      result_.warnings.push_back(
          "axes " + std::to_string(axis) + " and " + std::to_string(axis + 1) + " are " +
          io::FormatPrintf("%.2f", angle_deg) +
          "° from parallel in the model and no beta describes their tilt, which a real arm's "
          "axes have: give link " +
          std::to_string(link) + " beta: 0 (Hayati) and plan again, so that the plan " +
          "determines " + beta +
          " too (armcal_calibrate without it says whether the data show the tilt)");
    }
  }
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
  // Each message names the field and ends with the value it got.
  if (num_poses < 1) return fail("num_poses must be at least 1" + io::GotValue(num_poses));
  if (!IsSigmaMm(noise_mm)) {
    return fail(std::string("noise_mm must be a σ of ") + kSigmaMmRange + io::GotValue(noise_mm));
  }
  if (num_workspace_poses < 1) {
    return fail("num_workspace_poses must be at least 1" + io::GotValue(num_workspace_poses));
  }
  if (max_exchange_passes < 0) {
    return fail("max_exchange_passes must be ≥ 0" + io::GotValue(max_exchange_passes));
  }
  if (!(min_joint_range_deg >= 0.0)) {
    return fail("min_joint_range_deg must be ≥ 0" + io::GotValue(min_joint_range_deg));
  }
  if (!(sigma_inflation_limit >= 0.0)) {
    return fail("sigma_inflation_limit must be ≥ 0 (0: no check)" +
                io::GotValue(sigma_inflation_limit));
  }
  if (!(near_parallel_deg >= 0.0 && near_parallel_deg < 90.0)) {
    return fail("near_parallel_deg must be in [0, 90)" + io::GotValue(near_parallel_deg));
  }
  if (!std::isfinite(prior_length_mm) || prior_length_mm < 0.0) {
    return fail("prior_length_mm must be a finite σ ≥ 0 (0: the model's)" +
                io::GotValue(prior_length_mm));
  }
  if (!std::isfinite(prior_angle_rad) || prior_angle_rad < 0.0) {
    return fail("prior_angle_rad must be a finite σ ≥ 0 (0: the model's)" +
                io::GotValue(prior_angle_rad));
  }
  return true;
}

std::string PlanSummary::BriefReport() const {
  return "armcal_plan: " + std::to_string(greedy_steps) + " greedy steps, " +
         std::to_string(exchange_passes) + " exchange passes, " + std::to_string(swaps) +
         " swaps, " + io::FormatPrintf("%.3f", time_s) + " s";
}

std::vector<Eigen::VectorXd> RandomCandidates(const ArmModel& model, int count, uint64_t seed) {
  if (count < 0) {
    throw std::invalid_argument("RandomCandidates: count must be at least 0" + io::GotValue(count));
  }
  sim::Rng rng(seed);
  std::vector<Eigen::VectorXd> poses(count);
  for (Eigen::VectorXd& q : poses) q = sim::RandomJointReadings(model, &rng);
  return poses;
}

std::optional<std::vector<PlanCandidate>> SeatCandidates(
    const ArmModel& model, const std::map<std::string, Eigen::Vector3d>& seats_mm, int count,
    uint64_t seed, std::string* error, int num_threads, std::string* unreachable_seat) {
  if (count < 0) {
    if (error) *error = "count must be at least 0" + io::GotValue(count);
    return std::nullopt;
  }
  // Checked here rather than by every inverse kinematics solve.
  std::string why;
  if (!model.IsValid(&why)) {
    if (error) *error = "model: " + why;
    return std::nullopt;
  }
  for (const auto& [name, position] : seats_mm) {
    if (!IsPositionMm(position)) {
      if (error)
        *error = io::DescribeSeat(name, position) + ": a position must lie " + kLengthMmRange;
      return std::nullopt;
    }
  }
  if (seats_mm.empty() || count == 0) return std::vector<PlanCandidate>();
  const std::vector<std::pair<std::string, Eigen::Vector3d>> seats(seats_mm.begin(),
                                                                   seats_mm.end());
  std::vector<std::optional<PlanCandidate>> touches(count);
  auto reach = [&](int k, int attempts) {
    const auto& [name, position] = seats[k % seats.size()];
    sim::Rng rng(seed ^ (0x9E3779B97F4A7C15ULL * static_cast<uint64_t>(k + 1)));
    if (const auto q = sim::ReachPoint(model, position, &rng, attempts)) {
      touches[k] = PlanCandidate{Eigen::Map<const Eigen::VectorXd>(q->data(), q->size()), name};
    }
    return touches[k].has_value();
  };
  // Each seat once first: one out of reach fails at once rather than once per
  // touch. Before a seat is called out of reach, its first touch gets ten
  // times the starts: at the edge of the reach (joint 2 within [0°, 2°]),
  // 2 % of touches miss 20 + 20 starts. Later, a touch whose starts all miss
  // is left out: its seat is reachable.
  constexpr int kAttempts = 20, kFirstTouchAttempts = 200;
  const int first = std::min<int>(count, seats.size());
  for (int k = 0; k < first; ++k) {
    if (reach(k, kAttempts) || reach(k, kFirstTouchAttempts)) continue;
    const auto& [name, position] = seats[k];
    if (unreachable_seat) *unreachable_seat = name;
    if (error) {
      *error = io::DescribeSeat(name, position) +
               ": no articulation within the joint limits reaches it (inverse kinematics of "
               "the nominal model from " +
               std::to_string(kFirstTouchAttempts) + " random starts, and " +
               std::to_string(kFirstTouchAttempts) + " with the limits as bounds of the solve)";
    }
    return std::nullopt;
  }
  internal::ForEachShare(count - first, num_threads, [&](size_t begin, size_t end) {
    for (size_t k = first + begin; k < first + end; ++k) reach(k, kAttempts);
  });
  std::vector<PlanCandidate> reached;
  for (std::optional<PlanCandidate>& touch : touches) {
    if (touch) reached.push_back(std::move(*touch));
  }
  return reached;
}

std::optional<PlanResult> PlanPoses(const ArmModel& model,
                                    const std::vector<Eigen::VectorXd>& candidates,
                                    const PlanOptions& options, std::string* error) {
  return PlanPoses(model, AsCandidates(candidates), options, error);
}

std::optional<PlanResult> PlanPoses(const ArmModel& model,
                                    const std::vector<PlanCandidate>& candidates,
                                    const PlanOptions& options, std::string* error) {
  const auto start = std::chrono::steady_clock::now();
  Planning planning(model, candidates, options);
  if (!planning.CheckInputs(error) || !planning.AnalyzeStructure(error) ||
      !planning.ComputeInformation(error)) {
    return std::nullopt;
  }
  planning.WarnWhatTheCandidatesCannotDo();
  if (!planning.Select(error)) return std::nullopt;
  planning.Predict();
  planning.WarnAboutThePlan();
  PlanResult result = planning.TakeResult();
  result.summary.time_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace armcal
