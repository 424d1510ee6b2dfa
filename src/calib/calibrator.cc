#include "armcal/calib/calibrator.h"

#include <Eigen/QR>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <set>
#include <sstream>

#include "armcal/calib/distributions.h"
#include "armcal/calib/problem_builder.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/sim/inverse_kinematics.h"
#include "armcal/sim/random.h"

namespace armcal {
namespace {

std::string Join(const std::vector<std::string>& items, const char* sep = ", ") {
  std::string out;
  for (const std::string& s : items) out += (out.empty() ? "" : sep) + s;
  return out;
}

std::string Format(const char* fmt, double value) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), fmt, value);
  return buffer;
}

// Random poses within the joint limits: generic data of the reference-point
// type, whose Jacobian shows the couplings of the model itself.
Observations GenericPoses(const ArmModel& model, int count, uint64_t seed) {
  sim::Rng rng(seed);
  Observations generic;
  generic.num_joints = model.num_joints();
  for (int i = 0; i < count; ++i) {
    ReferencePoint point;
    point.joints_rad.resize(model.num_joints());
    for (int j = 0; j < model.num_joints(); ++j) {
      const JointLimit limit = model.LimitOf(j);
      point.joints_rad[j] = rng.Uniform(limit.min, limit.max);
    }
    point.position_mm = ProbePosition(model, point.joints_rad.data());
    generic.points.push_back(point);
  }
  return generic;
}

// State shared by the analysis steps of one calibration.
class Session {
 public:
  Session(const ArmModel& initial, const Observations& data, const CalibrationOptions& options,
          std::string* error)
      : options_(options), error_(error) {
    CalibrationProblem::Options problem_options;
    for (const std::string& name : options.free) {
      if (name == "probe_x" || name == "probe_y") problem_options.count_probe_xy = true;
    }
    problem_options.default_sigma_mm = options.noise_mm > 0.0 ? options.noise_mm : 1.0;
    problem_options.estimate_base_frame = options.estimate_base_frame;
    if (options.estimate_base_frame) {
      // Closed-form start (Kabsch/Horn on the initial model).
      problem_options.initial_frame = FitBaseFrame(initial, data.points);
    }
    problem_options_ = problem_options;
    problem_ = std::make_unique<CalibrationProblem>(initial, data, problem_options);
    initial_frame_ = problem_options.initial_frame;
    initial_seats_ = problem_->CurrentSeats();
    data_ = &data;
    for (int k : problem_->counted()) {
      names_.push_back(problem_->entries()[k].name);
      units_.push_back(problem_->entries()[k].unit);
    }
  }

  // A new problem over `data` starting from the current values.
  void Rebuild(const Observations& data) {
    const ArmModel current = problem_->CurrentModel();
    CalibrationProblem::Options o = problem_options_;
    o.initial_frame = problem_->CurrentFrame();
    o.initial_seats = problem_->CurrentSeats();
    problem_ = std::make_unique<CalibrationProblem>(current, data, o);
    data_ = &data;
  }

  bool Fail(const std::string& message) {
    if (error_) *error_ = message;
    return false;
  }

  int Column(const std::string& name) const {
    for (size_t k = 0; k < names_.size(); ++k) {
      if (names_[k] == name) return static_cast<int>(k);
    }
    return -1;
  }

  IdentifiabilityOptions AnalysisOptions() const {
    IdentifiabilityOptions o;
    o.rank_threshold = options_.rank_threshold;
    return o;
  }

  // The analysis of the data at the current values, from the streamed R
  // factor of the Jacobian (kept in `factor` when given).
  IdentifiabilityAnalysis AnalyzeData(JacobianFactor* factor = nullptr) const {
    JacobianFactor f = problem_->Factor(false, options_.num_threads);
    IdentifiabilityAnalysis a = AnalyzeFactor(f, names_, units_, AnalysisOptions());
    if (factor) *factor = std::move(f);
    return a;
  }

  // Generic data of the same types as the given ones, consistent with the
  // current values by construction: random reference points (in the current
  // frame), seat touches reached by inverse kinematics from random starts at
  // the current seat positions, and the same lengths at their current values.
  IdentifiabilityAnalysis AnalyzeGeneric() const {
    const ArmModel current = problem_->CurrentModel();
    const BaseFrame frame = problem_->CurrentFrame();
    const std::map<std::string, Eigen::Vector3d> seats = problem_->CurrentSeats();
    Observations generic;
    generic.num_joints = current.num_joints();
    if (!data_->points.empty()) {
      const int count = std::max(options_.num_generic_poses, 4 * static_cast<int>(names_.size()));
      generic = GenericPoses(current, count, options_.generic_seed);
      if (problem_options_.estimate_base_frame) {
        for (ReferencePoint& p : generic.points) p.position_mm = frame.ToInstrument(p.position_mm);
      }
    }
    sim::Rng rng(options_.generic_seed + 1);
    std::map<std::string, int> touches_per_seat;
    for (const SeatTouch& t : data_->seat_touches) ++touches_per_seat[t.seat];
    for (const auto& [name, given] : touches_per_seat) {
      // Enough generic touches to show the structure (a seat has three
      // unknowns), not one inverse kinematics solve per real touch.
      const int wanted = std::clamp(given, 12, 40);
      int reached = 0;
      for (int k = 0; k < 3 * wanted && reached < wanted; ++k) {
        const auto q = sim::ReachPoint(current, seats.at(name), &rng, 1);
        if (!q) continue;
        SeatTouch touch;
        touch.seat = name;
        touch.joints_rad = Eigen::Map<const Eigen::VectorXd>(q->data(), q->size());
        generic.seat_touches.push_back(touch);
        ++reached;
      }
      if (reached < 3) {  // unreachable for the current model: use the real touches
        for (const SeatTouch& t : data_->seat_touches) {
          if (t.seat == name) generic.seat_touches.push_back(t);
        }
      }
    }
    for (const ArtifactLength& length : data_->lengths) {
      ArtifactLength l = length;
      l.length_mm = (seats.at(length.from) - seats.at(length.to)).norm();
      generic.lengths.push_back(l);
    }
    CalibrationProblem::Options o = problem_options_;
    o.initial_frame = frame;
    o.initial_seats = seats;
    const CalibrationProblem generic_problem(current, generic, o);
    return AnalyzeFactor(generic_problem.Factor(false, options_.num_threads), names_, units_,
                         AnalysisOptions());
  }

