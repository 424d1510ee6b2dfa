// The one way armcal's YAML readers (model, seats, artifacts) turn file text
// into a document, and point at a node when it is wrong. Internal to the
// library: public headers do not expose yaml-cpp.
//
//   const YAML::Node root = LoadYamlDocument(text, path);   // throws InputError
//   if (!root["links"]) FailAt(path, root, "missing key \"links\"");
//
// YAML is UTF-8 text here (as armcal's CSV files are): bytes that are not
// UTF-8 are an error at their line and column before yaml-cpp sees them, so
// that no such byte reaches a message, report.json or a written model.
// (yaml-cpp itself refuses escapes of surrogates and of code points beyond
// U+10FFFF, so parsed scalars are UTF-8 too.)
#pragma once

#include <yaml-cpp/yaml.h>

#include <string>

namespace armcal::io {

/// The whole of the YAML file at `path`, `what` naming it in errors ("model",
/// "seat", "artifact"). Throws InputError when it cannot be opened or read, is
/// a directory, or is larger than kMaxYamlFileBytes (no model or artifact
/// file is near that: a device or a wrong path is).
constexpr size_t kMaxYamlFileBytes = 64 << 20;
std::string ReadYamlFile(const std::string& path, const std::string& what);

/// Parses `text`, the contents of `source`, as one YAML document. Throws
/// InputError at the first byte that is not UTF-8, or at yaml-cpp's mark for
/// a syntax error (its message with control bytes escaped).
YAML::Node LoadYamlDocument(const std::string& text, const std::string& source);

/// Throws InputError naming `source` and the node's line and column (just
/// `source` when the node has no mark).
[[noreturn]] void FailAt(const std::string& source, const YAML::Node& node,
                         const std::string& message);

/// How `node` reads in a message: "a list", "a mapping", "nothing" (an empty
/// value), or its text quoted.
std::string DescribeNode(const YAML::Node& node);

/// The finite number `node` holds; otherwise throws at the node
/// "`what`: expected a number, got a list" (or "a finite number, got ".nan"").
double FiniteNumberAt(const std::string& source, const YAML::Node& node, const std::string& what);

}  // namespace armcal::io
