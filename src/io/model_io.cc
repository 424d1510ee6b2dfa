#include "armcal/io/model_io.h"

#include <yaml-cpp/yaml.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cctype>
#include <set>
#include <sstream>

#include "armcal/data/observations.h"
#include "armcal/io/atomic_file.h"
#include "armcal/io/input_error.h"
#include "armcal/io/number_format.h"
#include "armcal/io/text_table.h"
#include "armcal/kinematics/parameters.h"
#include "armcal/version.h"
#include "common/symmetrized.h"
#include "yaml_document.h"

namespace armcal::io {
namespace {

// The largest variance (file units²) of a model's covariance: far below what
// would overflow the points' σ (a variance of 1e308 deg² made armcal_apply
// --with_sigma write sx = inf), and far beyond what the σ of 1e6 mm the
// other readers take would allow: a calibration states its parameters' σ
// however large (noise of 1e6 mm gave d4 ±1.4e6 mm), and its calibrated
// model must load again.
constexpr double kMaxCovarianceVariance = 1e200;

constexpr int kDecimals = 12;

class ModelParser {
 public:
  ModelParser(std::string source, std::vector<std::string>* warnings)
      : source_(std::move(source)), warnings_(warnings) {}

  [[noreturn]] void Fail(const YAML::Node& node, const std::string& message) {
    FailAt(source_, node, message);
  }

  void Warn(const YAML::Node& node, const std::string& message) {
    if (!warnings_) return;
    const YAML::Mark mark = node.Mark();
    std::string where = source_;
    if (!mark.is_null()) {
      where += ":" + std::to_string(mark.line + 1) + ":" + std::to_string(mark.column + 1);
    }
    warnings_->push_back(where + ": " + message);
  }

  double Number(const YAML::Node& node, const std::string& what) {
    return FiniteNumberAt(source_, node, what);
  }
  double Length(const YAML::Node& node, const std::string& what) {
    const double value = Number(node, what);
    if (!IsLengthMm(value)) {
      Fail(node, what + ": expected a length " + kLengthMmRange + ", got " + DescribeNode(node));
    }
    return value;
  }

  double Angle(const YAML::Node& node, const std::string& what) {
    const double value = Number(node, what);
    if (!IsAngleDeg(value)) {
      Fail(node, what + ": expected an angle " + kAngleDegRange + ", got " + DescribeNode(node));
    }
    return DegToRad(value);
  }

  // A value in degrees that reads as a right or straight angle in radians.
  static bool RadianLike(double deg) {
    return std::abs(std::abs(deg) - kPi / 2) < 1e-3 || std::abs(std::abs(deg) - kPi) < 1e-3;
  }

  // Twists copied in radians from a table that prints them so (alpha:
  // -1.5708 for a right angle): every |alpha| within π "degrees" and one a
  // right or straight angle in radians. No arm is built with such twists.
  void WarnTwistsInRadians(const YAML::Node& links, const ArmModel& model) {
    int right_angle = -1;
    for (size_t i = 0; i < model.links.size(); ++i) {
      const double alpha = std::abs(RadToDeg(model.links[i].alpha));
      if (alpha > kPi + 1e-3) return;
      if (right_angle < 0 && RadianLike(alpha)) {
        right_angle = static_cast<int>(i);
      }
    }
    if (right_angle < 0) return;
    const double alpha = RadToDeg(model.links[right_angle].alpha);
    const std::string what = "links[" + std::to_string(right_angle + 1) + "].alpha";
    Warn(links[right_angle]["alpha"],
         what + " is " + FormatPrintf("%.6g", alpha) +
             " and every twist lies within ±π: radians? Model angles are in degrees (" +
             FormatPrintf("%.6g", alpha) + " rad is " + FormatPrintf("%.4g", alpha * 180.0 / kPi) +
             "°)");
  }

