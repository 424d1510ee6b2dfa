// The robust loss, the studentised residuals and the outlier list of
// armcal::Calibrate (see calibration.h).
#include <algorithm>
#include <cmath>
#include <map>

#include "armcal/calib/distributions.h"
#include "armcal/io/number_format.h"
#include "calib/calibration.h"

namespace armcal::internal {
namespace {

// Median of the norm of a 3-D standard normal vector (χ with 3 degrees of
// freedom): a robust σ is the median pose residual norm divided by it.
constexpr double kChi3Median = 1.5381722;
// Residuals per free parameter from which Cauchy's loss iterates its own
// scale (ApplyRobustLoss): on the seed arm both ways agree from 30 poses
// (3.9 per parameter) up, and at 20 (2.6) its own scale understates.
constexpr double kCauchyOwnScaleResiduals = 4.0;
// Poses of each kind from which the outlier list judges reference points
// and seat touches each by its own robust σ: the median of 10 norms is
// within 18 % of its σ (one standard error).
constexpr size_t kMinPosesPerKind = 10;
// Ratio of the two kinds' robust σ beyond which a warning says that their
// stated σ weigh them wrongly: 2.7 standard errors at 10 poses each.
constexpr double kKindSigmaRatioWarned = 2.0;
// Each kind's σ has settled (WeighKinds) when a solve changes it by at most
// this much, or brings it back within this much of where it was before the
// last solve: on a fit pulled by gross errors a pose near the trim goes in
// and out, and σ swung by 3 % from solve to solve. Weights 2 % off cost the
// estimates nothing measurable (their error is of second order).
constexpr double kKindSigmaSettled = 0.02;
// Solves at most while it settles: 2–3 on clean data.
constexpr int kMaxKindSigmaIterations = 10;

const SourceLocation& PoseSource(const Observations& data, size_t k, std::string* id) {
  if (k < data.points.size()) {
    *id = data.points[k].id;
    return data.points[k].source;
  }
  *id = data.seat_touches[k - data.points.size()].id;
  return data.seat_touches[k - data.points.size()].source;
}

bool JudgedByKind(const Observations& data) {
  return data.points.size() >= kMinPosesPerKind && data.seat_touches.size() >= kMinPosesPerKind;
}

// √(rᵀV⁻¹r) over the directions V does not pin to zero (a direction the
// pose fixes by itself carries no residual and counts nothing).
double StudentizedNorm(const Eigen::Matrix3d& v, const Eigen::Vector3d& residual) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen;
  eigen.computeDirect(v);
  const Eigen::Vector3d r = eigen.eigenvectors().transpose() * residual;
  double t2 = 0.0;
  for (int d = 0; d < 3; ++d) {
    if (eigen.eigenvalues()[d] > 1e-9) t2 += r[d] * r[d] / eigen.eigenvalues()[d];
  }
  return std::sqrt(t2);
}

// Whether the list is what chance gives clean Gaussian data: no longer than
// its expected count allows (3 Poisson σ and one more), and no pose so far
// beyond the threshold that clean poses this many would reach it with
// probability below 1 %.
bool ListedByChanceAlone(const RobustReport& robust) {
  const double expected = robust.outliers_expected_by_chance;
  double largest = 0.0;
  for (const OutlierReport& o : robust.outliers) largest = std::max(largest, o.normalized_residual);
  return robust.outliers.size() <= expected + 3.0 * std::sqrt(expected) + 1.0 &&
         robust.num_poses_judged * ChiSquareUpperTail(largest * largest, 3.0) >= 0.01;
}

// For the outlier warning: how many a clean data set would list.
std::string ExpectedByChance(const RobustReport& robust) {
  return "clean data would put " + io::FormatPrintf("%.4g", robust.outliers_expected_by_chance) +
         " of the " + std::to_string(robust.num_poses_judged) + " poses there by chance";
}

}  // namespace

