#include "yaml_document.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <yaml-cpp/depthguard.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <string>
#include <vector>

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
    const std::vector<YAML::Node> documents = YAML::LoadAll(text);
    // A second document would be ignored: two files pasted into one. An
    // empty one (a trailing '---') holds nothing to lose.
    for (size_t k = 1; k < documents.size(); ++k) {
      if (documents[k].IsNull()) continue;
      const YAML::Mark mark = documents[k].Mark();
      throw InputError(source, mark.line + 1, mark.column + 1,
                       "a second YAML document (after '---'): the file holds one");
    }
    return documents.empty() ? YAML::Node() : documents[0];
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

}  // namespace armcal::io
