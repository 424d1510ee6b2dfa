#include "armcal/io/input_error.h"

#include <utility>

namespace armcal {
namespace {

std::string Locate(const std::string& file, int line, int column, const std::string& message) {
  std::string where = file;
  if (line > 0) where += ":" + std::to_string(line);
  if (line > 0 && column > 0) where += ":" + std::to_string(column);
  return where.empty() ? message : where + ": " + message;
}

}  // namespace

InputError::InputError(std::string file, int line, int column, const std::string& message)
    : std::runtime_error(Locate(file, line, column, message)),
      file_(std::move(file)),
      line_(line),
      column_(column),
      message_(message) {}

InputError::InputError(std::string file, const std::string& message)
    : InputError(std::move(file), 0, 0, message) {}

}  // namespace armcal
