#include "yaml_document.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <yaml-cpp/depthguard.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <optional>
#include <string>

#include "armcal/io/input_error.h"
#include "armcal/io/number_format.h"
#include "armcal/io/text_table.h"

namespace armcal::io {

std::string ReadYamlFile(const std::string& path, const std::string& what) {
  const int fd = open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    throw InputError(path,
                     "cannot open the " + what + " file for reading: " + std::strerror(errno));
  }
  struct stat info;
  if (fstat(fd, &info) == 0 && S_ISDIR(info.st_mode)) {
    close(fd);
    throw InputError(path, "is a directory, expected the " + what + " file");
  }
  std::string text;
  char buffer[65536];
  for (;;) {
    const ssize_t n = read(fd, buffer, sizeof(buffer));
    if (n == 0) break;
    if (n < 0) {
      if (errno == EINTR) continue;
      const int error = errno;
      close(fd);
      throw InputError(path, "cannot read the " + what + " file: " + std::strerror(error));
    }
    if (text.size() + static_cast<size_t>(n) > kMaxYamlFileBytes) {
      close(fd);
      throw InputError(path, "larger than " + std::to_string(kMaxYamlFileBytes >> 20) +
                                 " MiB: not a " + what + " file");
    }
    text.append(buffer, static_cast<size_t>(n));
  }
  close(fd);
  return text;
}

// Where a YAML text's content begins, and where a second document's does
// (1-based lines, 0 for none). Document markers are lines that start with
// "---" or "..." (YAML forbids them inside a scalar).
struct DocumentLines {
  int first_content = 0;
  std::string first_row;  // that line, without its indentation
  int second_document = 0;
};

DocumentLines FindDocumentLines(const std::string& text) {
  DocumentLines found;
  bool ended = false;
  int line = 0;
  for (size_t begin = 0; begin < text.size() && !found.second_document;) {
    size_t end = text.find('\n', begin);
    if (end == std::string::npos) end = text.size();
    std::string row = text.substr(begin, end - begin);
    begin = end + 1;
    ++line;
    if (!row.empty() && row.back() == '\r') row.pop_back();
    const bool marker = (row.rfind("---", 0) == 0 || row.rfind("...", 0) == 0) &&
                        (row.size() == 3 || row[3] == ' ' || row[3] == '\t');
    if (marker) {
      ended |= found.first_content > 0;
      row = row.substr(3);  // "--- {a: 1}" starts a document on its own line
    }
    const size_t first = row.find_first_not_of(" \t");
    if (first == std::string::npos || row[first] == '#' ||
        (!found.first_content && row[first] == '%')) {
      continue;
    }
    if (ended) {
      found.second_document = line;
    } else if (!found.first_content) {
      found.first_content = line;
      found.first_row = row.substr(first);
    }
  }
  return found;
}

YAML::Node LoadYamlDocument(const std::string& text, const std::string& source) {
  if (const size_t bad = FindInvalidUtf8(text)) {
    const size_t offset = bad - 1;  // 0-based
    const size_t newline = offset == 0 ? std::string::npos : text.rfind('\n', offset - 1);
    const size_t line_begin = newline == std::string::npos ? 0 : newline + 1;
    const size_t column = offset - line_begin + 1;
    const int line =
        1 + static_cast<int>(std::count(text.begin(), text.begin() + line_begin, '\n'));
    throw InputError(source, line, static_cast<int>(column),
                     "bytes that are not UTF-8 text (YAML files are read as UTF-8)");
  }
  try {
    // YAML::Load reads the first document and ignores the rest: two files
    // pasted into one would lose the second. (yaml-cpp 0.7's LoadAll never
    // returns on some malformed text: a fuzzer found one.) An empty second
    // document (a trailing '---') holds nothing to lose.
    YAML::Node document = YAML::Load(text);
    const DocumentLines lines = FindDocumentLines(text);
    if (lines.second_document) {
      throw InputError(source, lines.second_document, 1,
                       "a second YAML document (after '---'): the file holds one");
    }
    // yaml-cpp reads some malformed text as an empty document; a written
    // null ("~") is one too, which the callers call empty.
    const std::string& row = lines.first_row;
    const bool written_null = row == "~" || row == "null" || row == "Null" || row == "NULL";
    if (document.IsNull() && lines.first_content && !written_null) {
      throw InputError(source, lines.first_content, 1,
                       "not valid YAML: no value could be read from here on");
    }
    return document;
  } catch (const YAML::DeepRecursion& e) {
    // yaml-cpp's own message for this is "bad file".
    throw InputError(source, e.mark.line + 1, e.mark.column + 1,
                     "YAML nested too deeply (the reader, yaml-cpp, stops at " +
                         std::to_string(e.depth()) + " levels)");
  } catch (const YAML::ParserException& e) {
    throw InputError(source, e.mark.line + 1, e.mark.column + 1,
                     "not valid YAML: " + EscapeControlBytes(e.msg));
  }
}

void FailAt(const std::string& source, const YAML::Node& node, const std::string& message) {
  const YAML::Mark mark = node.Mark();
  if (mark.is_null()) throw InputError(source, message);
  throw InputError(source, mark.line + 1, mark.column + 1, message);
}

std::string DescribeNode(const YAML::Node& node) {
  switch (node.Type()) {
    case YAML::NodeType::Sequence:
      return "a list";
    case YAML::NodeType::Map:
      return "a mapping";
    case YAML::NodeType::Null:
      return "nothing";
    case YAML::NodeType::Scalar:
      return QuoteForMessage(node.Scalar());
    default:
      return "an undefined value";
  }
}

double FiniteNumberAt(const std::string& source, const YAML::Node& node, const std::string& what) {
  if (!node.IsScalar())
    FailAt(source, node, what + ": expected a number, got " + DescribeNode(node));
  const std::optional<double> value = ParseFiniteDouble(node.Scalar());
  if (!value) {
    FailAt(source, node, what + ": expected a finite number, got " + DescribeNode(node));
  }
  return *value;
}

}  // namespace armcal::io