  // Resolves user holds and frees into column sets; false on a bad name.
  bool ResolveUserChoices(const ArmModel& initial) {
    std::set<std::string> seen_fix, seen_free;
    auto check = [&](const std::string& name, const char* flag, std::set<std::string>* seen) {
      if (!ParseParameterName(name, initial.num_joints())) {
        return Fail(std::string(flag) + ": unknown parameter \"" + name +
                    "\" (names are theta<i>, d<i>, a<i>, alpha<i> for i = 1.." +
                    std::to_string(initial.num_joints()) + ", l, probe_x, probe_y)");
      }
      if (!seen->insert(name).second) {
        return Fail(std::string(flag) + ": \"" + name + "\" is named twice");
      }
      return true;
    };
    for (const std::string& name : options_.free) {
      if (!check(name, "--free", &seen_free)) return false;
    }
    for (const std::string& name : options_.fix) {
      if (!check(name, "--fix", &seen_fix)) return false;
      if (seen_free.count(name)) {
        return Fail("--fix and --free both name \"" + name + "\"");
      }
    }
    std::set<std::string> held_names(options_.fix.begin(), options_.fix.end());
    for (const std::string& name : initial.fixed) {
      if (!seen_free.count(name)) held_names.insert(name);
    }
    for (const std::string& name : held_names) {
      const int c = Column(name);
      if (c >= 0) user_held_.push_back(c);  // probe_x/y not freed: constant anyway
    }
    std::sort(user_held_.begin(), user_held_.end());
    for (const std::string& name : options_.free) free_first_.push_back(Column(name));
    return true;
  }

  // Columns in the order of preference for staying free: the user's --free,
  // then lengths joint by joint (d, a), l, probe_x, probe_y, then angles
  // (theta, alpha) joint by joint. User holds are left out.
  // Seats and the frame come first: where the data cannot tell them from the
  // arm (seats alone: theta1, d1; a tracker frame: theta1 ↔ base_rz,
  // d1 ↔ base_tz), the arm's own parameter is the one held.
  std::vector<int> PreferenceOrder() const {
    std::vector<int> order = free_first_;
    auto add = [&](int c) {
      if (c < 0) return;
      if (std::find(order.begin(), order.end(), c) != order.end()) return;
      if (std::binary_search(user_held_.begin(), user_held_.end(), c)) return;
      order.push_back(c);
    };
    for (size_t k = 0; k < names_.size(); ++k) {
      const ParameterKind kind = problem_->entries()[problem_->counted()[k]].id.kind;
      if (kind == ParameterKind::kSeat) add(static_cast<int>(k));
    }
    for (size_t k = 0; k < names_.size(); ++k) {
      const ParameterKind kind = problem_->entries()[problem_->counted()[k]].id.kind;
      if (kind == ParameterKind::kFrameTranslation || kind == ParameterKind::kFrameRotation) {
        add(static_cast<int>(k));
      }
    }
    const int n = problem_->CurrentModel().num_joints();
    for (int j = 1; j <= n; ++j) {
      add(Column("d" + std::to_string(j)));
      add(Column("a" + std::to_string(j)));
    }
    add(Column("l"));
    add(Column("probe_x"));
    add(Column("probe_y"));
    for (int j = 1; j <= n; ++j) {
      add(Column("theta" + std::to_string(j)));
      add(Column("alpha" + std::to_string(j)));
    }
    return order;
  }

  const CalibrationOptions& options_;
  std::string* error_;
  CalibrationProblem::Options problem_options_;
  std::unique_ptr<CalibrationProblem> problem_;
  std::vector<std::string> names_;
  std::vector<ParameterUnit> units_;
  std::vector<int> user_held_;
  std::vector<int> free_first_;
  const Observations* data_ = nullptr;
  BaseFrame initial_frame_;
  std::map<std::string, Eigen::Vector3d> initial_seats_;
};

// Median of the norm of a 3-D standard normal vector (χ with 3 degrees of
// freedom): a robust σ is the median pose residual norm divided by it.
constexpr double kChi3Median = 1.5381722;

std::vector<int> Minus(const std::vector<int>& a, const std::vector<int>& b) {
  std::vector<int> out;
  for (int x : a) {
    if (std::find(b.begin(), b.end(), x) == b.end()) out.push_back(x);
  }
  return out;
}

const SourceLocation& PoseSource(const Observations& data, size_t k, std::string* id) {
  if (k < data.points.size()) {
    *id = data.points[k].id;
    return data.points[k].source;
  }
  *id = data.seat_touches[k - data.points.size()].id;
  return data.seat_touches[k - data.points.size()].source;
}

