// Private to the library: armcal::Calibrate's working state and its steps,
// defined in four files by concern:
//   calibrator.cc          the public API, the mask (structure, data, priors)
//                          and the solves;
//   data_warnings.cc       what the poses say before anything is solved
//                          (frozen joints, seats touched in one way, units);
//   robust.cc              the robust loss, the studentised residuals and
//                          the outlier list;
//   calibration_results.cc what the solution reports: identifiability, fit,
//                          the start test, covariance, near-parallel axes,
//                          weak and large corrections, the parameters.
#pragma once

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "armcal/calib/calibration_problem.h"
#include "armcal/calib/calibrator.h"
#include "armcal/calib/covariance.h"

namespace armcal::internal {

using Clock = std::chrono::steady_clock;

inline std::string Join(const std::vector<std::string>& items, const char* sep = ", ") {
  std::string out;
  for (const std::string& s : items) out += (out.empty() ? "" : sep) + s;
  return out;
}

inline std::string Plural(size_t count, const std::string& word) {
  return std::to_string(count) + " " + word + (count == 1 ? "" : "s");
}

// a without the elements of b, in a's order.
inline std::vector<int> Minus(const std::vector<int>& a, const std::vector<int>& b) {
  std::vector<int> out;
  for (int x : a) {
    if (std::find(b.begin(), b.end(), x) == b.end()) out.push_back(x);
  }
  return out;
}

inline bool Contains(const std::vector<int>& items, int x) {
  return std::find(items.begin(), items.end(), x) != items.end();
}

// Random poses within the joint limits: generic data of the reference-point
// type, whose Jacobian shows the couplings of the model itself
// (calibrator.cc).
Observations GenericPoses(const ArmModel& model, int count, uint64_t seed);

// calibrator.cc:
// Whether Ceres takes `solver` beyond ceres::Solver::Options::IsValid: what
// that lets through but Ceres 2.1 then aborts on (a CHECK or LOG(FATAL)) or
// dereferences (CalibrationOptions::solver lists them), with the reason.
bool CeresTakes(const ceres::Solver::Options& solver, std::string* why);

// calibration_results.cc:
// The test of a ReleaseTrial in words: "fit RMS 0.6372 → 0.0181 mm, F = …
// on 6 and 210 degrees of freedom, p < 1e-300".
std::string DescribeReleaseTest(const ReleaseTrial& trial);
// calibrator.cc: why a ReleaseTrial held them again, in words ("within the
// noise", "the solve with them freed did not converge in 201 iterations").
std::string WhyHeldAgain(const ReleaseTrial& trial);
// theta, alpha and beta of every link to (−π, π]: the same arm, the angle
// as people write it (a solve may end many turns away).
void WrapAngles(ArmModel* model);

// data_warnings.cc:
// True when joint `joint` (1-based) moves the probe at none of 20 generic
// poses (central differences): its axis passes through the probe tip
// wherever the arm stands, so its readings tell nothing.
bool JointMovesNothing(const ArmModel& model, int joint);
// Warnings for joints whose readings barely move; the same text joined, or "".
std::string JointRangeWarnings(const Observations& data, double min_range_deg,
                               std::vector<std::string>* warnings);
// Warnings where the data's sizes disagree grossly with the starting model's.
void ScaleWarnings(const ArmModel& model, const Observations& data,
                   std::vector<std::string>* warnings);
// Warnings naming the seats touched only once or in one articulation only.
void SeatTouchWarnings(const ArmModel& model, const Observations& data, double min_range_deg,
                       std::vector<std::string>* warnings);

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
  bool WeighKinds(std::string* error);
  bool FreeBrokenCouplings(std::string* error);
  bool WeighPriors(std::string* error);
  bool ApplyRobustLoss(std::string* error);
  bool RetryReleaseRobustly(std::string* error);
  void WarnOutliers();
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
  // The rank of the data with every row's σ alike (1 mm) where the rows'
  // σ (stated or the default, and the lengths') span more than a factor of
  // 100, else 0; *span_mm, their smallest and largest. Above the data's
  // rank, the stated σ rather than the poses leave parameters undetermined.
  size_t RankWeightedAlike(std::array<double, 2>* span_mm) const;
  bool SolveOnce(const std::string& reason, std::string* error);
  // For FreeBrokenCouplings (calibrator.cc).
  std::vector<int> BrokenCouplings(const std::vector<int>& excluded) const;
  bool TryRelease(const std::vector<int>& released, ReleaseTrial* trial, std::string* error);
  void JudgeRelease(const Eigen::VectorXd& held_residuals, const ArmModel& held_model,
                    const std::vector<bool>& is_outlier, ReleaseTrial* trial) const;
  std::string MovedBeyondTheLimits(const ArmModel& before, const CovarianceReport& covariance,
                                   std::vector<std::string>* names) const;
  // The 3-D residuals' RMS in mm (FitReport::rms_mm) of whitened residuals.
  double RmsMm(const Eigen::VectorXd& whitened) const;
  // Whitened residuals at the current values, without the loss.
  Eigen::VectorXd Residuals() const;
  // The problem's loss of `type`: at --loss_scale_mm, else at
  // loss_scale_in_sigmas_.
  void SetTheLoss(LossType type);
  // Which kinds WeighKinds weighs by their own σ: the reference points, the
  // seat touches (those that state none), each apart or pooled; on: it does.
  struct KindWeights {
    bool points = false, touches = false, apart = false, on = false;
  };
  // Each weighed kind's σ from its residuals at the current fit, solved
  // again until it settles (the loss, and its automatic scale, kept).
  bool ReweighKinds(std::string* error);
  // The analysis at the solution (final_data_, solution_factor_, J kept)
  // at the current values, unless it was made there.
  bool ReanalyzeIfMoved(std::string* error);
  // Each pose's whitened residual norm studentised by its own leverage at
  // the current values (whose residuals `residuals` are).
  std::vector<double> StudentizedNorms(const Eigen::VectorXd& residuals);
  // Robust σ of the whitened residuals: median studentised norm / 1.538.
  static double RobustSigma(std::vector<double> studentized);
  // σ of the whitened residuals from the mean square of the studentised
  // norms within outlier_sigma robust σ, over 3 and the trim's consistency
  // factor (FitReport::trim_consistency): as efficient as least squares on
  // clean poses (the median's σ scatters 1.4 times as much at 60 poses), as
  // robust as the outlier list.
  // With `scale` (one per norm), each norm is judged as given and then
  // counted times its scale: a σ in the scale's units.
  double InlierSigma(const std::vector<double>& studentized,
                     const std::vector<double>& scale = {}) const;
  // FitReport::trim_consistency for this outlier_sigma; 0 where it cannot
  // be computed (k below about 1e-150).
  static double TrimConsistency(double outlier_sigma);
  // The robust σ of the reference points and of the seat touches, each of
  // its own poses when both kinds have kMinPosesPerKind, else both pooled.
  static std::array<double, 2> RobustSigmaByKind(const Observations& data,
                                                 const std::vector<double>& studentized);
  // robust_sigma_mm and those of each kind (RobustReport) in mm, and the
  // scatter of each kind that states σ (FitReport::scatter_points_mm, …).
  void SetRobustSigmas(const Observations& data, const std::vector<double>& studentized);
  // A warning when the two kinds' robust σ differ more than twofold.
  void WarnKindsScatterApart();
  void MarkOutliers();
  void ListOutliersAgain();
  // The poses whose studentised norm exceeds outlier_sigma robust σ of their kind.
  std::vector<OutlierReport> FindOutliers(const Observations& data,
                                          const Eigen::VectorXd& residuals,
                                          const std::vector<double>& studentized) const;
  bool RejectOutliers(std::string* error);
  // False, with the error, when `drop` takes every touch of a seat.
  bool EverySeatKeepsATouch(const std::vector<bool>& drop, std::string* error) const;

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
  KeptJacobian kept_jacobian_;       // from the analysis at the solution, for StudentizedNorms
  std::vector<double> final_factor_values_;
  std::vector<double> prior_sigma_;    // per column, internal units; 0: no prior
  double loss_scale_in_sigmas_ = 0.0;  // the automatic loss scale, whitened
  KindWeights kind_weights_;
};

}  // namespace armcal::internal
