#include "armcal/calib/calibrator.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <set>
#include <sstream>

#include "armcal/calib/calibration_problem.h"
#include "armcal/calib/covariance.h"
#include "armcal/calib/distributions.h"
#include "armcal/io/number_format.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/sim/inverse_kinematics.h"
#include "armcal/sim/random.h"
#include "calib/calibration.h"

namespace armcal {
namespace internal {
namespace {

constexpr char kNotFinite[] =
    "the residuals or their derivatives are not finite at the current parameter values "
    "(two seats at one position with a length between them?)";

// Σ r² of the whitened residuals (3 per pose, then the lengths) without
// the poses `is_outlier` names.
double SquaresOfInliers(const Eigen::VectorXd& whitened, const std::vector<bool>& is_outlier) {
  const Eigen::Index pose_rows = 3 * static_cast<Eigen::Index>(is_outlier.size());
  double squares = whitened.tail(whitened.size() - pose_rows).squaredNorm();
  for (size_t k = 0; k < is_outlier.size(); ++k) {
    if (!is_outlier[k]) squares += whitened.segment<3>(3 * k).squaredNorm();
  }
  return squares;
}

}  // namespace

Observations GenericPoses(const ArmModel& model, int count, uint64_t seed) {
  sim::Rng rng(seed);
  Observations generic;
  generic.num_joints = model.num_joints();
  for (int i = 0; i < count; ++i) {
    ReferencePoint point;
    point.joints_rad = sim::RandomJointReadings(model, &rng);
    point.position_mm = ProbePosition(model, point.joints_rad.data());
    generic.points.push_back(point);
  }
  return generic;
}

Calibration::Calibration(const ArmModel& nominal, const ArmModel& initial, const Observations& data,
                         const CalibrationOptions& options, CalibrationResult* result)
    : nominal_(nominal),
      initial_(initial),
      data_(data),
      options_(options),
      result_(*result),
      active_(&data) {
  for (const std::string& name : options.free) {
    if (name == "probe_x" || name == "probe_y") problem_options_.count_probe_xy = true;
  }
  problem_options_.default_sigma_mm = options.noise_mm > 0.0 ? options.noise_mm : 1.0;
  problem_options_.estimate_base_frame = options.estimate_base_frame;
  problem_options_.robust_loss = options.loss != LossType::kNone;
  if (options.estimate_base_frame) {
    // Closed-form start (Kabsch/Horn on the initial model).
    problem_options_.initial_frame = FitBaseFrame(initial, data.points);
  }
  problem_ = std::make_unique<CalibrationProblem>(initial, data, problem_options_);
  initial_frame_ = problem_options_.initial_frame;
  initial_seats_ = problem_->CurrentSeats();
  for (int k : problem_->counted()) {
    names_.push_back(problem_->entries()[k].name);
    units_.push_back(problem_->entries()[k].unit);
  }
  hold_reason_.assign(names_.size(), HoldReason::kNone);
  frozen_joints_ = JointRangeWarnings(data, options.min_joint_range_deg, &result_.warnings);
  SeatTouchWarnings(initial, data, options.min_joint_range_deg, &result_.warnings);
  ScaleWarnings(initial, data, &result_.warnings);
}

void Calibration::Mark(const char* stage) {
  const Clock::time_point now = Clock::now();
  const double seconds = std::chrono::duration<double>(now - last_mark_).count();
  last_mark_ = now;
  for (StageTime& s : result_.summary.stages) {
    if (s.stage == stage) {
      s.time_s += seconds;
      return;
    }
  }
  result_.summary.stages.push_back({stage, seconds});
}

int Calibration::Column(const std::string& name) const {
  const auto it = std::find(names_.begin(), names_.end(), name);
  return it == names_.end() ? -1 : static_cast<int>(it - names_.begin());
}

void Calibration::Hold(int column, HoldReason reason) {
  held_.push_back(column);
  hold_reason_[column] = reason;
}

std::vector<bool> Calibration::HeldMask() const {
  std::vector<bool> mask(names_.size(), false);
  for (int c : held_) mask[c] = true;
  return mask;
}

std::vector<std::string> Calibration::HeldNames() const {
  std::vector<int> sorted = held_;
  std::sort(sorted.begin(), sorted.end());
  std::vector<std::string> names;
  for (int c : sorted) names.push_back(names_[c]);
  return names;
}

IdentifiabilityOptions Calibration::AnalysisOptions() const {
  IdentifiabilityOptions o;
  o.rank_threshold = options_.rank_threshold;
  return o;
}

void Calibration::Rebuild(const Observations& data) {
  // What was evaluated on the old problem (other weights, other poses) no
  // longer holds, whatever the values; J is freed before the new problem
  // takes its memory.
  kept_jacobian_ = {};
  solution_values_.clear();
  final_factor_values_.clear();
  CalibrationProblem::Options o = problem_options_;
  o.initial_frame = problem_->CurrentFrame();
  o.initial_seats = problem_->CurrentSeats();
  const double prior_scale = problem_->prior_scale();
  const ArmModel model = problem_->CurrentModel();
  problem_.reset();  // so that two problems never hold memory at once
  problem_ = std::make_unique<CalibrationProblem>(model, data, o);
  problem_->SetPriorScale(prior_scale);
  active_ = &data;
}

bool Calibration::ResolveUserChoices(std::string* error) {
  std::set<std::string> seen_fix, seen_free;
  auto check = [&](const std::string& name, const char* flag, std::set<std::string>* seen) {
    if (!ParseParameterName(name, initial_)) {
      return Fail(error, std::string(flag) + ": unknown parameter \"" + name + "\" (names are " +
                             ParameterNamesHelp(initial_) + ")");
    }
    if (!seen->insert(name).second) {
      return Fail(error, std::string(flag) + ": \"" + name + "\" is named twice");
    }
    return true;
  };
  for (const std::string& name : options_.free) {
    if (!check(name, "--free", &seen_free)) return false;
  }
  for (const std::string& name : options_.fix) {
    if (!check(name, "--fix", &seen_fix)) return false;
    if (seen_free.count(name)) return Fail(error, "--fix and --free both name \"" + name + "\"");
  }
  std::set<std::string> held_names(options_.fix.begin(), options_.fix.end());
  for (const std::string& name : initial_.fixed) {
    if (!seen_free.count(name)) held_names.insert(name);
  }
  std::vector<int> user_held;
  for (const std::string& name : held_names) {
    const int c = Column(name);
    if (c >= 0) user_held.push_back(c);  // probe_x/y not freed: constant anyway
  }
  std::sort(user_held.begin(), user_held.end());
  for (int c : user_held) Hold(c, HoldReason::kUser);
  for (const std::string& name : options_.free) free_first_.push_back(Column(name));
  order_ = PreferenceOrder();
  ResolvePriors();
  Mark("setup");
  return true;
}

// The prior's σ of every column (the model's defaults and overrides, with
// the options'), centred on the nominal values (seats: the mean of their
// touches; the frame: its closed-form fit), and the problem's prior blocks.
void Calibration::ResolvePriors() {
  prior_sigma_.assign(names_.size(), 0.0);
  std::optional<ParameterPrior> prior;
  if (options_.use_model_prior && nominal_.prior) prior = nominal_.prior;
  if (options_.prior_length_mm > 0.0 || options_.prior_angle_rad > 0.0) {
    if (!prior) prior = ParameterPrior{};
    if (options_.prior_length_mm > 0.0) prior->length_mm = options_.prior_length_mm;
    if (options_.prior_angle_rad > 0.0) prior->angle_rad = options_.prior_angle_rad;
  }
  if (!prior) return;
  result_.prior = prior;
  for (size_t c = 0; c < names_.size(); ++c) {
    switch (Entry(static_cast<int>(c)).id.kind) {
      case ParameterKind::kD:
      case ParameterKind::kA:
      case ParameterKind::kProbeL:
      case ParameterKind::kProbeX:
      case ParameterKind::kProbeY:
        prior_sigma_[c] = prior->length_mm.value_or(0.0);
        break;
      case ParameterKind::kTheta:
      case ParameterKind::kAlpha:
      case ParameterKind::kBeta:
        prior_sigma_[c] = prior->angle_rad.value_or(0.0);
        break;
      default:  // seats and the frame: only where named
        break;
    }
  }
  for (const ParameterPrior::Entry& entry : prior->parameters) {
    const int c = Column(entry.name);
    if (c >= 0) {
      prior_sigma_[c] = entry.sigma;
      continue;
    }
    std::string where = prior->source;
    if (entry.line > 0) {
      where += ":" + std::to_string(entry.line) + ":" + std::to_string(entry.column);
    }
    result_.warnings.push_back((where.empty() ? "" : where + ": ") +
                               "prior.parameters: " + entry.name +
                               " is not a parameter of this calibration; its prior is ignored");
  }
  ParameterPriors priors;
  priors.rotation_center = initial_frame_.rotation;
  for (size_t c = 0; c < names_.size(); ++c) {
    if (!HasPrior(static_cast<int>(c))) continue;
    const ParameterEntry& e = Entry(static_cast<int>(c));
    priors.sigma[e.name] = prior_sigma_[c];
    if (e.id.kind == ParameterKind::kSeat) {
      priors.center[e.name] = initial_seats_.at(e.name.substr(5, e.name.size() - 7))[e.index];
    } else if (e.id.kind == ParameterKind::kFrameTranslation) {
      priors.center[e.name] = initial_frame_.translation[e.index];
    } else if (e.id.kind != ParameterKind::kFrameRotation) {
      priors.center[e.name] = GetParameter(nominal_, e.id);
    }
  }
  problem_options_.priors = priors;
  problem_->SetPriors(priors);
}

std::vector<int> Calibration::WithoutPrior(const std::vector<int>& columns) const {
  std::vector<int> out;
  for (int c : columns) {
    if (!HasPrior(c)) out.push_back(c);
  }
  return out;
}

double Calibration::EffectiveParameters(const JacobianFactor& factor) const {
  std::vector<int> free = Minus(order_, held_);
  if (!problem_->has_priors()) return static_cast<double>(free.size());
  const Eigen::MatrixXd prior = problem_->PriorJacobian();
  Eigen::MatrixXd r(factor.r.rows(), free.size()), p(prior.rows(), free.size());
  for (size_t k = 0; k < free.size(); ++k) {
    r.col(k) = factor.r.col(free[k]);
    p.col(k) = prior.col(free[k]);
  }
  const Eigen::MatrixXd data = r.transpose() * r;
  const Eigen::MatrixXd information = data + p.transpose() * p;
  return information.ldlt().solve(data).trace();
}

const JacobianFactor& Calibration::FinalFactor() {
  const std::vector<double> values = problem_->Values();
  if (values == solution_values_) return solution_factor_;
  if (values != final_factor_values_) {
    final_factor_ = problem_->Factor(false, num_threads());
    final_factor_values_ = values;
  }
  return final_factor_;
}

// Columns in the order of preference for staying free: the user's --free,
// then the seats and the frame (where the data cannot tell them from the
// arm — seats alone: theta1, d1; a tracker frame: theta1 ↔ base_rz, d1 ↔
// base_tz — the arm's own parameter is the one held), lengths joint by joint
// (d, a), l, probe_x, probe_y, then angles (theta, alpha, beta) joint by
// joint, and last the d of each link with beta (Hayati: beta replaces d
// where the next axis is parallel, so d is the one held). User holds are
// left out.
std::vector<int> Calibration::PreferenceOrder() const {
  std::vector<int> order = free_first_;
  auto add = [&](int c) {
    if (c < 0 || Contains(order, c) || Contains(held_, c)) return;
    order.push_back(c);
  };
  const int p = static_cast<int>(names_.size());
  for (int c = 0; c < p; ++c) {
    if (Entry(c).id.kind == ParameterKind::kSeat) add(c);
  }
  for (int c = 0; c < p; ++c) {
    const ParameterKind kind = Entry(c).id.kind;
    if (kind == ParameterKind::kFrameTranslation || kind == ParameterKind::kFrameRotation) add(c);
  }
  const int n = initial_.num_joints();
  for (int j = 1; j <= n; ++j) {
    if (!initial_.links[j - 1].has_beta) add(Column("d" + std::to_string(j)));
    add(Column("a" + std::to_string(j)));
  }
  add(Column("l"));
  add(Column("probe_x"));
  add(Column("probe_y"));
  for (int j = 1; j <= n; ++j) {
    add(Column("theta" + std::to_string(j)));
    add(Column("alpha" + std::to_string(j)));
    add(Column("beta" + std::to_string(j)));
  }
  for (int j = 1; j <= n; ++j) add(Column("d" + std::to_string(j)));
  return order;
}

bool Calibration::AnalyzeCurrent(IdentifiabilityAnalysis* analysis, std::string* error,
                                 JacobianFactor* factor, KeptJacobian* kept) const {
  std::function<void(const JacobianRun&)> keep;
  if (kept) {
    *kept = {};
    kept->values = problem_->Values();
    keep = [kept](const JacobianRun& run) {
      kept->runs.push_back({run.first, run.count, run.columns, run.rows.cast<float>()});
    };
  }
  JacobianFactor f = problem_->Factor(false, num_threads(), {}, keep);
  if (!f.finite) return Fail(error, kNotFinite);
  *analysis = AnalyzeFactor(f, names_, units_, AnalysisOptions());
  if (factor) *factor = std::move(f);
  return true;
}

// Generic data of the same types as the given ones, consistent with the
// current values by construction: random reference points (in the current
// frame), seat touches reached by inverse kinematics from random starts at
// the current seat positions, and the same lengths at their current values.
bool Calibration::AnalyzeGeneric(IdentifiabilityAnalysis* analysis, std::string* error) const {
  const ArmModel current = problem_->CurrentModel();
  const BaseFrame frame = problem_->CurrentFrame();
  std::map<std::string, Eigen::Vector3d> seats = problem_->CurrentSeats();
  Observations generic;
  generic.num_joints = current.num_joints();
  if (!active_->points.empty()) {
    const int count = std::max(options_.num_generic_poses, 4 * static_cast<int>(names_.size()));
    generic = GenericPoses(current, count, options_.generic_seed);
    if (problem_options_.estimate_base_frame) {
      for (ReferencePoint& p : generic.points) p.position_mm = frame.ToInstrument(p.position_mm);
    }
  }
  sim::Rng rng(options_.generic_seed + 1);
  std::map<std::string, int> touches_per_seat;
  for (const SeatTouch& t : active_->seat_touches) ++touches_per_seat[t.seat];
  for (const auto& [name, given] : touches_per_seat) {
    // Enough generic touches to show the structure (a seat has three
    // unknowns), not one inverse kinematics solve per real touch.
    // Free solves first (fast); where too few of them turn into the joint
    // limits (narrow ones), the limits as bounds of the solve (see
    // sim/inverse_kinematics.h); where still too few reach the seat, solves
    // that start from the real touches, which lie within the limits and near
    // the seat. (The real touches themselves misfit the current model, and
    // misfit hides couplings: joint 2 within [0°, 2°] hid theta1's.)
    const int wanted = std::clamp(given, 12, 40);
    const size_t first_generic = generic.seat_touches.size();
    int reached = 0;
    auto add_solved = [&](const Eigen::VectorXd& start, sim::JointLimitHandling limits) {
      const auto q = sim::SolveInverseKinematics(current, seats.at(name),
                                                 {start.begin(), start.end()}, limits);
      if (!q) return;
      SeatTouch touch;
      touch.seat = name;
      touch.joints_rad = Eigen::Map<const Eigen::VectorXd>(q->data(), q->size());
      generic.seat_touches.push_back(touch);
      ++reached;
    };
    auto reach = [&] {
      for (const auto limits :
           {sim::JointLimitHandling::kTurnsAfterSolve, sim::JointLimitHandling::kBounds}) {
        for (int k = 0; k < 3 * wanted && reached < wanted; ++k) {
          add_solved(sim::RandomJointReadings(current, &rng), limits);
        }
      }
      int tried = 0;
      for (const SeatTouch& t : active_->seat_touches) {
        if (reached == wanted || tried == 3 * wanted) break;
        if (t.seat != name) continue;
        add_solved(t.joints_rad, sim::JointLimitHandling::kBounds);
        ++tried;
      }
    };
    reach();
    if (reached < 3) {
      // An arm whose reach is a surface (shoulder axes that meet, a probe
      // at one distance from them) reaches no point just off it, and the
      // seat's position may be: the structure is the same at the point
      // where the first real touch puts the probe, which it reaches.
      generic.seat_touches.resize(first_generic);
      reached = 0;
      for (const SeatTouch& t : active_->seat_touches) {
        if (t.seat != name) continue;
        seats[name] = ProbePosition(current, t.joints_rad.data());
        break;
      }
      reach();
    }
    if (reached < 3) {  // unreachable for the current model: use the real touches
      for (const SeatTouch& t : active_->seat_touches) {
        if (t.seat == name) generic.seat_touches.push_back(t);
      }
    }
  }
  for (const ArtifactLength& length : active_->lengths) {
    ArtifactLength l = length;
    l.length_mm = (seats.at(length.from) - seats.at(length.to)).norm();
    generic.lengths.push_back(l);
  }
  CalibrationProblem::Options o = problem_options_;
  o.initial_frame = frame;
  o.initial_seats = seats;
  o.robust_loss = false;
  const CalibrationProblem generic_problem(current, generic, o);
  const JacobianFactor f = generic_problem.Factor(false, num_threads());
  if (!f.finite) return Fail(error, kNotFinite);
  *analysis = AnalyzeFactor(f, names_, units_, AnalysisOptions());
  return true;
}

// The scale direction: every length, seat coordinate and translation grows
// in proportion, angles stay. Unobservable when J·s ≈ 0.
bool Calibration::CheckScaleObservable(const IdentifiabilityAnalysis& generic) const {
  const int p = static_cast<int>(names_.size());
  Eigen::VectorXd scale(p);
  bool any_length = false;
  for (int c = 0; c < p; ++c) {
    const ParameterEntry& e = Entry(c);
    double value = 0.0;
    if (e.id.kind == ParameterKind::kSeat) {
      value = initial_seats_.at(e.name.substr(5, e.name.size() - 7))[e.index];
    } else if (e.id.kind == ParameterKind::kFrameTranslation) {
      value = initial_frame_.translation[e.index];
    } else if (e.id.kind != ParameterKind::kFrameRotation && !IsAngle(e.id.kind)) {
      value = GetParameter(initial_, e.id);
      any_length |= value != 0.0;
    }
    scale[c] = value * generic.column_norms[c];
  }
  const double norm = scale.norm();
  const double smax = generic.singular_values.empty() ? 0.0 : generic.singular_values[0];
  return !(any_length && norm > 0.0 && smax > 0.0 &&
           (generic.r * scale).norm() <= 10.0 * options_.rank_threshold * smax * norm);
}

// With priors, each coupled set is held at the member whose prior is
// tightest for its share of the coupling: holding a parameter at its initial
// value moves each partner k by c_k times that parameter's error, against
// the partner's prior σ_k. The preference order's choice can make tight
// partners absorb a loose parameter's error (Δtheta5 = -0.0585 rad/mm ·
// Δd6: 1° for d6's 0.3 mm against priors of 0.1°, a fit 5× the noise); the
// member with the largest |n_k|/σ_k along the null direction n bounds every
// partner's move by the held member's own error in units of its prior. The
// preference order's choice stands unless a partner weighs 3× more (within
// that, a partner moves by at most 3 of its σ for a 1σ error of the held
// one, and ties such as Δd7 = -1·Δd8 keep their order). No prior: never
// held (its error is not bounded); a --free parameter stays free; seats and
// the frame are never held (their priors centre on the first estimates, and
// the arm's placement is what seats leave open). A swap stands only if the
// free set stays independent.
void Calibration::HoldWhereThePriorsAreTightest(const IdentifiabilityAnalysis& generic) {
  if (std::none_of(prior_sigma_.begin(), prior_sigma_.end(), [](double s) { return s > 0.0; })) {
    return;
  }
  for (int held : Minus(order_, structural_free_)) {
    // A --free parameter with a prior is not held anyway (AnalyzeStructure).
    if (!IsArmParameter(Entry(held).id.kind) || Contains(free_first_, held)) continue;
    const Coupling coupling = DescribeCoupling(generic, held, structural_free_, AnalysisOptions());
    // n_held = 1, n_k = c_k; a parameter without a prior weighs 0.
    constexpr double kMargin = 3.0;
    double best = HasPrior(held) ? kMargin / prior_sigma_[held] : 0.0;
    int tightest = -1;
    for (size_t k = 0; k < coupling.partners.size(); ++k) {
      const int c = Column(coupling.partners[k]);
      if (c < 0 || !HasPrior(c) || Contains(free_first_, c) || !IsArmParameter(Entry(c).id.kind)) {
        continue;
      }
      const double weight = std::abs(coupling.coefficients[k]) / prior_sigma_[c];
      if (weight > best) best = weight, tightest = c;
    }
    if (tightest < 0) continue;
    std::vector<int> swapped;
    for (int c : order_) {
      if (c == held || (c != tightest && Contains(structural_free_, c))) swapped.push_back(c);
    }
    if (RelativeMinSingularValue(generic, swapped) > generic.threshold) {
      structural_free_ = std::move(swapped);
      held_for_priors_.push_back(tightest);
    }
  }
}

// 1. The couplings of the model itself, from generic data of the same types.
bool Calibration::AnalyzeStructure(std::string* error) {
  IdentifiabilityAnalysis generic;
  if (!AnalyzeGeneric(&generic, error)) return false;
  structural_free_ = SelectIndependent(generic, order_);
  HoldWhereThePriorsAreTightest(generic);
  if (!CheckScaleObservable(generic)) {
    result_.identifiability.scale_observable = false;
    result_.warnings.push_back(
        "the overall scale is not observable: these data cannot tell a larger arm from a "
        "smaller one (seat touches fix shapes, not sizes), so a length of the arm is held at "
        "its nominal value; a calibrated length (ball bar, --artifacts) is needed to "
        "determine the scale");
  }
  for (int c : free_first_) {
    // A prior determines what the data cannot: such a --free stands. So it
    // does without the automatic mask, which holds nothing anyway.
    if (options_.auto_mask && !Contains(structural_free_, c) && !HasPrior(c)) {
      const Coupling coupling = DescribeCoupling(generic, c, structural_free_, AnalysisOptions());
      return Fail(error, "--free: " + names_[c] +
                             " cannot be free together with the other free parameters; "
                             "the poses cannot tell them apart: " +
                             coupling.relation + ". Free only one of each coupled set.");
    }
  }
  std::vector<int> coupled;
  for (int c : Minus(order_, structural_free_)) {
    if (!(Contains(free_first_, c) && HasPrior(c))) coupled.push_back(c);
  }
  if (options_.auto_mask) {
    for (int c : coupled) Hold(c, HoldReason::kStructural);
  } else if (!coupled.empty()) {
    std::vector<std::string> list;
    for (int c : coupled) list.push_back(names_[c]);
    result_.warnings.push_back("automatic masking is off: the problem is rank deficient (" +
                               std::to_string(structural_free_.size()) + " of " +
                               std::to_string(order_.size()) + " free parameters identifiable); " +
                               Join(list) + " and their partners are not determined by the data");
  }
  Mark("structural analysis");
  return true;
}

// 2. What the given poses excite beyond the structure.
bool Calibration::AnalyzeData(std::string* error) {
  // A chunk's worth of poses spread over all of them, or the first chunks,
  // usually determine every parameter the structure allows, and more rows
  // can only confirm it: the Jacobian stops there, with a margin of 10³ over
  // the rank threshold (100,000 poses: 0.25 → 0.03 s). Otherwise every row
  // counts.
  std::optional<IdentifiabilityAnalysis> early;
  const JacobianFactor f =
      problem_->Factor(false, num_threads(), [&](const JacobianFactor& partial) {
        IdentifiabilityAnalysis a = AnalyzeFactor(partial, names_, units_, AnalysisOptions());
        if (SelectIndependent(a, structural_free_).size() != structural_free_.size() ||
            !(RelativeMinSingularValue(a, structural_free_) > 1e3 * options_.rank_threshold)) {
          return false;
        }
        early = std::move(a);
        return true;
      });
  if (!f.finite) return Fail(error, kNotFinite);
  const IdentifiabilityAnalysis actual =
      early ? *early : AnalyzeFactor(f, names_, units_, AnalysisOptions());
  const std::vector<int> data_free = SelectIndependent(actual, structural_free_);
  // What the poses do not excite but a prior covers stays free: the prior
  // determines it (its data_fraction says how much).
  const std::vector<int> unexcited = WithoutPrior(Minus(structural_free_, data_free));
  if (!unexcited.empty()) {
    std::vector<std::string> list;
    for (int c : unexcited) list.push_back(names_[c]);
    // Do the stated σ, rather than the poses, leave them undetermined?
    std::array<double, 2> span_mm{};
    const size_t alike_rank = RankWeightedAlike(&span_mm);
    const bool weights = alike_rank > data_free.size();
    const bool weights_alone = alike_rank == structural_free_.size();
    std::string message = "the poses do not determine the parameters: rank " +
                          std::to_string(data_free.size()) + " of the " +
                          std::to_string(structural_free_.size()) + " identifiable ones (" +
                          std::to_string(data_.num_poses()) +
                          (data_.num_poses() == 1 ? " pose gives " : " poses give ") +
                          std::to_string(problem_->num_residuals()) + " equations for " +
                          std::to_string(structural_free_.size()) + " free parameters); " +
                          (weights ? "not determined: " : "not excited: ") + Join(list);
    if (!frozen_joints_.empty()) message += "; " + frozen_joints_;
    if (weights) {
      message += "; weighted alike, the same poses determine " +
                 (weights_alone ? std::string("all ") : std::to_string(alike_rank) + " of the ") +
                 std::to_string(structural_free_.size()) + ": the rows' σ span " +
                 io::FormatShortest(span_mm[0]) + " to " + io::FormatShortest(span_mm[1]) +
                 " mm, and beside the rows stated tightest the loosest carry too little weight "
                 "to count";
    }
    if (!options_.hold_unexcited) {
      return Fail(error, message +
                             (!weights        ? ". Add poses that move every joint, or pass "
                              : weights_alone ? ". Check the σ the rows state, or pass "
                                              : ". Check the σ the rows state and add poses "
                                                "that move every joint, or pass ") +
                             "--hold_unexcited to hold these parameters.");
    }
    result_.warnings.push_back(message + "; held at their initial values (--hold_unexcited)");
    for (int c : unexcited) {
      Hold(c, HoldReason::kUnexcited);
      result_.identifiability.unexcited.push_back(names_[c]);
    }
  }
  Mark("data analysis");
  return true;
}

size_t Calibration::RankWeightedAlike(std::array<double, 2>* span_mm) const {
  // The σ's span over the rows (stated or the default) and the lengths.
  double& smallest = (*span_mm)[0] = HUGE_VAL;
  double& largest = (*span_mm)[1] = 0.0;
  auto span = [&](double sigma_mm) {
    smallest = std::min(smallest, sigma_mm);
    largest = std::max(largest, sigma_mm);
  };
  auto span_row = [&](const auto& row, double default_mm) {
    span(row.has_sigma ? row.sigma_mm.minCoeff() : default_mm);
    span(row.has_sigma ? row.sigma_mm.maxCoeff() : default_mm);
  };
  const double touch_default = problem_options_.default_seat_touch_sigma_mm > 0.0
                                   ? problem_options_.default_seat_touch_sigma_mm
                                   : problem_options_.default_sigma_mm;
  for (const ReferencePoint& p : active_->points) span_row(p, problem_options_.default_sigma_mm);
  for (const SeatTouch& t : active_->seat_touches) span_row(t, touch_default);
  for (const ArtifactLength& l : active_->lengths) span(l.sigma_mm);
  // σ within a factor of 100 weigh too alike to hide what the poses show.
  if (!(largest > 100.0 * smallest)) return 0;

  Observations alike = *active_;
  for (ReferencePoint& p : alike.points) p.has_sigma = false;
  for (SeatTouch& t : alike.seat_touches) t.has_sigma = false;
  for (ArtifactLength& l : alike.lengths) l.sigma_mm = 1.0;
  CalibrationProblem::Options o = problem_options_;
  o.default_sigma_mm = 1.0;
  o.default_seat_touch_sigma_mm = 0.0;
  o.initial_frame = problem_->CurrentFrame();
  o.initial_seats = problem_->CurrentSeats();
  const CalibrationProblem problem(problem_->CurrentModel(), alike, o);
  const JacobianFactor f = problem.Factor(false, num_threads());
  if (!f.finite) return 0;
  return SelectIndependent(AnalyzeFactor(f, names_, units_, AnalysisOptions()), structural_free_)
      .size();
}

// One ceres::Solve with the current mask, recorded as a pass.
bool Calibration::SolveOnce(const std::string& reason, std::string* error) {
  SolvePass pass;
  pass.summary = problem_->Solve(HeldMask(), SolverOptionsFor(options_, problem_->num_residuals()));
  const ceres::Solver::Summary& s = pass.summary;
  pass.iterations = s.num_successful_steps + s.num_unsuccessful_steps;
  pass.jacobian_evaluations = s.num_jacobian_evaluations;
  pass.termination = ceres::TerminationTypeToString(s.termination_type);
  pass.initial_cost = s.initial_cost;
  pass.final_cost = s.final_cost;
  pass.time_s = s.total_time_in_seconds;
  pass.reason = reason;
  pass.held = HeldNames();
  result_.summary.passes.push_back(pass);
  if (!s.IsSolutionUsable() || !problem_->AllFinite()) {
    return Fail(error, "the solver failed: " + s.message);
  }
  // A solution beyond the range a model file takes would be written as a
  // calibrated model that does not load again (a d of 1,000,900 mm, from a
  // start of 999,000 mm and a held l of −1,000 mm).
  ArmModel solved = problem_->CurrentModel();
  WrapAngles(&solved);
  if (std::string why; !solved.IsValid(&why)) {
    return Fail(error, "the solution is no arm a model file can hold (" + why +
                           "): the poses do not describe this arm (another arm's data, noise "
                           "far larger than the arm, or held parameters that push the fitted "
                           "ones out of range)");
  }
  return true;
}

// 3–4. Solve with the mask, re-analyse at the solution, and tighten the mask
// and solve again while the rank drops.
bool Calibration::SolveAndReanalyze(std::string* error) {
  std::string reason = "initial mask";
  for (int pass = 0; pass < options_.max_passes; ++pass) {
    if (!SolveOnce(reason, error)) return false;
    Mark("solve");
    // The outliers' leverages (StudentizedNorms) take J from here.
    if (!AnalyzeGeneric(&final_generic_, error) ||
        !AnalyzeCurrent(&final_data_, error, &solution_factor_, &kept_jacobian_)) {
      return false;
    }
    solution_values_ = problem_->Values();
    Mark("analysis at the solution");
    const std::vector<int> free_columns = Minus(order_, held_);
    // Coupled for any data of these types, by the structure at the solution:
    // the analysis at the start can miss a coupling (where the starting
    // model could not reach a seat, the real touches stood in for generic
    // ones, and their misfit hides the seats' rotation with the arm), and
    // these data's noise would not show it.
    const std::vector<int> coupled =
        WithoutPrior(Minus(free_columns, SelectIndependent(final_generic_, free_columns)));
    const std::vector<int> structurally_free = Minus(free_columns, coupled);
    const std::vector<int> dropped =
        WithoutPrior(Minus(structurally_free, SelectIndependent(final_data_, structurally_free)));
    if ((coupled.empty() && dropped.empty()) || !options_.auto_mask) break;
    if (pass + 1 == options_.max_passes) {
      result_.warnings.push_back("the rank dropped again at the solution after " +
                                 std::to_string(options_.max_passes) +
                                 " passes; estimates of the weakest parameters are unreliable");
      break;
    }
    std::vector<std::string> list;
    for (int c : coupled) {
      Hold(c, HoldReason::kStructural);
      list.push_back(names_[c]);
      // Held, as the others coupled, at its initial value: the first solve
      // moved it along a direction the data do not see.
      const ParameterEntry& e = Entry(c);
      if (IsArmParameter(e.id.kind)) {
        problem_->BlockPointers()[e.block][e.index] = GetParameter(initial_, e.id);
      }
    }
    if (!coupled.empty()) {
      result_.warnings.push_back("the structure at the solution couples " + Join(list) +
                                 " too, which the analysis at the starting model missed: "
                                 "holding " +
                                 (coupled.size() == 1 ? "it" : "them") + " and solving again");
    }
    std::vector<std::string> dropped_names;
    for (int c : dropped) {
      Hold(c, HoldReason::kRankDropped);
      dropped_names.push_back(names_[c]);
      list.push_back(names_[c]);
    }
    if (!dropped.empty()) {
      result_.warnings.push_back("the rank dropped at the solution: holding " +
                                 Join(dropped_names) + " and solving again");
    }
    reason = std::string(coupled.empty()   ? "rank dropped at the solution"
                         : dropped.empty() ? "coupled at the solution"
                                           : "coupled, and the rank dropped, at the solution") +
             "; also holding " + Join(list);
  }
  return true;
}

// The arm's parameters that moved from `before` beyond the large-correction
// limits by more than 3σ (`covariance` at the current values; a weakly
// determined one wanders within its σ), as "d3 by 456282 mm, …", or "" (also
// when the limits are 0); their names in *names.
std::string Calibration::MovedBeyondTheLimits(const ArmModel& before,
                                              const CovarianceReport& covariance,
                                              std::vector<std::string>* names) const {
  const ArmModel now = problem_->CurrentModel();
  std::string moved;
  for (size_t c = 0; c < names_.size(); ++c) {
    const ParameterId& id = Entry(static_cast<int>(c)).id;
    if (!IsArmParameter(id.kind)) continue;
    const double limit =
        IsAngle(id.kind) ? options_.large_correction_deg : options_.large_correction_mm;
    const double change =
        std::abs(FileUnitChange(id.kind, GetParameter(before, id), GetParameter(now, id)));
    double sigma = 0.0;
    for (size_t k = 0; covariance.ok && k < covariance.names.size(); ++k) {
      if (covariance.names[k] == names_[c]) {
        sigma = ToFileUnits(id.kind, std::sqrt(std::max(0.0, covariance.matrix(k, k))));
      }
    }
    if (limit > 0.0 && change - 3.0 * sigma > limit) {
      moved += (moved.empty() ? "" : ", ") + names_[c] + " by " + io::FormatPrintf("%.4g", change) +
               " " + FileUnit(id.kind);
      if (names) names->push_back(names_[c]);
    }
  }
  return moved;
}

std::string WhyHeldAgain(const ReleaseTrial& t) {
  using Outcome = ReleaseTrial::Outcome;
  switch (t.outcome) {
    case Outcome::kKept:
      return "";
    case Outcome::kWithinNoise:
      return "within the noise";
    case Outcome::kMovedFar:
      return "the solve with them freed moved " + t.detail +
             " (beyond the large-correction limits by more than 3σ): not a small correction, "
             "but the offsets along nearly parallel axes running away, or another description "
             "of the arm";
    case Outcome::kNotConverged:
      return "the solve with them freed did not converge in " + std::to_string(t.solve.iterations) +
             " iterations";
    case Outcome::kFailed:
      return t.detail;
  }
  return "?";
}

// The held couplings of the starting model (without a prior, not in
// `excluded`) that the structure and the data at the solution both
// determine, in the order of preference.
std::vector<int> Calibration::BrokenCouplings(const std::vector<int>& excluded) const {
  const std::vector<int> free_columns = Minus(order_, held_);
  std::vector<int> candidates = free_columns;
  for (int c : order_) {
    if (Contains(held_, c) && hold_reason_[c] == HoldReason::kStructural && !HasPrior(c) &&
        !Contains(excluded, c)) {
      candidates.push_back(c);
    }
  }
  std::vector<int> broken = Minus(SelectIndependent(final_generic_, candidates), free_columns);
  std::vector<int> with = free_columns;
  with.insert(with.end(), broken.begin(), broken.end());
  return Minus(SelectIndependent(final_data_, with), free_columns);
}

// The test of the solve with trial->parameters freed (the current values)
// against the fit with them held (`held_residuals`, at `held_model`; the
// poses `is_outlier` names left out of both), and what becomes of it.
void Calibration::JudgeRelease(const Eigen::VectorXd& held_residuals, const ArmModel& held_model,
                               const std::vector<bool>& is_outlier, ReleaseTrial* trial) const {
  const Eigen::VectorXd freed_residuals = Residuals();
  trial->fit_rms_freed_mm = RmsMm(freed_residuals);
  const double held_squares = SquaresOfInliers(held_residuals, is_outlier);
  const double freed_squares = SquaresOfInliers(freed_residuals, is_outlier);
  trial->num_outliers_left_out =
      static_cast<int>(std::count(is_outlier.begin(), is_outlier.end(), true));
  trial->dof_freed = static_cast<double>(trial->parameters.size());
  trial->dof_residual = problem_->num_residuals() - 3.0 * trial->num_outliers_left_out -
                        EffectiveParameters(solution_factor_);
  if (trial->dof_residual > 0.0 && freed_squares > 0.0) {
    trial->f_statistic = std::max(0.0, held_squares - freed_squares) / trial->dof_freed /
                         (freed_squares / trial->dof_residual);
    trial->p_value = FUpperTail(trial->f_statistic, trial->dof_freed, trial->dof_residual);
  } else {  // an exact fit: any decrease is beyond the noise
    trial->f_statistic = held_squares > freed_squares ? INFINITY : 0.0;
    trial->p_value = held_squares > freed_squares ? 0.0 : 1.0;
  }
  if (!(trial->p_value < options_.release_test_alpha)) {
    trial->outcome = ReleaseTrial::Outcome::kWithinNoise;
    return;
  }
  CovarianceOptions covariance;
  covariance.rank_threshold = options_.rank_threshold;
  covariance.num_threads = num_threads();
  covariance.scale = options_.noise_mm > 0.0 || !(trial->dof_residual > 0.0)
                         ? 1.0
                         : freed_squares / trial->dof_residual;
  trial->detail = MovedBeyondTheLimits(
      held_model, armcal::EstimateCovariance(*problem_, HeldMask(), covariance, &solution_factor_),
      &trial->moved);
  if (!trial->detail.empty()) {
    trial->outcome = ReleaseTrial::Outcome::kMovedFar;
  } else if (result_.summary.passes.back().summary.termination_type != ceres::CONVERGENCE) {
    trial->outcome = ReleaseTrial::Outcome::kNotConverged;
  } else {
    trial->outcome = ReleaseTrial::Outcome::kKept;
  }
}

// 4b. Couplings of the starting model that the structure at the solution
// breaks: a nominal with exactly parallel or coaxial axes, an arm whose axes
// are a little apart. They are freed together and solved again from the
// solution. The freed calibration stands when the nested F test of the two
// fits says that the data show them (release_test_alpha: a tilt of
// hundredths of a degree leaves the misfit of holding them within the
// noise, a degree can leave it far above), its solve converged, and it moved
// no parameter of the arm beyond the large-correction limits: where the
// nominal's axes are parallel and the arm's nearly so, the standard DH
// offsets along them run away (Hayati), and beta, not they, describes the
// tilt (the near-parallel warning says so). Otherwise they are held again;
// where some ran away, those are held and the others tried once more.
bool Calibration::FreeBrokenCouplings(std::string* error) {
  if (!options_.auto_mask || !(options_.release_test_alpha > 0.0)) return true;
  std::vector<int> ran_away;  // in a first trial: held in the second
  for (int attempt = 0; attempt < 2; ++attempt) {
    const std::vector<int> released = BrokenCouplings(ran_away);
    if (released.empty()) return true;
    ReleaseTrial trial;
    for (int c : ran_away) trial.held_back.push_back(names_[c]);
    if (!TryRelease(released, &trial, error)) return false;
    result_.identifiability.released = trial;
    if (trial.outcome != ReleaseTrial::Outcome::kMovedFar) return true;
    // Those of them that ran away held, the others may stand: one more try.
    for (int c : released) {
      if (std::find(trial.moved.begin(), trial.moved.end(), names_[c]) != trial.moved.end()) {
        ran_away.push_back(c);
      }
    }
    if (ran_away.empty()) return true;
  }
  return true;
}

// 6b. Gross errors swamp the first trial's test, which compared the
// least-squares fits of every pose (a coupling a degree off in a fit of
// 0.03 mm hid under 4 poses 0.5–3 mm off). After a loss or a rejection the
// trial runs once more on the robust fit (the loss kept, the rejected poses
// out), the listed outliers left out of its squares; kept, the outliers are
// listed again at the freed solution.
bool Calibration::RetryReleaseRobustly(std::string* error) {
  const std::optional<ReleaseTrial>& released = result_.identifiability.released;
  const bool robust = options_.loss != LossType::kNone || result_.robust.num_rejected > 0;
  if (!robust || (released && released->kept())) return true;
  if (!FreeBrokenCouplings(error)) return false;
  if (released && released->kept()) ListOutliersAgain();
  return true;
}

// One trial: `released` freed and solved again from the solution, judged,
// and undone unless kept (values, mask and analyses as they were).
bool Calibration::TryRelease(const std::vector<int>& released, ReleaseTrial* trial,
                             std::string* error) {
  for (int c : released) trial->parameters.push_back(names_[c]);
  const Eigen::VectorXd held_residuals = Residuals();
  trial->fit_rms_held_mm = RmsMm(held_residuals);
  // Listed outliers (RetryReleaseRobustly) are left out of the test.
  std::vector<bool> is_outlier = is_outlier_;
  is_outlier.resize(active_->num_poses(), false);
  const std::vector<double> held_values = problem_->Values();
  const ArmModel held_model = problem_->CurrentModel();
  const std::vector<int> held_before = held_;
  held_ = Minus(held_, released);
  for (int c : released) hold_reason_[c] = HoldReason::kNone;

  std::string why;
  const std::vector<int> now_free = Minus(order_, held_);
  trial->outcome = ReleaseTrial::Outcome::kFailed;
  if (!SolveOnce("couplings of the starting model that the solution breaks: freeing " +
                     Join(trial->parameters),
                 &why)) {
    trial->detail = "the solve with them freed failed: " + why;
  } else if (!AnalyzeGeneric(&final_generic_, &why) ||
             !AnalyzeCurrent(&final_data_, &why, &solution_factor_, &kept_jacobian_)) {
    trial->detail = "the analysis at the solution with them freed failed: " + why;
  } else if (SelectIndependent(final_data_, now_free).size() != now_free.size() ||
             SelectIndependent(final_generic_, now_free).size() != now_free.size()) {
    trial->detail = "at the solution with them freed, the data no longer determine them";
  } else {
    JudgeRelease(held_residuals, held_model, is_outlier, trial);
  }
  SolvePass& pass = result_.summary.passes.back();
  trial->solve = pass;
  pass.reason += "; " + DescribeReleaseOutcome(*trial);
  if (trial->dof_freed > 0.0) {
    pass.reason += " (F = " + io::FormatPrintf("%.3g", trial->f_statistic) + ", " +
                   io::FormatPValue("%.2g", trial->p_value) + ")";
  }
  trial->solve.reason = pass.reason;
  // The passes are the solves that led to the result.
  if (!trial->kept()) result_.summary.passes.pop_back();
  Mark("couplings the solution breaks");
  if (!trial->kept()) {  // back to the calibration with them held
    held_ = held_before;
    for (int c : released) hold_reason_[c] = HoldReason::kStructural;
    problem_->SetValues(held_values);
    if (!AnalyzeGeneric(&final_generic_, error) ||
        !AnalyzeCurrent(&final_data_, error, &solution_factor_, &kept_jacobian_)) {
      return false;
    }
  }
  solution_values_ = problem_->Values();
  return true;
}

// 5. With priors and an unknown σ: the data's σ is ŝ times the stated one,
// ŝ² = Σr²/(m − p_eff), so the prior's weight relative to the whitened data
// is ŝ (docs/CALIBRATION.md). Solved again until ŝ settles.
bool Calibration::WeighPriors(std::string* error) {
  if (!problem_->has_priors() || options_.noise_mm > 0.0) return true;
  const double mean_sigma = problem_->MeanSigmaMm();
  for (int it = 0; it < options_.max_prior_weight_iterations; ++it) {
    const double dof = problem_->num_residuals() - EffectiveParameters(solution_factor_);
    if (!(dof > 0.0)) break;
    const double s = std::sqrt(Residuals().squaredNorm() / dof);
    if (!(s > 0.0) || std::abs(s - problem_->prior_scale()) <= 0.01 * problem_->prior_scale()) {
      break;
    }
    problem_->SetPriorScale(s);
    if (!SolveOnce(
            "prior weighted for the data's σ̂ = " + io::FormatPrintf("%.4g", s * mean_sigma) + " mm",
            error) ||
        !AnalyzeCurrent(&final_data_, error, &solution_factor_)) {
      return false;
    }
    solution_values_ = problem_->Values();
  }
  Mark("prior weight");
  return true;
}

}  // namespace internal

using internal::Calibration;
using internal::Clock;
using internal::Join;

namespace {

// Everything Ceres would CHECK, and what no calibration can use, as an error
// in words.
bool ValidateInputs(const ArmModel& nominal, const ArmModel& initial, const Observations& data,
                    const CalibrationOptions& options, std::string* error) {
  auto fail = [error](const std::string& message) {
    if (error) *error = message;
    return false;
  };
  std::string why;
  if (!options.IsValid(&why)) return fail(why);
  if (!nominal.IsValid(&why)) return fail("nominal model: " + why);
  if (!initial.IsValid(&why)) return fail("initial model: " + why);
  if (nominal.num_joints() != initial.num_joints()) {
    return fail("the nominal and initial models have different joint counts");
  }
  if (nominal.convention != initial.convention) {
    return fail("the nominal and initial models have different conventions");
  }
  for (int i = 0; i < initial.num_joints(); ++i) {
    if (nominal.links[i].has_beta != initial.links[i].has_beta) {
      return fail("link " + std::to_string(i + 1) +
                  " has beta in one of the nominal and initial models only");
    }
  }
  if (data.points.empty() && data.seat_touches.empty()) {
    return fail("no reference points or seat touches to calibrate from");
  }
  if (options.estimate_base_frame && data.points.size() < 3) {
    return fail(
        "--estimate_base_frame needs reference points (x,y,z) in the instrument's "
        "frame; the poses have " +
        std::to_string(data.points.size()));
  }
  if (!ValidateObservations(initial, data, error)) return false;
  const std::set<std::string> seat_names = TouchedSeats(data.seat_touches);
  if (seat_names.size() > kMaxSeats) {
    return fail(std::to_string(seat_names.size()) + " seats: a calibration takes at most " +
                std::to_string(kMaxSeats) +
                " (each adds three unknowns to dense analyses: 200 take seconds, 2,000 hours)");
  }
  return true;
}

}  // namespace

CalibrationOptions::CalibrationOptions() {
  solver.minimizer_type = ceres::TRUST_REGION;
  solver.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  solver.max_num_iterations = 200;
  solver.function_tolerance = 1e-13;
  solver.gradient_tolerance = 1e-15;
  solver.parameter_tolerance = 1e-13;
  solver.num_threads = 1;
  solver.linear_solver_type = ceres::DENSE_QR;
  solver.logging_type = ceres::SILENT;
  solver.minimizer_progress_to_stdout = false;
}

ceres::Solver::Options SolverOptionsFor(const CalibrationOptions& options, int num_residuals) {
  ceres::Solver::Options solver = options.solver;
  if (options.dense_qr_max_residuals > 0) {
    solver.linear_solver_type = num_residuals <= options.dense_qr_max_residuals
                                    ? ceres::DENSE_QR
                                    : ceres::DENSE_NORMAL_CHOLESKY;
  }
  return solver;
}

bool internal::CeresTakes(const ceres::Solver::Options& solver, std::string* why) {
  const bool sparse_factorization = solver.linear_solver_type == ceres::SPARSE_NORMAL_CHOLESKY ||
                                    solver.linear_solver_type == ceres::SPARSE_SCHUR;
  if (solver.linear_solver_type == ceres::CGNR && solver.preconditioner_type != ceres::IDENTITY &&
      solver.preconditioner_type != ceres::JACOBI) {
    *why = std::string("CGNR takes the IDENTITY or JACOBI preconditioner, got ") +
           ceres::PreconditionerTypeToString(solver.preconditioner_type);
    return false;
  }
  if (solver.use_mixed_precision_solves && sparse_factorization &&
      (solver.sparse_linear_algebra_library_type == ceres::SUITE_SPARSE ||
       solver.sparse_linear_algebra_library_type == ceres::CX_SPARSE)) {
    *why =
        std::string("use_mixed_precision_solves with ") +
        ceres::LinearSolverTypeToString(solver.linear_solver_type) +
        " needs sparse_linear_algebra_library_type EIGEN_SPARSE (" +
        ceres::SparseLinearAlgebraLibraryTypeToString(solver.sparse_linear_algebra_library_type) +
        " has no single-precision factorisation)";
    return false;
  }
  // The calibration's parameter blocks are its own: an ordering cannot name
  // them, and Ceres aborts on an empty one or one naming other blocks.
  if (solver.linear_solver_ordering || solver.inner_iteration_ordering) {
    *why =
        "linear_solver_ordering and inner_iteration_ordering must be unset: the calibration's "
        "parameter blocks are its own";
    return false;
  }
  if (std::find(solver.callbacks.begin(), solver.callbacks.end(), nullptr) !=
      solver.callbacks.end()) {
    *why = "callbacks holds a null pointer";
    return false;
  }
  return true;
}

bool CalibrationOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  // Each message names the field and ends with the value it got.
  if (!(rank_threshold > 0.0 && rank_threshold < 1.0)) {
    return fail("rank_threshold must be in (0, 1)" + io::GotValue(rank_threshold));
  }
  if (noise_mm != 0.0 && !IsSigmaMm(noise_mm)) {
    return fail(std::string("noise_mm must be a σ of ") + kSigmaMmRange + ", or 0 (estimate it)" +
                io::GotValue(noise_mm));
  }
  if (solver.max_num_iterations < 1) {
    return fail("max_iterations must be at least 1" + io::GotValue(solver.max_num_iterations));
  }
  if (solver.num_threads < 1 || solver.num_threads > 256) {
    return fail("num_threads must be 1 to 256" + io::GotValue(solver.num_threads));
  }
  std::string solver_error;
  if (!solver.IsValid(&solver_error)) return fail("solver options: " + solver_error);
  if (!internal::CeresTakes(solver, &solver_error)) return fail("solver options: " + solver_error);
  if (dense_qr_max_residuals < 0) {
    return fail("dense_qr_max_residuals must be ≥ 0" + io::GotValue(dense_qr_max_residuals));
  }
  if (!(near_parallel_deg >= 0.0 && near_parallel_deg < 90.0)) {
    return fail("near_parallel_deg must be in [0, 90)" + io::GotValue(near_parallel_deg));
  }
  if (!(sigma_inflation_limit >= 0.0)) {
    return fail("sigma_inflation_limit must be ≥ 0 (0: no check)" +
                io::GotValue(sigma_inflation_limit));
  }
  if (!(large_correction_mm >= 0.0)) {
    return fail("large_correction_mm must be ≥ 0 (0: no check)" +
                io::GotValue(large_correction_mm));
  }
  if (!(large_correction_deg >= 0.0)) {
    return fail("large_correction_deg must be ≥ 0 (0: no check)" +
                io::GotValue(large_correction_deg));
  }
  if (!(chi2_alpha > 0.0 && chi2_alpha < 1.0)) {
    return fail("chi2_alpha must be in (0, 1)" + io::GotValue(chi2_alpha));
  }
  if (!(start_test_alpha > 0.0 && start_test_alpha < 1.0)) {
    return fail("start_test_alpha must be in (0, 1)" + io::GotValue(start_test_alpha));
  }
  if (!(release_test_alpha >= 0.0 && release_test_alpha < 1.0)) {
    return fail("release_test_alpha must be in [0, 1) (0: no trial)" +
                io::GotValue(release_test_alpha));
  }
  if (max_passes < 1) return fail("max_passes must be at least 1" + io::GotValue(max_passes));
  if (num_generic_poses < 1) {
    return fail("num_generic_poses must be at least 1" + io::GotValue(num_generic_poses));
  }
  if (!std::isfinite(loss_scale_mm) || loss_scale_mm < 0.0) {
    return fail("loss_scale_mm must be a finite number ≥ 0 (0: automatic)" +
                io::GotValue(loss_scale_mm));
  }
  if (!(outlier_sigma > 0.0) || !std::isfinite(outlier_sigma)) {
    return fail("outlier_sigma must be a positive number" + io::GotValue(outlier_sigma));
  }
  if (!(huber_factor > 0.0)) return fail("huber_factor must be > 0" + io::GotValue(huber_factor));
  if (!(cauchy_factor > 0.0))
    return fail("cauchy_factor must be > 0" + io::GotValue(cauchy_factor));
  if (max_scale_iterations < 1) {
    return fail("max_scale_iterations must be at least 1" + io::GotValue(max_scale_iterations));
  }
  if (!std::isfinite(prior_length_mm) || prior_length_mm < 0.0) {
    return fail("prior_length_mm must be a finite σ ≥ 0 (0: the model's)" +
                io::GotValue(prior_length_mm));
  }
  if (!std::isfinite(prior_angle_rad) || prior_angle_rad < 0.0) {
    return fail("prior_angle_rad must be a finite σ ≥ 0 (0: the model's)" +
                io::GotValue(prior_angle_rad));
  }
  if (max_prior_weight_iterations < 1) {
    return fail("max_prior_weight_iterations must be at least 1" +
                io::GotValue(max_prior_weight_iterations));
  }
  return true;
}