std::string JointRangeWarnings(const Observations& data, double min_range_deg,
                               std::vector<std::string>* warnings) {
  std::string frozen;
  const int n = data.num_joints;
  for (int j = 0; j < n && data.num_poses() > 0; ++j) {
    double lo = INFINITY, hi = -INFINITY;
    for (const ReferencePoint& p : data.points) {
      lo = std::min(lo, p.joints_rad[j]);
      hi = std::max(hi, p.joints_rad[j]);
    }
    for (const SeatTouch& t : data.seat_touches) {
      lo = std::min(lo, t.joints_rad[j]);
      hi = std::max(hi, t.joints_rad[j]);
    }
    const double range_deg = (hi - lo) * 180.0 / kPi;
    if (range_deg < min_range_deg) {
      const std::string w = "joint " + std::to_string(j + 1) + " barely moved (range " +
                            Format("%.3g", range_deg) + " deg): theta" + std::to_string(j + 1) +
                            " and its neighbours are not observable";
      warnings->push_back(w);
      frozen += (frozen.empty() ? "" : "; ") + w;
    }
  }
  return frozen;
}

}  // namespace

bool CalibrationOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (!(rank_threshold > 0.0 && rank_threshold < 1.0)) {
    return fail("rank_threshold must be in (0, 1)");
  }
  if (!std::isfinite(noise_mm) || noise_mm < 0.0) {
    return fail("noise_mm must be a finite number ≥ 0 (0: estimate it)");
  }
  if (max_iterations < 1) return fail("max_iterations must be at least 1");
  if (num_threads < 1 || num_threads > 256) return fail("num_threads must be 1 to 256");
  if (max_passes < 1) return fail("max_passes must be at least 1");
  if (num_generic_poses < 1) return fail("num_generic_poses must be at least 1");
  if (!std::isfinite(loss_scale_mm) || loss_scale_mm < 0.0) {
    return fail("loss_scale_mm must be a finite number ≥ 0 (0: automatic)");
  }
  if (!(outlier_sigma > 0.0) || !std::isfinite(outlier_sigma)) {
    return fail("outlier_sigma must be a positive number");
  }
  if (!(huber_factor > 0.0) || !(cauchy_factor > 0.0)) return fail("loss factors must be > 0");
  if (max_scale_iterations < 1) return fail("max_scale_iterations must be at least 1");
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

std::string CalibrationSummary::BriefReport() const {
  std::ostringstream out;
  int iterations = 0;
  for (const SolvePass& p : passes) iterations += p.iterations;
  out << "armcal: " << passes.size() << (passes.size() == 1 ? " pass, " : " passes, ") << iterations
      << " iterations";
  if (!passes.empty()) {
    out << ", cost " << Format("%.6g", passes.front().initial_cost) << " -> "
        << Format("%.6g", passes.back().final_cost) << ", " << passes.back().termination;
  }
  out << ", " << Format("%.3f", total_time_s) << " s";
  return out.str();
}

std::string CalibrationSummary::FullReport() const {
  std::ostringstream out;
  out << BriefReport() << "\n";
  for (size_t i = 0; i < passes.size(); ++i) {
    const SolvePass& p = passes[i];
    out << "pass " << i + 1 << " (" << p.reason << "): " << p.iterations << " iterations, cost "
        << Format("%.6g", p.initial_cost) << " -> " << Format("%.6g", p.final_cost) << ", "
        << p.termination << ", " << Format("%.4f", p.time_s)
        << " s\n  held: " << (p.held.empty() ? "none" : Join(p.held)) << "\n";
  }
  return out.str();
}

