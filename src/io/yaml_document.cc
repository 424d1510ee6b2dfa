#include "yaml_document.h"

#include <algorithm>

#include "armcal/io/input_error.h"
#include "armcal/io/number_format.h"
#include "armcal/io/text_table.h"

namespace armcal::io {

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
    return YAML::Load(text);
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

}  // namespace armcal::io
