#include "armcal/io/artifacts.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <map>
#include <tuple>

#include "armcal/data/observations.h"
#include "armcal/io/input_error.h"
#include "armcal/io/number_format.h"
#include "armcal/kinematics/arm_model.h"
#include "yaml_document.h"

namespace armcal::io {
namespace {

std::string Text(const std::string& source, const YAML::Node& node, const std::string& what) {
  if (!node.IsScalar() || node.Scalar().empty()) {
    FailAt(source, node, what + ": expected a seat name, got " + DescribeNode(node));
  }
  if (HasControlBytes(node.Scalar())) {
    FailAt(source, node,
           what + ": seat name " + QuoteForMessage(node.Scalar()) + " holds a control character");
  }
  return node.Scalar();
}

double Positive(const std::string& source, const YAML::Node& node, const std::string& what) {
  const double value = FiniteNumberAt(source, node, what);
  if (!(value > 0.0)) {
    FailAt(source, node, what + ": expected a number > 0, got " + DescribeNode(node));
  }
  return value;
}

}  // namespace

std::vector<ArtifactLength> ParseArtifacts(const std::string& yaml_text, const std::string& source,
                                           const std::set<std::string>* known_seats,
                                           std::vector<std::string>* warnings) {
  const YAML::Node root = LoadYamlDocument(yaml_text, source);
  if (!root || root.IsNull()) {
    throw InputError(source, "empty file: expected a list under \"lengths\"");
  }
  if (!root.IsMap()) FailAt(source, root, "expected a mapping with the key \"lengths\"");
  for (const auto& entry : root) {
    if (!entry.first.IsScalar() || entry.first.Scalar() != "lengths") {
      if (warnings) {
        const YAML::Mark m = entry.first.Mark();
        warnings->push_back(source + ":" + std::to_string(m.line + 1) + ":" +
                            std::to_string(m.column + 1) + ": unknown key \"" +
                            (entry.first.IsScalar() ? entry.first.Scalar() : "?") + "\" (ignored)");
      }
    }
  }
  const YAML::Node lengths = root["lengths"];
  if (!lengths) FailAt(source, root, "missing key \"lengths\"");
  if (!lengths.IsSequence() || lengths.size() == 0) {
    FailAt(source, lengths,
           "lengths: expected a non-empty list of {from, to, length_mm, sigma_mm}");
  }
  std::vector<ArtifactLength> out;
  // (seat, seat, length, σ) → the first entry with them: one look-up per entry.
  std::map<std::tuple<std::string, std::string, double, double>, size_t> first_of;
  for (size_t i = 0; i < lengths.size(); ++i) {
    const YAML::Node entry = lengths[i];
    const std::string what = "lengths[" + std::to_string(i + 1) + "]";
    if (!entry.IsMap()) FailAt(source, entry, what + ": expected {from, to, length_mm, sigma_mm}");
    for (const char* key : {"from", "to", "length_mm", "sigma_mm"}) {
      if (!entry[key]) FailAt(source, entry, what + ": missing key \"" + key + "\"");
    }
    for (const auto& kv : entry) {
      const std::string key = kv.first.IsScalar() ? kv.first.Scalar() : "?";
      if (key != "from" && key != "to" && key != "length_mm" && key != "sigma_mm" && warnings) {
        const YAML::Mark m = kv.first.Mark();
        warnings->push_back(source + ":" + std::to_string(m.line + 1) + ":" +
                            std::to_string(m.column + 1) + ": " + what + ": unknown key \"" + key +
                            "\" (ignored)");
      }
    }
    ArtifactLength length;
    length.from = Text(source, entry["from"], what + ".from");
    length.to = Text(source, entry["to"], what + ".to");
    if (length.from == length.to) {
      FailAt(source, entry["to"],
             what + ": from and to name the same seat \"" + length.from + "\"");
    }
    length.length_mm = Positive(source, entry["length_mm"], what + ".length_mm");
    if (!IsLengthMm(length.length_mm)) {
      FailAt(source, entry["length_mm"],
             what + ".length_mm: expected a length " + kLengthMmRange + ", got " +
                 DescribeNode(entry["length_mm"]));
    }
    length.sigma_mm = Positive(source, entry["sigma_mm"], what + ".sigma_mm");
    if (!IsSigmaMm(length.sigma_mm)) {
      FailAt(source, entry["sigma_mm"],
             what + ".sigma_mm: expected a standard deviation of " + kSigmaMmRange + ", got " +
                 DescribeNode(entry["sigma_mm"]));
    }
    length.source = {source, entry.Mark().line + 1};
    if (known_seats) {
      for (const char* key : {"from", "to"}) {
        const std::string seat = entry[key].Scalar();
        if (!known_seats->count(seat)) {
          FailAt(source, entry[key],
                 what + "." + key + ": unknown seat \"" + seat + "\" (no pose touches it)");
        }
      }
    }
    // The same bar written twice by mistake would count twice: its weight
    // doubled. Two measurements of one bar differ in their digits.
    const auto key =
        std::make_tuple(std::min(length.from, length.to), std::max(length.from, length.to),
                        length.length_mm, length.sigma_mm);
    if (const auto [first, inserted] = first_of.emplace(key, i); !inserted && warnings) {
      const YAML::Mark m = entry.Mark();
      warnings->push_back(source + ":" + std::to_string(m.line + 1) + ":" +
                          std::to_string(m.column + 1) + ": " + what + " repeats lengths[" +
                          std::to_string(first->second + 1) + "] (" + length.from + "–" +
                          length.to +
                          ", the same length_mm and sigma_mm): counted as a second "
                          "measurement; remove it if it is a copy");
    }
    out.push_back(length);
  }
  return out;
}

std::map<std::string, Eigen::Vector3d> ParseSeatPositions(
    const std::string& yaml_text, const std::string& source,
    std::map<std::string, SeatPlace>* places) {
  const YAML::Node root = LoadYamlDocument(yaml_text, source);
  if (!root || !root.IsMap() || !root["seats"] || !root["seats"].IsMap() ||
      root["seats"].size() == 0) {
    throw InputError(source, "expected \"seats: {A: [x, y, z], ...}\" with at least one seat");
  }
  std::map<std::string, Eigen::Vector3d> seats;
  for (const auto& entry : root["seats"]) {
    const std::string name = entry.first.IsScalar() ? entry.first.Scalar() : "";
    if (name.empty()) FailAt(source, entry.first, "seats: expected a seat name");
    if (HasControlBytes(name)) {
      FailAt(source, entry.first,
             "seats: seat name " + QuoteForMessage(name) + " holds a control character");
    }
    const YAML::Node xyz = entry.second;
    if (!xyz.IsSequence() || xyz.size() != 3) {
      FailAt(
          source, xyz,
          "seats." + name + ": expected [x, y, z] in mm, got " +
              (xyz.IsSequence() ? "a list of " + std::to_string(xyz.size()) : DescribeNode(xyz)));
    }
    Eigen::Vector3d c;
    for (int k = 0; k < 3; ++k) {
      c[k] = FiniteNumberAt(source, xyz[k], "seats." + name);
      if (!IsLengthMm(c[k])) {
        FailAt(source, xyz[k],
               "seats." + name + ": expected a coordinate " + kLengthMmRange + ", got " +
                   DescribeNode(xyz[k]));
      }
    }
    if (!seats.emplace(name, c).second) FailAt(source, entry.first, "seats: " + name + " twice");
    if (const YAML::Mark mark = entry.first.Mark(); places && !mark.is_null()) {
      (*places)[name] = SeatPlace{mark.line + 1, mark.column + 1};
    }
  }
  return seats;
}

std::map<std::string, Eigen::Vector3d> LoadSeatPositions(const std::string& path,
                                                         std::map<std::string, SeatPlace>* places) {
  return ParseSeatPositions(ReadYamlFile(path, "seat"), path, places);
}

std::string DescribeSeat(const std::string& name, const Eigen::Vector3d& position_mm) {
  return "seat " + name + " at (" + FormatPrintf("%g", position_mm.x()) + ", " +
         FormatPrintf("%g", position_mm.y()) + ", " + FormatPrintf("%g", position_mm.z()) + ") mm";
}

InputError SeatError(const std::string& path, const std::map<std::string, SeatPlace>& places,
                     const std::string& seat, const std::string& message) {
  const auto place = places.find(seat);
  if (place == places.end()) return InputError(path, message);
  return InputError(path, place->second.line, place->second.column, message);
}

std::vector<ArtifactLength> LoadArtifacts(const std::string& path,
                                          const std::set<std::string>* known_seats,
                                          std::vector<std::string>* warnings) {
  return ParseArtifacts(ReadYamlFile(path, "artifact"), path, known_seats, warnings);
}

}  // namespace armcal::io