void Calibration::SetTheLoss(LossType type) {
  if (options_.loss_scale_mm > 0.0) {
    problem_->SetLoss(type, options_.loss_scale_mm);
  } else {
    problem_->SetLossInSigmas(type, loss_scale_in_sigmas_);
  }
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
  const bool reuse =
      !weighted && !kept_jacobian_.runs.empty() && kept_jacobian_.values == problem_->Values();
  if (!reuse) kept_jacobian_ = {};  // of other values, or of no use with a loss
  KeptJacobian evaluated;
  const KeptJacobian& jacobian = reuse ? kept_jacobian_ : evaluated;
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
  if (!reuse) {
    finite = problem_->VisitJacobianRows(num_threads(), [&](const JacobianRun& run) {
      add(run);
      evaluated.runs.push_back({run.first, run.count, run.columns, run.rows.cast<float>()});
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
      norms[pose] = StudentizedNorm(v, residuals.segment<3>(3 * pose));
    }
  });
  return norms;
}

double Calibration::RobustSigma(std::vector<double> studentized) {
  std::nth_element(studentized.begin(), studentized.begin() + studentized.size() / 2,
                   studentized.end());
  return studentized[studentized.size() / 2] / kChi3Median;
}

// Reference points come from a tracker or a CMM, seat touches from the
// arm's own probe: their scatter differs, and the σ they are stated with
// (one for all, or none) need not rank them right. Judged by a pooled σ
// the noisier kind is listed wholesale (touches at 0.04 mm with points at
// 0.005: most of the touches), and rejection then strips it round by round
// until the rest no longer determine the arm.
std::array<double, 2> Calibration::RobustSigmaByKind(const Observations& data,
                                                     const std::vector<double>& norms) {
  if (!JudgedByKind(data)) {
    const double pooled = RobustSigma(norms);
    return {pooled, pooled};
  }
  const auto first_seat = norms.begin() + data.points.size();
  return {RobustSigma({norms.begin(), first_seat}), RobustSigma({first_seat, norms.end()})};
}

void Calibration::SetRobustSigmas(const Observations& data, const std::vector<double>& norms) {
  RobustReport& robust = result_.robust;
  const double mean_sigma = problem_->MeanSigmaMm();
  robust.robust_sigma_mm = RobustSigma(norms) * mean_sigma;
  const std::array<double, 2> sigma = RobustSigmaByKind(data, norms);
  // Each kind in its own σ's millimetres (they differ under sigma_by_kind).
  const size_t num_points = data.points.size();
  robust.robust_sigma_points_mm =
      JudgedByKind(data) ? sigma[0] * problem_->MeanSigmaMm(0, num_points) : 0.0;
  robust.robust_sigma_seat_touches_mm =
      JudgedByKind(data) ? sigma[1] * problem_->MeanSigmaMm(num_points) : 0.0;
  // A kind whose rows state σ: how much it scatters in mm, whatever the
  // stated σ' scale. Each studentised norm is judged in σ units (their
  // spread is one where the stated σ are right), then counted in mm.
  auto scatter = [&](const auto& rows, size_t first) {
    const bool stated =
        std::any_of(rows.begin(), rows.end(), [](const auto& row) { return row.has_sigma; });
    if (!stated || rows.size() < kMinPosesPerKind) return 0.0;
    const std::vector<double> of_kind(norms.begin() + first, norms.begin() + first + rows.size());
    std::vector<double> mm_per_sigma(rows.size());
    for (size_t k = 0; k < rows.size(); ++k) {
      mm_per_sigma[k] = problem_->MeanSigmaMm(first + k, 1);
    }
    return InlierSigma(of_kind, mm_per_sigma);
  };
  result_.fit.scatter_points_mm = scatter(data.points, 0);
  result_.fit.scatter_seat_touches_mm = scatter(data.seat_touches, num_points);
}

double Calibration::InlierSigma(const std::vector<double>& studentized,
                                const std::vector<double>& scale) const {
  const double robust = RobustSigma(studentized);
  const double k = options_.outlier_sigma;
  double sum = 0.0;
  int count = 0;
  for (size_t i = 0; i < studentized.size(); ++i) {
    if (studentized[i] > k * robust) continue;
    const double norm = studentized[i] * (scale.empty() ? 1.0 : scale[i]);
    sum += norm * norm;
    ++count;
  }
  const double trim = TrimConsistency(k);
  if (count == 0 || !(trim > 0.0)) return robust;
  return std::sqrt(sum / (3.0 * count * trim));
}

