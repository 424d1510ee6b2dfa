// report.html: a single offline page (inline CSS and SVG, no scripts, nothing
// fetched). Sections carry ids that tests and users can link to.
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <locale>
#include <ostream>
#include <string>
#include <vector>

#include "armcal/io/number_format.h"
#include "armcal/io/text_table.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/report/report.h"
#include "armcal/version.h"
#include "report/chance_of_ratio.h"
#include "report/require_complete.h"

namespace armcal::report {
namespace {

std::string F(const char* fmt, double v) {
  if (!std::isfinite(v)) return "–";
  return io::FormatForDisplay(fmt, v);
}

// The page is text appended to strings with room reserved up front (fresh
// memory is slow to touch, and a stringstream copies as it grows and again
// in str()); its thousands of numbers (plot coordinates) go through
// std::to_chars, with the same text as the classic locale.
struct PageBuffer : std::streambuf {
  std::string text;
  int_type overflow(int_type c) override {
    if (!traits_type::eq_int_type(c, traits_type::eof()))
      text.push_back(traits_type::to_char_type(c));
    return traits_type::not_eof(c);
  }
  std::streamsize xsputn(const char* s, std::streamsize n) override {
    text.append(s, static_cast<size_t>(n));
    return n;
  }
};

class PageStream : private PageBuffer, public std::ostream {
 public:
  explicit PageStream(size_t reserve = 16384) : std::ostream(static_cast<PageBuffer*>(this)) {
    text.reserve(reserve);
    std::ostream::imbue(std::locale::classic());
  }
  std::string str() { return std::move(text); }
};

// Also makes the text UTF-8 (the page says it is; paths are bytes), and
// control characters, which HTML does not allow, U+FFFD.
std::string Escape(const std::string& raw) {
  const std::string text = io::ReplaceInvalidUtf8(raw);
  std::string out;
  for (char c : text) {
    const unsigned char u = static_cast<unsigned char>(c);
    if ((u < 0x20 && c != '\t' && c != '\n') || u == 0x7f) {
      out += "\xEF\xBF\xBD";
      continue;
    }
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

// "Nice" tick values covering [lo, hi].
std::vector<double> Ticks(double lo, double hi, int target = 5) {
  std::vector<double> ticks;
  if (!(hi > lo)) return {lo};
  const double raw = (hi - lo) / target;
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 5.0, 10.0}) {
    if (m * mag >= raw) {
      step = m * mag;
      break;
    }
  }
  for (double t = std::ceil(lo / step) * step; t <= hi + 1e-9 * step; t += step) {
    ticks.push_back(std::abs(t) < 1e-12 * step ? 0.0 : t);
  }
  return ticks;
}

std::string TickLabel(double v) { return io::FormatForDisplay("%g", v); }

struct Series {
  std::string name;
  std::string colour;
  std::vector<double> y;
};

// Points over pose index, one polyline and markers per series (seed Fig. 6–8).
// At most kMaxPlotted points per series are drawn (every k-th pose), so that
// a page of 100,000 poses stays small; the title says so.
constexpr size_t kMaxPlotted = 2000;

std::string SeriesPlot(const std::string& id, std::string title, const std::string& y_label,
                       const std::vector<Series>& series) {
  const double w = 640, h = 220, left = 60, right = 10, top = 24, bottom = 36;
  size_t total = 0;
  for (const Series& s : series) total = std::max(total, s.y.size());
  const size_t stride = (total + kMaxPlotted - 1) / kMaxPlotted;
  if (stride > 1) title += " (every " + std::to_string(stride) + "th pose)";
  double lo = 0, hi = 0;
  size_t n = 0;
  for (const Series& s : series) {
    for (double v : s.y) {
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
    n = std::max(n, s.y.size());
  }
  if (hi - lo < 1e-12) hi = lo + 1;
  const double pad = 0.05 * (hi - lo);
  lo -= pad;
  hi += pad;
  auto X = [&](double i) { return left + (w - left - right) * (n > 1 ? i / (n - 1) : 0.5); };
  auto Y = [&](double v) { return top + (h - top - bottom) * (hi - v) / (hi - lo); };
  PageStream o;
  o << "<svg id=\"" << id << "\" class=\"plot\" viewBox=\"0 0 " << w << " " << h << "\" width=\""
    << w << "\" height=\"" << h << "\" role=\"img\"><title>" << Escape(title) << "</title>";
  o << "<text x=\"" << left << "\" y=\"15\" class=\"t\">" << Escape(title) << "</text>";
  for (double t : Ticks(lo, hi)) {
    o << "<line x1=\"" << left << "\" x2=\"" << w - right << "\" y1=\"" << F("%.1f", Y(t))
      << "\" y2=\"" << F("%.1f", Y(t)) << "\" class=\"grid\"/><text x=\"" << left - 4 << "\" y=\""
      << F("%.1f", Y(t) + 4) << "\" class=\"yl\">" << TickLabel(t) << "</text>";
  }
  for (double t : Ticks(1, static_cast<double>(std::max<size_t>(n, 2)))) {
    o << "<text x=\"" << F("%.1f", X(t - 1)) << "\" y=\"" << h - bottom + 14 << "\" class=\"xl\">"
      << TickLabel(t) << "</text>";
  }
  o << "<text x=\"" << (w + left) / 2 << "\" y=\"" << h - 4 << "\" class=\"xl\">pose</text>";
  o << "<text x=\"12\" y=\"" << (h - bottom + top) / 2
    << "\" class=\"xl\" transform=\"rotate(-90 12 " << (h - bottom + top) / 2 << ")\">"
    << Escape(y_label) << "</text>";
  o << "<rect x=\"" << left << "\" y=\"" << top << "\" width=\"" << w - left - right
    << "\" height=\"" << h - top - bottom << "\" class=\"frame\"/>";
  double legend_x = w - right - 10;
  for (auto it = series.rbegin(); it != series.rend(); ++it) {
    legend_x -= 110;
    o << "<rect x=\"" << legend_x << "\" y=\"6\" width=\"10\" height=\"10\" fill=\"" << it->colour
      << "\"/><text x=\"" << legend_x + 14 << "\" y=\"15\" class=\"lg\">" << Escape(it->name)
      << "</text>";
  }
  // Each point's coordinates, formatted once for the line and the marker.
  std::vector<std::string> xs, ys;
  for (const Series& s : series) {
    xs.clear();
    ys.clear();
    for (size_t i = 0; i < s.y.size(); i += std::max<size_t>(stride, 1)) {
      xs.push_back(F("%.1f", X(i)));
      ys.push_back(F("%.1f", Y(s.y[i])));
    }
    o << "<polyline class=\"series\" fill=\"none\" stroke=\"" << s.colour
      << "\" stroke-width=\"1\" points=\"";
    for (size_t k = 0; k < xs.size(); ++k) o << xs[k] << "," << ys[k] << " ";
    o << "\"/>";
    for (size_t k = 0; k < xs.size(); ++k) {
      o << "<circle cx=\"" << xs[k] << "\" cy=\"" << ys[k] << "\" r=\"1.8\" fill=\"" << s.colour
        << "\"/>";
    }
  }
  o << "</svg>\n";
  return o.str();
}

std::string Histogram(const std::string& id, const std::string& title,
                      const std::vector<Series>& series, int bins = 24) {
  const double w = 640, h = 220, left = 50, right = 10, top = 24, bottom = 36;
  double hi = 0;
  for (const Series& s : series) {
    for (double v : s.y) hi = std::max(hi, v);
  }
  if (!(hi > 0)) hi = 1;
  std::vector<std::vector<int>> counts(series.size(), std::vector<int>(bins, 0));
  int max_count = 1;
  for (size_t k = 0; k < series.size(); ++k) {
    for (double v : series[k].y) {
      const int b = std::min(bins - 1, static_cast<int>(v / hi * bins));
      max_count = std::max(max_count, ++counts[k][b]);
    }
  }
  const double bw = (w - left - right) / bins;
  PageStream o;
  o << "<svg id=\"" << id << "\" class=\"plot\" viewBox=\"0 0 " << w << " " << h << "\" width=\""
    << w << "\" height=\"" << h << "\" role=\"img\"><title>" << Escape(title) << "</title>";
  o << "<text x=\"" << left << "\" y=\"15\" class=\"t\">" << Escape(title) << "</text>";
  o << "<rect x=\"" << left << "\" y=\"" << top << "\" width=\"" << w - left - right
    << "\" height=\"" << h - top - bottom << "\" class=\"frame\"/>";
  for (double t : Ticks(0, max_count, 4)) {
    const double y = top + (h - top - bottom) * (1 - t / max_count);
    o << "<text x=\"" << left - 4 << "\" y=\"" << F("%.1f", y + 4) << "\" class=\"yl\">"
      << TickLabel(t) << "</text>";
  }
  for (double t : Ticks(0, hi, 6)) {
    o << "<text x=\"" << F("%.1f", left + (w - left - right) * t / hi) << "\" y=\""
      << h - bottom + 14 << "\" class=\"xl\">" << TickLabel(t) << "</text>";
  }
  o << "<text x=\"" << (w + left) / 2 << "\" y=\"" << h - 4
    << "\" class=\"xl\">3-D error |e| (mm); bars: pose count</text>";
  for (size_t k = 0; k < series.size(); ++k) {
    for (int b = 0; b < bins; ++b) {
      if (!counts[k][b]) continue;
      const double bh = (h - top - bottom) * counts[k][b] / max_count;
      o << "<rect class=\"bar\" x=\"" << F("%.1f", left + b * bw + 1) << "\" y=\""
        << F("%.1f", h - bottom - bh) << "\" width=\"" << F("%.1f", bw - 2) << "\" height=\""
        << F("%.1f", bh) << "\" fill=\"" << series[k].colour << "\" fill-opacity=\"0.6\"/>";
    }
    o << "<rect x=\"" << w - right - 120 * (series.size() - k) << "\" y=\"6\" width=\"10\" "
      << "height=\"10\" fill=\"" << series[k].colour << "\"/><text x=\""
      << w - right - 120 * (series.size() - k) + 14 << "\" y=\"15\" class=\"lg\">"
      << Escape(series[k].name) << "</text>";
  }
  o << "</svg>\n";
  return o.str();
}

void StatsTable(std::ostream& out, const std::string& id, const std::string& title,
                const ErrorStatistics& s) {
  out << "<table id=\"" << id << "\" class=\"stats\"><caption>" << Escape(title) << " (" << s.count
      << " poses, model − reference, mm)</caption><tr><th>direction</th>"
      << "<th>max</th><th>SD</th><th>ave</th><th>AA</th></tr>";
  const char* axis[3] = {"x", "y", "z"};
  for (int k = 0; k < 3; ++k) {
    const AxisStatistics& a = s.axis[k];
    out << "<tr><td>" << axis[k] << "</td><td>" << F("%.4f", a.max) << "</td><td>"
        << F("%.4f", a.sd) << "</td><td>" << F("%.4f", a.mean) << "</td><td>"
        << F("%.4f", a.mean_abs) << "</td></tr>";
  }
  out << "<tr><td>3-D</td><td colspan=\"4\">RMS " << F("%.4f", s.rms_3d) << " · max "
      << F("%.4f", s.max_3d) << " · 95th percentile " << F("%.4f", s.p95_3d)
      << "</td></tr></table>\n";
}

// Value with digits suited to its standard deviation.
std::string WithDigits(double value, std::optional<double> sd) {
  int digits = 4;
  if (sd && *sd > 0) digits = std::clamp(2 - static_cast<int>(std::floor(std::log10(*sd))), 1, 9);
  return io::FormatForDisplay(("%." + std::to_string(digits) + "f").c_str(), value);
}

// Parameter table: estimate − nominal with a ±2σ bar, per row.
std::string ParameterTable(const CalibrationResult& r) {
  PageStream o;
  const bool prior = r.prior.has_value();
  const std::vector<std::string>& weak = r.identifiability.weakly_determined;
  const std::vector<std::string>& large = r.large_corrections;
  o << "<table id=\"parameter-table\"><tr><th>parameter</th><th>unit</th><th>nominal</th>"
       "<th>estimate</th><th>estimate − nominal</th><th>σ</th><th>95 % interval</th>"
    << (prior ? "<th>prior σ</th><th>data share</th>" : "")
    << "<th>status</th><th>estimate − nominal ± 2σ (scaled per unit)</th></tr>\n";
  double span_mm = 1e-9, span_deg = 1e-9;
  for (const ParameterEstimate& p : r.parameters) {
    const double extent =
        std::abs(FileUnitChange(p.id.kind, p.nominal, p.estimate)) + 2 * p.stddev.value_or(0.0);
    (p.unit == "deg" ? span_deg : span_mm) = std::max(p.unit == "deg" ? span_deg : span_mm, extent);
  }
  for (const ParameterEstimate& p : r.parameters) {
    const double span = p.unit == "deg" ? span_deg : span_mm;
    const double bw = 220, mid = bw / 2, scale = (bw / 2 - 6) / span;
    const double delta = FileUnitChange(p.id.kind, p.nominal, p.estimate);
    const double sd = p.stddev.value_or(0.0);
    o << "<tr><td>" << Escape(p.name) << "</td><td>" << p.unit << "</td><td>"
      << F("%.4f", p.nominal) << "</td><td>" << WithDigits(p.estimate, p.stddev) << "</td><td>"
      << WithDigits(delta, p.stddev) << "</td><td>"
      << (p.stddev ? F("%.2g", *p.stddev) : std::string("–")) << "</td><td class=\"interval\">"
      << (p.ci95_low
              ? WithDigits(*p.ci95_low, p.stddev) + " … " + WithDigits(*p.ci95_high, p.stddev)
              : std::string("–"));
    if (prior) {
      o << "</td><td>" << (p.prior_sigma ? F("%.3g", *p.prior_sigma) : std::string("–"))
        << "</td><td>"
        << (p.data_fraction ? F("%.0f", 100.0 * *p.data_fraction) + " %" : std::string("–"));
    }
    o << "</td><td class=\"" << StatusName(p.status) << "\">" << StatusName(p.status);
    if (std::find(weak.begin(), weak.end(), p.name) != weak.end()) {
      o << "<br><span class=\"weak\" title=\"weakly determined: its σ is this many times the "
           "σ it would have if the other parameters were known\">weak: σ ×"
        << F("%.3g", *p.sigma_inflation) << "</span>";
    }
    if (std::find(large.begin(), large.end(), p.name) != large.end()) {
      o << "<br><span class=\"weak\" title=\"beyond the large-correction limit and 3σ: do the "
           "poses and the model describe the same arm?\">large correction</span>";
    }
    o << "</td><td><svg class=\"bar-chart\" width=\"" << bw << "\" height=\"14\" viewBox=\"0 0 "
      << bw << " 14\"><line x1=\"" << mid << "\" x2=\"" << mid
      << "\" y1=\"0\" y2=\"14\" stroke=\"#999\"/>";
    if (sd > 0) {
      o << "<line x1=\"" << F("%.1f", mid + scale * (delta - 2 * sd)) << "\" x2=\""
        << F("%.1f", mid + scale * (delta + 2 * sd))
        << "\" y1=\"7\" y2=\"7\" stroke=\"#1f77b4\" stroke-width=\"2\"/>";
    }
    o << "<circle cx=\"" << F("%.1f", mid + scale * delta) << "\" cy=\"7\" r=\"3\" fill=\""
      << (p.status == ParameterStatus::kEstimated ? "#1f77b4" : "#888") << "\"/></svg></td></tr>\n";
  }
  o << "</table>\n<p class=\"note\">Bars share one scale per unit: ±" << F("%.3g", span_mm)
    << " mm and ±" << F("%.3g", span_deg) << " deg across the column.</p>\n";
  if (prior) {
    o << "<p class=\"note\" id=\"prior-note\">Maximum a posteriori: a parameter with a prior σ "
         "is pulled towards its nominal value by that tolerance; its data share is 1 − "
         "posterior variance / prior variance (100 %: the data alone decide it, 0 %: the prior "
         "alone).";
    std::string dominated;
    for (const ParameterEstimate& p : r.parameters) {
      if (p.data_fraction && *p.data_fraction < 0.5) {
        dominated += (dominated.empty() ? "" : ", ") + p.name + " (" +
                     F("%.0f", 100.0 * *p.data_fraction) + " %)";
      }
    }
    o << (dominated.empty() ? " The data decide every parameter more than its prior."
                            : " Set mostly by their priors: " + Escape(dominated) +
                                  " (what to measure: see the warnings).")
      << "</p>\n";
  }
  return o.str();
}

// Above this many free parameters the heatmap leaves out the seats'
// coordinates: 200 seats make 625² cells, a 50 MB page.
constexpr int kMaxHeatmapParameters = 64;

std::string Heatmap(const CovarianceReport& cov, const ArmModel& model) {
  std::vector<int> shown;
  for (int i = 0; i < static_cast<int>(cov.names.size()); ++i) {
    const auto kind = CalibrationParameterKind(cov.names[i], model);
    if (cov.names.size() <= kMaxHeatmapParameters || kind != ParameterKind::kSeat) {
      shown.push_back(i);
    }
  }
  auto rho = [&cov](int i, int j) {
    return cov.matrix(i, j) / std::sqrt(cov.matrix(i, i) * cov.matrix(j, j));
  };
  const int q = static_cast<int>(shown.size());
  const double cell = 18, left = 60, top = 60;
  const double size_w = left + cell * q + 10, size_h = top + cell * q + 10;
  PageStream o;
  o << "<svg id=\"correlation-heatmap\" class=\"plot\" width=\"" << size_w << "\" height=\""
    << size_h << "\" viewBox=\"0 0 " << size_w << " " << size_h
    << "\" role=\"img\"><title>Correlation of the free parameters</title>";
  // The cells' coordinates, formatted once (a cell is q² times the work).
  std::vector<std::string> xs(q), ys(q);
  for (int i = 0; i < q; ++i) {
    xs[i] = "<rect class=\"cell\" x=\"" + F("%g", left + cell * i) + "\" y=\"";
    ys[i] = F("%g", top + cell * i) + "\" width=\"" + F("%g", cell - 1) + "\" height=\"" +
            F("%g", cell - 1) + "\" fill=\"";
  }
  for (int i = 0; i < q; ++i) {
    const std::string& name = cov.names[shown[i]];
    o << "<text x=\"" << left - 4 << "\" y=\"" << top + cell * i + 13 << "\" class=\"yl\">"
      << Escape(name) << "</text>";
    o << "<text x=\"" << left + cell * i + 12 << "\" y=\"" << top - 4 << "\" class=\"hl\" "
      << "transform=\"rotate(-60 " << left + cell * i + 12 << " " << top - 4 << ")\">"
      << Escape(name) << "</text>";
    for (int j = 0; j < q; ++j) {
      const double r = rho(shown[i], shown[j]);
      const int shade = static_cast<int>(255 * (1 - std::min(1.0, std::abs(r))));
      static const char kHex[] = "0123456789abcdef";
      const char s1 = kHex[(shade >> 4) & 15], s2 = kHex[shade & 15];
      char colour[8] = {'#', 'f', 'f', s1, s2, s1, s2, '\0'};  // red: ρ ≥ 0
      if (r < 0) colour[1] = s1, colour[2] = s2, colour[5] = 'f', colour[6] = 'f';
      o << xs[j] << ys[i] << colour << "\"><title>" << Escape(name) << " / "
        << Escape(cov.names[shown[j]]) << ": ρ = " << F("%.3f", r) << "</title></rect>";
    }
  }
  o << "</svg>\n";
  const int left_out = static_cast<int>(cov.names.size()) - q;
  if (left_out > 0) {
    // What the map does not show, in one figure: the seat coordinate most
    // correlated with anything else.
    double largest = 0.0;
    int at_i = 0, at_j = 0;
    for (int i = 0; i < static_cast<int>(cov.names.size()); ++i) {
      if (std::binary_search(shown.begin(), shown.end(), i)) continue;
      for (int j = 0; j < static_cast<int>(cov.names.size()); ++j) {
        if (j == i || !(std::abs(rho(i, j)) > std::abs(largest))) continue;
        largest = rho(i, j);
        at_i = i;
        at_j = j;
      }
    }
    o << "<p class=\"note\">The map leaves out the " << left_out << " seat coordinates (of "
      << cov.names.size() << " free parameters; report.json's <code>correlation</code> holds them "
      << "all). The largest correlation of a seat coordinate: " << Escape(cov.names[at_i]) << " / "
      << Escape(cov.names[at_j]) << ", ρ = " << F("%.3f", largest) << ".</p>\n";
  }
  return o.str();
}

std::string Spectrum(const std::vector<double>& values, double threshold) {
  const double w = 640, h = 220, left = 60, right = 10, top = 24, bottom = 30;
  const int n = static_cast<int>(values.size());
  const double smax = n ? values[0] : 1;
  double lo = -16;
  for (double v : values) {
    if (v > 0) lo = std::min(lo, std::floor(std::log10(v / smax)));
  }
  lo = std::max(lo, -18.0);
  auto Y = [&](double v) {
    const double l = v > 0 ? std::max(lo, std::log10(v / smax)) : lo;
    return top + (h - top - bottom) * (-l) / (-lo);
  };
  const double bw = (w - left - right) / std::max(n, 1);
  PageStream o;
  o << "<svg id=\"singular-values\" class=\"plot\" viewBox=\"0 0 " << w << " " << h << "\" width=\""
    << w << "\" height=\"" << h << "\" role=\"img\"><title>Singular values"
    << "</title><text x=\"" << left << "\" y=\"15\" class=\"t\">Singular values σᵢ/σ₁ of the "
    << "column-scaled Jacobian (log scale)</text>";
  o << "<rect x=\"" << left << "\" y=\"" << top << "\" width=\"" << w - left - right
    << "\" height=\"" << h - top - bottom << "\" class=\"frame\"/>";
  for (double e = 0; e >= lo; e -= (lo < -8 ? 4 : 2)) {
    o << "<text x=\"" << left - 4 << "\" y=\"" << F("%.1f", Y(smax * std::pow(10, e)) + 4)
      << "\" class=\"yl\">1e" << static_cast<int>(e) << "</text>";
  }
  for (int i = 0; i < n; ++i) {
    // At least 3 px: a zero singular value (an exact null direction) is a
    // short red bar at the floor, not a missing one.
    const double y = std::min(Y(values[i]), h - bottom - 3);
    o << "<rect class=\"bar\" x=\"" << F("%.1f", left + i * bw + 1) << "\" y=\"" << F("%.1f", y)
      << "\" width=\"" << F("%.1f", std::max(1.0, bw - 2)) << "\" height=\""
      << F("%.1f", h - bottom - y) << "\" fill=\""
      << (values[i] > threshold * smax ? "#1f77b4" : "#d62728") << "\"><title>σ" << i + 1 << " = "
      << F("%.3g", values[i]) << "</title></rect>";
  }
  // The threshold over the bars, and named in the title line, where no bar
  // hides the name.
  const double ty = Y(smax * threshold);
  o << "<line x1=\"" << left << "\" x2=\"" << w - right << "\" y1=\"" << F("%.1f", ty) << "\" y2=\""
    << F("%.1f", ty) << "\" stroke=\"#d62728\" stroke-dasharray=\"4 3\"/>"
    << "<line x1=\"" << w - right - 130 << "\" x2=\"" << w - right - 106
    << "\" y1=\"11\" y2=\"11\" stroke=\"#d62728\" stroke-dasharray=\"4 3\"/><text x=\""
    << w - right - 102 << "\" y=\"15\" class=\"hl\">rank threshold</text>";
  o << "</svg>\n";
  return o.str();
}

// The error-plots and histogram sections: per axis the errors of each pose
// before and after (seed Figures 6–8), and the 3-D error lengths.
void ErrorPlotSections(std::ostream& out, const std::string& poses_word,
                       const std::vector<Eigen::Vector3d>& before,
                       const std::vector<Eigen::Vector3d>& after, bool aligned) {
  out << "<section id=\"error-plots\"><h2>Errors per " << poses_word << " pose"
      << (aligned ? " after a best-fit rigid alignment" : "") << " (seed Figures 6–8)</h2>\n";
  if (aligned) {
    out << "<p class=\"note\">The nominal and the calibrated model each aligned onto the "
           "references: the validation is judged after the alignment (seat touches do not fix "
           "where the arm stands, or the references are in another frame).</p>";
  }
  const char* axis[3] = {"x", "y", "z"};
  for (int k = 0; k < 3; ++k) {
    Series sb{"before", "#d62728", {}}, sa{"after", "#1f77b4", {}};
    for (const Eigen::Vector3d& e : before) sb.y.push_back(e[k]);
    for (const Eigen::Vector3d& e : after) sa.y.push_back(e[k]);
    out << SeriesPlot(std::string("error-plot-") + axis[k],
                      std::string("Error in ") + axis[k] + ", before and after", "mm", {sb, sa});
    out << SeriesPlot(std::string("error-plot-after-") + axis[k],
                      std::string("Error in ") + axis[k] + " after calibration", "mm", {sa});
  }
  out << "</section>\n";

  out << "<section id=\"histogram\"><h2>Error histogram</h2>\n";
  Series sb{"before", "#d62728", {}}, sa{"after", "#1f77b4", {}};
  for (const Eigen::Vector3d& e : before) sb.y.push_back(e.norm());
  for (const Eigen::Vector3d& e : after) sa.y.push_back(e.norm());
  out << Histogram("error-histogram-after", "3-D error after calibration", {sa});
  out << Histogram("error-histogram", "3-D error before and after", {sb, sa});
  out << "</section>\n";
}

// What the page shows the point errors of: the validation poses when given,
// else the identification's.
struct ShownErrors {
  explicit ShownErrors(const Evaluation& e)
      : has_validation(e.validation_before && e.validation_after),
        before(has_validation ? e.validation_errors_before : e.identification_errors_before),
        after(has_validation ? e.validation_errors_after : e.identification_errors_after),
        poses_word(has_validation ? "validation" : "identification"),
        b(has_validation ? *e.validation_before : e.identification_before),
        a(has_validation ? *e.validation_after : e.identification_after),
        // Seat touches alone, without validation poses, have no point errors:
        // SPAT and the lengths judge them, and empty tables and plots would not.
        has_point_errors(b.count > 0) {}
  const bool has_validation;
  const std::vector<Eigen::Vector3d>& before;
  const std::vector<Eigen::Vector3d>& after;
  const std::string poses_word;
  const ErrorStatistics& b;
  const ErrorStatistics& a;
  const bool has_point_errors;
};

void PageHead(std::ostream& out, const std::string& name) {
  out << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
         "<meta name=\"viewport\" content=\"width=device-width\">"
         "<title>armcal report: "
      << Escape(name)
      << "</title>\n<style>"
         "body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:72em;color:#222;"
         "padding:0 1em}h1{font-size:1.5em}h2{font-size:1.2em;border-bottom:1px solid #ccc;"
         "margin-top:1.6em}table{border-collapse:collapse;margin:.6em 1em .6em 0}"
         "td,th{border:1px solid #ccc;padding:2px 7px;text-align:right;font-size:.9em}"
         "th{background:#f3f3f3}caption{font-weight:600;text-align:left;padding:.2em 0}"
         ".stats{display:inline-table}.warn,.weak{color:#a40}span.weak,td.interval{white-space:"
         "nowrap}"
         ".note{color:#555;font-size:.85em}"
         ".fixed_coupled,.fixed_user{color:#888}svg.plot{display:block;margin:.5em 0;"
         "background:#fff}svg text{font-size:11px;fill:#333}svg .t{font-weight:600}"
         "svg .yl{text-anchor:end}svg .xl{text-anchor:middle}svg .hl{text-anchor:start}"
         "svg .grid{stroke:#eee}svg .frame{fill:none;stroke:#999}.kv td:first-child{"
         "text-align:left}</style></head><body>\n";
  out << "<h1>armcal calibration report — " << Escape(name) << "</h1>\n";
}

void SummarySection(std::ostream& out, const CalibrationReport& report, const ShownErrors& shown) {
  const CalibrationResult& r = *report.result;
  const Evaluation& e = report.evaluation;
  const IdentifiabilityReport& id = r.identifiability;
  out << "<section id=\"summary\"><h2>Summary</h2><table class=\"kv\">"
      << "<tr><td>arm</td><td>" << Escape(report.nominal->name) << " (" << r.model.num_joints()
      << " joints, convention " << DhConventionName(r.model.convention) << "), model "
      << Escape(report.model_path) << "</td></tr>"
      << "<tr><td>identification data</td><td>" << r.fit.num_poses << " poses from "
      << Escape(report.poses_path) << "</td></tr>"
      << "<tr><td>validation data</td><td>"
      << (shown.has_validation || !e.validation_spat_after.empty()
              ? (shown.has_validation ? std::to_string(e.validation_before->count) + " poses"
                                      : "") +
                    (shown.has_validation && !e.validation_spat_after.empty() ? " and " : "") +
                    (e.validation_spat_after.empty()
                         ? std::string()
                         : std::to_string(e.validation_spat_after.size()) + " seats' touches") +
                    " from " + Escape(report.validation_path)
              : std::string("none"))
      << "</td></tr><tr><td>identifiability</td><td>" << Escape(DescribeRank(id)) << ", "
      << id.num_free << " free, " << id.couplings.size() << " held by coupling or choice"
      << (id.weakly_determined.empty()
              ? std::string()
              : "; <span class=\"weak\">" + std::to_string(id.weakly_determined.size()) +
                    " weakly determined</span> (see Warnings)")
      << (r.large_corrections.empty()
              ? std::string()
              : "; <span class=\"weak\">" + std::to_string(r.large_corrections.size()) +
                    " large correction" + (r.large_corrections.size() == 1 ? "" : "s") +
                    "</span> (see Warnings)")
      << "</td></tr>"
      << "<tr><td>3-D RMS error, " << shown.poses_word << " poses"
      << (e.validation_judged_aligned ? ", as given" : "") << "</td><td>"
      << (shown.has_point_errors ? F("%.4f", shown.b.rms_3d) + " mm before → " +
                                       F("%.4f", shown.a.rms_3d) + " mm after"
                                 : std::string("none (no reference points; see SPAT)"))
      << "</td></tr>";
  if (e.validation_after_aligned) {
    out << "<tr><td>3-D RMS error after a best-fit rigid alignment, validation poses</td><td>";
    out << F("%.4f", e.validation_before_aligned->rms_3d) << " mm before → "
        << F("%.4f", e.validation_after_aligned->rms_3d) << " mm after</td></tr>";
  }
  if (!e.spat_after.empty()) {
    auto largest = [](const std::vector<SeatSpat>& spat) {
      double m = 0.0;
      for (const SeatSpat& seat : spat) m = std::max(m, seat.max_mm);
      return m;
    };
    out << "<tr><td>SPAT, largest max |d| of the " << e.spat_after.size() << " seats</td><td>"
        << F("%.4f", largest(e.spat_before)) << " mm before → " << F("%.4f", largest(e.spat_after))
        << " mm after</td></tr>";
  }
  if (e.lengths_after) {
    out << "<tr><td>lengths, max |measured − model|</td><td>"
        << F("%.4f", e.lengths_before->max_abs_mm) << " mm before → "
        << F("%.4f", e.lengths_after->max_abs_mm) << " mm after</td></tr>";
  }
  out << "<tr><td>fit</td><td>RMS " << F("%.4f", r.fit.rms_mm) << " mm per coordinate, σ̂ "
      << F("%.4f", r.fit.sigma_mm) << " mm on " << F("%.4g", r.fit.inlier_dof)
      << " degrees of freedom</td></tr>";
  if (const std::string by_kind =
          DescribeSigmaByKind(r.fit.sigma_points_mm, r.fit.sigma_seat_touches_mm);
      !by_kind.empty()) {
    out << "<tr><td>weights</td><td>" << Escape(by_kind) << "</td></tr>";
  }
  if (const std::string scatter = DescribeScatterByKind(r.fit); !scatter.empty()) {
    out << "<tr><td>scatter</td><td>" << Escape(scatter) << "</td></tr>";
  }
  if (r.fit.start_tested) {
    out << "<tr><td>corrections against noise</td><td>"
        << (r.fit.start_contradicted ? "<span>" : "<span class=\"warn\">")
        << Escape(DescribeStartTest(r.fit))
        << (r.fit.start_contradicted ? ": the data contradict the starting model"
                                     : ": the data do not show the starting model to be wrong")
        << "</span></td></tr>";
  }
  if (e.point_uncertainty.ok) {
    out << "<tr><td>predicted point uncertainty (1σ)</td><td>mean "
        << F("%.4f", e.point_uncertainty.mean_radius_mm) << " mm, max "
        << F("%.4f", e.point_uncertainty.max_radius_mm) << " mm</td></tr>";
  }
  if (e.validation_prediction) {
    const PredictionCheck& check = *e.validation_prediction;
    out << "<tr><td>validation against prediction"
        << (check.aligned ? " (after best-fit alignment)" : "") << "</td><td>"
        << (PredictionContradicted(check) || PredictionOverstated(check) ? "<span class=\"warn\">"
                                                                         : "<span>")
        << "3-D RMS " << F("%.4f", check.observed_rms_mm) << " mm observed, "
        << F("%.4f", check.predicted_rms_mm) << " mm predicted (" << F("%.2f", check.ratio) << "×"
        << internal::ChanceOfRatio(check) << ")</span></td></tr>";
  }
  out << "<tr><td>solver</td><td>" << Escape(r.summary.BriefReport()) << "</td></tr>"
      << "<tr><td>armcal</td><td>" << kVersion << "</td></tr></table></section>\n";
}

// The seed's tables, then the error plots and histograms.
void TablesSection(std::ostream& out, const Evaluation& e, const ShownErrors& shown) {
  out << "<section id=\"tables\"><h2>Error tables (seed Tables 2 and 4)</h2>\n";
  if (!shown.has_point_errors) {
    out << "<p>"
        << (e.validation_spat_after.empty()
                ? "No reference points among the identification data and no validation poses: "
                  "the seat touches' single-point articulation (SPAT) below shows the "
                  "calibration, with the lengths when given."
                : "No reference points among the identification or the validation data: the "
                  "single-point articulation (SPAT) of the validation's seat touches below shows "
                  "the calibration.")
        << "</p></section>\n";
    return;
  }
  StatsTable(out, "table-before", "Before calibration, " + shown.poses_word + " poses", shown.b);
  StatsTable(out, "table-after",
             "After calibration, " + shown.poses_word + " poses" +
                 (e.validation_judged_aligned ? ", as given" : ""),
             shown.a);
  if (e.validation_after_aligned) {
    StatsTable(out, "table-after-aligned",
               "After calibration and a best-fit rigid alignment, validation poses",
               *e.validation_after_aligned);
  }
  if (shown.has_validation && e.identification_after.count > 0) {
    StatsTable(out, "table-ident-after", "After calibration, identification poses",
               e.identification_after);
  }
  out << "<p class=\"note\">max is the signed value of largest magnitude; SD uses n − 1; "
         "AA is the mean of |e|.</p></section>\n";
  if (e.validation_judged_aligned) {
    ErrorPlotSections(out, shown.poses_word, e.validation_errors_aligned_before,
                      e.validation_errors_aligned_after, true);
  } else {
    ErrorPlotSections(out, shown.poses_word, shown.before, shown.after, false);
  }
}

void CorrelationSection(std::ostream& out, const CalibrationResult& r) {
  out << "<section id=\"correlation\"><h2>Correlation of the free parameters</h2>\n";
  if (r.covariance.ok) {
    out << Heatmap(r.covariance, r.model)
        << "<p class=\"note\">Red: ρ &gt; 0, blue: ρ &lt; 0; the deeper the colour, the "
           "larger |ρ| (white 0, full colour ±1). A cell's title gives its value.</p>";
    const auto pairs = HighCorrelations(r.covariance);
    out << "<p>" << pairs.size() << " pair" << (pairs.size() == 1 ? "" : "s")
        << " with |ρ| &gt; 0.9";
    for (size_t i = 0; i < pairs.size() && i < 30; ++i) {
      out << (i ? ", " : ": ") << Escape(pairs[i].a) << "/" << Escape(pairs[i].b) << " ("
          << F("%.3f", pairs[i].rho) << ")";
    }
    out << ".</p>";
  } else {
    out << "<p class=\"warn\">No covariance: " << Escape(r.covariance.failure) << "</p>";
  }
  out << "</section>\n";
}

void SpectrumSection(std::ostream& out, const IdentifiabilityReport& id) {
  out << "<section id=\"spectrum\"><h2>Singular value spectrum</h2>\n"
      << Spectrum(id.singular_values, id.threshold) << "<p class=\"note\">" << Escape(id.scaling)
      << "; threshold " << F("%.1e", id.threshold) << " × σ₁; condition number "
      << F("%.4g", id.condition_number) << "; of the free set "
      << F("%.4g", id.free_condition_number) << ". Observability indices of the free set: O1 "
      << F("%.4g", id.o1) << ", O2 " << F("%.4g", id.o2) << ", O3 " << F("%.4g", id.o3) << ", O4 "
      << F("%.4g", id.o4) << ", O5 " << F("%.4g", id.o5) << ".</p></section>\n";
}

void CouplingsSection(std::ostream& out, const IdentifiabilityReport& id) {
  out << "<section id=\"couplings\"><h2>Couplings</h2>\n";
  if (id.couplings.empty()) out << "<p>No parameter needed holding.</p>";
  out << "<ul>";
  for (const CouplingReport& c : id.couplings) {
    const std::string readable = ReadableRelation(c.coupling);
    out << "<li><b>" << Escape(c.coupling.held) << "</b> is held ("
        << (c.kind == HoldReason::kStructural ? "a structural coupling of this arm and data type"
            : c.kind == HoldReason::kUser     ? "held by the user, which resolves a coupling"
                                              : "the poses do not excite it")
        << "): " << Escape(readable)
        << " — moving these together changes no prediction, so only their combination is "
           "determined.";
    if (c.freed_singular_value && *c.freed_singular_value > id.threshold) {
      out << " (Exactly so in the starting model; the values at the solution break it only "
             "slightly: freed alone, it would add a singular value of "
          << F("%.2g", *c.freed_singular_value) << "·σ₁.)";
    }
    if (readable != c.coupling.relation) {
      out << "<details><summary>every term</summary>" << Escape(c.coupling.relation)
          << "</details>";
    }
    out << "</li>";
  }
  out << "</ul></section>\n";
}

void PointUncertaintySection(std::ostream& out, const CalibrationReport& report,
                             const std::string& poses_word) {
  out << "<section id=\"point-uncertainty\"><h2>Predicted point uncertainty</h2>\n";
  if (report.evaluation.point_uncertainty.ok) {
    const PointUncertainty& u = report.evaluation.point_uncertainty;
    out << "<p>1-σ uncertainty that the calibration leaves in each " << poses_word
        << " point, √trace(J Σ Jᵀ): mean " << F("%.4f", u.mean_radius_mm) << " mm, max "
        << F("%.4f", u.max_radius_mm) << " mm; per axis mean x " << F("%.4f", u.mean_sigma_mm[0])
        << ", y " << F("%.4f", u.mean_sigma_mm[1]) << ", z " << F("%.4f", u.mean_sigma_mm[2])
        << " mm.</p>";
    out << SeriesPlot("point-uncertainty-plot", "Predicted 1-σ point uncertainty per pose", "mm",
                      {Series{"1-σ radius", "#2ca02c", u.radius_mm}});
  } else {
    out << "<p class=\"warn\">Not available: " << Escape(report.result->covariance.failure)
        << "</p>";
  }
  out << "</section>\n";
}

// The identification's seats, or the validation's (their own section).
void SpatSection(std::ostream& out, const char* id, const char* title,
                 const std::vector<SeatSpat>& before, const std::vector<SeatSpat>& after,
                 const std::string& note) {
  out << "<section id=\"" << id << "\"><h2>" << title << "</h2>\n<table id=\"" << id
      << "-table\"><tr><th>seat</th><th>touches</th><th>max |d| before</th>"
         "<th>max |d| after</th><th>2·RMS before</th><th>2·RMS after</th>"
         "<th>(max−min)/2 x, y, z after</th></tr>";
  for (size_t i = 0; i < after.size(); ++i) {
    const SeatSpat& sb = before[i];
    const SeatSpat& sa = after[i];
    out << "<tr><td>" << Escape(sa.seat) << "</td><td>" << sa.touches << "</td><td>"
        << F("%.4f", sb.max_mm) << "</td><td>" << F("%.4f", sa.max_mm) << "</td><td>"
        << F("%.4f", sb.two_rms_mm) << "</td><td>" << F("%.4f", sa.two_rms_mm) << "</td><td>"
        << F("%.4f", sa.half_range_mm[0]) << ", " << F("%.4f", sa.half_range_mm[1]) << ", "
        << F("%.4f", sa.half_range_mm[2]) << "</td></tr>";
  }
  out << "</table><p class=\"note\">Deviations of each touch from the seat's mean point, "
         "mm. In the spirit of ASME B89.4.22 and ISO 10360-12; not a certified test."
      << note << "</p></section>\n";
}

// The identification's lengths, or the validation's (their own section).
void LengthSection(std::ostream& out, const char* id, const char* table_id, const char* title,
                   const LengthSummary& before, const LengthSummary& after,
                   const std::string& note) {
  out << "<section id=\"" << id << "\"><h2>" << title << "</h2>\n<table id=\"" << table_id
      << "\"><tr><th>from</th><th>to</th><th>measured</th><th>error before</th>"
         "<th>error after</th></tr>";
  for (size_t i = 0; i < after.lengths.size(); ++i) {
    const LengthError& eb = before.lengths[i];
    const LengthError& ea = after.lengths[i];
    out << "<tr><td>" << Escape(ea.from) << "</td><td>" << Escape(ea.to) << "</td><td>"
        << F("%.4f", ea.measured_mm) << "</td><td>" << F("%+.4f", eb.error_mm) << "</td><td>"
        << F("%+.4f", ea.error_mm) << "</td></tr>";
  }
  out << "</table><p class=\"note\">e = L_measured − L_model (mm); after: max |e| "
      << F("%.4f", after.max_abs_mm) << ", RMS " << F("%.4f", after.rms_mm) << "." << note
      << "</p></section>\n";
}

void SeatAndLengthSections(std::ostream& out, const Evaluation& e) {
  if (!e.spat_after.empty()) {
    SpatSection(out, "spat", "Single-point articulation (SPAT)", e.spat_before, e.spat_after, "");
  }
  if (!e.validation_spat_after.empty()) {
    std::string note = " All seats: 2·RMS " + F("%.4f", PooledTwoRms(e.validation_spat_before)) +
                       " mm before, " + F("%.4f", PooledTwoRms(e.validation_spat_after)) +
                       " mm after.";
    if (e.validation_spat_prediction) {
      const PredictionCheck& check = *e.validation_spat_prediction;
      note += " Predicted after: " + F("%.4f", 2.0 * check.predicted_rms_mm) + " mm (" +
              F("%.2f", check.ratio) + "×" + internal::ChanceOfRatio(check) +
              "; measurement σ from " + Escape(e.validation_spat_sigma_from) + ").";
    }
    SpatSection(out, "validation-spat", "Validation: single-point articulation (SPAT)",
                e.validation_spat_before, e.validation_spat_after, note);
  }
  if (e.lengths_after) {
    LengthSection(out, "lengths", "length-table", "Calibrated lengths", *e.lengths_before,
                  *e.lengths_after, "");
  }
  if (e.validation_lengths_after) {
    std::string note;
    if (e.validation_lengths_prediction) {
      const PredictionCheck& check = *e.validation_lengths_prediction;
      note = " Predicted RMS after: " + F("%.4f", check.predicted_rms_mm) + " mm (" +
             F("%.2f", check.ratio) + "×" + internal::ChanceOfRatio(check) + ").";
    }
    LengthSection(out, "validation-lengths", "validation-length-table",
                  "Validation: calibrated lengths", *e.validation_lengths_before,
                  *e.validation_lengths_after, note);
  }
}

void OutliersSection(std::ostream& out, const RobustReport& robust) {
  out << "<section id=\"outliers\"><h2>Outliers</h2>\n<p>Loss: " << LossTypeName(robust.loss);
  if (robust.loss != LossType::kNone) {
    out << ", scale " << F("%.4g", robust.loss_scale_mm) << " mm after " << robust.scale_iterations
        << " re-estimation" << (robust.scale_iterations == 1 ? "" : "s")
        << (robust.scale_under_huber ? " under Huber's loss" : "");
  }
  out << "; robust σ of the pose residual norms " << F("%.4g", robust.robust_sigma_mm) << " mm";
  if (robust.robust_sigma_points_mm > 0.0) {
    out << " (" << F("%.4g", robust.robust_sigma_points_mm) << " mm of the reference points, "
        << F("%.4g", robust.robust_sigma_seat_touches_mm)
        << " mm of the seat touches, by which each kind is judged)";
  }
  out << ". Clean Gaussian data would list " << F("%.4g", robust.outliers_expected_by_chance)
      << " of the " << robust.num_poses_judged << " poses by chance.</p>";
  if (robust.outliers.empty()) {
    out << "<p>No pose is an outlier.</p>";
  } else {
    out << "<table id=\"outlier-table\"><tr><th>line</th><th>id</th><th>|residual| (mm)</th>"
           "<th>normalised</th><th>rejected</th></tr>";
    for (const OutlierReport& o : robust.outliers) {
      out << "<tr><td>" << o.source.line << "</td><td>" << Escape(o.id) << "</td><td>"
          << F("%.4f", o.residual_mm) << "</td><td>" << F("%.1f", o.normalized_residual)
          << "</td><td>" << (o.rejected ? "yes" : "no") << "</td></tr>";
    }
    out << "</table>";
  }
  out << "</section>\n";
}

}  // namespace

std::string HtmlReport(const CalibrationReport& report) {
  internal::RequireComplete(report, "HtmlReport");
  const CalibrationResult& r = *report.result;
  const ShownErrors shown(report.evaluation);
  PageStream out(1 << 18);
  PageHead(out, report.nominal->name);
  SummarySection(out, report, shown);
  TablesSection(out, report.evaluation, shown);
  out << "<section id=\"parameters\"><h2>Parameters</h2>\n" << ParameterTable(r) << "</section>\n";
  CorrelationSection(out, r);
  SpectrumSection(out, r.identifiability);
  CouplingsSection(out, r.identifiability);
  PointUncertaintySection(out, report, shown.poses_word);
  SeatAndLengthSections(out, report.evaluation);
  if (r.base_frame) {
    out << "<section id=\"base-frame\"><h2>Instrument frame</h2><p>x_instrument = R·p_base + T "
           "with "
        << Escape(DescribeBaseFrame(*r.base_frame)) << ".</p></section>\n";
  }
  OutliersSection(out, r.robust);
  out << "<section id=\"warnings\"><h2>Warnings</h2><ul>\n";
  const auto warnings = AllWarnings(report);
  if (warnings.empty()) out << "<li>none</li>";
  for (const std::string& w : warnings) out << "<li class=\"warn\">" << Escape(w) << "</li>\n";
  out << "</ul></section>\n</body></html>\n";
  return out.str();
}

}  // namespace armcal::report
