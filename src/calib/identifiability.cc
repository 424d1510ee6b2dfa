#include "armcal/calib/identifiability.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>

namespace armcal {
namespace {

const char* UnitName(ParameterUnit unit) { return unit == ParameterUnit::kRadian ? "rad" : "mm"; }

std::string RatioUnit(ParameterUnit numerator, ParameterUnit denominator) {
  if (numerator == denominator) return "";
  return std::string(UnitName(numerator)) + "/" + UnitName(denominator);
}

// Householder reduction of `b` (rows ≥ cols) to upper bidiagonal form:
// diagonal d, superdiagonal e with e[i] = B(i−1, i) and e[0] = 0.
void Bidiagonalize(Eigen::MatrixXd& b, Eigen::VectorXd* d, Eigen::VectorXd* e) {
  const Eigen::Index rows = b.rows(), cols = b.cols();
  Eigen::VectorXd work(std::max(rows, cols));
  d->resize(cols);
  *e = Eigen::VectorXd::Zero(cols);
  for (Eigen::Index k = 0; k < cols; ++k) {
    double tau = 0.0, beta = 0.0;
    auto column = b.col(k).tail(rows - k);
    column.makeHouseholderInPlace(tau, beta);
    (*d)[k] = beta;
    if (k + 1 == cols) break;
    b.bottomRightCorner(rows - k, cols - k - 1)
        .applyHouseholderOnTheLeft(column.tail(rows - k - 1), tau, work.data());
    auto row = b.row(k).tail(cols - k - 1);
    row.makeHouseholderInPlace(tau, beta);
    (*e)[k + 1] = beta;
    b.bottomRightCorner(rows - k - 1, cols - k - 1)
        .applyHouseholderOnTheRight(row.tail(cols - k - 2).transpose(), tau, work.data());
  }
}

// Golub–Kahan–Reinsch: implicit-shift QR sweeps on the bidiagonal (w, e),
// splitting at negligible elements and chasing out a zero diagonal entry,
// singular values only (the EISPACK SVD's diagonalisation without its
// vectors). Negligible means ≤ ε·‖B‖, so every value has an absolute error
// of a few ε·σ_1. False when a value needs more than 75 sweeps.
bool BidiagonalSingularValues(Eigen::VectorXd& w, Eigen::VectorXd& e) {
  const int n = static_cast<int>(w.size());
  double norm = 0.0;
  for (int i = 0; i < n; ++i) norm = std::max(norm, std::abs(w[i]) + std::abs(e[i]));
  const double negligible = std::numeric_limits<double>::epsilon() * norm;
  // Plain sqrt: the values are column-scaled (no overflow) and tiny ones
  // square to ~1e-34, far above underflow; hypot would triple the cost.
  auto length = [](double a, double b) { return std::sqrt(a * a + b * b); };
  for (int k = n - 1; k >= 0; --k) {
    for (int sweep = 0;; ++sweep) {
      if (sweep == 75) return false;
      // The unreduced block [l, k]; `cancel` when w[l − 1] is negligible.
      int l = k;
      bool cancel = false;
      for (; l > 0; --l) {
        if (std::abs(e[l]) <= negligible) break;
        if (std::abs(w[l - 1]) <= negligible) {
          cancel = true;
          break;
        }
      }
      if (cancel) {  // rotate e[l] away against the rows below
        double c = 0.0, s = 1.0;
        for (int i = l; i <= k; ++i) {
          const double f = s * e[i];
          e[i] *= c;
          if (std::abs(f) <= negligible) break;
          const double g = w[i], h = length(f, g);
          w[i] = h;
          c = g / h;
          s = -f / h;
        }
      }
      double z = w[k];
      if (l == k) {  // converged
        w[k] = std::abs(z);
        break;
      }
      // Shift: the eigenvalue of the trailing 2×2 of BᵀB nearer its end.
      double x = w[l], y = w[k - 1], g = e[k - 1], h = e[k];
      double f = ((y - z) * (y + z) + (g - h) * (g + h)) / (2.0 * h * y);
      g = length(f, 1.0);
      f = ((x - z) * (x + z) + h * ((y / (f + std::copysign(g, f))) - h)) / x;
      double c = 1.0, s = 1.0;
      for (int j = l; j < k; ++j) {  // chase the bulge down the block
        const int i = j + 1;
        g = e[i];
        y = w[i];
        h = s * g;
        g = c * g;
        z = length(f, h);
        e[j] = z;
        c = f / z;
        s = h / z;
        f = x * c + g * s;
        g = g * c - x * s;
        h = y * s;
        y *= c;
        z = length(f, h);
        w[j] = z;
        if (z != 0.0) {
          c = f / z;
          s = h / z;
        }
        f = c * g + s * y;
        x = c * y - s * g;
      }
      e[l] = 0.0;
      e[k] = f;
      w[k] = x;
    }
  }
  return true;
}

}  // namespace

Eigen::VectorXd SingularValues(const Eigen::MatrixXd& matrix) {
  Eigen::MatrixXd b = matrix.rows() >= matrix.cols() ? matrix : matrix.transpose();
  if (b.cols() == 0) return Eigen::VectorXd();
  Eigen::VectorXd d, e;
  Bidiagonalize(b, &d, &e);
  if (!d.allFinite() || !e.allFinite() || !BidiagonalSingularValues(d, e)) {
    return Eigen::JacobiSVD<Eigen::MatrixXd>(matrix).singularValues();
  }
  std::sort(d.data(), d.data() + d.size(), std::greater<double>());
  return d;
}

bool IdentifiabilityOptions::IsValid(std::string* why) const {
  if (!(rank_threshold > 0.0 && rank_threshold < 1.0)) {
    if (why) *why = "rank_threshold must be in (0, 1)";
    return false;
  }
  if (!(partner_threshold > 0.0 && partner_threshold < 1.0)) {
    if (why) *why = "partner_threshold must be in (0, 1)";
    return false;
  }
  return true;
}

namespace {

// Column-scales `matrix` (J or its R factor: the same column norms) and
// factors it; the rest of the analysis works on the p×p R of Js.
IdentifiabilityAnalysis Analyze(const Eigen::MatrixXd& matrix, int num_residuals,
                                const std::vector<std::string>& names,
                                const std::vector<ParameterUnit>& units,
                                const IdentifiabilityOptions& options) {
  IdentifiabilityAnalysis a;
  const int p = static_cast<int>(matrix.cols());
  a.num_parameters = p;
  a.num_residuals = num_residuals;
  a.threshold = options.rank_threshold;
  a.names = names;
  a.units = units;
  a.column_norms = matrix.colwise().norm().transpose();
  Eigen::MatrixXd scaled = matrix;
  for (int j = 0; j < p; ++j) {
    // An all-zero column stays zero (its parameter is not excited at all).
    if (a.column_norms[j] > 0.0)
      scaled.col(j) /= a.column_norms[j];
    else
      a.column_norms[j] = 1.0;
  }
  if (scaled.rows() == p && scaled.isUpperTriangular(0.0)) {
    a.r = std::move(scaled);  // an R factor already: column scaling keeps it one
  } else if (scaled.rows() >= p) {
    Eigen::HouseholderQR<Eigen::MatrixXd> qr(scaled);
    a.r = qr.matrixQR().topRows(p).triangularView<Eigen::Upper>();
  } else {
    // Fewer rows than columns: R is the matrix itself padded with zero rows.
    a.r = Eigen::MatrixXd::Zero(p, p);
    a.r.topRows(scaled.rows()) = scaled;
  }
  const Eigen::VectorXd s = SingularValues(a.r);
  a.singular_values.assign(s.data(), s.data() + s.size());
  const double smax = p > 0 ? s[0] : 0.0;
  a.rank = 0;
  for (int i = 0; i < p; ++i) {
    if (s[i] > options.rank_threshold * smax) ++a.rank;
  }
  a.condition_number = a.rank > 0 ? smax / s[a.rank - 1] : INFINITY;
  return a;
}

}  // namespace

IdentifiabilityAnalysis AnalyzeJacobian(const Eigen::MatrixXd& jacobian,
                                        const std::vector<std::string>& names,
                                        const std::vector<ParameterUnit>& units,
                                        const IdentifiabilityOptions& options) {
  return Analyze(jacobian, static_cast<int>(jacobian.rows()), names, units, options);
}

IdentifiabilityAnalysis AnalyzeFactor(const JacobianFactor& factor,
                                      const std::vector<std::string>& names,
                                      const std::vector<ParameterUnit>& units,
                                      const IdentifiabilityOptions& options) {
  return Analyze(factor.r, factor.num_rows, names, units, options);
}

namespace {

// The columns `subset` of the analysis's R factor.
Eigen::MatrixXd SubsetColumns(const IdentifiabilityAnalysis& analysis,
                              const std::vector<int>& subset) {
  Eigen::MatrixXd columns(analysis.r.rows(), subset.size());
  for (size_t k = 0; k < subset.size(); ++k) columns.col(k) = analysis.r.col(subset[k]);
  return columns;
}

// σ_min of `columns` / smax to a few ε·σ_1 for any σ_min. σ_min of the
// columns is σ_min of their k×k triangular factor T (a backward-stable QR:
// error ~ε·σ_1, far below any threshold), found by inverse iteration:
// 1/‖T⁻ᵀx‖ bounds σ_min from above and converges fast when σ_min is well
// below the next singular value — the rank decisions this path serves. A
// slow case takes the Jacobi SVD.
double AccurateRelativeMin(const Eigen::MatrixXd& columns, double smax) {
  const int k = static_cast<int>(columns.cols());
  Eigen::HouseholderQR<Eigen::MatrixXd> qr(columns);
  const Eigen::MatrixXd t = qr.matrixQR().topRows(std::min<int>(k, columns.rows()));
  if (t.rows() < k) return 0.0;
  for (int i = 0; i < k; ++i) {
    if (t(i, i) == 0.0) return 0.0;  // exactly singular
  }
  const auto upper = t.triangularView<Eigen::Upper>();
  Eigen::VectorXd x = Eigen::VectorXd::Constant(k, 1.0 / std::sqrt(static_cast<double>(k)));
  double previous = INFINITY;
  for (int iteration = 0; iteration < 60; ++iteration) {
    const Eigen::VectorXd y = upper.transpose().solve(x);  // T⁻ᵀx
    const double estimate = 1.0 / y.norm();                // ≥ σ_min
    if (!std::isfinite(estimate)) break;
    if (std::abs(previous - estimate) <= 1e-12 * estimate) return estimate / smax;
    previous = estimate;
    x = upper.solve(y);  // (TᵀT)⁻¹x
    const double norm = x.norm();
    if (!(norm > 0.0) || !std::isfinite(norm)) break;
    x /= norm;
  }
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(columns);
  return svd.singularValues()[k - 1] / smax;
}

// Below this σ_min/σ_1 the Gram matrix CᵀC (error ~ε·σ_1²) no longer gives
// σ_min to 1e-4 relative, and the accurate route is taken.
constexpr double kGramLimit = 1e-6;

// σ_min/σ_1 of `subset` > analysis.threshold, the question the greedy
// choice asks many times: a Cholesky factorisation of CᵀC − (cσ_1)²I with
// c = max(threshold, kGramLimit) succeeds exactly when every eigenvalue of
// CᵀC exceeds (cσ_1)² (to its ~ε·σ_1² rounding), a third of the work of the
// eigenvalues. When it fails, the answer is what RelativeMinSingularValue
// would give: below kGramLimit, the accurate route; above, the eigenvalues.
bool IsIndependent(const IdentifiabilityAnalysis& analysis, const std::vector<int>& subset) {
  const double smax = analysis.singular_values.empty() ? 0.0 : analysis.singular_values[0];
  if (subset.empty() || !(smax > 0.0)) return false;
  const Eigen::MatrixXd columns = SubsetColumns(analysis, subset);
  Eigen::MatrixXd shifted = columns.transpose() * columns;
  if (shifted.allFinite()) {
    const double screen = std::max(analysis.threshold, kGramLimit) * smax;
    shifted.diagonal().array() -= screen * screen;
    if (Eigen::LLT<Eigen::MatrixXd>(shifted).info() == Eigen::Success) return true;
    if (analysis.threshold < kGramLimit) {
      return AccurateRelativeMin(columns, smax) > analysis.threshold;
    }
  }
  return RelativeMinSingularValue(analysis, subset) > analysis.threshold;
}

}  // namespace

double RelativeMinSingularValue(const IdentifiabilityAnalysis& analysis,
                                const std::vector<int>& subset) {
  if (subset.empty() || analysis.singular_values.empty()) return 0.0;
  const double smax = analysis.singular_values[0];
  if (!(smax > 0.0)) return 0.0;
  const Eigen::MatrixXd columns = SubsetColumns(analysis, subset);
  // Fast path: the smallest eigenvalue of the k×k Gram matrix has an error
  // of about ε·σ_1², so σ_min from it is exact to ~1e-4 relative or better
  // once σ_min/σ_1 > kGramLimit, far above any rank threshold. Smaller ones
  // (the rank decisions themselves) take the accurate route.
  const Eigen::MatrixXd gram = columns.transpose() * columns;
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(gram, Eigen::EigenvaluesOnly);
  if (eigen.info() == Eigen::Success) {
    const double ratio = std::sqrt(std::max(0.0, eigen.eigenvalues()[0])) / smax;
    if (ratio > kGramLimit) return ratio;
  }
  return AccurateRelativeMin(columns, smax);
}

std::vector<int> SelectIndependent(const IdentifiabilityAnalysis& analysis,
                                   const std::vector<int>& order) {
  // The greedy rule (a column joins while the set's smallest singular value
  // stays above τ·σ_1) without one SVD per column: adding columns never
  // raises the smallest singular value, so the first column that would fail
  // is found by bisection over prefixes of the remaining order. Typical
  // cost: one SVD when everything is independent, a few per held column.
  std::vector<int> selected;
  auto independent = [&](size_t begin, size_t end) {
    std::vector<int> trial = selected;
    trial.insert(trial.end(), order.begin() + begin, order.begin() + end);
    return trial.empty() || IsIndependent(analysis, trial);
  };
  size_t next = 0;
  while (next < order.size()) {
    if (independent(next, order.size())) {
      selected.insert(selected.end(), order.begin() + next, order.end());
      break;
    }
    // Smallest end in (next, size] whose prefix fails: order[end − 1] is
    // the first column the greedy rule leaves out.
    size_t good = next, bad = order.size();
    while (bad - good > 1) {
      const size_t mid = good + (bad - good) / 2;
      if (independent(next, mid))
        good = mid;
      else
        bad = mid;
    }
    selected.insert(selected.end(), order.begin() + next, order.begin() + good);
    next = bad;
  }
  return selected;
}

Coupling DescribeCoupling(const IdentifiabilityAnalysis& analysis, int held,
                          const std::vector<int>& independent,
                          const IdentifiabilityOptions& options) {
  Coupling coupling;
  coupling.held = analysis.names[held];
  Eigen::VectorXd beta;
  if (!independent.empty()) {
    Eigen::MatrixXd rs(analysis.r.rows(), independent.size());
    for (size_t k = 0; k < independent.size(); ++k) {
      rs.col(k) = analysis.r.col(independent[k]);
    }
    beta = rs.colPivHouseholderQr().solve(analysis.r.col(held));
  }
  const double largest = beta.size() ? beta.cwiseAbs().maxCoeff() : 0.0;
  std::string relation;
  for (int k = 0; k < beta.size(); ++k) {
    if (!(std::abs(beta[k]) >= options.partner_threshold * largest) || largest == 0.0) {
      continue;
    }
    const int j = independent[k];
    // Δx_j per unit Δx_h in internal units (see the header).
    const double c = -beta[k] * analysis.column_norms[held] / analysis.column_norms[j];
    const std::string unit = RatioUnit(analysis.units[j], analysis.units[held]);
    coupling.partners.push_back(analysis.names[j]);
    coupling.coefficients.push_back(c);
    coupling.units.push_back(unit);
    char text[256];
    std::snprintf(text, sizeof(text), "Δ%s = %.6g%s%s · Δ%s", analysis.names[j].c_str(), c,
                  unit.empty() ? "" : " ", unit.c_str(), coupling.held.c_str());
    relation += (relation.empty() ? "" : "; ") + std::string(text);
  }
  if (relation.empty()) {
    relation = "Δ" + coupling.held + " does not change any residual";
  }
  coupling.relation = relation;
  return coupling;
}

}  // namespace armcal
