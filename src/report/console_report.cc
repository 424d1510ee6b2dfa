#include <cmath>
#include <cstdio>
#include <sstream>

#include "armcal/io/number_format.h"
#include "armcal/report/report.h"
#include "report/chance_of_ratio.h"
#include "report/require_complete.h"

namespace armcal::report {
namespace {

std::string F(const char* fmt, double v) {
  if (!std::isfinite(v)) return "-";
  return io::FormatForDisplay(fmt, v);
}

const ParameterEstimate* FindParameter(const CalibrationResult& r, const std::string& name) {
  for (const ParameterEstimate& p : r.parameters) {
    if (p.name == name) return &p;
  }
  return nullptr;
}

// "61.942" or "15*" for a held value.
std::string Cell(const CalibrationResult& r, const std::string& name) {
  const ParameterEstimate* p = FindParameter(r, name);
  if (!p) return "-";
  return F("%.4f", p->estimate) + (p->status == ParameterStatus::kEstimated ? " " : "*");
}

// A free parameter's 1σ ("0.0031"), "held" for a held one, "-" without a
// covariance.
std::string SigmaCell(const CalibrationResult& r, const std::string& name) {
  const ParameterEstimate* p = FindParameter(r, name);
  if (!p) return "-";
  if (p->status != ParameterStatus::kEstimated) return "held";
  return p->stddev ? F("%.3g", *p->stddev) : "-";
}

// One row per joint in the seed Table 3 layout (a, d, Δθ, α[, β]), each
// cell from `cell`.
void JointTable(std::ostream& out, const CalibrationResult& r, bool beta,
                std::string (*cell)(const CalibrationResult&, const std::string&)) {
  out << "   i      a_i [mm]       d_i [mm]    Δθ_i [deg]     α_i [deg]"
      << (beta ? "     β_i [deg]" : "") << "\n";
  for (int j = 1; j <= r.model.num_joints(); ++j) {
    const std::string s = std::to_string(j);
    char line[200];
    std::snprintf(line, sizeof(line), "  %2d  %12s  %13s  %12s  %12s", j, cell(r, "a" + s).c_str(),
                  cell(r, "d" + s).c_str(), cell(r, "theta" + s).c_str(),
                  cell(r, "alpha" + s).c_str());
    out << line;
    if (beta) {
      std::snprintf(line, sizeof(line), "  %12s", cell(r, "beta" + s).c_str());
      out << line;
    }
    out << "\n";
  }
  out << "  l = " << cell(r, "l") << " mm\n";
  for (const char* xy : {"probe_x", "probe_y"}) {
    if (FindParameter(r, xy)) out << "  " << xy << " = " << cell(r, xy) << " mm\n";
  }
}

void ErrorTable(std::ostream& out, const char* title, const ErrorStatistics& s) {
  out << title << " (" << s.count << " poses; model − reference, mm)\n";
  out << "  dir        max        SD       ave        AA\n";
  const char* axis[3] = {"x", "y", "z"};
  for (int k = 0; k < 3; ++k) {
    const AxisStatistics& a = s.axis[k];
    out << "  " << axis[k] << "   " << F("%9.4f", a.max) << " " << F("%9.4f", a.sd) << " "
        << F("%9.4f", a.mean) << " " << F("%9.4f", a.mean_abs) << "\n";
  }
  out << "  3-D: RMS " << F("%.4f", s.rms_3d) << ", max " << F("%.4f", s.max_3d)
      << ", 95th percentile " << F("%.4f", s.p95_3d) << "\n";
}

// "title: statistic X mm observed, Y mm predicted (ratio; p; σ from)", the
// statistic `scale` times the check's RMS (2 for SPAT's 2·RMS).
void PredictionLine(std::ostream& out, const std::string& title, const char* statistic,
                    double scale, const PredictionCheck& check, const std::string& sigma_from) {
  out << title << ": " << statistic << " " << F("%.4f", scale * check.observed_rms_mm)
      << " mm observed, " << F("%.4f", scale * check.predicted_rms_mm) << " mm predicted ("
      << F("%.2f", check.ratio) << "×";
  out << internal::ChanceOfRatio(check) << "; measurement σ from " << sigma_from << ")\n";
}

void PredictionLine(std::ostream& out, const CalibrationReport& report) {
  const PredictionCheck& check = *report.evaluation.validation_prediction;
  PredictionLine(out,
                 std::string("Validation against prediction") +
                     (check.aligned ? " (after the alignment)" : ""),
                 "3-D RMS", 1.0, check, report.evaluation.measurement_sigma_from);
}

void LengthsLine(std::ostream& out, const std::string& title, const LengthSummary& before,
                 const LengthSummary& after) {
  out << title << " (measured − model, mm): max |e| " << F("%.4f", before.max_abs_mm) << " -> "
      << F("%.4f", after.max_abs_mm) << ", RMS " << F("%.4f", before.rms_mm) << " -> "
      << F("%.4f", after.rms_mm) << "\n";
}

void SpatTable(std::ostream& out, const std::string& title, const std::vector<SeatSpat>& before,
               const std::vector<SeatSpat>& after) {
  out << title
      << " (deviation from each seat's mean point, mm): seat, touches, max before -> after, "
         "2·RMS before -> after\n";
  for (size_t i = 0; i < after.size(); ++i) {
    out << "  " << after[i].seat << "  " << after[i].touches << "  " << F("%.4f", before[i].max_mm)
        << " -> " << F("%.4f", after[i].max_mm) << "  " << F("%.4f", before[i].two_rms_mm) << " -> "
        << F("%.4f", after[i].two_rms_mm) << "\n";
  }
}

// The parameters (seed Table 3) and their standard deviations.
void ParameterTables(std::ostream& out, const CalibrationReport& report) {
  const CalibrationResult& r = *report.result;
  const bool beta = r.model.HasBeta();
  out << "Identified structural parameters of " << report.nominal->name << " (convention "
      << DhConventionName(r.model.convention)
      << (r.model.convention == DhConvention::kModified ? ", row i: α_{i-1}, a_{i-1}, θ_i, d_i"
                                                        : ", seed Table 3 layout")
      << "; * = held)\n";
  JointTable(out, r, beta, Cell);
  if (r.covariance.ok) {
    out << "Standard deviations (1σ, from the covariance" << (r.prior ? " with the priors" : "")
        << "; report.json has the 95 % intervals and correlations)\n";
    JointTable(out, r, beta, SigmaCell);
  }
}

// The rank and couplings, the priors' share, the instrument frame and the fit.
void IdentificationLines(std::ostream& out, const CalibrationResult& r) {
  const IdentifiabilityReport& id = r.identifiability;
  out << "Identifiability: " << DescribeRank(id) << ", " << id.num_free
      << " free; condition number of the free set " << F("%.3g", id.free_condition_number) << "\n";
  for (const CouplingReport& c : id.couplings) {
    out << "  " << HoldReasonName(c.kind) << ": " << ReadableRelation(c.coupling)
        << "  (held: " << c.coupling.held << ")\n";
  }
  if (!id.weakly_determined.empty()) {
    std::string names;
    for (const std::string& n : id.weakly_determined) names += (names.empty() ? "" : ", ") + n;
    out << "  weakly determined (see the warnings): " << names << "\n";
  }
  if (r.prior) {
    std::string dominated;
    for (const ParameterEstimate& p : r.parameters) {
      if (p.data_fraction && *p.data_fraction < 0.5) {
        dominated += (dominated.empty() ? "" : ", ") + p.name + " (data " +
                     F("%.0f", 100.0 * *p.data_fraction) + " %)";
      }
    }
    out << "Prior (maximum a posteriori): "
        << (dominated.empty() ? "the data decide every parameter more than its prior"
                              : "set mostly by their priors: " + dominated)
        << "\n";
  }
  if (r.base_frame) {
    out << "Instrument frame: x_instrument = R·p_base + T, " << DescribeBaseFrame(*r.base_frame)
        << "\n";
  }
  out << "Fit: " << r.fit.num_poses << " poses, RMS " << F("%.4f", r.fit.rms_mm)
      << " mm per coordinate, σ̂ " << F("%.4f", r.fit.sigma_mm) << " mm\n";
  if (const std::string by_kind =
          DescribeSigmaByKind(r.fit.sigma_points_mm, r.fit.sigma_seat_touches_mm);
      !by_kind.empty()) {
    out << "Weights: " << by_kind << "\n";
  }
  if (const std::string scatter = DescribeScatterByKind(r.fit); !scatter.empty()) {
    out << "Scatter: " << scatter << "\n";
  }
  if (r.fit.start_tested) {
    out << "Corrections against noise: " << DescribeStartTest(r.fit)
        << (r.fit.start_contradicted ? " (the data contradict the starting model)"
                                     : " (the data do not show the starting model to be wrong)")
        << "\n";
  }
}

// The seed's Tables 2 and 4 (or the identification's), SPAT and lengths,
// each with its prediction check.
void EvaluationTables(std::ostream& out, const CalibrationReport& report) {
  const Evaluation& e = report.evaluation;
  if (e.validation_before && e.validation_after) {
    ErrorTable(out, "Validation before calibration (seed Table 2)", *e.validation_before);
    // Where the aligned table below is the measure, this one says "as given".
    ErrorTable(out,
               e.validation_judged_aligned ? "Validation after calibration, as given (seed "
                                             "Table 4)"
                                           : "Validation after calibration (seed Table 4)",
               *e.validation_after);
    if (e.validation_prediction && !e.validation_prediction->aligned) PredictionLine(out, report);
  } else if (e.identification_before.count > 0) {
    ErrorTable(out, "Identification poses before calibration", e.identification_before);
    ErrorTable(out, "Identification poses after calibration", e.identification_after);
  } else if (e.validation_spat_after.empty()) {
    out << "No reference points and no --validation: the seats' SPAT below shows the "
           "calibration.\n";
  }
  if (e.validation_after_aligned) {
    ErrorTable(out, "Validation after calibration and best-fit alignment",
               *e.validation_after_aligned);
    if (e.validation_prediction && e.validation_prediction->aligned) PredictionLine(out, report);
  }
  if (!e.spat_after.empty()) SpatTable(out, "SPAT", e.spat_before, e.spat_after);
  if (!e.validation_spat_after.empty()) {
    SpatTable(out, "Validation SPAT", e.validation_spat_before, e.validation_spat_after);
    out << "  all " << e.validation_spat_after.size() << " seats: 2·RMS "
        << F("%.4f", PooledTwoRms(e.validation_spat_before)) << " -> "
        << F("%.4f", PooledTwoRms(e.validation_spat_after)) << "\n";
    if (e.validation_spat_prediction) {
      PredictionLine(out, "Validation SPAT against prediction", "2·RMS", 2.0,
                     *e.validation_spat_prediction, e.validation_spat_sigma_from);
    }
  }
  if (e.validation_lengths_after) {
    LengthsLine(out, "Validation lengths", *e.validation_lengths_before,
                *e.validation_lengths_after);
    if (e.validation_lengths_prediction) {
      PredictionLine(out, "Validation lengths against prediction", "RMS", 1.0,
                     *e.validation_lengths_prediction, e.validation_spat_sigma_from);
    }
  }
  if (e.lengths_after) LengthsLine(out, "Lengths", *e.lengths_before, *e.lengths_after);
}

void OutlierLines(std::ostream& out, const RobustReport& robust) {
  if (robust.outliers.empty()) return;
  out << "Outliers (normalised residual, robust σ ";
  if (robust.robust_sigma_points_mm > 0.0) {
    out << F("%.4f", robust.robust_sigma_points_mm) << " mm of the points, "
        << F("%.4f", robust.robust_sigma_seat_touches_mm) << " mm of the seat touches";
  } else {
    out << F("%.4f", robust.robust_sigma_mm) << " mm";
  }
  out << "; clean data would list " << F("%.4g", robust.outliers_expected_by_chance) << " of the "
      << robust.num_poses_judged << " poses by chance):";
  // A file with thousands of gross errors would flood the terminal: the
  // first ones by line, then a count.
  constexpr size_t kListed = 20;
  for (size_t k = 0; k < robust.outliers.size() && k < kListed; ++k) {
    const OutlierReport& o = robust.outliers[k];
    out << "\n  line " << o.source.line << (o.id.empty() ? "" : " (" + o.id + ")") << ": "
        << F("%.4f", o.residual_mm) << " mm, " << F("%.1f", o.normalized_residual) << " σ"
        << (o.rejected ? ", rejected" : "");
  }
  if (robust.outliers.size() > kListed) {
    out << "\n  … and " << robust.outliers.size() - kListed
        << " more (report.json's outliers and report.html list each)";
  }
  out << "\n";
}

}  // namespace

std::string ConsoleReport(const CalibrationReport& report) {
  internal::RequireComplete(report, "ConsoleReport");
  std::ostringstream out;
  ParameterTables(out, report);
  IdentificationLines(out, *report.result);
  out << "\n";
  EvaluationTables(out, report);
  OutlierLines(out, report.result->robust);
  out << report.result->summary.BriefReport() << "\n";
  for (const std::string& w : AllWarnings(report)) out << "warning: " << w << "\n";
  return out.str();
}

}  // namespace armcal::report
