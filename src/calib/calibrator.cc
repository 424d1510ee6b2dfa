#include "armcal/calib/calibrator.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <set>
#include <sstream>

#include "armcal/calib/calibration_problem.h"
#include "armcal/calib/distributions.h"
#include "armcal/io/number_format.h"
#include "armcal/kinematics/forward_kinematics.h"
#include "armcal/sim/inverse_kinematics.h"
#include "armcal/sim/random.h"

namespace armcal {
namespace {

using Clock = std::chrono::steady_clock;

std::string Join(const std::vector<std::string>& items, const char* sep = ", ") {
  std::string out;
  for (const std::string& s : items) out += (out.empty() ? "" : sep) + s;
  return out;
}

std::string Plural(size_t count, const std::string& word) {
  return std::to_string(count) + " " + word + (count == 1 ? "" : "s");
}

// a without the elements of b, in a's order.
std::vector<int> Minus(const std::vector<int>& a, const std::vector<int>& b) {
  std::vector<int> out;
  for (int x : a) {
    if (std::find(b.begin(), b.end(), x) == b.end()) out.push_back(x);
  }
  return out;
}

bool Contains(const std::vector<int>& items, int x) {
  return std::find(items.begin(), items.end(), x) != items.end();
}

constexpr char kNotFinite[] =
    "the residuals or their derivatives are not finite at the current parameter values "
    "(two seats at one position with a length between them?)";

// Median of the norm of a 3-D standard normal vector (χ with 3 degrees of
// freedom): a robust σ is the median pose residual norm divided by it.
constexpr double kChi3Median = 1.5381722;
// Residuals per free parameter from which Cauchy's loss iterates its own
// scale (ApplyRobustLoss): on the seed arm both ways agree from 30 poses
// (3.9 per parameter) up, and at 20 (2.6) its own scale understates.
constexpr double kCauchyOwnScaleResiduals = 4.0;

// A calibration with beta on nearly parallel axes whose F test has a p value
// below this says that the data show their tilt.
constexpr double kBetaTrialAlpha = 0.05;
// Below this share of beta (its p_eff) the data leave it to the prior.
constexpr double kBetaTrialMinDataShare = 0.01;

// Random poses within the joint limits: generic data of the reference-point
// type, whose Jacobian shows the couplings of the model itself.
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

// True when joint `joint` (1-based) moves the probe at none of 20 generic
// poses (central differences): its axis passes through the probe tip
// wherever the arm stands, so its readings tell nothing.
bool JointMovesNothing(const ArmModel& model, int joint) {
  constexpr double kStep = 1e-6;  // rad
  for (const ReferencePoint& p : GenericPoses(model, 20, 11).points) {
    Eigen::VectorXd plus = p.joints_rad, minus = p.joints_rad;
    plus[joint - 1] += kStep;
    minus[joint - 1] -= kStep;
    const double speed_mm_per_rad =
        (ProbePosition(model, plus.data()) - ProbePosition(model, minus.data())).norm() /
        (2 * kStep);
    if (speed_mm_per_rad > 1e-6 * (1.0 + p.position_mm.norm())) return false;
  }
  return true;
}

const SourceLocation& PoseSource(const Observations& data, size_t k, std::string* id) {
  if (k < data.points.size()) {
    *id = data.points[k].id;
    return data.points[k].source;
  }
  *id = data.seat_touches[k - data.points.size()].id;
  return data.seat_touches[k - data.points.size()].source;
}

// Warnings for joints whose readings barely move; the same text joined, or "".
std::string JointRangeWarnings(const Observations& data, double min_range_deg,
                               std::vector<std::string>* warnings) {
  std::string frozen;
  const int n = data.num_joints;
  const double min_range_rad = DegToRad(min_range_deg);
  for (int j = 0; j < n && data.num_poses() > 0; ++j) {
    // A reading further than the threshold from the first one (around the
    // circle) shows the joint travelled at least that far: most joints are
    // settled here, without sorting every reading.
    const double first =
        !data.points.empty() ? data.points[0].joints_rad[j] : data.seat_touches[0].joints_rad[j];
    auto moved = [&](const Eigen::VectorXd& q) {
      return std::abs(std::remainder(q[j] - first, 2.0 * kPi)) > min_range_rad;
    };
    if (std::any_of(data.points.begin(), data.points.end(),
                    [&](const ReferencePoint& p) { return moved(p.joints_rad); }) ||
        std::any_of(data.seat_touches.begin(), data.seat_touches.end(),
                    [&](const SeatTouch& t) { return moved(t.joints_rad); })) {
      continue;
    }
    std::vector<double> readings;
    readings.reserve(data.num_poses());
    for (const ReferencePoint& p : data.points) readings.push_back(p.joints_rad[j]);
    for (const SeatTouch& t : data.seat_touches) readings.push_back(t.joints_rad[j]);
    const double range_deg = RadToDeg(JointTravelRad(std::move(readings)));
    if (range_deg < min_range_deg) {
      const std::string w = "joint " + std::to_string(j + 1) + " barely moved (range " +
                            io::FormatPrintf("%.3g", range_deg) + " deg): theta" +
                            std::to_string(j + 1) + " and its neighbours are not observable";
      warnings->push_back(w);
      frozen += (frozen.empty() ? "" : "; ") + w;
    }
  }
  return frozen;
}

// The question a data-to-model scale of about `ratio` asks, or "".
std::string UnitQuestion(double ratio) {
  const std::pair<double, const char*> units[] = {
      {1e-3, "are they in metres?"},
      {1.0 / 25.4, "are they in inches?"},
      {0.1, "are they in centimetres?"},
      {10.0, "is the model in centimetres?"},
      {25.4, "is the model in inches?"},
      {1e3, "is the model in metres, or are they in micrometres?"}};
  for (const auto& [scale, question] : units) {
    if (std::abs(std::log(ratio / scale)) < std::log(1.2)) return question;
  }
  return "";
}

double Median(std::vector<double> values) {
  std::nth_element(values.begin(), values.begin() + values.size() / 2, values.end());
  return values[values.size() / 2];
}

// Warnings where the data's sizes disagree grossly with the starting model's
// (a factor of 2 or more; a calibration corrects fractions of a percent):
// reference coordinates or calibrated lengths in metres or inches, or the
// model of another arm. The spread of the points about their centroid is
// compared, which no placement or instrument frame changes; lengths against
// the distances of the seats' touch centroids. Up to 1,000 points are
// sampled: a median needs no more.
void ScaleWarnings(const ArmModel& model, const Observations& data,
                   std::vector<std::string>* warnings) {
  // `what` (a sentence's start) and the ratio; the hint names a unit.
  auto say = [warnings](double ratio, const std::string& what) {
    if (!(ratio < 0.5 || ratio > 2.0)) return;
    const std::string question = UnitQuestion(ratio);
    warnings->push_back(what + ": " +
                        (question.empty()
                             ? "is the model the arm that measured them?"
                             : question + " Coordinates and lengths are in millimetres"));
  };
  const size_t step = std::max<size_t>(1, data.points.size() / 1000);
  std::vector<Eigen::Vector3d> measured, modelled;
  for (size_t i = 0; i < data.points.size(); i += step) {
    measured.push_back(data.points[i].position_mm);
    modelled.push_back(ProbePosition(model, data.points[i].joints_rad.data()));
  }
  auto spread = [](const std::vector<Eigen::Vector3d>& p) {
    Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
    for (const Eigen::Vector3d& x : p) centroid += x / p.size();
    std::vector<double> distances;
    for (const Eigen::Vector3d& x : p) distances.push_back((x - centroid).norm());
    return Median(distances);
  };
  if (measured.size() >= 3 && spread(modelled) > 1.0) {
    const double measured_mm = spread(measured), modelled_mm = spread(modelled);
    say(measured_mm / modelled_mm,
        "the reference points lie " + io::FormatPrintf("%.3g", measured_mm / modelled_mm) +
            " times as far from their centroid as the starting model puts them (median " +
            io::FormatPrintf("%.4g", measured_mm) + " against " +
            io::FormatPrintf("%.4g", modelled_mm) + " mm)");
  }
  if (!data.lengths.empty()) {
    std::map<std::string, std::pair<Eigen::Vector3d, int>> sums;
    for (const SeatTouch& t : data.seat_touches) {
      auto& [sum, count] = sums.try_emplace(t.seat, Eigen::Vector3d::Zero(), 0).first->second;
      if (count == 50) continue;  // enough for a centroid
      sum += ProbePosition(model, t.joints_rad.data());
      ++count;
    }
    std::vector<double> ratios;
    for (const ArtifactLength& l : data.lengths) {
      const auto a = sums.find(l.from), b = sums.find(l.to);
      if (a == sums.end() || b == sums.end()) continue;
      const double modelled_mm =
          (a->second.first / a->second.second - b->second.first / b->second.second).norm();
      if (modelled_mm > 1.0) ratios.push_back(l.length_mm / modelled_mm);
    }
    if (!ratios.empty()) {
      const double ratio = Median(ratios);
      say(ratio, "the calibrated lengths are " + io::FormatPrintf("%.3g", ratio) +
                     " times the starting model's distances of their seats (the median ratio)");
    }
  }
}

// Warnings naming the seats touched only once, and those touched only in one
// articulation (every joint that moves the probe within `min_range_deg` of
// the seat's first touch): either only locates its seat (three equations, three unknowns,
// repeated) and tells nothing of the arm but through the seat's lengths. A
// misspelt name in one row looks like the first; a touch repeated without
// moving the arm, or an arm with too few joints to reach a point in more
// than one way, like the second.
void SeatTouchWarnings(const ArmModel& model, const Observations& data, double min_range_deg,
                       std::vector<std::string>* warnings) {
  std::map<std::string, std::vector<const SeatTouch*>> touches_of;
  for (const SeatTouch& t : data.seat_touches) touches_of[t.seat].push_back(&t);
  if (touches_of.empty()) return;
  const double min_range_rad = DegToRad(min_range_deg);
  std::vector<int> moving;  // joints that move the probe (0-based)
  for (int j = 0; j < model.num_joints(); ++j) {
    if (!JointMovesNothing(model, j + 1)) moving.push_back(j);
  }
  auto line = [](const SeatTouch& t) {
    return t.source.line > 0 ? "line " + std::to_string(t.source.line) : std::string();
  };
  std::vector<std::string> once, one_articulation;
  for (const auto& [seat, touches] : touches_of) {
    const Eigen::VectorXd& first = touches[0]->joints_rad;
    const bool moved = std::any_of(touches.begin(), touches.end(), [&](const SeatTouch* t) {
      for (int j : moving) {
        if (std::abs(std::remainder(t->joints_rad[j] - first[j], 2.0 * kPi)) > min_range_rad) {
          return true;
        }
      }
      return false;
    });
    if (touches.size() == 1) {
      once.push_back(seat + (line(*touches[0]).empty() ? "" : " (" + line(*touches[0]) + ")"));
    } else if (!moved) {
      one_articulation.push_back(seat + " (" + std::to_string(touches.size()) + " touches" +
                                 (line(*touches[0]).empty() ? "" : " from " + line(*touches[0])) +
                                 ")");
    }
  }
  auto join = [](const std::vector<std::string>& items) {
    std::string list;
    for (size_t k = 0; k < items.size(); ++k) {
      list += (k == 0 ? "" : k + 1 == items.size() ? " and " : ", ") + items[k];
    }
    return list;
  };
  if (!once.empty()) {
    warnings->push_back(
        (once.size() == 1 ? "seat " + join(once) + " has" : "seats " + join(once) + " have") +
        " only one touch, which only locates the seat and tells nothing of the "
        "arm but through its lengths: touch each seat in several articulations "
        "(or is a seat name misspelt?)");
  }
  if (!one_articulation.empty()) {
    warnings->push_back(
        (one_articulation.size() == 1 ? "seat " + join(one_articulation) + " is"
                                      : "seats " + join(one_articulation) + " are each") +
        " touched in one articulation only (every joint that moves the probe within " +
        io::FormatPrintf("%.3g", min_range_deg) +
        "° of its first touch): repeated touches only locate the seat and tell nothing of the "
        "arm but through its lengths; touch each seat with the arm's joints turned differently "
        "(an arm with too few joints reaches a point in only a few ways)");
  }
}

// theta and alpha of every link to (−π, π]: the same arm, the angle as
// people write it (a solve may end many turns away).
void WrapAngles(ArmModel* model) {
  auto wrap = [](double angle) {
    const double wrapped = std::remainder(angle, 2.0 * kPi);  // [−π, π]
    return wrapped <= -kPi ? wrapped + 2.0 * kPi : wrapped;
  };
  for (DhLink& link : model->links) {
    link.theta = wrap(link.theta);
    link.alpha = wrap(link.alpha);
  }
}

// What would let the data decide a parameter its prior now sets.
std::string PriorAdvice(const ParameterEntry& e, int num_joints) {
  switch (e.id.kind) {
    case ParameterKind::kSeat:
      return "touch that seat in more varied articulations";
    case ParameterKind::kFrameRotation:
    case ParameterKind::kFrameTranslation:
      return "measure points spread over more of the instrument's volume";
    case ParameterKind::kProbeL:
    case ParameterKind::kProbeX:
    case ParameterKind::kProbeY:
      return "measure poses that move joint " + std::to_string(num_joints) + " more";
    default:  // link i: its axes move with joint i − 1
      return "measure poses that move joint " + std::to_string(std::max(1, e.id.joint - 1)) +
             " more";
  }
}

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
  std::set<std::string> seat_names;
  for (const SeatTouch& t : data.seat_touches) seat_names.insert(t.seat);
  if (seat_names.size() > kMaxSeats) {
    return fail(std::to_string(seat_names.size()) + " seats: a calibration takes at most " +
                std::to_string(kMaxSeats) +
                " (each adds three unknowns to dense analyses: 200 take seconds, 2,000 hours)");
  }
  return true;
}

// One calibration: the problem, the names of its counted parameters, the
// mask, and the steps of Calibrate in the order it calls them. Columns are
// indices into the counted parameters.
class Calibration {
 public:
  Calibration(const ArmModel& nominal, const ArmModel& initial, const Observations& data,
              const CalibrationOptions& options, CalibrationResult* result);