  // Joint limits in radians ([-3.1416, 3.1416] for a full turn): every limit
  // within ±π "degrees" and one a right or straight angle in radians; such
  // limits would hold the arm within a few degrees.
  void WarnLimitsInRadians(const YAML::Node& limits, const ArmModel& model) {
    int joint = -1;
    for (size_t i = 0; i < model.joint_limits.size(); ++i) {
      const double min = RadToDeg(model.joint_limits[i].min);
      const double max = RadToDeg(model.joint_limits[i].max);
      if (std::abs(min) > kPi + 1e-3 || std::abs(max) > kPi + 1e-3) return;
      if (joint < 0 && (RadianLike(min) || RadianLike(max))) joint = static_cast<int>(i);
    }
    if (joint < 0) return;
    Warn(limits[joint], "joint_limits_deg[" + std::to_string(joint + 1) + "] is [" +
                            FormatPrintf("%.6g", RadToDeg(model.joint_limits[joint].min)) + ", " +
                            FormatPrintf("%.6g", RadToDeg(model.joint_limits[joint].max)) +
                            "] and every limit lies within ±π: radians? Joint limits are in "
                            "degrees, and these would hold each joint within a few");
  }

  // Checks that `map` is a mapping with no duplicate keys, warns about keys
  // outside `known` (fails, with unknown_is_error), and fails when a key of
  // `required` is missing.
  void CheckKeys(const YAML::Node& map, const std::string& what, const std::set<std::string>& known,
                 const std::vector<std::string>& required, bool unknown_is_error = false) {
    if (!map.IsMap()) Fail(map, what + ": expected a mapping, got " + DescribeNode(map));
    std::set<std::string> seen;
    for (const auto& entry : map) {
      if (!entry.first.IsScalar()) Fail(entry.first, what + ": keys must be names");
      const std::string key = entry.first.Scalar();
      if (!seen.insert(key).second) {
        Fail(entry.first, what + ": duplicate key \"" + key + "\"");
      }
      if (!known.count(key)) {
        std::string keys;
        for (const std::string& k : known) keys += (keys.empty() ? "" : ", ") + k;
        if (unknown_is_error) {
          Fail(entry.first, what + ": unknown key \"" + key + "\" (expected " + keys + ")");
        }
        Warn(entry.first, what + ": unknown key \"" + key + "\" (ignored)");
      }
    }
    for (const std::string& key : required) {
      if (!seen.count(key)) Fail(map, what + ": missing key \"" + key + "\"");
    }
  }