double Calibration::TrimConsistency(double outlier_sigma) {
  // The mean of χ²₃ below k² is 3·P(χ²₅ < k²)/P(χ²₃ < k²) (FitReport::
  // trim_consistency).
  const double k2 = outlier_sigma * outlier_sigma;
  const double trim = ChiSquareLowerTail(k2, 5) / ChiSquareLowerTail(k2, 3);
  return trim > 0.0 && trim <= 1.0 ? trim : 0.0;  // 0/0 below k ≈ 1e-150
}

// 4b. Rows that state no σ, with the noise unknown, share the 1 mm that σ̂
// later scales: right only when they scatter alike and nothing else is
// weighed against them. Reference points (a tracker, a CMM) and seat touches
// (the arm's own probe) seldom scatter alike, and the lengths' σ_L is in mm.
// So each such kind takes its own σ from its residuals (docs/CALIBRATION.md,
// "Weights"): the σ of the poses the outlier list would keep (InlierSigma),
// so that gross errors do not set it, in units of the current one, until it
// settles.
bool Calibration::WeighKinds(std::string* error) {
  if (!options_.sigma_by_kind || options_.noise_mm > 0.0) return true;
  const Observations& data = *active_;
  auto unstated = [](const auto& rows) {
    return !rows.empty() &&
           std::none_of(rows.begin(), rows.end(), [](const auto& row) { return row.has_sigma; });
  };
  KindWeights& w = kind_weights_;
  w.points = unstated(data.points);
  w.touches = unstated(data.seat_touches);
  w.apart = w.points && w.touches && JudgedByKind(data);
  const size_t num_unstated =
      (w.points ? data.points.size() : 0) + (w.touches ? data.seat_touches.size() : 0);
  const bool stated_rows = !data.lengths.empty() || (!w.points && !data.points.empty()) ||
                           (!w.touches && !data.seat_touches.empty());
  w.on = w.apart || (stated_rows && num_unstated >= kMinPosesPerKind);
  if (!w.on) return true;
  if (!ReweighKinds(error) || !ReanalyzeIfMoved(error)) return false;
  Mark("σ by kind");
  return true;
}

bool Calibration::ReanalyzeIfMoved(std::string* error) {
  if (problem_->Values() == solution_values_) return true;
  if (!AnalyzeCurrent(&final_data_, error, &solution_factor_, &kept_jacobian_)) return false;
  solution_values_ = problem_->Values();
  return true;
}

bool Calibration::ReweighKinds(std::string* error) {
  const KindWeights& w = kind_weights_;
  const Observations& data = *active_;
  const auto kind = [&](size_t pose) { return pose < data.points.size() ? 0 : 1; };
  const bool unstated[2] = {w.points, w.touches};
  // In mm: the points' σ, the touches' σ (of the rows that state none).
  std::array<double, 2> sigma = {problem_options_.default_sigma_mm,
                                 problem_options_.default_seat_touch_sigma_mm > 0.0
                                     ? problem_options_.default_seat_touch_sigma_mm
                                     : problem_options_.default_sigma_mm};
  std::array<double, 2> previous = sigma;  // before the last solve
  for (int it = 0; it < kMaxKindSigmaIterations; ++it) {
    // Without a loss the leverages take J from the analysis at these
    // values, which the calibration needs there anyway.
    if (problem_->loss_type() == LossType::kNone && !ReanalyzeIfMoved(error)) return false;
    const std::vector<double> norms = StudentizedNorms(Residuals());
    std::vector<double> of_kind[2];
    for (size_t k = 0; k < norms.size(); ++k) of_kind[kind(k)].push_back(norms[k]);
    std::vector<double> pooled;
    for (int c = 0; c < 2; ++c) {
      if (unstated[c]) pooled.insert(pooled.end(), of_kind[c].begin(), of_kind[c].end());
    }
    std::array<double, 2> updated = sigma;
    bool settled = true, cycled = it > 0;
    for (int c = 0; c < 2; ++c) {
      if (!unstated[c]) continue;
      const double spread = InlierSigma(w.apart ? of_kind[c] : pooled);
      // Noise-free data: the floor.
      updated[c] = std::clamp(sigma[c] * spread, kMinSigmaMm, kMaxSigmaMm);
      settled &= std::abs(updated[c] - sigma[c]) <= kKindSigmaSettled * sigma[c];
      cycled &= std::abs(updated[c] - previous[c]) <= kKindSigmaSettled * previous[c];
    }
    if (settled || cycled) break;
    previous = sigma;
    const LossType loss = problem_->loss_type();
    if (loss != LossType::kNone && options_.loss_scale_mm <= 0.0) {
      // The automatic scale follows the whitened residuals' spread.
      std::vector<double> reweighed = norms;
      for (size_t k = 0; k < norms.size(); ++k) reweighed[k] *= sigma[kind(k)] / updated[kind(k)];
      loss_scale_in_sigmas_ *= RobustSigma(reweighed) / RobustSigma(norms);
      result_.robust.loss_scale_mm = loss_scale_in_sigmas_ * problem_->MeanSigmaMm();
    }
    sigma = updated;
    problem_options_.default_sigma_mm = sigma[0];
    problem_options_.default_seat_touch_sigma_mm = sigma[1];
    Rebuild(data);
    if (loss != LossType::kNone) SetTheLoss(loss);
    if (!SolveOnce(DescribeSigmaByKind(w.points ? sigma[0] : 0.0, w.touches ? sigma[1] : 0.0),
                   error)) {
      return false;
    }
  }
  result_.fit.sigma_points_mm = w.points ? sigma[0] : 0.0;
  result_.fit.sigma_seat_touches_mm = w.touches ? sigma[1] : 0.0;
  return true;
}

