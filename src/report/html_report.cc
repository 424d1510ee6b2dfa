#include <cstdio>
#include <sstream>

#include "armcal/report/report.h"
#include "armcal/version.h"

namespace armcal::report {
namespace {

std::string F(const char* fmt, double v) {
  char b[64];
  std::snprintf(b, sizeof(b), fmt, v);
  return b;
}

std::string Escape(const std::string& text) {
  std::string out;
  for (char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

void StatsTable(std::ostringstream& out, const std::string& id, const std::string& title,
                const ErrorStatistics& s) {
  out << "<table id=\"" << id << "\"><caption>" << Escape(title) << " (" << s.count
      << " poses, mm)</caption><tr><th>direction</th><th>max</th><th>SD</th><th>ave</th>"
         "<th>AA</th></tr>";
  const char* axis[3] = {"x", "y", "z"};
  for (int k = 0; k < 3; ++k) {
    const AxisStatistics& a = s.axis[k];
    out << "<tr><td>" << axis[k] << "</td><td>" << F("%.4f", a.max) << "</td><td>"
        << F("%.4f", a.sd) << "</td><td>" << F("%.4f", a.mean) << "</td><td>"
        << F("%.4f", a.mean_abs) << "</td></tr>";
  }
  out << "<tr><td>3-D</td><td colspan=\"4\">RMS " << F("%.4f", s.rms_3d) << ", max "
      << F("%.4f", s.max_3d) << ", p95 " << F("%.4f", s.p95_3d) << "</td></tr></table>\n";
}

}  // namespace

std::string HtmlReport(const CalibrationReport& report) {
  const CalibrationResult& r = *report.result;
  std::ostringstream out;
  out << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
         "<title>armcal report: " << Escape(report.nominal->name) << "</title>\n"
         "<style>body{font-family:sans-serif;margin:2em;max-width:70em}"
         "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
         "padding:2px 8px;text-align:right}caption{font-weight:bold;text-align:left}"
         ".warn{color:#a40}</style></head><body>\n";
  out << "<h1>armcal calibration report</h1>\n<section id=\"summary\"><h2>Summary</h2><p>"
      << "Arm <b>" << Escape(report.nominal->name) << "</b>, " << r.model.num_joints()
      << " joints; " << r.fit.num_poses << " identification poses from "
      << Escape(report.poses_path) << "; rank " << r.identifiability.rank << " of "
      << r.identifiability.num_parameters << "; RMS per coordinate "
      << F("%.4f", report.identification_before.rms_3d / 1.7320508075688772) << " mm before, "
      << F("%.4f", r.fit.rms_mm) << " mm after. armcal " << kVersion << ".</p></section>\n";
  out << "<section id=\"errors\"><h2>Errors</h2>\n";
  if (report.validation_before && report.validation_after) {
    StatsTable(out, "validation-before", "Validation before calibration", *report.validation_before);
    StatsTable(out, "validation-after", "Validation after calibration", *report.validation_after);
  }
  StatsTable(out, "ident-before", "Identification poses before", report.identification_before);
  StatsTable(out, "ident-after", "Identification poses after", report.identification_after);
  out << "</section>\n<section id=\"parameters\"><h2>Parameters</h2><table><tr><th>name</th>"
         "<th>unit</th><th>nominal</th><th>estimate</th><th>estimate − nominal</th>"
         "<th>σ</th><th>status</th></tr>\n";
  for (const ParameterEstimate& p : r.parameters) {
    out << "<tr><td>" << p.name << "</td><td>" << p.unit << "</td><td>"
        << F("%.5f", p.nominal) << "</td><td>" << F("%.5f", p.estimate) << "</td><td>"
        << F("%+.5f", p.estimate - p.nominal) << "</td><td>"
        << (p.stddev ? F("%.2e", *p.stddev) : "–") << "</td><td>" << StatusName(p.status)
        << "</td></tr>\n";
  }
  out << "</table></section>\n<section id=\"couplings\"><h2>Couplings</h2><ul>\n";
  for (const CouplingReport& c : r.identifiability.couplings) {
    out << "<li>" << Escape(c.kind) << ": " << Escape(c.coupling.relation) << " — "
        << Escape(c.coupling.held) << " held</li>\n";
  }
  out << "</ul></section>\n<section id=\"warnings\"><h2>Warnings</h2><ul>\n";
  for (const std::string& w : AllWarnings(report)) out << "<li class=\"warn\">" << Escape(w) << "</li>\n";
  out << "</ul></section>\n</body></html>\n";
  return out.str();
}

}  // namespace armcal::report