  ArmModel Parse(const std::string& text) {
    const YAML::Node root = LoadYamlDocument(text, source_);
    if (!root || root.IsNull()) {
      throw InputError(source_,
                       "empty file: expected a model with keys name, "
                       "convention, links and probe");
    }
    CheckKeys(root, "model",
              {"name", "convention", "links", "probe", "joint_limits_deg", "fixed", "comment",
               "covariance", "prior"},
              {"links", "probe"});
    ArmModel model;
    if (root["name"]) {
      if (!root["name"].IsScalar()) Fail(root["name"], "name: expected text");
      model.name = root["name"].Scalar();
    }
    if (root["convention"]) {
      const YAML::Node c = root["convention"];
      if (c.IsScalar() && c.Scalar() == "mdh") {
        model.convention = DhConvention::kModified;
      } else if (!c.IsScalar() || c.Scalar() != "dh") {
        Fail(c, "convention: expected dh (standard, seed eq. 1) or mdh (Craig's modified), got " +
                    DescribeNode(c));
      }
    }
    const YAML::Node links = root["links"];
    if (!links.IsSequence()) {
      Fail(links, "links: expected a list of links, got " + DescribeNode(links));
    }
    if (links.size() < 1 || links.size() > static_cast<size_t>(kMaxJoints)) {
      Fail(links, "links: expected 1 to " + std::to_string(kMaxJoints) + " links, got " +
                      std::to_string(links.size()));
    }
    for (size_t i = 0; i < links.size(); ++i) {
      const YAML::Node link = links[i];
      const std::string what = "links[" + std::to_string(i + 1) + "]";
      // A misspelt key in a link changes the kinematics: an error, not a warning.
      CheckKeys(link, what, {"theta", "d", "a", "alpha", "beta"}, {"theta", "d", "a", "alpha"},
                /*unknown_is_error=*/true);
      DhLink dh;
      dh.theta = Angle(link["theta"], what + ".theta");
      dh.d = Length(link["d"], what + ".d");
      dh.a = Length(link["a"], what + ".a");
      dh.alpha = Angle(link["alpha"], what + ".alpha");
      if (const YAML::Node beta = link["beta"]) {
        if (model.convention == DhConvention::kStandard && i + 1 == links.size()) {
          Fail(FindKey(link, "beta"), what + ": " + kBetaOnLastLink);
        }
        dh.beta = Angle(beta, what + ".beta");
        dh.has_beta = true;
      }
      model.links.push_back(dh);
    }
    WarnTwistsInRadians(links, model);
    const YAML::Node probe = root["probe"];
    // Strict, like a link's keys: a misspelt x would silently move the tip.
    CheckKeys(probe, "probe", {"l", "x", "y"}, {"l"}, /*unknown_is_error=*/true);
    model.probe.l = Length(probe["l"], "probe.l");
    if (probe["x"]) model.probe.x = Length(probe["x"], "probe.x");
    if (probe["y"]) model.probe.y = Length(probe["y"], "probe.y");

    if (const YAML::Node limits = root["joint_limits_deg"]) {
      if (!limits.IsSequence() || limits.size() != links.size()) {
        Fail(limits, "joint_limits_deg: expected one [min, max] per joint (" +
                         std::to_string(links.size()) + "), got " +
                         (limits.IsSequence() ? std::to_string(limits.size()) + " entries"
                                              : DescribeNode(limits)));
      }
      for (size_t i = 0; i < limits.size(); ++i) {
        const YAML::Node pair = limits[i];
        const std::string what = "joint_limits_deg[" + std::to_string(i + 1) + "]";
        if (!pair.IsSequence() || pair.size() != 2) {
          Fail(pair, what + ": expected [min, max], got " + DescribeNode(pair));
        }
        JointLimit limit{Angle(pair[0], what + ".min"), Angle(pair[1], what + ".max")};
        if (!(limit.min < limit.max)) Fail(pair, what + ": min must be below max");
        model.joint_limits.push_back(limit);
      }
      WarnLimitsInRadians(limits, model);
    }
    if (const YAML::Node fixed = root["fixed"]) {
      if (!fixed.IsSequence() && !fixed.IsNull()) {
        Fail(fixed, "fixed: expected a list of parameter names, got " + DescribeNode(fixed));
      }
      std::set<std::string> seen;
      for (size_t i = 0; fixed.IsSequence() && i < fixed.size(); ++i) {
        const YAML::Node name = fixed[i];
        if (!name.IsScalar()) Fail(name, "fixed: expected a parameter name");
        const std::string n = name.Scalar();
        if (!ParseParameterName(n, model)) {
          Fail(name, "fixed: unknown parameter \"" + n + "\" (names are " +
                         ParameterNamesHelp(model) + ")");
        }
        if (!seen.insert(n).second) Fail(name, "fixed: \"" + n + "\" is listed twice");
        model.fixed.push_back(n);
      }
    }
    if (const YAML::Node cov = root["covariance"]) ParseCovariance(cov, &model);
    if (const YAML::Node prior = root["prior"]) ParsePrior(prior, &model);
    std::string why;
    if (!model.IsValid(&why)) throw InputError(source_, why);
    return model;
  }

  // The key node named `key` of `map` (for its position in messages).
  static YAML::Node FindKey(const YAML::Node& map, const std::string& key) {
    for (const auto& entry : map) {
      if (entry.first.IsScalar() && entry.first.Scalar() == key) return entry.first;
    }
    return map;
  }