const char* StatusName(ParameterStatus status) {
  switch (status) {
    case ParameterStatus::kEstimated:
      return "estimated";
    case ParameterStatus::kFixedCoupled:
      return "fixed_coupled";
    case ParameterStatus::kFixedUser:
      return "fixed_user";
  }
  return "?";
}

std::string DescribeStartTest(const FitReport& fit) {
  const std::string dof = std::to_string(fit.start_dof_arm);
  return (fit.noise_known
              ? "Wald test, χ² = " + io::FormatPrintf("%.4g", fit.start_statistic) + " on " + dof +
                    " degrees of freedom"
              : "Wald test, F = " + io::FormatPrintf("%.4g", fit.start_statistic) + " on " + dof +
                    " and " + io::FormatPrintf("%.4g", fit.start_dof_residual) +
                    " degrees of freedom") +
         ", " + io::FormatPValue("%.2g", fit.start_p_value);
}

namespace {

// "reference points 0.0201 mm, seat touches 0.0794 mm", a kind at 0 left
// out; "" when both are.
std::string KindsInMm(double points_mm, double seat_touches_mm) {
  std::string out;
  if (points_mm > 0.0) out += "reference points " + io::FormatPrintf("%.4g", points_mm) + " mm";
  if (points_mm > 0.0 && seat_touches_mm > 0.0) out += ", ";
  if (seat_touches_mm > 0.0) {
    out += "seat touches " + io::FormatPrintf("%.4g", seat_touches_mm) + " mm";
  }
  return out;
}

}  // namespace