  bool ResolveUserChoices(std::string* error);
  bool AnalyzeStructure(std::string* error);
  bool AnalyzeData(std::string* error);
  bool SolveAndReanalyze(std::string* error);
  bool WeighPriors(std::string* error);
  bool ApplyRobustLoss(std::string* error);
  void ReportIdentifiability();
  void ReportFit();
  void TestTheStart();
  void EstimateCovariance();
  void ReportParameters();
  void ReportNearParallel();
  std::optional<NearParallelAxes::BetaTrial> TryBeta(int link) const;
  double RobustVarianceFactor(const Eigen::VectorXd& whitened, int num_lengths, double dof) const;
  std::string DescribeBetaTrial(int link, const NearParallelAxes::BetaTrial& trial) const;
  void ReportWeaklyDetermined();
  void ReportLargeCorrections();
  StructuralMask Mask() const { return {names_, HeldNames(), prior_sigma_, result_.warnings}; }

 private:
  // Adds the time since the previous mark to `stage`.
  void Mark(const char* stage);
  bool Fail(std::string* error, const std::string& message) const {
    if (error) *error = message;
    return false;
  }
  int Column(const std::string& name) const;
  const ParameterEntry& Entry(int column) const {
    return problem_->entries()[problem_->counted()[column]];
  }
  std::vector<int> PreferenceOrder() const;
  void HoldWhereThePriorsAreTightest(const IdentifiabilityAnalysis& generic);
  void ResolvePriors();
  bool HasPrior(int column) const { return prior_sigma_[column] > 0.0; }
  // The columns of `columns` without a prior (those the data must determine).
  std::vector<int> WithoutPrior(const std::vector<int>& columns) const;
  // p_eff = trace((JᵀJ + JpᵀJp)⁻¹·JᵀJ) over the free columns, from the data
  // Jacobian's R factor and the priors' Jacobian: the data's share of the
  // free parameters (their number without priors).
  double EffectiveParameters(const JacobianFactor& factor) const;
  // The R factor at the final values: the analysis at the solution's unless
  // a solve moved the values since.
  const JacobianFactor& FinalFactor();
  void Hold(int column, HoldReason reason);
  std::vector<bool> HeldMask() const;
  std::vector<std::string> HeldNames() const;
  int num_threads() const { return options_.solver.num_threads; }
  IdentifiabilityOptions AnalysisOptions() const;
  // A new problem over `data` starting from the current values.
  void Rebuild(const Observations& data);
  // J at some values, in single precision (0.3 KB per pose), kept by the
  // analysis at the solution so that the outliers' leverages need no
  // second evaluation of it.
  struct KeptJacobian {
    struct Run {
      size_t first = 0, count = 0;
      std::vector<int> columns;
      Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rows;
    };
    std::vector<Run> runs;
    std::vector<double> values;  // of the problem's blocks
  };
  // The analysis of the data at the current values (the Jacobian's R
  // factor kept in *factor when given, and J in *kept); false when it is
  // not finite.
  bool AnalyzeCurrent(IdentifiabilityAnalysis* analysis, std::string* error,
                      JacobianFactor* factor = nullptr, KeptJacobian* kept = nullptr) const;
  bool AnalyzeGeneric(IdentifiabilityAnalysis* analysis, std::string* error) const;
  bool CheckScaleObservable(const IdentifiabilityAnalysis& generic) const;
  bool SolveOnce(const std::string& reason, std::string* error);
  // Whitened residuals at the current values, without the loss.
  Eigen::VectorXd Residuals() const;
  // Each pose's whitened residual norm studentised by its own leverage at
  // the current values (whose residuals `residuals` are).
  std::vector<double> StudentizedNorms(const Eigen::VectorXd& residuals);
  // Robust σ of the whitened residuals: median studentised norm / 1.538.
  static double RobustSigma(std::vector<double> studentized);
  // The poses whose studentised norm exceeds outlier_sigma robust σ.
  std::vector<OutlierReport> FindOutliers(const Observations& data,
                                          const Eigen::VectorXd& residuals,
                                          const std::vector<double>& studentized) const;
  bool RejectOutliers(std::string* error);

  const ArmModel& nominal_;
  const ArmModel& initial_;
  const Observations& data_;
  const CalibrationOptions& options_;
  CalibrationResult& result_;
  Clock::time_point last_mark_ = Clock::now();