  // A σ of the prior: a finite number > 0 in `unit`, within the range of a
  // measurement's σ (observations.h; the same numbers in deg for an angle).
  double Sigma(const YAML::Node& node, const std::string& what, const char* unit) {
    const double sigma = Number(node, what);
    if (!(sigma > 0.0)) {
      Fail(node,
           what + ": expected a standard deviation > 0 " + unit + ", got " + DescribeNode(node));
    }
    if (!IsSigmaMm(sigma)) {
      Fail(node, what + ": expected a standard deviation of 1e-6 to 1e6 " + unit + ", got " +
                     DescribeNode(node));
    }
    return sigma;
  }

  // prior: {length_mm, angle_deg, parameters: {name: σ}}, file units.
  void ParsePrior(const YAML::Node& node, ArmModel* model) {
    CheckKeys(node, "prior", {"length_mm", "angle_deg", "parameters"}, {});
    ParameterPrior prior;
    prior.source = source_;
    if (node["length_mm"]) prior.length_mm = Sigma(node["length_mm"], "prior.length_mm", "mm");
    if (node["angle_deg"]) {
      prior.angle_rad = DegToRad(Sigma(node["angle_deg"], "prior.angle_deg", "deg"));
    }
    if (const YAML::Node parameters = node["parameters"]) {
      if (!parameters.IsMap()) {
        Fail(parameters, "prior.parameters: expected a mapping of parameter names to σ, got " +
                             DescribeNode(parameters));
      }
      std::set<std::string> seen;
      for (const auto& entry : parameters) {
        if (!entry.first.IsScalar()) Fail(entry.first, "prior.parameters: keys must be names");
        const std::string name = entry.first.Scalar();
        const auto kind = CalibrationParameterKind(name, *model);
        if (!kind) {
          Fail(entry.first, "prior.parameters: unknown parameter \"" + name + "\" (names are " +
                                ParameterNamesHelp(*model) +
                                ", seat_<id>_x|y|z, base_rx|ry|rz, base_tx|ty|tz)");
        }
        if (!seen.insert(name).second) {
          Fail(entry.first, "prior.parameters: \"" + name + "\" is named twice");
        }
        const std::string what = "prior.parameters." + name;
        const double sigma = FromFileUnits(*kind, Sigma(entry.second, what, FileUnit(*kind)));
        const YAML::Mark mark = entry.first.Mark();
        prior.parameters.push_back({name, sigma, mark.is_null() ? 0 : mark.line + 1,
                                    mark.is_null() ? 0 : mark.column + 1});
      }
    }
    model->prior = std::move(prior);
  }