std::string DescribeSigmaByKind(double points_mm, double seat_touches_mm) {
  const std::string kinds = KindsInMm(points_mm, seat_touches_mm);
  return kinds.empty() ? "" : "weighted by the σ of their own residuals: " + kinds;
}

std::string DescribeScatterByKind(const FitReport& fit) {
  const std::string kinds = KindsInMm(fit.scatter_points_mm, fit.scatter_seat_touches_mm);
  return kinds.empty() ? "" : kinds + " per axis, from the residuals of rows that state σ";
}

const char* HoldReasonName(HoldReason reason) {
  switch (reason) {
    case HoldReason::kNone:
      return "";
    case HoldReason::kUser:
      return "user";
    case HoldReason::kStructural:
      return "structural";
    case HoldReason::kUnexcited:
      return "unexcited";
    case HoldReason::kRankDropped:
      return "rank dropped at the solution";
  }
  return "?";
}

const char* ReleaseOutcomeName(ReleaseTrial::Outcome outcome) {
  switch (outcome) {
    case ReleaseTrial::Outcome::kKept:
      return "kept";
    case ReleaseTrial::Outcome::kWithinNoise:
      return "within_noise";
    case ReleaseTrial::Outcome::kMovedFar:
      return "moved_far";
    case ReleaseTrial::Outcome::kNotConverged:
      return "not_converged";
    case ReleaseTrial::Outcome::kFailed:
      return "failed";
  }
  return "?";
}