  CalibrationProblem::Options problem_options_;
  std::unique_ptr<CalibrationProblem> problem_;
  const Observations* active_;  // the data the problem holds
  Observations kept_data_;      // the data without rejected outliers
  BaseFrame initial_frame_;
  std::map<std::string, Eigen::Vector3d> initial_seats_;
  std::vector<std::string> names_;  // counted parameters
  std::vector<ParameterUnit> units_;
  std::vector<int> free_first_;  // --free, in the user's order
  std::vector<int> order_;       // preference for staying free
  std::vector<int> held_;        // in the order they were held
  std::vector<HoldReason> hold_reason_;
  std::string frozen_joints_;
  std::vector<int> structural_free_;
  std::vector<int> held_for_priors_;  // held instead of the order's choice
  IdentifiabilityAnalysis final_data_, final_generic_;
  JacobianFactor solution_factor_;  // R at solution_values_
  std::vector<double> solution_values_;
  std::vector<bool> is_outlier_;     // per active pose, when outliers are kept
  Eigen::VectorXd final_residuals_;  // whitened, without the loss, at the final values
  int chi2_warning_ = -1;            // in result_.warnings: residuals beyond the stated σ
  JacobianFactor final_factor_;      // see FinalFactor()
  KeptJacobian kept_jacobian_;       // from the analysis at the solution to StudentizedNorms
  std::vector<double> final_factor_values_;
  std::vector<double> prior_sigma_;  // per column, internal units; 0: no prior
};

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
  CalibrationProblem::Options o = problem_options_;
  o.initial_frame = problem_->CurrentFrame();
  o.initial_seats = problem_->CurrentSeats();
  const double prior_scale = problem_->prior_scale();
  problem_ = std::make_unique<CalibrationProblem>(problem_->CurrentModel(), data, o);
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
    // A prior determines what the data cannot: such a --free stands.
    if (!Contains(structural_free_, c) && !HasPrior(c)) {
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
  // The first chunks of the poses usually determine every parameter the
  // structure allows, and more rows can only confirm it: the Jacobian stops
  // there, with a margin of 10³ over the rank threshold (100,000 poses:
  // 0.25 → 0.03 s). Otherwise every row counts.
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
    std::string message =
        "the poses do not determine the parameters: rank " + std::to_string(data_free.size()) +
        " of the " + std::to_string(structural_free_.size()) + " identifiable ones (" +
        std::to_string(data_.num_poses()) +
        (data_.num_poses() == 1 ? " pose gives " : " poses give ") +
        std::to_string(problem_->num_residuals()) + " equations for " +
        std::to_string(structural_free_.size()) + " free parameters); not excited: " + Join(list);
    if (!frozen_joints_.empty()) message += "; " + frozen_joints_;
    if (!options_.hold_unexcited) {
      return Fail(error, message +
                             ". Add poses that move every joint, or pass "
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

Eigen::VectorXd Calibration::Residuals() const {
  Eigen::VectorXd residuals;
  problem_->Evaluate(false, num_threads(), nullptr, &residuals);
  return residuals;
}

// With the weights wᵢ = ρ′ᵢ of the poses' losses held fixed, the fit moves
// by δ = A⁻¹·Σ wⱼJⱼᵀeⱼ, A = Σ wⱼJⱼᵀJⱼ, B = Σ wⱼ²JⱼᵀJⱼ (lengths and priors
// with w = 1; free columns), so a clean pose's residual rᵢ = eᵢ − Jᵢδ has
// covariance σ²·Vᵢ, Vᵢ = I − 2wᵢHᵢ + Kᵢ with Hᵢ = JᵢA⁻¹Jᵢᵀ, Kᵢ = JᵢA⁻¹BA⁻¹Jᵢᵀ,
// and tᵢ = √(rᵢᵀVᵢ⁻¹rᵢ) is distributed as the norm of 3 standard normals
// times σ (docs/ROBUSTNESS.md). Without a loss Vᵢ = I − Hᵢ, the studentised
// residual: the fit absorbs most of the error of a pose that alone moves a
// parameter, whose norm alone would hide a gross error. A pose the fit
// ignores (w = 0) has Vᵢ = I + Kᵢ, the variance of its prediction by the
// others. Directions the pose fixes by itself (Vᵢ ≈ 0, a seat touched once)
// carry no residual and count nothing.
std::vector<double> Calibration::StudentizedNorms(const Eigen::VectorXd& residuals) {
  const std::vector<int> free = Minus(order_, held_);
  const int p = static_cast<int>(free.size());
  std::vector<double> norms = problem_->PoseResidualNorms(residuals);
  const size_t num_poses = norms.size();
  std::vector<double> weight(num_poses);
  for (size_t i = 0; i < num_poses; ++i) {
    weight[i] = problem_->PoseLoss(i, residuals.segment<3>(3 * i).squaredNorm())[1];
  }
  const bool weighted = problem_->loss_type() != LossType::kNone;
  // J at these values in single precision: without a loss the one the
  // analysis at the solution handed over (with A = JᵀJ from its R), or else
  // evaluated here once while A and B are summed from its exact rows.
  KeptJacobian jacobian = std::move(kept_jacobian_);
  kept_jacobian_ = {};
  const int n = static_cast<int>(names_.size());
  Eigen::MatrixXd a_all = Eigen::MatrixXd::Zero(n, n), b_all = Eigen::MatrixXd::Zero(n, n);
  auto add = [&](const JacobianRun& run) {
    Eigen::VectorXd w = Eigen::VectorXd::Ones(run.rows.rows());  // lengths have no loss
    for (size_t i = 0; i < run.count && run.first < num_poses; ++i) {
      w.segment<3>(3 * i).setConstant(weight[run.first + i]);
    }
    a_all(run.columns, run.columns) += run.rows.transpose() * w.asDiagonal() * run.rows;
    b_all(run.columns, run.columns) += run.rows.transpose() * w.cwiseAbs2().asDiagonal() * run.rows;
  };
  constexpr int kPosesPerSlice = 128;
  // Visits the kept J in slices of poses, each in double precision.
  auto for_each_kept_run = [&](const std::function<void(const JacobianRun&)>& visit) {
    JacobianRun::RowMajorMatrix slice_rows;
    for (const KeptJacobian::Run& run : jacobian.runs) {
      const int rows_per_block = static_cast<int>(run.rows.rows() / run.count);
      for (size_t slice = 0; slice < run.count; slice += kPosesPerSlice) {
        const size_t count = std::min<size_t>(kPosesPerSlice, run.count - slice);
        slice_rows =
            run.rows.middleRows(rows_per_block * slice, rows_per_block * count).cast<double>();
        visit({run.first + slice, count, run.columns,
               Eigen::Map<const JacobianRun::RowMajorMatrix>(slice_rows.data(), slice_rows.rows(),
                                                             slice_rows.cols())});
      }
    }
  };
  bool finite = true;
  if (weighted || jacobian.runs.empty() || jacobian.values != problem_->Values()) {
    jacobian = {};
    finite = problem_->VisitJacobianRows(num_threads(), [&](const JacobianRun& run) {
      add(run);
      jacobian.runs.push_back({run.first, run.count, run.columns, run.rows.cast<float>()});
    });
  } else {
    const JacobianFactor& factor = FinalFactor();  // at the solution, as J
    a_all = factor.r.transpose() * factor.r;
    b_all = a_all;
    finite = factor.finite;
  }
  Eigen::MatrixXd a = a_all(free, free), b = b_all(free, free);
  if (problem_->has_priors()) {
    const Eigen::MatrixXd prior = problem_->PriorJacobian()(Eigen::all, free);
    a += prior.transpose() * prior;
    b += prior.transpose() * prior;
  }
  // Scaling the columns keeps A's Cholesky factor accurate however the
  // parameters' units differ.
  const Eigen::VectorXd scale = a.diagonal().cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
  const Eigen::LLT<Eigen::MatrixXd> llt(scale.asDiagonal() * a * scale.asDiagonal());
  if (!finite || llt.info() != Eigen::Success || p == 0) {
    // No leverages: the mean correction √(m/(m − p)) for every pose.
    const double m = 3.0 * num_poses;
    const double mean = m > p + 1 ? std::sqrt(m / (m - p)) : 1.0;
    for (double& norm : norms) norm *= mean;
    return norms;
  }
  // A⁻¹ and A⁻¹BA⁻¹ over every counted column, zero where one is held.
  const Eigen::MatrixXd a_inverse =
      scale.asDiagonal() * llt.solve(Eigen::MatrixXd::Identity(p, p)) * scale.asDiagonal();
  Eigen::MatrixXd a_inverse_all = Eigen::MatrixXd::Zero(n, n);
  Eigen::MatrixXd sandwich_all = Eigen::MatrixXd::Zero(n, n);
  a_inverse_all(free, free) = a_inverse;
  sandwich_all(free, free) = weighted ? Eigen::MatrixXd(a_inverse * b * a_inverse) : a_inverse;
  // Pose by pose, in slices whose A⁻¹Jᵀ and A⁻¹BA⁻¹Jᵀ stay in the cache.
  Eigen::MatrixXd a_inverse_jt, sandwich_jt;
  for_each_kept_run([&](const JacobianRun& run) {
    if (run.first >= num_poses) return;
    // Columns 3i..3i+2: pose i's A⁻¹Jᵢᵀ and A⁻¹BA⁻¹Jᵢᵀ.
    a_inverse_jt.noalias() = a_inverse_all(run.columns, run.columns) * run.rows.transpose();
    if (weighted) {
      sandwich_jt.noalias() = sandwich_all(run.columns, run.columns) * run.rows.transpose();
    }
    const Eigen::MatrixXd& k_jt = weighted ? sandwich_jt : a_inverse_jt;
    for (size_t i = 0; i < run.count; ++i) {
      const size_t pose = run.first + i;
      const auto rows_i = run.rows.middleRows<3>(3 * i);
      const Eigen::Matrix3d h = rows_i.lazyProduct(a_inverse_jt.middleCols<3>(3 * i));
      const Eigen::Matrix3d k = rows_i.lazyProduct(k_jt.middleCols<3>(3 * i));
      const Eigen::Matrix3d v = Eigen::Matrix3d::Identity() - 2.0 * weight[pose] * h + k;
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen;
      eigen.computeDirect(v);
      const Eigen::Vector3d r = eigen.eigenvectors().transpose() * residuals.segment<3>(3 * pose);
      double t2 = 0.0;
      for (int d = 0; d < 3; ++d) {
        if (eigen.eigenvalues()[d] > 1e-9) t2 += r[d] * r[d] / eigen.eigenvalues()[d];
      }
      norms[pose] = std::sqrt(t2);
    }
  });
  return norms;
}

double Calibration::RobustSigma(std::vector<double> studentized) {
  std::nth_element(studentized.begin(), studentized.begin() + studentized.size() / 2,
                   studentized.end());
  return studentized[studentized.size() / 2] / kChi3Median;
}

std::vector<OutlierReport> Calibration::FindOutliers(const Observations& data,
                                                     const Eigen::VectorXd& residuals,
                                                     const std::vector<double>& norms) const {
  std::vector<OutlierReport> found;
  const double sigma = RobustSigma(norms);
  const std::vector<Eigen::Vector3d> errors = problem_->PoseErrors(residuals);
  for (size_t k = 0; k < norms.size(); ++k) {
    const double z = sigma > 0.0 ? norms[k] / sigma : 0.0;
    if (z > options_.outlier_sigma) {
      OutlierReport o;
      o.index = static_cast<int>(k);
      o.source = PoseSource(data, k, &o.id);
      o.normalized_residual = z;
      o.residual_mm = errors[k].norm();
      found.push_back(o);
    }
  }
  return found;
}

// 5. A robust loss with its scale re-estimated from the residuals as the fit
// improves (docs/ROBUSTNESS.md), then the outlier list and, on request, a
// solve without the outliers.
bool Calibration::ApplyRobustLoss(std::string* error) {
  RobustReport& robust = result_.robust;
  robust.loss = options_.loss;
  const double mean_sigma = problem_->MeanSigmaMm();
  // Cauchy's loss redescends: iterated with its own scale on few residuals
  // per free parameter, it can close in on a subset of the poses, which it
  // fits the better the smaller the scale gets (15 poses for 17 parameters:
  // σ̂ 0.0015 mm against the true 0.005). There the scale settles under
  // Huber's convex loss and Cauchy's solve takes it, as an MM-estimator
  // takes its scale from a first, stable fit. With more residuals Cauchy
  // iterates its own scale, which withstands 40 % of gross errors where
  // Huber's fit, and so its scale, does not.
  const double free_count = static_cast<double>(Minus(order_, held_).size());
  const bool few_residuals = problem_->num_residuals() < kCauchyOwnScaleResiduals * free_count;
  const LossType iterated =
      options_.loss == LossType::kCauchy && few_residuals ? LossType::kHuber : options_.loss;
  robust.scale_under_huber = iterated != options_.loss && options_.loss_scale_mm <= 0.0;
  if (options_.loss != LossType::kNone && few_residuals) {
    const int m = problem_->num_residuals();
    const int more = static_cast<int>(std::ceil((kCauchyOwnScaleResiduals * free_count - m) / 3.0));
    result_.warnings.push_back(
        std::string(LossTypeName(options_.loss)) + " loss on " + std::to_string(m) +
        " residuals for " + std::to_string(static_cast<int>(free_count)) + " free parameters (" +
        io::FormatPrintf("%.1f", m / free_count) +
        " per parameter): so few leave a robust fit free to set clean poses aside, and its "
        "outlier list may name them; measure at least " +
        io::FormatPrintf("%g", kCauchyOwnScaleResiduals) + " residuals per free parameter (" +
        Plural(more, "more pose") + ")");
  }
  auto factor = [this](LossType loss) {
    return loss == LossType::kHuber ? options_.huber_factor : options_.cauchy_factor;
  };
  auto solve_with = [&](LossType loss, double scale_mm) {
    problem_->SetLoss(loss, scale_mm);
    robust.loss_scale_mm = scale_mm;
    return SolveOnce(std::string(LossTypeName(loss)) + " loss, scale " +
                         io::FormatPrintf("%.4g", scale_mm) + " mm",
                     error);
  };
  std::vector<double> norms;  // studentised, at the current values (when not empty)
  if (options_.loss != LossType::kNone && options_.loss_scale_mm > 0.0) {
    robust.scale_iterations = 1;
    if (!solve_with(options_.loss, options_.loss_scale_mm)) return false;
  } else if (options_.loss != LossType::kNone) {
    norms = StudentizedNorms(Residuals());
    double sigma = RobustSigma(norms);
    for (int it = 0; it < options_.max_scale_iterations; ++it) {
      robust.scale_iterations = it + 1;
      if (!solve_with(iterated, factor(iterated) * sigma * mean_sigma)) return false;
      norms = StudentizedNorms(Residuals());
      const double updated = RobustSigma(norms);
      const bool settled = std::abs(updated - sigma) <= 0.01 * sigma;
      sigma = updated;
      if (settled) break;
    }
    if (iterated != options_.loss) {
      if (!solve_with(options_.loss, factor(options_.loss) * sigma * mean_sigma)) return false;
      norms.clear();  // of Huber's solution
    }
  }
  final_residuals_ = Residuals();
  if (norms.empty()) norms = StudentizedNorms(final_residuals_);
  robust.robust_sigma_mm = RobustSigma(norms) * mean_sigma;
  robust.outliers = FindOutliers(data_, final_residuals_, norms);
  if (options_.reject_outliers && !robust.outliers.empty()) {
    if (!RejectOutliers(error)) return false;
  } else if (!robust.outliers.empty()) {
    std::string list;
    for (size_t i = 0; i < robust.outliers.size() && i < 10; ++i) {
      const OutlierReport& o = robust.outliers[i];
      list += (i ? ", " : "") + std::string("line ") + std::to_string(o.source.line) +
              (o.id.empty() ? "" : " (" + o.id + ")");
    }
    if (robust.outliers.size() > 10) list += ", …";
    result_.warnings.push_back(
        Plural(robust.outliers.size(), "outlier pose") + " (normalised residual > " +
        io::FormatPrintf("%g", options_.outlier_sigma) + "): " + list +
        (options_.loss == LossType::kNone ? "; consider --loss=cauchy or --reject_outliers" : ""));
  }
  // The loss, or the rejection, moved the estimates: the identifiability
  // (rank, singular values, the couplings' coefficients) is reported where
  // they are, not at the least-squares solution of all the poses.
  if (problem_->Values() != solution_values_) {
    if (!AnalyzeGeneric(&final_generic_, error) ||
        !AnalyzeCurrent(&final_data_, error, &solution_factor_)) {
      return false;
    }
    solution_values_ = problem_->Values();
  }
  Mark("robust loss and outliers");
  is_outlier_.assign(active_->num_poses(), false);
  if (!options_.reject_outliers) {
    for (const OutlierReport& o : robust.outliers) is_outlier_[o.index] = true;
  }
  return true;
}

// Without a robust loss the fit is pulled towards the gross errors and their
// neighbours look bad too, so each round drops only the worst poses — those
// above half the largest normalised residual — and solves again: the rounds
// grow with the logarithm of the largest error, not with the number of
// outliers. With a loss the list is reliable and goes at once.
bool Calibration::RejectOutliers(std::string* error) {
  RobustReport& robust = result_.robust;
  const double mean_sigma = problem_->MeanSigmaMm();
  std::vector<int> original(data_.num_poses());
  for (size_t k = 0; k < original.size(); ++k) original[k] = static_cast<int>(k);
  kept_data_ = data_;
  std::vector<OutlierReport> rejected;
  std::vector<OutlierReport> current = robust.outliers;
  std::vector<double> norms;  // studentised, at the current values (when not empty)
  const int max_rounds = data_.num_poses() / 4;
  for (int round = 0; !current.empty() && round < max_rounds; ++round) {
    if (options_.loss == LossType::kNone) {
      double worst = 0.0;
      for (const OutlierReport& o : current) worst = std::max(worst, o.normalized_residual);
      std::vector<OutlierReport> worst_ones;
      for (const OutlierReport& o : current) {
        if (o.normalized_residual >= 0.5 * worst) worst_ones.push_back(o);
      }
      current = std::move(worst_ones);
    }
    std::vector<bool> drop(kept_data_.num_poses(), false);
    for (OutlierReport o : current) {
      drop[o.index] = true;
      o.index = original[o.index];
      o.rejected = true;
      rejected.push_back(o);
    }
    Observations next;
    next.num_joints = data_.num_joints;
    next.lengths = data_.lengths;
    std::vector<int> next_original;
    const size_t num_points = kept_data_.points.size();
    for (size_t k = 0; k < drop.size(); ++k) {
      if (drop[k]) continue;
      if (k < num_points) {
        next.points.push_back(kept_data_.points[k]);
      } else {
        next.seat_touches.push_back(kept_data_.seat_touches[k - num_points]);
      }
      next_original.push_back(original[k]);
    }
    kept_data_ = std::move(next);
    original = std::move(next_original);
    Rebuild(kept_data_);
    if (options_.loss != LossType::kNone) problem_->SetLoss(options_.loss, robust.loss_scale_mm);
    IdentifiabilityAnalysis after;
    if (!AnalyzeCurrent(&after, error)) return false;
    const std::vector<int> free_now = Minus(order_, held_);
    if (!WithoutPrior(Minus(free_now, SelectIndependent(after, free_now))).empty()) {
      return Fail(error, "after rejecting " + std::to_string(rejected.size()) +
                             " outliers the remaining poses no longer determine the free "
                             "parameters; rerun without --reject_outliers or add poses");
    }
    if (!SolveOnce("without " + Plural(rejected.size(), "rejected outlier"), error)) return false;
    final_data_ = after;
    const Eigen::VectorXd residuals = Residuals();
    norms = StudentizedNorms(residuals);
    current = FindOutliers(kept_data_, residuals, norms);
  }
  std::sort(rejected.begin(), rejected.end(),
            [](const OutlierReport& a, const OutlierReport& b) { return a.index < b.index; });
  robust.outliers = rejected;
  robust.num_rejected = static_cast<int>(rejected.size());
  final_residuals_ = Residuals();
  if (norms.empty()) norms = StudentizedNorms(final_residuals_);
  robust.robust_sigma_mm = RobustSigma(norms) * mean_sigma;
  result_.warnings.push_back("rejected " + Plural(robust.num_rejected, "outlier pose") +
                             " (normalised residual > " +
                             io::FormatPrintf("%g", options_.outlier_sigma) + ") and solved again");
  return true;
}

void Calibration::ReportIdentifiability() {
  const std::vector<int> free_columns = [&] {
    std::vector<int> f = Minus(order_, held_);
    std::sort(f.begin(), f.end());
    return f;
  }();
  result_.held = HeldNames();
  IdentifiabilityReport& ident = result_.identifiability;
  ident.num_parameters = static_cast<int>(names_.size());
  ident.rank = final_data_.rank;
  ident.structural_rank = final_generic_.rank;
  ident.num_free = static_cast<int>(free_columns.size());
  ident.threshold = options_.rank_threshold;
  ident.singular_values = final_data_.singular_values;
  ident.condition_number = final_data_.condition_number;
  const double smin = RelativeMinSingularValue(final_data_, free_columns);
  ident.free_condition_number = smin > 0.0 ? 1.0 / smin : INFINITY;
  for (int c : held_) {
    CouplingReport report;
    const IdentifiabilityAnalysis* analysis = &final_generic_;
    if (hold_reason_[c] == HoldReason::kStructural) {
      report.kind = HoldReason::kStructural;
    } else if (hold_reason_[c] == HoldReason::kUser) {
      // A user's hold is reported as a coupling when it resolves one.
      std::vector<int> with = free_columns;
      with.push_back(c);
      if (RelativeMinSingularValue(final_generic_, with) > options_.rank_threshold) continue;
      report.kind = HoldReason::kUser;
    } else {
      report.kind = HoldReason::kUnexcited;
      analysis = &final_data_;
    }
    report.coupling = DescribeCoupling(*analysis, c, free_columns, AnalysisOptions());
    ident.couplings.push_back(report);
  }
  std::sort(ident.couplings.begin(), ident.couplings.end(),
            [&](const CouplingReport& a, const CouplingReport& b) {
              return Column(a.coupling.held) < Column(b.coupling.held);
            });
  for (const CouplingReport& c : ident.couplings) {
    if (c.kind == HoldReason::kStructural) {
      std::string why;
      const auto id = ParseParameterName(c.coupling.held, initial_);
      if (c.coupling.partners.empty() && id && id->kind == ParameterKind::kTheta &&
          JointMovesNothing(problem_->CurrentModel(), id->joint)) {
        why = ": joint " + std::to_string(id->joint) +
              " does not move the probe (its axis passes through the probe tip), so its "
              "readings tell nothing";
      }
      result_.warnings.push_back(
          "coupled parameters: " + ReadableRelation(c.coupling) + why + "; " + c.coupling.held +
          " is held at its initial value" +
          (Contains(held_for_priors_, Column(c.coupling.held))
               ? " (of the set, its prior is the tightest for its share of the coupling)"
               : ""));
    }
  }
  // Fragile: nearly dependent in the data, and no prior to steady them.
  const std::vector<int> unsupported = WithoutPrior(free_columns);
  const double smin_unsupported = RelativeMinSingularValue(final_data_, unsupported);
  if (!unsupported.empty() && !(smin_unsupported > 1e-6)) {
    const double condition = smin_unsupported > 0.0 ? 1.0 / smin_unsupported : INFINITY;
    result_.warnings.push_back(
        std::string("the free parameters") +
        (unsupported.size() < free_columns.size() ? " without a prior" : "") +
        " are nearly dependent (condition number " + io::FormatPrintf("%.3g", condition) +
        " of the scaled Jacobian): their estimates are fragile");
  }
}

// The M-estimator's variance factor under the loss (Huber, Robust
// Statistics, 1981, §7.6, as R's MASS::rlm states it; here for blocks of kᵢ
// residuals with sᵢ their squared whitened norm), over every pose: unlike
// r², the loss's gradient ρ′ᵢ²sᵢ is bounded, so outliers count as much as
// they move the estimate and no more. The covariance inverts the
// loss-corrected information Σ ρ′ᵢ·JᵢᵀJᵢ ≈ w̄·JᵀJ (Ceres's corrector for
// ρ″ ≤ 0), while the estimate scatters as K²·κ₂/κ₁²·(JᵀJ)⁻¹: w̄ = Σ kᵢρ′ᵢ/m;
// κ₁ = Σ kᵢcᵢ/m, the objective's curvature, with cᵢ = ρ′ᵢ + 2ρ″ᵢsᵢ/kᵢ;
// κ₂ = Σ ρ′ᵢ²sᵢ/ν, its gradient's variance, ν = m − p; and K = 1 + (p/m)·
// var(c)/κ₁², Huber's correction for p parameters among m residuals. The
// factor is K²·κ₂·w̄/κ₁²; without a loss, Σ r²/ν.
double Calibration::RobustVarianceFactor(const Eigen::VectorXd& whitened, int num_lengths,
                                         double dof) const {
  struct Block {
    double k, s, rho1, rho2;
    double c() const { return rho1 + 2.0 * rho2 * s / k; }
  };
  std::vector<Block> blocks;
  const Eigen::Index num_poses = (whitened.size() - num_lengths) / 3;
  for (Eigen::Index k = 0; k < num_poses; ++k) {
    const double s = whitened.segment<3>(3 * k).squaredNorm();
    const Eigen::Vector3d rho = problem_->PoseLoss(k, s);
    blocks.push_back({3.0, s, rho[1], rho[2]});
  }
  for (int i = 0; i < num_lengths; ++i) {  // lengths have no loss
    blocks.push_back({1.0, std::pow(whitened[whitened.size() - num_lengths + i], 2), 1.0, 0.0});
  }
  double m = 0.0, weight = 0.0, curvature = 0.0, gradient = 0.0;
  for (const Block& b : blocks) {
    m += b.k;
    weight += b.k * b.rho1;
    curvature += b.k * b.c();
    gradient += b.rho1 * b.rho1 * b.s;
  }
  const double kappa1 = curvature / m;
  if (!(kappa1 > 0.0)) return NAN;
  double spread = 0.0;
  for (const Block& b : blocks) spread += b.k * std::pow(b.c() - kappa1, 2);
  const double correction = 1.0 + (m - dof) / m * (spread / m) / (kappa1 * kappa1);
  return correction * correction * (gradient / dof) * (weight / m) / (kappa1 * kappa1);
}

void Calibration::ReportFit() {
  const std::vector<int> free_columns = Minus(order_, held_);
  result_.model = problem_->CurrentModel();
  WrapAngles(&result_.model);
  result_.seats = problem_->CurrentSeats();
  if (options_.estimate_base_frame) result_.base_frame = problem_->CurrentFrame();
  const Eigen::VectorXd& whitened = final_residuals_;
  FitReport& fit = result_.fit;
  fit.num_poses = active_->num_poses();
  fit.num_residuals = static_cast<int>(whitened.size());
  fit.num_free = static_cast<int>(free_columns.size());
  fit.degrees_of_freedom = fit.num_residuals - fit.num_free;
  fit.effective_parameters = EffectiveParameters(FinalFactor());
  fit.sum_squares = whitened.squaredNorm();
  fit.residual_dof = fit.num_residuals - fit.effective_parameters;
  fit.noise_known = options_.noise_mm > 0.0;
  // σ̂ and the variance factor come from the inliers (every pose when none
  // is an outlier), so that gross errors do not inflate the covariance.
  double sum_sq = 0.0, inlier_sq = 0.0, inlier_whitened = 0.0;
  int inliers = 0;
  const std::vector<Eigen::Vector3d> pose_errors = problem_->PoseErrors(whitened);
  for (size_t k = 0; k < pose_errors.size(); ++k) {
    const double e2 = pose_errors[k].squaredNorm();
    sum_sq += e2;
    if (is_outlier_[k]) continue;
    inlier_sq += e2;
    inlier_whitened += whitened.segment<3>(3 * k).squaredNorm();
    ++inliers;
  }
  // Length residuals (already whitened) count as inlier observations.
  const int num_lengths = static_cast<int>(active_->lengths.size());
  const Eigen::VectorXd lengths = whitened.tail(num_lengths);
  fit.rms_mm = std::sqrt(sum_sq / std::max<size_t>(1, 3 * pose_errors.size()));
  fit.num_inliers = inliers;
  fit.rms_inliers_mm = inliers ? std::sqrt(inlier_sq / (3.0 * inliers)) : 0.0;
  fit.inlier_dof = 3 * inliers + num_lengths - fit.effective_parameters;
  // The mean of χ²₃ below k² is 3·P(χ²₅ < k²)/P(χ²₃ < k²) (the header).
  const double k2 = options_.outlier_sigma * options_.outlier_sigma;
  const double trim = ChiSquareLowerTail(k2, 5) / ChiSquareLowerTail(k2, 3);
  fit.trim_consistency = trim > 0.0 && trim <= 1.0 ? trim : 1.0;  // 0/0 below k ≈ 1e-150
  inlier_sq /= fit.trim_consistency;
  inlier_whitened = inlier_whitened / fit.trim_consistency + lengths.squaredNorm();
  if (fit.inlier_dof > 0) {
    fit.sigma_mm = std::sqrt(inlier_sq / fit.inlier_dof);
    fit.variance_factor = inlier_whitened / fit.inlier_dof;
  }
  fit.covariance_factor = fit.noise_known ? 1.0 : fit.variance_factor;
  if (problem_->loss_type() != LossType::kNone && fit.inlier_dof > 0 && fit.residual_dof > 0) {
    const double factor = RobustVarianceFactor(whitened, num_lengths, fit.residual_dof) /
                          (fit.noise_known ? fit.variance_factor : 1.0);
    if (factor > 0.0 && std::isfinite(factor)) fit.covariance_factor = factor;
  }
  // Ceres's NO_CONVERGENCE is easy to miss in solver.termination; the
  // estimates then need not be the least-squares solution.
  const SolvePass& last = result_.summary.passes.back();
  if (last.summary.termination_type == ceres::NO_CONVERGENCE) {
    result_.warnings.push_back(
        "the solver stopped at --max_iterations=" +
        std::to_string(options_.solver.max_num_iterations) +
        " before converging: the estimates need not minimise the residuals (fit RMS " +
        io::FormatPrintf("%.4g", fit.rms_mm) + " mm); check the data, or raise --max_iterations");
  }
  // χ² test when the stated σ is trusted.
  if (fit.noise_known && fit.inlier_dof > 0) {
    fit.chi2_tested = true;
    fit.chi2 = inlier_whitened;
    fit.chi2_p_value = ChiSquareUpperTail(fit.chi2, fit.inlier_dof);
    fit.residual_ratio = std::sqrt(fit.variance_factor);
    const double half = 0.5 * options_.chi2_alpha;
    if (fit.chi2_p_value < half) {
      fit.chi2_passed = false;
      chi2_warning_ = static_cast<int>(result_.warnings.size());
      result_.warnings.push_back(
          "χ² test failed (" + io::FormatPValue("%.2g", fit.chi2_p_value) + "): residuals are " +
          io::FormatPrintf("%.3g", fit.residual_ratio) +
          "× larger than the stated instrument σ: unmodelled errors or a wrong σ");
    } else if (fit.chi2_p_value > 1.0 - half) {
      fit.chi2_passed = false;
      result_.warnings.push_back("χ² test failed (" + io::FormatPValue("%.4g", fit.chi2_p_value) +
                                 "): residuals are only " +
                                 io::FormatPrintf("%.3g", fit.residual_ratio) +
                                 "× the stated instrument σ: the stated σ is too pessimistic");
    }
  }
  Mark("fit statistics");
}

// Are the corrections more than noise? Periodic re-calibration of an arm
// already in calibration: a starting model the data do not contradict may be
// better kept than replaced by noisier estimates.
void Calibration::TestTheStart() {
  FitReport& fit = result_.fit;
  // The arm's block of the covariance, which EstimateCovariance gave the
  // model (seats and frame are not the question).
  const std::optional<ParameterCovariance>& arm = result_.model.covariance;
  if (!arm || problem_->has_priors()) return;
  std::vector<double> change;
  for (const std::string& name : arm->names) {
    const ParameterId id = *ParseParameterName(name, initial_);
    const double delta = GetParameter(result_.model, id) - GetParameter(initial_, id);
    change.push_back(IsAngle(id.kind) ? std::remainder(delta, 2.0 * kPi) : delta);
  }
  const int p = static_cast<int>(change.size());
  if (p == 0 || (!fit.noise_known && !(fit.inlier_dof > 0.0))) return;
  const Eigen::MatrixXd& sigma = arm->matrix;
  const Eigen::VectorXd delta = Eigen::Map<const Eigen::VectorXd>(change.data(), p);
  const double wald = delta.dot(sigma.ldlt().solve(delta));
  if (!std::isfinite(wald)) return;
  fit.start_tested = true;
  fit.start_dof_arm = p;
  if (fit.noise_known) {
    fit.start_statistic = wald;
    fit.start_p_value = ChiSquareUpperTail(wald, p);
  } else {
    fit.start_statistic = wald / p;
    fit.start_dof_residual = fit.inlier_dof;
    fit.start_p_value = FUpperTail(fit.start_statistic, p, fit.inlier_dof);
  }
  fit.start_contradicted = !(fit.start_p_value > options_.start_test_alpha);
  if (fit.start_contradicted) return;
  result_.warnings.push_back(
      "the data do not show the starting model to be wrong: the corrections to its " +
      std::to_string(p) + " free parameters are, together, no larger than their uncertainty " +
      "explains (" + DescribeStartTest(fit) +
      "); the starting model may be as good as the calibrated one: keep it, or compare both " +
      "on validation data");
}

// 6. The covariance of the free parameters, and the observability indices
// of the free set (Borm & Menq and successors), from the Jacobian at the
// final values: the one of the analysis at the solution unless a loss or a
// rejection moved the values since.
void Calibration::EstimateCovariance() {
  std::vector<int> free_columns = Minus(order_, held_);
  std::sort(free_columns.begin(), free_columns.end());
  const JacobianFactor& final_factor = FinalFactor();
  IdentifiabilityReport& ident = result_.identifiability;
  {
    Eigen::MatrixXd rf(final_factor.r.rows(), free_columns.size());
    for (size_t k = 0; k < free_columns.size(); ++k) {
      rf.col(k) = final_factor.r.col(free_columns[k]);
    }
    const IdentifiabilityAnalysis fa =
        AnalyzeFactor({rf, final_factor.num_rows}, {}, {}, AnalysisOptions());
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
  const FitReport& fit = result_.fit;
  CovarianceOptions covariance_options;
  covariance_options.method = options_.covariance_method;
  covariance_options.rank_threshold = options_.rank_threshold;
  covariance_options.num_threads = num_threads();
  covariance_options.scale = fit.covariance_factor;
  // Σ = c·(A + c·W)⁻¹ = (A/c + W)⁻¹: the data's information is A/c, the
  // priors' W. Without a loss the prior rows already carry √c (WeighPriors'
  // σ̂, or 1 with the noise stated); under one c is the M-estimator's factor,
  // so the prior rows take √c here, for the covariance only.
  const double prior_scale = problem_->prior_scale();
  if (problem_->loss_type() != LossType::kNone) {
    problem_->SetPriorScale(std::sqrt(fit.covariance_factor));
  }
  covariance_options.prior_jacobian = problem_->PriorJacobian();
  if (fit.inlier_dof <= 0 && !fit.noise_known) {
    result_.covariance.failure = "no residual degrees of freedom to estimate the noise from (" +
                                 std::to_string(fit.num_residuals) + " residuals for " +
                                 std::to_string(fit.num_free) + " free parameters)";
    for (int c : free_columns) result_.covariance.names.push_back(names_[c]);
  } else {
    // With a loss, the loss-corrected Jacobian (as in the solve).
    result_.covariance = armcal::EstimateCovariance(
        *problem_, HeldMask(), covariance_options,
        problem_->loss_type() == LossType::kNone ? &final_factor : nullptr);
  }
  problem_->SetPriorScale(prior_scale);
  const CovarianceReport& cov = result_.covariance;
  if (!cov.ok) result_.warnings.push_back("no covariance: " + cov.failure);
  result_.model.covariance.reset();
  if (cov.ok) {
    // The model carries the covariance of its own parameters only (seats and
    // the instrument frame belong to this calibration, not to the arm).
    std::vector<int> arm;
    ParameterCovariance pc;
    for (size_t k = 0; k < cov.names.size(); ++k) {
      if (ParseParameterName(cov.names[k], initial_)) {
        arm.push_back(static_cast<int>(k));
        pc.names.push_back(cov.names[k]);
      }
    }
    pc.matrix.resize(arm.size(), arm.size());
    for (size_t i = 0; i < arm.size(); ++i) {
      for (size_t j = 0; j < arm.size(); ++j) pc.matrix(i, j) = cov.matrix(arm[i], arm[j]);
    }
    if (!arm.empty()) result_.model.covariance = pc;
  }
  Mark("covariance");
}

// Nearly parallel axes at the solution where no beta describes their tilt
// (NearlyParallelAxesWithoutBeta), and what a calibration with beta finds.
void Calibration::ReportNearParallel() {
  if (!(options_.near_parallel_deg > 0.0)) return;
  for (const ParallelAxes& parallel :
       NearlyParallelAxesWithoutBeta(result_.model, options_.near_parallel_deg)) {
    const auto [i, link, angle_deg] = parallel;
    NearParallelAxes axes;
    axes.axis = i;
    axes.link = link;
    axes.angle_deg = angle_deg;
    std::string offsets;
    for (int j : {i, i + 1}) {
      const std::string name = "d" + std::to_string(j);
      axes.offsets.push_back(name);
      for (const ParameterEstimate& p : result_.parameters) {
        if (p.name != name) continue;
        offsets += offsets.empty() ? "" : ", ";
        if (p.status != ParameterStatus::kEstimated) {
          offsets += name + " " + io::FormatPrintf("%.4f", p.estimate) + " mm held (" +
                     (p.status == ParameterStatus::kFixedUser ? "by you" : "coupled") + ")";
        } else if (p.stddev) {
          offsets += name + " " + io::FormatPrintf("%.4f", p.estimate) + " ± " +
                     io::FormatPrintf("%.3g", *p.stddev) + " mm";
        } else {
          offsets += name + " " + io::FormatPrintf("%.4f", p.estimate) + " mm";
        }
      }
    }
    const std::string axis = std::to_string(i);
    axes.with_beta = TryBeta(link);
    if (axes.with_beta && !axes.with_beta->beta_determined) {
      // Not a warning: beta would add nothing that the data can see.
      axes.message = "axes " + axis + " and " + std::to_string(i + 1) + " are " +
                     io::FormatPrintf("%.2f", angle_deg) +
                     "° from parallel, but the data cannot tell the tilt of axis " +
                     std::to_string(i + 1) + " that beta would describe (a calibration with " +
                     "beta: 0 on link " + std::to_string(link) +
                     " holds it, coupled with others, or leaves it to its prior): the model " +
                     "loses nothing without it";
      result_.identifiability.near_parallel.push_back(axes);
      continue;
    }
    axes.message = "axes " + axis + " and " + std::to_string(i + 1) + " are " +
                   io::FormatPrintf("%.2f", angle_deg) + "° from parallel: d" + axis +
                   " is ill-conditioned (" + offsets + "); add beta: 0 to link " +
                   std::to_string(link) + " (Hayati), which describes a small tilt of axis " +
                   std::to_string(i + 1) + " where the common normal, and with it d" + axis +
                   ", would move far";
    if (axes.with_beta) axes.message += DescribeBetaTrial(link, *axes.with_beta);
    result_.warnings.push_back(axes.message);
    result_.identifiability.near_parallel.push_back(axes);
  }
  const std::string tilts = AxesWithShownTilt(result_.identifiability);
  if (chi2_warning_ >= 0 && !tilts.empty()) {
    result_.warnings[chi2_warning_] +=
        " (among them the tilt of " + tilts + ", which no beta describes: see the warning on them)";
  }
  if (!result_.identifiability.near_parallel.empty()) Mark("calibrations with beta");
}

// The calibration again with beta: 0 on `link` (no trial within it), and
// what beta buys: nested models, so an F test of the whitened squares, or,
// under a robust loss, which does not minimise them, Wald's test of beta.
std::optional<NearParallelAxes::BetaTrial> Calibration::TryBeta(int link) const {
  ArmModel nominal = nominal_, initial = initial_;
  for (ArmModel* model : {&nominal, &initial}) {
    model->links[link - 1].has_beta = true;
    model->links[link - 1].beta = 0.0;
  }
  CalibrationOptions options = options_;
  options.near_parallel_deg = 0.0;
  options.reject_outliers = false;  // the same poses: *active_ is without those rejected
  const std::optional<CalibrationResult> trial =
      Calibrate(nominal, initial, *active_, options, nullptr);
  if (!trial) return std::nullopt;
  NearParallelAxes::BetaTrial t;
  const std::string name = "beta" + std::to_string(link);
  bool estimated = false;
  for (const ParameterEstimate& p : trial->parameters) {
    if (p.name != name) continue;
    t.beta_deg = p.estimate;
    estimated = p.status == ParameterStatus::kEstimated;
    if (estimated) t.beta_stddev_deg = p.stddev;
  }
  const FitReport& without = result_.fit;
  const FitReport& with = trial->fit;
  t.fit_rms_mm = with.rms_mm;
  const double data_share = without.residual_dof - with.residual_dof;
  t.beta_determined = estimated && data_share > kBetaTrialMinDataShare;
  if (options_.loss == LossType::kNone) {
    t.dof_residual = with.residual_dof;
    t.dof_beta = data_share;
    t.f_statistic = std::max(0.0, without.sum_squares - with.sum_squares) / t.dof_beta /
                    (with.sum_squares / t.dof_residual);
  } else {
    t.test = NearParallelAxes::BetaTrial::Test::kWald;
    t.dof_beta = 1.0;
    t.dof_residual = with.noise_known ? INFINITY : with.inlier_dof;
    t.f_statistic = t.beta_stddev_deg ? std::pow(t.beta_deg / *t.beta_stddev_deg, 2) : NAN;
  }
  const bool testable = t.dof_beta > 1e-9 && t.dof_residual > 0.0 && std::isfinite(t.f_statistic);
  t.p_value = !testable                    ? NAN
              : std::isinf(t.dof_residual) ? ChiSquareUpperTail(t.f_statistic, 1.0)
                                           : FUpperTail(t.f_statistic, t.dof_beta, t.dof_residual);
  t.tilt_shown = t.p_value < kBetaTrialAlpha;
  return t;
}

std::string Calibration::DescribeBetaTrial(int link, const NearParallelAxes::BetaTrial& t) const {
  std::string beta = "beta" + std::to_string(link) + " " + io::FormatPrintf("%.4g", t.beta_deg);
  if (t.beta_stddev_deg) beta += " ± " + io::FormatPrintf("%.2g", *t.beta_stddev_deg);
  std::string out = ". Calibrated with it: " + beta + "°, fit RMS " +
                    io::FormatPrintf("%.4f", t.fit_rms_mm) + " mm against " +
                    io::FormatPrintf("%.4f", result_.fit.rms_mm) + " mm without";
  if (std::isnan(t.p_value)) return out;
  const std::string wald =
      t.test == NearParallelAxes::BetaTrial::Test::kWald
          ? "Wald test of beta under the " + std::string(LossTypeName(options_.loss)) + " loss, "
          : "";
  out += std::isinf(t.dof_residual)
             ? " (" + wald + "χ² = " + io::FormatPrintf("%.3g", t.f_statistic) +
                   " on 1 degree of freedom, " + io::FormatPValue("%.2g", t.p_value) + ")"
             : " (" + wald + "F = " + io::FormatPrintf("%.3g", t.f_statistic) + " on " +
                   io::FormatPrintf("%.3g", t.dof_beta) + " and " +
                   io::FormatPrintf("%.4g", t.dof_residual) + " degrees of freedom, " +
                   io::FormatPValue("%.2g", t.p_value) + ")";
  return out + (t.tilt_shown ? ": the data show the tilt, and the model without beta misses it"
                             : ": within the noise, the data show no tilt");
}

// The arm's free parameters (without a prior, which bounds them and has its
// own warning) whose σ the correlation with others inflates beyond the
// limit. Seats and the instrument frame are left out: they share the base's
// placement by nature, and the model does not carry them.
void Calibration::ReportWeaklyDetermined() {
  if (!(options_.sigma_inflation_limit > 0.0)) return;
  std::vector<const ParameterEstimate*> weak;
  for (const ParameterEstimate& p : result_.parameters) {
    if (IsArmParameter(p.id.kind) && p.sigma_inflation && !p.prior_sigma &&
        *p.sigma_inflation > options_.sigma_inflation_limit) {
      weak.push_back(&p);
    }
  }
  if (weak.empty()) return;
  std::stable_sort(weak.begin(), weak.end(),
                   [](const ParameterEstimate* a, const ParameterEstimate* b) {
                     return *a->sigma_inflation > *b->sigma_inflation;
                   });
  constexpr size_t kListed = 6;
  std::string list;
  for (size_t k = 0; k < weak.size(); ++k) {
    result_.identifiability.weakly_determined.push_back(weak[k]->name);
    if (k >= kListed) continue;
    list += (k ? ", " : "") + weak[k]->name + " ± " + io::FormatPrintf("%.3g", *weak[k]->stddev) +
            " " + weak[k]->unit;
  }
  if (weak.size() > kListed) list += " and " + std::to_string(weak.size() - kListed) + " more";
  const std::string most = io::FormatPrintf("%.3g", *weak.front()->sigma_inflation);
  const std::string least = io::FormatPrintf("%.3g", *weak.back()->sigma_inflation);
  result_.warnings.push_back(
      "weakly determined: " + list + ": " + (weak.size() == 1 ? "its σ is " : "each σ is ") +
      (most == least ? most : least + " to " + most) +
      " times the σ it would have if the other parameters were known; the data fix combinations "
      "of parameters, not these values, and the model can err away from the measured poses. "
      "Measure poses spread over more of the joints' ranges, hold one of them (--fix), or give "
      "them priors (prior: in the model)");
}

// Corrections far beyond manufacturing tolerances: the data and the model
// disagree about what arm this is (seat names mixed up, joints in another
// order, sign or unit, another arm's file), or the model was a rough guess.
// A fit can be perfect and still wrong: inconsistent seat touches shrink
// the arm towards a point.
void Calibration::ReportLargeCorrections() {
  auto limit_of = [&](ParameterKind kind) {  // file units
    return IsAngle(kind) ? options_.large_correction_deg : options_.large_correction_mm;
  };
  auto kind_of = [&](const std::string& name) {
    for (const ParameterEstimate& p : result_.parameters) {
      if (p.name == name) return p.id.kind;
    }
    return ParameterKind::kSeat;  // not an arm parameter: no limit
  };
  // A partner of a held parameter absorbs the held one's error through the
  // coupling: with a steep one (Δd3 = 9118 mm/rad · Δalpha3 where axis 3
  // nearly meets the probe's line) a held error of 0.09° moves d3 by 14 mm.
  // Such a correction says nothing about the arm.
  auto explained_by_coupling = [&](const ParameterEstimate& p, double change) {
    for (const CouplingReport& report : result_.identifiability.couplings) {
      const Coupling& c = report.coupling;
      const ParameterKind held = kind_of(c.held);
      if (!IsArmParameter(held) || !(limit_of(held) > 0.0)) continue;
      for (size_t k = 0; k < c.partners.size(); ++k) {
        if (c.partners[k] != p.name || c.coefficients[k] == 0.0) continue;
        const double held_error = FromFileUnits(p.id.kind, change) / std::abs(c.coefficients[k]);
        if (held_error <= FromFileUnits(held, limit_of(held))) return true;
      }
    }
    return false;
  };
  std::vector<std::pair<double, const ParameterEstimate*>> large;  // |Δ| / limit
  for (const ParameterEstimate& p : result_.parameters) {
    if (!IsArmParameter(p.id.kind)) continue;
    const double limit = limit_of(p.id.kind);
    const double change = std::abs(FileUnitChange(p.id.kind, p.initial, p.estimate));
    // Beyond the limit by more than its own 3σ: a weakly determined
    // parameter wanders within its σ (and has its own warning).
    const double beyond_doubt = change - 3.0 * p.stddev.value_or(0.0);
    if (limit > 0.0 && beyond_doubt > limit && !explained_by_coupling(p, change)) {
      large.push_back({change / limit, &p});
    }
  }
  if (large.empty()) return;
  std::stable_sort(large.begin(), large.end(),
                   [](const auto& a, const auto& b) { return a.first > b.first; });
  constexpr size_t kListed = 6;
  std::string list;
  for (size_t k = 0; k < large.size(); ++k) {
    const ParameterEstimate& p = *large[k].second;
    result_.large_corrections.push_back(p.name);
    if (k >= kListed) continue;
    list += (k ? ", " : "") + p.name + " " + io::FormatPrintf("%.3f", p.initial) + " → " +
            io::FormatPrintf("%.3f", p.estimate) + " " + p.unit;
  }
  if (large.size() > kListed) list += " and " + std::to_string(large.size() - kListed) + " more";
  result_.warnings.push_back(
      "large corrections: " + list + " (beyond " +
      io::FormatPrintf("%g", options_.large_correction_mm) + " mm or " +
      io::FormatPrintf("%g", options_.large_correction_deg) +
      " deg from the model given, and by more than 3σ): calibration corrects small deviations "
      "of a close model; "
      "corrections this large mean that the poses and the model describe different arms "
      "(joints in another order, sign or unit, seat names mixed up, another arm's file) or "
      "that the model was a rough guess. Check the data and the fit before using this model "
      "(--large_correction_mm, --large_correction_deg set the limits)");
}

// The parameter table in file units, with standard errors and 95 % intervals.
void Calibration::ReportParameters() {
  const FitReport& fit = result_.fit;
  const CovarianceReport& cov = result_.covariance;
  std::vector<int> free_columns = Minus(order_, held_);
  std::sort(free_columns.begin(), free_columns.end());
  // σ̂'s degrees of freedom.
  const double t95 = fit.noise_known || fit.inlier_dof <= 0.0
                         ? NormalQuantile(0.975)
                         : StudentTQuantile(0.975, fit.inlier_dof);
  for (int c = 0; c < static_cast<int>(names_.size()); ++c) {
    const ParameterEntry& e = Entry(c);
    ParameterEstimate est;
    est.name = e.name;
    est.id = e.id;
    est.unit = FileUnit(e.id.kind);
    if (e.id.kind == ParameterKind::kSeat) {
      // Seats start (and are "nominal") at the mean FK of their touches.
      const std::string seat = e.name.substr(5, e.name.size() - 7);
      est.nominal = est.initial = initial_seats_.at(seat)[e.index];
      est.estimate = result_.seats.at(seat)[e.index];
    } else if (e.id.kind == ParameterKind::kFrameRotation) {
      // Reported as the rotation vector of R (deg); the start is the
      // closed-form (Kabsch) frame.
      const Eigen::AngleAxisd a0(initial_frame_.rotation), a(result_.base_frame->rotation);
      est.nominal = est.initial = RadToDeg((a0.angle() * a0.axis())[e.index]);
      est.estimate = RadToDeg((a.angle() * a.axis())[e.index]);
    } else if (e.id.kind == ParameterKind::kFrameTranslation) {
      est.nominal = est.initial = initial_frame_.translation[e.index];
      est.estimate = result_.base_frame->translation[e.index];
    } else {
      est.nominal = ToFileUnits(e.id.kind, GetParameter(nominal_, e.id));
      est.initial = ToFileUnits(e.id.kind, GetParameter(initial_, e.id));
      est.estimate = ToFileUnits(e.id.kind, GetParameter(result_.model, e.id));
    }
    if (HasPrior(c)) est.prior_sigma = ToFileUnits(e.id.kind, prior_sigma_[c]);
    if (Contains(held_, c)) {
      est.status = hold_reason_[c] == HoldReason::kUser ? ParameterStatus::kFixedUser
                                                        : ParameterStatus::kFixedCoupled;
      est.hold_reason = hold_reason_[c];
      est.stddev = 0.0;
    } else if (cov.ok) {
      const auto k = std::find(free_columns.begin(), free_columns.end(), c) - free_columns.begin();
      est.stddev = ToFileUnits(e.id.kind, std::sqrt(cov.matrix(k, k)));
      est.ci95_low = est.estimate - t95 * *est.stddev;
      est.ci95_high = est.estimate + t95 * *est.stddev;
      est.sigma_inflation = cov.sigma_inflation[k];
      if (HasPrior(c)) {
        est.data_fraction =
            std::max(0.0, 1.0 - cov.matrix(k, k) / (prior_sigma_[c] * prior_sigma_[c]));
        if (*est.data_fraction < 0.5) {
          result_.warnings.push_back(est.name + " is set by its prior (data " +
                                     io::FormatPrintf("%.0f", 100.0 * *est.data_fraction) +
                                     " %): " + PriorAdvice(e, initial_.num_joints()));
        }
      }
    }
    result_.parameters.push_back(est);
  }
}

}  // namespace

CalibrationOptions::CalibrationOptions() {
  solver.minimizer_type = ceres::TRUST_REGION;
  solver.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  solver.max_num_iterations = 200;
  solver.function_tolerance = 1e-15;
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

bool CalibrationOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (!(rank_threshold > 0.0 && rank_threshold < 1.0)) {
    return fail("rank_threshold must be in (0, 1)");
  }
  if (noise_mm != 0.0 && !IsSigmaMm(noise_mm)) {
    return fail(std::string("noise_mm must be a σ of ") + kSigmaMmRange + ", or 0 (estimate it)");
  }
  if (solver.max_num_iterations < 1) return fail("max_iterations must be at least 1");
  if (solver.num_threads < 1 || solver.num_threads > 256) {
    return fail("num_threads must be 1 to 256");
  }
  std::string solver_error;
  if (!solver.IsValid(&solver_error)) return fail("solver options: " + solver_error);
  if (dense_qr_max_residuals < 0) return fail("dense_qr_max_residuals must be ≥ 0");
  if (!(near_parallel_deg >= 0.0 && near_parallel_deg < 90.0)) {
    return fail("near_parallel_deg must be in [0, 90)");
  }
  if (!(sigma_inflation_limit >= 0.0)) {
    return fail("sigma_inflation_limit must be ≥ 0 (0: no check)");
  }
  if (!(large_correction_mm >= 0.0) || !(large_correction_deg >= 0.0)) {
    return fail("large_correction_mm and large_correction_deg must be ≥ 0 (0: no check)");
  }
  if (!(chi2_alpha > 0.0 && chi2_alpha < 1.0) ||
      !(start_test_alpha > 0.0 && start_test_alpha < 1.0)) {
    return fail("chi2_alpha and start_test_alpha must be in (0, 1)");
  }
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
  if (!std::isfinite(prior_length_mm) || prior_length_mm < 0.0 || !std::isfinite(prior_angle_rad) ||
      prior_angle_rad < 0.0) {
    return fail("prior σ must be a finite number > 0 (0: the model's)");
  }
  if (max_prior_weight_iterations < 1) {
    return fail("max_prior_weight_iterations must be at least 1");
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
    if (!model.AreJointReadings(p.joints_rad) || !p.position_mm.allFinite() ||
        !IsLengthMm(p.position_mm.cwiseAbs().maxCoeff()) || !IsSigmaMm(p.sigma_mm.minCoeff()) ||
        !IsSigmaMm(p.sigma_mm.maxCoeff())) {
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
      !calibration.WeighPriors(error) || !calibration.ApplyRobustLoss(error)) {
    return std::nullopt;
  }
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
