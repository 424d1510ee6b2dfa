#include "armcal/calib/identifiability.h"

#include <Eigen/QR>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "armcal/io/number_format.h"

namespace armcal {
namespace {

const char* UnitName(ParameterUnit unit) { return unit == ParameterUnit::kRadian ? "rad" : "mm"; }

std::string RatioUnit(ParameterUnit numerator, ParameterUnit denominator) {
  if (numerator == denominator) return "";
  return std::string(UnitName(numerator)) + "/" + UnitName(denominator);
}

// Singular values of `matrix`, descending (Eigen's BDCSVD, values only); NaN
// for a matrix with NaN or Inf, of which BDCSVD returned uninitialised values.
Eigen::VectorXd SingularValues(const Eigen::MatrixXd& matrix) {
  if (matrix.rows() == 0 || matrix.cols() == 0) return Eigen::VectorXd();
  if (!matrix.allFinite()) {
    return Eigen::VectorXd::Constant(std::min(matrix.rows(), matrix.cols()), NAN);
  }
  return Eigen::BDCSVD<Eigen::MatrixXd>(matrix).singularValues();
}

}  // namespace

bool IdentifiabilityOptions::IsValid(std::string* why) const {
  if (!(rank_threshold > 0.0 && rank_threshold < 1.0)) {
    if (why) *why = "rank_threshold must be in (0, 1)" + io::GotValue(rank_threshold);
    return false;
  }
  if (!(partner_threshold > 0.0 && partner_threshold < 1.0)) {
    if (why) *why = "partner_threshold must be in (0, 1)" + io::GotValue(partner_threshold);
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
  const int p = static_cast<int>(matrix.cols());
  // The analysis indexes names and units by column (DescribeCoupling).
  auto require_one_per_column = [p](size_t count, const char* what) {
    if (count != 0 && count != static_cast<size_t>(p)) {
      throw std::invalid_argument(std::string("identifiability analysis: ") +
                                  std::to_string(count) + " " + what + " for " + std::to_string(p) +
                                  " columns");
    }
  };
  require_one_per_column(names.size(), "names");
  require_one_per_column(units.size(), "units");
  IdentifiabilityAnalysis a;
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
  a.condition_number = a.rank > 0 ? smax / s[a.rank - 1] : std::isnan(smax) ? NAN : INFINITY;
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
  for (int column : subset) {
    if (column < 0 || column >= analysis.r.cols()) {
      throw std::invalid_argument("identifiability analysis: column " + std::to_string(column) +
                                  " is beyond its " + std::to_string(analysis.r.cols()));
    }
  }
  Eigen::MatrixXd columns(analysis.r.rows(), subset.size());
  for (size_t k = 0; k < subset.size(); ++k) columns.col(k) = analysis.r.col(subset[k]);
  return columns;
}

}  // namespace

double RelativeMinSingularValue(const IdentifiabilityAnalysis& analysis,
                                const std::vector<int>& subset) {
  if (subset.empty() || analysis.singular_values.empty()) return 0.0;
  const double smax = analysis.singular_values[0];
  if (!(smax > 0.0)) return 0.0;
  const Eigen::VectorXd s = SingularValues(SubsetColumns(analysis, subset));
  return s[s.size() - 1] / smax;
}

std::vector<int> SelectIndependent(const IdentifiabilityAnalysis& analysis,
                                   const std::vector<int>& order) {
  // The greedy rule (a column joins while the set's smallest singular value
  // stays above τ·σ_1) without one SVD per column: adding columns never
  // raises the smallest singular value, so the first column that would fail
  // is found by bisection over prefixes of the remaining order: one SVD when
  // everything is independent, a few per held column.
  std::vector<int> selected;
  auto independent = [&](size_t begin, size_t end) {
    std::vector<int> trial = selected;
    trial.insert(trial.end(), order.begin() + begin, order.begin() + end);
    return trial.empty() || RelativeMinSingularValue(analysis, trial) > analysis.threshold;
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

namespace {

// "Δa6 = -97.864 mm/rad · Δtheta6" for partner k.
std::string CouplingTerm(const Coupling& coupling, size_t k) {
  char text[256];
  std::snprintf(text, sizeof(text), "Δ%s = %.6g%s%s · Δ%s", coupling.partners[k].c_str(),
                coupling.coefficients[k], coupling.units[k].empty() ? "" : " ",
                coupling.units[k].c_str(), coupling.held.c_str());
  return text;
}

}  // namespace

Coupling DescribeCoupling(const IdentifiabilityAnalysis& analysis, int held,
                          const std::vector<int>& independent,
                          const IdentifiabilityOptions& options) {
  const int p = analysis.num_parameters;
  auto in_range = [p](int column) { return column >= 0 && column < p; };
  if (analysis.names.size() != static_cast<size_t>(p) ||
      analysis.units.size() != static_cast<size_t>(p)) {
    throw std::invalid_argument("DescribeCoupling: the analysis has no names or units");
  }
  if (!in_range(held) || !std::all_of(independent.begin(), independent.end(), in_range)) {
    throw std::invalid_argument("DescribeCoupling: a column beyond the analysis's " +
                                std::to_string(p));
  }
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
    relation +=
        (relation.empty() ? "" : "; ") + CouplingTerm(coupling, coupling.partners.size() - 1);
  }
  if (relation.empty()) {
    relation = "Δ" + coupling.held + " does not change any residual";
  }
  coupling.relation = relation;
  return coupling;
}

std::string ReadableRelation(const Coupling& coupling) {
  constexpr size_t kSeatsNamed = 8;
  std::string terms;
  std::vector<std::string> seats;
  for (size_t k = 0; k < coupling.partners.size(); ++k) {
    const std::string& partner = coupling.partners[k];
    // seat_<name>_<axis>: the seat's name may itself hold underscores.
    if (partner.rfind("seat_", 0) == 0 && partner.size() > 7) {
      const std::string seat = partner.substr(5, partner.size() - 7);
      if (std::find(seats.begin(), seats.end(), seat) == seats.end()) seats.push_back(seat);
      continue;
    }
    terms += (terms.empty() ? "" : "; ") + CouplingTerm(coupling, k);
  }
  if (seats.empty()) return coupling.relation;
  std::string names;
  for (size_t k = 0; k < std::min(seats.size(), kSeatsNamed); ++k) {
    names += (k ? ", " : "") + seats[k];
  }
  if (seats.size() > kSeatsNamed) {
    names += " and " + std::to_string(seats.size() - kSeatsNamed) + " more";
  }
  return (terms.empty() ? "" : terms + "; ") + "Δ" + coupling.held +
         (terms.empty() ? " moves " : " also moves ") +
         (seats.size() == 1 ? "the position of seat " : "the positions of seats ") + names +
         " (report.json has each term)";
}

}  // namespace armcal