// Weights that put the two kinds on one scale although one scatters more
// lean on the noisier and mix the two in σ̂: the engineer gives each row
// its σ.
void Calibration::WarnKindsScatterApart() {
  const double points = result_.robust.robust_sigma_points_mm;
  const double seats = result_.robust.robust_sigma_seat_touches_mm;
  if (points <= 0.0 || seats <= 0.0) return;
  // Each for the σ it is given: in units of its kind's mean σ.
  const size_t num_points = active_->points.size();
  const double ratio =
      (seats / problem_->MeanSigmaMm(num_points)) / (points / problem_->MeanSigmaMm(0, num_points));
  if (std::max(ratio, 1.0 / ratio) <= kKindSigmaRatioWarned) return;
  result_.warnings.push_back(
      std::string(ratio > 1.0 ? "the seat touches scatter " : "the reference points scatter ") +
      io::FormatPrintf("%.1f", std::max(ratio, 1.0 / ratio)) + " times as much as the " +
      (ratio > 1.0 ? "reference points" : "seat touches") + " for the σ they are given (robust σ " +
      io::FormatPrintf("%.4g", seats) + " mm of the seat touches, " +
      io::FormatPrintf("%.4g", points) +
      " mm of the points): those σ weigh them wrongly, and σ̂ and the covariance mix the two; "
      "give each row its σ (column sigma or sx,sy,sz)" +
      (options_.noise_mm > 0.0   ? ", or leave out --noise_mm and each kind is weighed by its own"
       : !options_.sigma_by_kind ? ", or leave out --nosigma_by_kind and each kind is weighed by "
                                   "its own"
                                 : "") +
      ". The outlier list judges each kind by its own");
}