  // covariance: {parameters: [names], matrix: [[...]]}, file units (deg, mm).
  void ParseCovariance(const YAML::Node& cov, ArmModel* model) {
    CheckKeys(cov, "covariance", {"parameters", "matrix"}, {"parameters", "matrix"});
    const YAML::Node names = cov["parameters"];
    if (!names.IsSequence() || names.size() == 0) {
      Fail(names, "covariance.parameters: expected a list of parameter names");
    }
    ParameterCovariance pc;
    std::vector<ParameterKind> kinds;
    std::set<std::string> seen;
    for (size_t i = 0; i < names.size(); ++i) {
      if (!names[i].IsScalar()) Fail(names[i], "covariance.parameters: expected a name");
      const std::string n = names[i].Scalar();
      const auto id = ParseParameterName(n, *model);
      if (!id) Fail(names[i], "covariance.parameters: unknown parameter \"" + n + "\"");
      if (!seen.insert(n).second) {
        Fail(names[i], "covariance.parameters: \"" + n + "\" is listed twice");
      }
      pc.names.push_back(n);
      kinds.push_back(id->kind);
    }
    const YAML::Node matrix = cov["matrix"];
    const size_t q = pc.names.size();
    if (!matrix.IsSequence() || matrix.size() != q) {
      Fail(matrix, "covariance.matrix: expected " + std::to_string(q) + " rows");
    }
    pc.matrix.resize(q, q);
    for (size_t i = 0; i < q; ++i) {
      const YAML::Node row = matrix[i];
      if (!row.IsSequence() || row.size() != q) {
        Fail(row, "covariance.matrix row " + std::to_string(i + 1) + ": expected " +
                      std::to_string(q) + " numbers");
      }
      for (size_t j = 0; j < q; ++j) {
        const double v = Number(row[j], "covariance.matrix");
        pc.matrix(i, j) = FromFileUnits(kinds[i], FromFileUnits(kinds[j], v));
        if (i == j && v > kMaxCovarianceVariance) {
          const char* unit = FileUnit(kinds[i]);
          Fail(row[j], "covariance.matrix: the variance of " + pc.names[i] + " is " +
                           DescribeNode(row[j]) + ": expected at most 1e200 " + unit +
                           "² (a σ of 1e100 " + unit + ")");
        }
      }
      if (!(pc.matrix(i, i) >= 0.0)) {
        Fail(row, "covariance.matrix: negative variance for " + pc.names[i]);
      }
    }
    const double scale = pc.matrix.cwiseAbs().maxCoeff();
    if ((pc.matrix - pc.matrix.transpose()).cwiseAbs().maxCoeff() > 1e-9 * scale) {
      Fail(matrix, "covariance.matrix: not symmetric");
    }
    // What is left is rounding: averaged away, so the model's matrix is
    // exactly symmetric (ParameterCovariance's invariant).
    pc.matrix = internal::Symmetrized(pc.matrix);
    // Positive semidefinite, as every covariance is: on the correlation scale
    // (each σ to 1), so that the test is independent of units; the margin
    // is far above the rounding of a written matrix.
    const Eigen::VectorXd sigma = pc.matrix.diagonal().cwiseSqrt();
    const Eigen::VectorXd inverse =
        sigma.unaryExpr([](double s) { return s > 0.0 ? 1.0 / s : 1.0; });
    const Eigen::MatrixXd correlation = inverse.asDiagonal() * pc.matrix * inverse.asDiagonal();
    const double smallest =
        Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(correlation, Eigen::EigenvaluesOnly)
            .eigenvalues()
            .minCoeff();
    if (smallest < -1e-6) {
      Fail(matrix,
           "covariance.matrix: not positive semidefinite (its correlation matrix has the "
           "eigenvalue " +
               FormatPrintf("%.3g", smallest) + "): not a covariance");
    }
    model->covariance = pc;
  }