std::string DescribeReleaseOutcome(const ReleaseTrial& t) {
  return t.kept() ? "kept" : "held again: " + internal::WhyHeldAgain(t);
}

std::string CalibrationSummary::BriefReport() const {
  std::string out;
  for (size_t i = 0; i < passes.size(); ++i) {
    out += (i ? "\n" : "") + std::string("pass ") + std::to_string(i + 1) + " (" +
           passes[i].reason + "): " + passes[i].summary.BriefReport();
  }
  return out;
}

std::string CalibrationSummary::FullReport() const {
  std::ostringstream out;
  for (size_t i = 0; i < passes.size(); ++i) {
    const SolvePass& p = passes[i];
    out << "pass " << i + 1 << " (" << p.reason
        << "), held: " << (p.held.empty() ? "none" : Join(p.held)) << "\n"
        << p.summary.FullReport() << "\n";
  }
  out << "total " << io::FormatPrintf("%.4f", total_time_s) << " s\n";
  return out.str();
}

std::string AxesWithShownTilt(const IdentifiabilityReport& identifiability) {
  std::string axes;
  for (const NearParallelAxes& a : identifiability.near_parallel) {
    if (!a.with_beta || !a.with_beta->tilt_shown) continue;
    axes += (axes.empty() ? "axes " : " and of axes ") + std::to_string(a.axis) + " and " +
            std::to_string(a.axis + 1);
  }
  return axes;
}