std::vector<OutlierReport> Calibration::FindOutliers(const Observations& data,
                                                     const Eigen::VectorXd& residuals,
                                                     const std::vector<double>& norms) const {
  std::vector<OutlierReport> found;
  const std::array<double, 2> kind_sigma = RobustSigmaByKind(data, norms);
  const std::vector<Eigen::Vector3d> errors = problem_->PoseErrors(residuals);
  for (size_t k = 0; k < norms.size(); ++k) {
    const double sigma = kind_sigma[k < data.points.size() ? 0 : 1];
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
  const std::vector<double> start = problem_->Values();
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
  // The automatic scale is a multiple of the whitened residuals' robust σ,
  // alike for every pose in units of its own σ: a pose judged by its σ, as
  // the outlier list judges it.
  auto solve_with = [&](LossType loss, double scale_in_sigmas) {
    loss_scale_in_sigmas_ = scale_in_sigmas;
    SetTheLoss(loss);
    robust.loss_scale_mm =
        options_.loss_scale_mm > 0.0 ? options_.loss_scale_mm : scale_in_sigmas * mean_sigma;
    return SolveOnce(std::string(LossTypeName(loss)) + " loss, scale " +
                         io::FormatPrintf("%.4g", robust.loss_scale_mm) + " mm",
                     error);
  };
  std::vector<double> norms;  // studentised, at the current values (when not empty)
  if (options_.loss != LossType::kNone && options_.loss_scale_mm > 0.0) {
    robust.scale_iterations = 1;
    if (!solve_with(options_.loss, 0.0)) return false;
  } else if (options_.loss != LossType::kNone) {
    norms = StudentizedNorms(Residuals());
    double sigma = RobustSigma(norms);
    for (int it = 0; it < options_.max_scale_iterations; ++it) {
      robust.scale_iterations = it + 1;
      if (!solve_with(iterated, factor(iterated) * sigma)) return false;
      norms = StudentizedNorms(Residuals());
      const double updated = RobustSigma(norms);
      const bool settled = std::abs(updated - sigma) <= 0.01 * sigma;
      sigma = updated;
      if (settled) break;
    }
    if (iterated != options_.loss) {
      if (!solve_with(options_.loss, factor(options_.loss) * sigma)) return false;
      norms.clear();  // of Huber's solution
    }
  }
  final_residuals_ = Residuals();
  if (norms.empty()) norms = StudentizedNorms(final_residuals_);
  SetRobustSigmas(data_, norms);
  robust.outliers = FindOutliers(data_, final_residuals_, norms);
  robust.num_poses_judged = data_.num_poses();
  robust.outliers_expected_by_chance =
      data_.num_poses() * ChiSquareUpperTail(options_.outlier_sigma * options_.outlier_sigma, 3.0);
  if (options_.reject_outliers && !robust.outliers.empty()) {
    if (!RejectOutliers(error)) return false;
  }
  // The kinds' σ came from the least-squares fit of every pose, which gross
  // errors pull; the loss, or the rejection, leaves them out.
  if (kind_weights_.on && (options_.loss != LossType::kNone || robust.num_rejected > 0)) {
    if (!ReweighKinds(error)) return false;
    ListOutliersAgain();
  }
  kept_jacobian_ = {};  // the leverages above were its last use
  // The loss, or the rejection, moved the estimates: the identifiability
  // (rank, singular values, the couplings' coefficients) is reported where
  // they are, not at the least-squares solution of all the poses.
  if (problem_->Values() != start && !AnalyzeGeneric(&final_generic_, error)) return false;
  if (problem_->Values() != solution_values_) {
    if (!AnalyzeCurrent(&final_data_, error, &solution_factor_)) return false;
    solution_values_ = problem_->Values();
  }
  Mark("robust loss and outliers");
  MarkOutliers();
  return true;
}

// is_outlier_ from the list (none when they were rejected: they are gone).
void Calibration::MarkOutliers() {
  is_outlier_.assign(active_->num_poses(), false);
  if (options_.reject_outliers) return;
  for (const OutlierReport& o : result_.robust.outliers) is_outlier_[o.index] = true;
}

// After a freed calibration was kept on the robust fit (RetryReleaseRobustly)
// the listed outliers and the robust σ are those of the freed solution.
void Calibration::ListOutliersAgain() {
  final_residuals_ = Residuals();
  const std::vector<double> norms = StudentizedNorms(final_residuals_);
  SetRobustSigmas(*active_, norms);
  if (options_.reject_outliers) return;  // the rejected poses stay the list
  result_.robust.outliers = FindOutliers(*active_, final_residuals_, norms);
  MarkOutliers();
}

// The listed poses that stay in the fit, and two kinds that scatter apart.
void Calibration::WarnOutliers() {
  const RobustReport& robust = result_.robust;
  if (robust.num_rejected == 0 && !robust.outliers.empty()) {
    std::string list;
    for (size_t i = 0; i < robust.outliers.size() && i < 10; ++i) {
      const OutlierReport& o = robust.outliers[i];
      list += (i ? ", " : "") + std::string("line ") + std::to_string(o.source.line) +
              (o.id.empty() ? "" : " (" + o.id + ")");
    }
    if (robust.outliers.size() > 10) list += ", …";
    result_.warnings.push_back(
        Plural(robust.outliers.size(), "outlier pose") + " (normalised residual > " +
        io::FormatPrintf("%g", options_.outlier_sigma) + "; " + ExpectedByChance(robust) +
        "): " + list +
        (ListedByChanceAlone(robust)
             ? "; as many as chance lists, none far beyond: no sign of a gross error"
         : options_.loss == LossType::kNone ? "; consider --loss=cauchy or --reject_outliers"
                                            : ""));
  }
  WarnKindsScatterApart();
}

// A seat is three unknowns that only its touches determine: rejecting every
// touch of one would leave them (and its lengths) with nothing, so the run
// stops and says which seat, rather than calibrate without it unasked.
bool Calibration::EverySeatKeepsATouch(const std::vector<bool>& drop, std::string* error) const {
  const size_t num_points = kept_data_.points.size();
  std::map<std::string, std::vector<int>> dropped_lines;  // per seat that keeps none
  for (const std::string& seat : TouchedSeats(kept_data_.seat_touches)) dropped_lines[seat];
  for (size_t k = num_points; k < drop.size(); ++k) {
    const SeatTouch& touch = kept_data_.seat_touches[k - num_points];
    auto it = dropped_lines.find(touch.seat);
    if (it == dropped_lines.end()) continue;
    if (drop[k]) {
      it->second.push_back(touch.source.line);
    } else {
      dropped_lines.erase(it);
    }
  }
  if (dropped_lines.empty()) return true;
  const auto& [seat, lines] = *dropped_lines.begin();
  std::string where;
  for (size_t i = 0; i < lines.size() && i < 10; ++i) {
    where += (i ? ", " : "") + std::to_string(lines[i]);
  }
  if (lines.size() > 10) where += ", …";
  return Fail(error, "every touch of seat \"" + seat + "\" is an outlier (" +
                         (lines.size() == 1 ? "line " : "lines ") + where +
                         "): rejected, they would leave its position undetermined; touch it "
                         "again, or remove its rows and the lengths that name it (without "
                         "--reject_outliers the calibration lists them and keeps them)");
}

// Without a robust loss the fit is pulled towards the gross errors and their
// neighbours look bad too, so each round drops only the worst poses — those
// above half the largest normalised residual — and solves again: the rounds
// grow with the logarithm of the largest error, not with the number of
// outliers. With a loss the list is reliable and goes at once.
bool Calibration::RejectOutliers(std::string* error) {
  RobustReport& robust = result_.robust;
  std::vector<int> original(data_.num_poses());
  for (size_t k = 0; k < original.size(); ++k) original[k] = static_cast<int>(k);
  kept_data_ = data_;
  std::vector<OutlierReport> rejected;
  std::vector<OutlierReport> current = robust.outliers;
  std::vector<double> norms;  // studentised, at the current values (when not empty)
  const int max_rounds = data_.num_poses() / 4;
  // Under --noauto_mask the free set may be dependent from the start: only
  // what the rejection itself leaves undetermined stops it.
  const std::vector<int> free_now = Minus(order_, held_);
  const size_t dependent_before =
      WithoutPrior(Minus(free_now, SelectIndependent(final_data_, free_now))).size();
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
    if (!EverySeatKeepsATouch(drop, error)) return false;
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
    if (options_.loss != LossType::kNone) SetTheLoss(options_.loss);
    IdentifiabilityAnalysis after;
    if (!AnalyzeCurrent(&after, error)) return false;
    if (WithoutPrior(Minus(free_now, SelectIndependent(after, free_now))).size() >
        dependent_before) {
      return Fail(error, "after rejecting " + Plural(rejected.size(), "outlier") +
                             " the remaining poses no longer determine the free "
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
  SetRobustSigmas(kept_data_, norms);
  result_.warnings.push_back("rejected " + Plural(robust.num_rejected, "outlier pose") +
                             " (normalised residual > " +
                             io::FormatPrintf("%g", options_.outlier_sigma) + ") and solved again");
  return true;
}

}  // namespace armcal::internal