 private:
  std::string source_;
  std::vector<std::string>* warnings_;
};

std::string Yaml(double value) { return FormatFixed(value, kDecimals); }

}  // namespace

ArmModel ParseModel(const std::string& yaml_text, const std::string& source,
                    std::vector<std::string>* warnings) {
  return ModelParser(source, warnings).Parse(yaml_text);
}

ArmModel LoadModel(const std::string& path, std::vector<std::string>* warnings) {
  return ParseModel(ReadYamlFile(path, "model"), path, warnings);
}

std::string ModelToYaml(const ArmModel& model, const std::string& comment) {
  std::ostringstream out;
  // The comment names input paths, which may hold any byte: each line break
  // (LF, CR) starts a new comment line, and bytes that are not UTF-8 become
  // U+FFFD, so that the file always loads again.
  if (!comment.empty()) {
    out << "# ";
    for (const char c : ReplaceInvalidUtf8(comment)) {
      if (c == '\n' || c == '\r') {
        out << "\n# ";
      } else {
        out << c;
      }
    }
    out << "\n";
  }
  out << "name: " << QuoteYaml(model.name) << "\n";
  const bool mdh = model.convention == DhConvention::kModified;
  out << "convention: " << DhConventionName(model.convention) << "\n";
  out << (model.HasBeta() ? "links:  # theta, alpha, beta in deg; d, a in mm"
                          : "links:  # theta, alpha in deg; d, a in mm");
  out << (mdh ? "; row i: alpha_(i-1), a_(i-1), theta_i, d_i\n" : "\n");
  for (const DhLink& link : model.links) {
    // Each convention's own order: dh {theta, d, a, alpha}, mdh {alpha, a, theta, d}.
    const std::string theta = "theta: " + Yaml(RadToDeg(link.theta));
    const std::string d = "d: " + Yaml(link.d);
    const std::string a = "a: " + Yaml(link.a);
    const std::string alpha = "alpha: " + Yaml(RadToDeg(link.alpha));
    out << "  - {"
        << (mdh ? alpha + ", " + a + ", " + theta + ", " + d
                : theta + ", " + d + ", " + a + ", " + alpha);
    if (link.has_beta) out << ", beta: " << Yaml(RadToDeg(link.beta));
    out << "}\n";
  }
  out << "probe: {l: " << Yaml(model.probe.l);
  if (model.probe.x != 0.0 || model.probe.y != 0.0) {
    out << ", x: " << Yaml(model.probe.x) << ", y: " << Yaml(model.probe.y);
  }
  out << "}\n";
  if (!model.joint_limits.empty()) {
    out << "joint_limits_deg:\n";
    for (const JointLimit& limit : model.joint_limits) {
      out << "  - [" << Yaml(RadToDeg(limit.min)) << ", " << Yaml(RadToDeg(limit.max)) << "]\n";
    }
  }
  out << "fixed: [";
  for (size_t i = 0; i < model.fixed.size(); ++i) {
    out << (i ? ", " : "") << model.fixed[i];
  }
  out << "]\n";
  if (model.prior && !model.prior->length_mm && !model.prior->angle_rad &&
      model.prior->parameters.empty()) {
    out << "prior: {}\n";  // read from one with only unknown keys (warned), say
  } else if (model.prior) {
    const ParameterPrior& prior = *model.prior;
    out << "prior:  # 1-sigma tolerances around the nominal values (deg, mm)\n";
    if (prior.length_mm) out << "  length_mm: " << Yaml(*prior.length_mm) << "\n";
    if (prior.angle_rad) out << "  angle_deg: " << Yaml(RadToDeg(*prior.angle_rad)) << "\n";
    if (!prior.parameters.empty()) {
      out << "  parameters: {";
      for (size_t i = 0; i < prior.parameters.size(); ++i) {
        const ParameterPrior::Entry& e = prior.parameters[i];
        const auto kind = CalibrationParameterKind(e.name, model);
        out << (i ? ", " : "") << YamlScalar(e.name) << ": "
            << Yaml(kind ? ToFileUnits(*kind, e.sigma) : e.sigma);
      }
      out << "}\n";
    }
  }
  if (model.covariance) {
    const ParameterCovariance& pc = *model.covariance;
    out << "covariance:  # of the calibrated parameters, file units (deg, mm)\n"
        << "  parameters: [";
    std::vector<ParameterKind> kinds;
    for (size_t i = 0; i < pc.names.size(); ++i) {
      out << (i ? ", " : "") << pc.names[i];
      kinds.push_back(ParseParameterName(pc.names[i], model)->kind);
    }
    out << "]\n  matrix:\n";
    for (size_t i = 0; i < pc.names.size(); ++i) {
      out << "    - [";
      for (size_t j = 0; j < pc.names.size(); ++j) {
        out << (j ? ", " : "")
            << FormatShortest(ToFileUnits(kinds[i], ToFileUnits(kinds[j], pc.matrix(i, j))));
      }
      out << "]\n";
    }
  }
  return out.str();
}

void SaveModel(const ArmModel& model, const std::string& path, const std::string& comment) {
  WriteFileAtomically(path, ModelToYaml(model, comment));
}

}  // namespace armcal::io
