// The exception every armcal reader throws for bad input.
//
// what() is "file:line[:column]: message", where message says what was
// expected and what was found. Front ends print it on one line and exit 1.
//
//   try { model = armcal::io::LoadModel(path); }
//   catch (const armcal::InputError& e) { std::cerr << e.what() << "\n"; }
//
// Thread safety: an immutable value.
#pragma once

#include <stdexcept>
#include <string>

namespace armcal {

class InputError : public std::runtime_error {
 public:
  /// line and column are 1-based; 0 leaves them out of the message.
  InputError(std::string file, int line, int column, const std::string& message);
  /// An error about a file as a whole, or about no file (a flag, say).
  InputError(std::string file, const std::string& message);

  const std::string& file() const { return file_; }
  int line() const { return line_; }
  int column() const { return column_; }
  /// The message without the location prefix.
  const std::string& message() const { return message_; }

 private:
  std::string file_;
  int line_ = 0;
  int column_ = 0;
  std::string message_;
};

}  // namespace armcal