bool ValidateObservations(const ArmModel& model, const Observations& data, std::string* error) {
  auto fail = [error](const std::string& message) {
    if (error) *error = message;
    return false;
  };
  if (data.num_poses() > 0 && data.num_joints != model.num_joints()) {
    return fail("the poses have " + std::to_string(data.num_joints) + " joints, the model " +
                std::to_string(model.num_joints()));
  }
  // file:line, or "observation" for one not from a file (a library caller's).
  auto where = [](const SourceLocation& s) {
    return s.file.empty() ? std::string("observation") : s.file + ":" + std::to_string(s.line);
  };
  for (const ReferencePoint& p : data.points) {
    if (!model.AreJointReadings(p.joints_rad) || !IsPositionMm(p.position_mm) ||
        !IsSigmaMm(p.sigma_mm.minCoeff()) || !IsSigmaMm(p.sigma_mm.maxCoeff())) {
      return fail(where(p.source) + ": a pose with a non-finite value, a joint reading not " +
                  kAngleDegRange + ", a coordinate not " + kLengthMmRange + " or a σ outside " +
                  kSigmaMmRange);
    }
  }
  std::set<std::string> seat_names;
  for (const SeatTouch& t : data.seat_touches) {
    if (!model.AreJointReadings(t.joints_rad) || !IsSigmaMm(t.sigma_mm.minCoeff()) ||
        !IsSigmaMm(t.sigma_mm.maxCoeff()) || t.seat.empty()) {
      return fail(where(t.source) + ": a seat touch with a non-finite value, a joint reading not " +
                  kAngleDegRange + ", a σ outside " + kSigmaMmRange + " or no seat name");
    }
    seat_names.insert(t.seat);
  }
  for (const ArtifactLength& l : data.lengths) {
    if (!seat_names.count(l.from) || !seat_names.count(l.to)) {
      return fail(where(l.source) + ": the length " + l.from + "–" + l.to +
                  " names a seat that no pose touches");
    }
    if (l.from == l.to) {
      return fail(where(l.source) + ": the length " + l.from + "–" + l.to +
                  " joins a seat to itself");
    }
    if (!(l.length_mm > 0.0) || !IsLengthMm(l.length_mm) || !IsSigmaMm(l.sigma_mm)) {
      return fail(where(l.source) + ": a length needs length_mm > 0 and " + kLengthMmRange +
                  ", and a sigma_mm of " + kSigmaMmRange);
    }
  }
  return true;
}