std::optional<CalibrationResult> Calibrate(const ArmModel& nominal, const ArmModel& initial,
                                           const Observations& data,
                                           const CalibrationOptions& options, std::string* error) {
  const auto start = std::chrono::steady_clock::now();
  auto fail = [error](const std::string& message) -> std::optional<CalibrationResult> {
    if (error) *error = message;
    return std::nullopt;
  };
  std::string why;
  if (!options.IsValid(&why)) return fail(why);
  if (!initial.IsValid(&why)) return fail("initial model: " + why);
  if (nominal.num_joints() != initial.num_joints()) {
    return fail("the nominal and initial models have different joint counts");
  }
  if (data.num_joints != initial.num_joints()) {
    return fail("the poses have " + std::to_string(data.num_joints) + " joints, the model " +
                std::to_string(initial.num_joints()));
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
  for (const ReferencePoint& p : data.points) {
    if (p.joints_rad.size() != initial.num_joints() || !p.joints_rad.allFinite() ||
        !p.position_mm.allFinite() || !(p.sigma_mm.minCoeff() > 0.0)) {
      return fail(p.source.file + ":" + std::to_string(p.source.line) +
                  ": a pose with a non-finite value or σ ≤ 0");
    }
  }
  std::set<std::string> seat_names;
  for (const SeatTouch& t : data.seat_touches) {
    if (t.joints_rad.size() != initial.num_joints() || !t.joints_rad.allFinite() ||
        !(t.sigma_mm.minCoeff() > 0.0) || t.seat.empty()) {
      return fail(t.source.file + ":" + std::to_string(t.source.line) +
                  ": a seat touch with a non-finite value, σ ≤ 0 or no seat name");
    }
    seat_names.insert(t.seat);
  }
  for (const ArtifactLength& l : data.lengths) {
    if (!seat_names.count(l.from) || !seat_names.count(l.to)) {
      return fail(l.source.file + ":" + std::to_string(l.source.line) + ": the length " + l.from +
                  "–" + l.to + " names a seat that no pose touches");
    }
    if (!(l.length_mm > 0.0) || !(l.sigma_mm > 0.0) || !std::isfinite(l.length_mm) ||
        !std::isfinite(l.sigma_mm)) {
      return fail(l.source.file + ":" + std::to_string(l.source.line) +
                  ": a length needs length_mm > 0 and sigma_mm > 0");
    }
  }

  CalibrationResult result;
  auto last_mark = start;
  // Adds the time since the previous mark to `stage`.
  auto mark = [&](const char* stage) {
    const auto now = std::chrono::steady_clock::now();
    const double seconds = std::chrono::duration<double>(now - last_mark).count();
    last_mark = now;
    for (StageTime& s : result.summary.stages) {
      if (s.stage == stage) {
        s.time_s += seconds;
        return;
      }
    }
    result.summary.stages.push_back({stage, seconds});
  };
  Session session(initial, data, options, error);
  if (!session.ResolveUserChoices(initial)) return std::nullopt;
  const std::vector<std::string>& names = session.names_;
  const int p = static_cast<int>(names.size());
  const std::vector<int> order = session.PreferenceOrder();

  const std::string frozen =
      JointRangeWarnings(data, options.min_joint_range_deg, &result.warnings);

  // 1–2. Structural and data analysis at the start.
  std::vector<int> held = session.user_held_;
  std::vector<std::string> hold_reason(p);
  for (int c : held) hold_reason[c] = "user";
  std::vector<int> structural_free;
  mark("setup");
  {
    const IdentifiabilityAnalysis generic = session.AnalyzeGeneric();
    structural_free = SelectIndependent(generic, order);
    // The scale direction: every length, seat coordinate and translation
    // grows in proportion, angles stay. Unobservable when J·s ≈ 0.
    {
      Eigen::VectorXd scale(p);
      bool any_length = false;
      for (int c = 0; c < p; ++c) {
        const ParameterEntry& e = session.problem_->entries()[session.problem_->counted()[c]];
        double value = 0.0;
        if (e.id.kind == ParameterKind::kSeat) {
          value = session.initial_seats_.at(e.name.substr(5, e.name.size() - 7))[e.index];
        } else if (e.id.kind == ParameterKind::kFrameTranslation) {
          value = session.initial_frame_.translation[e.index];
        } else if (e.id.kind != ParameterKind::kFrameRotation && !IsAngle(e.id.kind)) {
          value = GetParameter(initial, e.id);
          any_length |= value != 0.0;
        }
        scale[c] = value * generic.column_norms[c];
      }
      const double norm = scale.norm();
      const double smax = generic.singular_values.empty() ? 0.0 : generic.singular_values[0];
      if (any_length && norm > 0.0 && smax > 0.0 &&
          (generic.r * scale).norm() <= 10.0 * options.rank_threshold * smax * norm) {
        result.identifiability.scale_observable = false;
        result.warnings.push_back(
            "the overall scale is not observable: these data cannot tell a larger arm from a "
            "smaller one (seat touches fix shapes, not sizes), so a length of the arm is held at "
            "its nominal value; a calibrated length (ball bar, --artifacts) is needed to "
            "determine the scale");
      }
    }
    for (int c : session.free_first_) {
      if (std::find(structural_free.begin(), structural_free.end(), c) == structural_free.end()) {
        std::vector<int> others = structural_free;
        const Coupling coupling = DescribeCoupling(generic, c, others, session.AnalysisOptions());
        return fail("--free: " + names[c] +
                    " cannot be free together with the other free parameters; "
                    "the poses cannot tell them apart: " +
                    coupling.relation + ". Free only one of each coupled set.");
      }
    }
    if (options.auto_mask) {
      for (int c : Minus(order, structural_free)) {
        held.push_back(c);
        hold_reason[c] = "structural";
      }
    } else if (structural_free.size() < order.size()) {
      std::vector<std::string> list;
      for (int c : Minus(order, structural_free)) list.push_back(names[c]);
      result.warnings.push_back("automatic masking is off: the problem is rank deficient (" +
                                std::to_string(structural_free.size()) + " of " +
                                std::to_string(order.size()) + " free parameters identifiable); " +
                                Join(list) + " and their partners are not determined by the data");
    }
  }
  mark("structural analysis");
  {
    const IdentifiabilityAnalysis actual = session.AnalyzeData();
    const std::vector<int> data_free = SelectIndependent(actual, structural_free);
    const std::vector<int> unexcited = Minus(structural_free, data_free);
    if (!unexcited.empty()) {
      std::vector<std::string> list;
      for (int c : unexcited) list.push_back(names[c]);
      const int m = session.problem_->num_residuals();
      std::string message = "the poses do not determine the parameters: rank " +
                            std::to_string(static_cast<int>(data_free.size())) + " of the " +
                            std::to_string(static_cast<int>(structural_free.size())) +
                            " identifiable ones (" + std::to_string(data.num_poses()) +
                            " poses give " + std::to_string(m) + " equations for " +
                            std::to_string(static_cast<int>(structural_free.size())) +
                            " free parameters); not excited: " + Join(list);
      if (!frozen.empty()) message += "; " + frozen;
      if (!options.hold_unexcited) {
        return fail(message +
                    ". Add poses that move every joint, or pass "
                    "--hold_unexcited to hold these parameters.");
      }
      result.warnings.push_back(message + "; held at their initial values (--hold_unexcited)");
      for (int c : unexcited) {
        held.push_back(c);
        hold_reason[c] = "unexcited";
        result.identifiability.unexcited.push_back(names[c]);
      }
    }
  }

  mark("data analysis");
  // 3–4. Solve, re-analyse at the solution, tighten if the rank dropped.
  // Every evaluation is split into fixed chunks summed in order, so the
  // result is the same bit for bit whatever --num_threads is.
  SolverOptions solver_options;
  solver_options.max_iterations = options.max_iterations;
  solver_options.function_tolerance = options.function_tolerance;
  solver_options.gradient_tolerance = options.gradient_tolerance;
  solver_options.parameter_tolerance = options.parameter_tolerance;
  solver_options.num_threads = options.num_threads;
  std::string reason = "initial mask";
  IdentifiabilityAnalysis final_data, final_generic;
  JacobianFactor solution_factor;  // R at solution_values
  std::vector<double> solution_values;
  std::vector<int> free_columns;
  // One Levenberg–Marquardt solve with the current mask, recorded as a pass.
  auto solve_once = [&](const std::string& why) -> bool {
    std::vector<bool> mask(p, false);
    for (int c : held) mask[c] = true;
    const SolverSummary summary = session.problem_->Solve(mask, solver_options);
    SolvePass solve_pass;
    solve_pass.iterations = summary.iterations;
    solve_pass.jacobian_evaluations = summary.jacobian_evaluations;
    solve_pass.termination = summary.termination;
    solve_pass.initial_cost = summary.initial_cost;
    solve_pass.final_cost = summary.final_cost;
    solve_pass.time_s = summary.time_s;
    solve_pass.reason = why;
    std::vector<int> sorted_held = held;
    std::sort(sorted_held.begin(), sorted_held.end());
    for (int c : sorted_held) solve_pass.held.push_back(names[c]);
    result.summary.passes.push_back(solve_pass);
    if (!summary.ok() || !session.problem_->AllFinite()) {
      if (error) *error = "the solver failed: " + summary.message;
      return false;
    }
    return true;
  };
  for (int pass = 0; pass < options.max_passes; ++pass) {
    if (!solve_once(reason)) return std::nullopt;
    mark("solve");
    final_generic = session.AnalyzeGeneric();
    final_data = session.AnalyzeData(&solution_factor);
    solution_values = session.problem_->Values();
    mark("analysis at the solution");
    free_columns = Minus(order, held);
    const std::vector<int> still_free = SelectIndependent(final_data, free_columns);
    const std::vector<int> dropped = Minus(free_columns, still_free);
    if (dropped.empty() || !options.auto_mask) break;
    if (pass + 1 == options.max_passes) {
      result.warnings.push_back("the rank dropped again at the solution after " +
                                std::to_string(options.max_passes) +
                                " passes; estimates of the weakest parameters are unreliable");
      break;
    }
    std::vector<std::string> list;
    for (int c : dropped) {
      held.push_back(c);
      hold_reason[c] = "rank dropped at the solution";
      list.push_back(names[c]);
    }
    reason = "rank dropped at the solution; also holding " + Join(list);
    result.warnings.push_back("the rank dropped at the solution: holding " + Join(list) +
                              " and solving again");
  }
  // Robust loss with a scale re-estimated from the residuals as the fit
  // improves (docs/ROBUSTNESS.md), then the outlier list and, on request,
  // a solve without the outliers.
  const Observations* active = &data;
  Observations kept_data;
  RobustReport& robust = result.robust;
  robust.loss = options.loss;
  // Robust σ of the whitened pose residuals: median norm / 1.538, corrected
  // for the residuals the fit itself absorbs, √(m / (m − p)).
  auto robust_sigma = [&]() {
    std::vector<double> norms = session.problem_->PoseResidualNorms(options.num_threads);
    std::nth_element(norms.begin(), norms.begin() + norms.size() / 2, norms.end());
    const double m = 3.0 * norms.size();
    const double free_count = static_cast<double>(Minus(order, held).size());
    const double dof = m > free_count + 1 ? std::sqrt(m / (m - free_count)) : 1.0;
    return dof * norms[norms.size() / 2] / kChi3Median;
  };
  const double factor =
      options.loss == LossType::kHuber ? options.huber_factor : options.cauchy_factor;
  const double mean_sigma = session.problem_->MeanSigmaMm();
  if (options.loss != LossType::kNone) {
    double sigma = robust_sigma();
    for (int it = 0; it < options.max_scale_iterations; ++it) {
      const double scale_mm =
          options.loss_scale_mm > 0.0 ? options.loss_scale_mm : factor * sigma * mean_sigma;
      session.problem_->SetLoss(options.loss, scale_mm);
      robust.loss_scale_mm = scale_mm;
      robust.scale_iterations = it + 1;
      if (!solve_once(std::string(LossTypeName(options.loss)) + " loss, scale " +
                      Format("%.4g", scale_mm) + " mm")) {
        return std::nullopt;
      }
      if (options.loss_scale_mm > 0.0) break;
      const double updated = robust_sigma();
      const bool settled = std::abs(updated - sigma) <= 0.01 * sigma;
      sigma = updated;
      if (settled) break;
    }
  }
  auto find_outliers = [&](const Observations& obs, double sigma) {
    std::vector<OutlierReport> found;
    const std::vector<double> norms = session.problem_->PoseResidualNorms(options.num_threads);
    const std::vector<Eigen::Vector3d> errors = session.problem_->PoseErrors(options.num_threads);
    for (size_t k = 0; k < norms.size(); ++k) {
      const double z = sigma > 0.0 ? norms[k] / sigma : 0.0;
      if (z > options.outlier_sigma) {
        OutlierReport o;
        o.index = static_cast<int>(k);
        o.source = PoseSource(obs, k, &o.id);
        o.normalized_residual = z;
        o.residual_mm = errors[k].norm();
        found.push_back(o);
      }
    }
    return found;
  };
  robust.robust_sigma_mm = robust_sigma() * mean_sigma;
  robust.outliers = find_outliers(data, robust.robust_sigma_mm / mean_sigma);
  if (options.reject_outliers && !robust.outliers.empty()) {
    // Without a robust loss the fit is pulled towards the gross errors and
    // their neighbours look bad too, so each round drops only the worst
    // poses — those above half the largest normalised residual — and solves
    // again: the rounds grow with the logarithm of the largest error, not
    // with the number of outliers (no O(outliers × poses) on large data).
    // With a loss the list is reliable and goes at once.
    std::vector<int> original(data.num_poses());
    for (size_t k = 0; k < original.size(); ++k) original[k] = static_cast<int>(k);
    kept_data = data;
    std::vector<OutlierReport> rejected;
    std::vector<OutlierReport> current = robust.outliers;
    const int max_rounds = data.num_poses() / 4;
    for (int round = 0; !current.empty() && round < max_rounds; ++round) {
      if (options.loss == LossType::kNone) {
        double worst = 0.0;
        for (const OutlierReport& o : current) worst = std::max(worst, o.normalized_residual);
        std::vector<OutlierReport> worst_ones;
        for (const OutlierReport& o : current) {
          if (o.normalized_residual >= 0.5 * worst) worst_ones.push_back(o);
        }
        current = std::move(worst_ones);
      }
      std::vector<bool> drop(kept_data.num_poses(), false);
      for (OutlierReport o : current) {
        drop[o.index] = true;
        o.index = original[o.index];
        o.rejected = true;
        rejected.push_back(o);
      }
      Observations next;
      next.num_joints = data.num_joints;
      next.lengths = data.lengths;
      std::vector<int> next_original;
      const size_t num_points = kept_data.points.size();
      for (size_t k = 0; k < drop.size(); ++k) {
        if (drop[k]) continue;
        if (k < num_points)
          next.points.push_back(kept_data.points[k]);
        else
          next.seat_touches.push_back(kept_data.seat_touches[k - num_points]);
        next_original.push_back(original[k]);
      }
      kept_data = std::move(next);
      original = std::move(next_original);
      session.Rebuild(kept_data);
      if (options.loss != LossType::kNone) {
        session.problem_->SetLoss(options.loss, robust.loss_scale_mm);
      }
      const IdentifiabilityAnalysis after = session.AnalyzeData();
      const std::vector<int> free_now = Minus(order, held);
      if (static_cast<int>(SelectIndependent(after, free_now).size()) <
          static_cast<int>(free_now.size())) {
        return fail("after rejecting " + std::to_string(rejected.size()) +
                    " outliers the remaining poses no longer determine the free parameters; "
                    "rerun without --reject_outliers or add poses");
      }
      if (!solve_once("without " + std::to_string(rejected.size()) + " rejected outlier" +
                      (rejected.size() == 1 ? "" : "s"))) {
        return std::nullopt;
      }
      final_data = after;
      current = find_outliers(kept_data, robust_sigma());
    }
    std::sort(rejected.begin(), rejected.end(),
              [](const OutlierReport& a, const OutlierReport& b) { return a.index < b.index; });
    robust.outliers = rejected;
    robust.num_rejected = static_cast<int>(rejected.size());
    robust.robust_sigma_mm = robust_sigma() * mean_sigma;
    active = &kept_data;
    result.warnings.push_back("rejected " + std::to_string(robust.num_rejected) + " outlier pose" +
                              (robust.num_rejected == 1 ? "" : "s") + " (normalised residual > " +
                              Format("%g", options.outlier_sigma) + ") and solved again");
  } else if (!robust.outliers.empty()) {
    std::string list;
    for (size_t i = 0; i < robust.outliers.size() && i < 10; ++i) {
      const OutlierReport& o = robust.outliers[i];
      list += (i ? ", " : "") + std::string("line ") + std::to_string(o.source.line) +
              (o.id.empty() ? "" : " (" + o.id + ")");
    }
    if (robust.outliers.size() > 10) list += ", …";
    result.warnings.push_back(
        std::to_string(robust.outliers.size()) + " outlier pose" +
        (robust.outliers.size() == 1 ? "" : "s") + " (normalised residual > " +
        Format("%g", options.outlier_sigma) + "): " + list +
        (options.loss == LossType::kNone ? "; consider --loss=cauchy or --reject_outliers" : ""));
  }
  mark("robust loss and outliers");
  std::vector<bool> is_outlier(active->num_poses(), false);
  if (!options.reject_outliers) {
    for (const OutlierReport& o : robust.outliers) is_outlier[o.index] = true;
  }

  free_columns = Minus(order, held);
  std::sort(free_columns.begin(), free_columns.end());
  {
    std::vector<int> sorted_held = held;
    std::sort(sorted_held.begin(), sorted_held.end());
    for (int c : sorted_held) result.held.push_back(names[c]);
  }

  // Identifiability report at the solution.
  IdentifiabilityReport& ident = result.identifiability;
  ident.num_parameters = p;
  ident.rank = final_data.rank;
  ident.structural_rank = final_generic.rank;
  ident.num_free = static_cast<int>(free_columns.size());
  ident.threshold = options.rank_threshold;
  ident.singular_values = final_data.singular_values;
  ident.condition_number = final_data.condition_number;
  {
    const double smin = RelativeMinSingularValue(final_data, free_columns);
    ident.free_condition_number = smin > 0.0 ? 1.0 / smin : INFINITY;
  }
  for (int c : held) {
    CouplingReport report;
    if (hold_reason[c] == "structural") {
      report.kind = "structural";
      report.coupling = DescribeCoupling(final_generic, c, free_columns, session.AnalysisOptions());
    } else if (hold_reason[c] == "user") {
      // A user's hold is reported as a coupling when it resolves one.
      std::vector<int> with = free_columns;
      with.push_back(c);
      if (RelativeMinSingularValue(final_generic, with) > options.rank_threshold) continue;
      report.kind = "user";
      report.coupling = DescribeCoupling(final_generic, c, free_columns, session.AnalysisOptions());
    } else {
      report.kind = "unexcited";
      report.coupling = DescribeCoupling(final_data, c, free_columns, session.AnalysisOptions());
    }
    ident.couplings.push_back(report);
  }
  std::sort(ident.couplings.begin(), ident.couplings.end(),
            [&](const CouplingReport& a, const CouplingReport& b) {
              return session.Column(a.coupling.held) < session.Column(b.coupling.held);
            });
  for (const CouplingReport& c : ident.couplings) {
    if (c.kind == "structural") {
      result.warnings.push_back("coupled parameters: " + c.coupling.relation + "; " +
                                c.coupling.held + " is held at its initial value");
    }
  }
  if (ident.free_condition_number > 1e6) {
    result.warnings.push_back("the free parameters are nearly dependent (condition number " +
                              Format("%.3g", ident.free_condition_number) +
                              " of the scaled Jacobian): their estimates are fragile");
  }

  // Fit statistics (whitened cost and unweighted errors).
  Eigen::VectorXd whitened;
  session.problem_->Evaluate(nullptr, &whitened, options.num_threads);
  // R of the Jacobian at the final values (RᵀR = JᵀJ): the observability
  // indices, and the covariance when no loss corrects the Jacobian.
  // (Unchanged since the analysis at the solution unless a loss or a
  // rejection moved the values.)
  const JacobianFactor final_factor = session.problem_->Values() == solution_values
                                          ? solution_factor
                                          : session.problem_->Factor(false, options.num_threads);
  result.model = session.problem_->CurrentModel();
  result.seats = session.problem_->CurrentSeats();
  if (options.estimate_base_frame) result.base_frame = session.problem_->CurrentFrame();
  FitReport& fit = result.fit;
  fit.num_poses = active->num_poses();
  fit.num_residuals = static_cast<int>(whitened.size());
  fit.num_free = static_cast<int>(free_columns.size());
  fit.degrees_of_freedom = fit.num_residuals - fit.num_free;
  fit.noise_known = options.noise_mm > 0.0;
  // σ̂ and the variance factor come from the inliers (every pose when none
  // is an outlier), so that gross errors do not inflate the covariance.
  double sum_sq = 0.0, inlier_sq = 0.0, inlier_whitened = 0.0;
  int inliers = 0;
  const std::vector<Eigen::Vector3d> pose_errors =
      session.problem_->PoseErrors(options.num_threads);
  for (size_t k = 0; k < pose_errors.size(); ++k) {
    const double e2 = pose_errors[k].squaredNorm();
    sum_sq += e2;
    if (is_outlier[k]) continue;
    inlier_sq += e2;
    inlier_whitened += whitened.segment<3>(3 * k).squaredNorm();
    ++inliers;
  }
  // Length residuals (already whitened) count as inlier observations.
  const int num_lengths = static_cast<int>(active->lengths.size());
  for (int k = 0; k < num_lengths; ++k) {
    inlier_whitened += whitened[3 * pose_errors.size() + k] * whitened[3 * pose_errors.size() + k];
  }
  fit.rms_mm = std::sqrt(sum_sq / std::max<size_t>(1, 3 * pose_errors.size()));
  fit.num_inliers = inliers;
  fit.rms_inliers_mm = inliers ? std::sqrt(inlier_sq / (3.0 * inliers)) : 0.0;
  const int inlier_dof = 3 * inliers + num_lengths - fit.num_free;
  if (inlier_dof > 0) {
    fit.sigma_mm = std::sqrt(inlier_sq / inlier_dof);
    fit.variance_factor = inlier_whitened / inlier_dof;
  }

  // χ² test when the stated σ is trusted.
  if (fit.noise_known && inlier_dof > 0) {
    fit.chi2_tested = true;
    fit.chi2 = inlier_whitened;
    fit.chi2_p_value = ChiSquareUpperTail(fit.chi2, inlier_dof);
    fit.residual_ratio = std::sqrt(fit.variance_factor);
    const double half = 0.5 * options.chi2_alpha;
    if (fit.chi2_p_value < half) {
      fit.chi2_passed = false;
      result.warnings.push_back(
          "χ² test failed (p = " + Format("%.2g", fit.chi2_p_value) + "): residuals are " +
          Format("%.3g", fit.residual_ratio) +
          "× larger than the stated instrument σ: unmodelled errors or a wrong σ");
    } else if (fit.chi2_p_value > 1.0 - half) {
      fit.chi2_passed = false;
      result.warnings.push_back("χ² test failed (p = " + Format("%.4g", fit.chi2_p_value) +
                                "): residuals are only " + Format("%.3g", fit.residual_ratio) +
                                "× the stated instrument σ: the stated σ is too pessimistic");
    }
  }

  // Observability indices of the free set (Borm & Menq and successors).
  {
    Eigen::MatrixXd rf(final_factor.r.rows(), free_columns.size());
    for (size_t k = 0; k < free_columns.size(); ++k)
      rf.col(k) = final_factor.r.col(free_columns[k]);
    const IdentifiabilityAnalysis fa =
        AnalyzeFactor({rf, final_factor.num_rows}, {}, {}, session.AnalysisOptions());
    ident.free_singular_values = fa.singular_values;
    const int q = static_cast<int>(fa.singular_values.size());
    if (q > 0 && fa.singular_values.back() > 0.0) {
      double log_sum = 0.0, inverse_sum = 0.0;
      for (double sv : fa.singular_values) {
        log_sum += std::log(sv);
        inverse_sum += 1.0 / sv;
      }
      const double smax = fa.singular_values.front(), smin = fa.singular_values.back();
      ident.o1 = std::exp(log_sum / q) / std::sqrt(static_cast<double>(final_factor.num_rows));
      ident.o2 = smin / smax;
      ident.o3 = smin;
      ident.o4 = smin * smin / smax;
      ident.o5 = 1.0 / inverse_sum;
    }
  }

  mark("fit statistics");
  // 5. Covariance of the free parameters.
  std::vector<bool> held_mask(p, false);
  for (int c : held) held_mask[c] = true;
  CovarianceOptions covariance_options;
  covariance_options.method = options.covariance_method;
  covariance_options.rank_threshold = options.rank_threshold;
  covariance_options.num_threads = options.num_threads;
  covariance_options.scale = fit.noise_known ? 1.0 : fit.variance_factor;
  if (inlier_dof <= 0 && !fit.noise_known) {
    result.covariance.failure = "no residual degrees of freedom to estimate the noise from (" +
                                std::to_string(fit.num_residuals) + " residuals for " +
                                std::to_string(fit.num_free) + " free parameters)";
    for (int c : free_columns) result.covariance.names.push_back(names[c]);
  } else {
    result.covariance = EstimateCovariance(
        *session.problem_, held_mask, covariance_options,
        session.problem_->loss_type() == LossType::kNone ? &final_factor : nullptr);
  }
  const CovarianceReport& cov = result.covariance;
  if (!cov.ok) result.warnings.push_back("no covariance: " + cov.failure);
  result.model.covariance.reset();
  if (cov.ok) {
    // The model carries the covariance of its own parameters only (seats and
    // the instrument frame belong to this calibration, not to the arm).
    std::vector<int> arm;
    ParameterCovariance pc;
    for (size_t k = 0; k < cov.names.size(); ++k) {
      if (ParseParameterName(cov.names[k], initial.num_joints())) {
        arm.push_back(static_cast<int>(k));
        pc.names.push_back(cov.names[k]);
      }
    }
    pc.matrix.resize(arm.size(), arm.size());
    for (size_t i = 0; i < arm.size(); ++i) {
      for (size_t j = 0; j < arm.size(); ++j) pc.matrix(i, j) = cov.matrix(arm[i], arm[j]);
    }
    if (!arm.empty()) result.model.covariance = pc;
  }
  mark("covariance");
  const double t95 = fit.noise_known || fit.degrees_of_freedom <= 0
                         ? NormalQuantile(0.975)
                         : StudentTQuantile(0.975, fit.degrees_of_freedom);

  // Parameter table in file units.
  for (int c = 0; c < p; ++c) {
    const ParameterEntry& e = session.problem_->entries()[session.problem_->counted()[c]];
    ParameterEstimate est;
    est.name = e.name;
    est.id = e.id;
    est.unit = FileUnit(e.id.kind);
    if (e.id.kind == ParameterKind::kSeat) {
      // Seats start (and are "nominal") at the mean FK of their touches.
      const std::string seat = e.name.substr(5, e.name.size() - 7);
      est.nominal = est.initial = session.initial_seats_.at(seat)[e.index];
      est.estimate = result.seats.at(seat)[e.index];
    } else if (e.id.kind == ParameterKind::kFrameRotation) {
      // Reported as the rotation vector of R (deg); the start is the
      // closed-form (Kabsch) frame.
      const Eigen::AngleAxisd a0(session.initial_frame_.rotation), a(result.base_frame->rotation);
      est.nominal = est.initial = RadToDeg((a0.angle() * a0.axis())[e.index]);
      est.estimate = RadToDeg((a.angle() * a.axis())[e.index]);
    } else if (e.id.kind == ParameterKind::kFrameTranslation) {
      est.nominal = est.initial = session.initial_frame_.translation[e.index];
      est.estimate = result.base_frame->translation[e.index];
    } else {
      est.nominal = ToFileUnits(e.id.kind, GetParameter(nominal, e.id));
      est.initial = ToFileUnits(e.id.kind, GetParameter(initial, e.id));
      est.estimate = ToFileUnits(e.id.kind, GetParameter(result.model, e.id));
    }
    const auto held_it = std::find(held.begin(), held.end(), c);
    if (held_it != held.end()) {
      est.status =
          hold_reason[c] == "user" ? ParameterStatus::kFixedUser : ParameterStatus::kFixedCoupled;
      est.hold_reason = hold_reason[c];
      est.stddev = 0.0;
    } else if (cov.ok) {
      const auto k = std::find(free_columns.begin(), free_columns.end(), c) - free_columns.begin();
      est.stddev = ToFileUnits(e.id.kind, std::sqrt(cov.matrix(k, k)));
      est.ci95_low = est.estimate - t95 * *est.stddev;
      est.ci95_high = est.estimate + t95 * *est.stddev;
    }
    result.parameters.push_back(est);
  }
  result.summary.total_time_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace armcal