std::optional<StructuralMask> AnalyzeStructure(const ArmModel& model, const Observations& data,
                                               const CalibrationOptions& options,
                                               std::string* error) {
  if (!ValidateInputs(model, model, data, options, error)) return std::nullopt;
  CalibrationResult result;
  Calibration calibration(model, model, data, options, &result);
  if (!calibration.ResolveUserChoices(error) || !calibration.AnalyzeStructure(error)) {
    return std::nullopt;
  }
  return calibration.Mask();
}

std::optional<CalibrationResult> Calibrate(const ArmModel& nominal, const ArmModel& initial,
                                           const Observations& data,
                                           const CalibrationOptions& options, std::string* error) {
  const Clock::time_point start = Clock::now();
  if (!ValidateInputs(nominal, initial, data, options, error)) return std::nullopt;
  CalibrationResult result;
  Calibration calibration(nominal, initial, data, options, &result);
  if (!calibration.ResolveUserChoices(error) || !calibration.AnalyzeStructure(error) ||
      !calibration.AnalyzeData(error) || !calibration.SolveAndReanalyze(error) ||
      !calibration.WeighKinds(error) || !calibration.FreeBrokenCouplings(error) ||
      !calibration.WeighPriors(error) || !calibration.ApplyRobustLoss(error) ||
      !calibration.RetryReleaseRobustly(error)) {
    return std::nullopt;
  }
  calibration.WarnOutliers();
  calibration.ReportIdentifiability();
  calibration.ReportFit();
  calibration.EstimateCovariance();
  calibration.TestTheStart();
  calibration.ReportParameters();
  calibration.ReportNearParallel();
  calibration.ReportWeaklyDetermined();
  calibration.ReportLargeCorrections();
  result.summary.total_time_s = std::chrono::duration<double>(Clock::now() - start).count();
  return result;
}

}  // namespace armcal
