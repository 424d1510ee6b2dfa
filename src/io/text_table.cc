#include "armcal/io/text_table.h"

#include <cerrno>
#include <cstring>
#include <iostream>

#include "armcal/io/input_error.h"

namespace armcal::io {
namespace {

bool IsBlank(char c) { return c == ' ' || c == '\t'; }

}  // namespace

CsvReader::CsvReader(const std::string& path, size_t max_line_bytes)
    : path_(path == "-" ? "<stdin>" : path), max_line_bytes_(max_line_bytes) {
  if (path == "-") {
    in_ = &std::cin;
    return;
  }
  file_ = std::make_unique<std::ifstream>(path, std::ios::binary);
  if (!*file_) {
    throw InputError(path, std::string("cannot open for reading: ") +
                               std::strerror(errno));
  }
  in_ = file_.get();
}

bool CsvReader::Next(CsvRecord* record) {
  while (std::getline(*in_, line_)) {
    ++line_number_;
    if (line_number_ == 1 && line_.compare(0, 3, "\xEF\xBB\xBF") == 0) {
      line_.erase(0, 3);
    }
    if (!line_.empty() && line_.back() == '\r') line_.pop_back();
    if (line_.size() > max_line_bytes_) {
      throw InputError(path_, line_number_, 0,
                       "line is " + std::to_string(line_.size()) +
                           " bytes long, more than the limit of " +
                           std::to_string(max_line_bytes_));
    }
    if (size_t bad = FindInvalidUtf8(line_)) {
      throw InputError(path_, line_number_, static_cast<int>(bad),
                       "bytes that are not UTF-8 text");
    }
    size_t first = 0;
    while (first < line_.size() && IsBlank(line_[first])) ++first;
    if (first == line_.size() || line_[first] == '#') continue;
    SplitCsvLine(line_, path_, line_number_, record);
    return true;
  }
  if (in_->bad()) {
    throw InputError(path_, line_number_ + 1, 0, "read error");
  }
  return false;
}

void SplitCsvLine(const std::string& line, const std::string& path,
                  int line_number, CsvRecord* record) {
  record->line = line_number;
  record->fields.clear();
  record->columns.clear();
  size_t i = 0;
  const size_t n = line.size();
  while (true) {
    while (i < n && IsBlank(line[i])) ++i;
    record->columns.push_back(static_cast<int>(i + 1));
    std::string field;
    if (i < n && line[i] == '"') {
      const size_t open = i;
      ++i;
      bool closed = false;
      while (i < n) {
        if (line[i] == '"') {
          if (i + 1 < n && line[i + 1] == '"') {
            field += '"';
            i += 2;
            continue;
          }
          closed = true;
          ++i;
          break;
        }
        field += line[i++];
      }
      if (!closed) {
        throw InputError(path, line_number, static_cast<int>(open + 1),
                         "unterminated quoted field (a field may not span "
                         "lines)");
      }
      while (i < n && IsBlank(line[i])) ++i;
      if (i < n && line[i] != ',') {
        throw InputError(path, line_number, static_cast<int>(i + 1),
                         "expected ',' after a quoted field, got '" +
                             std::string(1, line[i]) + "'");
      }
    } else {
      const size_t start = i;
      while (i < n && line[i] != ',') ++i;
      size_t end = i;
      while (end > start && IsBlank(line[end - 1])) --end;
      field = line.substr(start, end - start);
    }
    record->fields.push_back(std::move(field));
    if (i >= n) break;
    ++i;  // the comma
  }
}

size_t FindInvalidUtf8(const std::string& text) {
  const size_t n = text.size();
  size_t i = 0;
  while (i < n) {
    const unsigned char c = static_cast<unsigned char>(text[i]);
    int extra = 0;
    unsigned int code = 0;
    if (c < 0x80) {
      ++i;
      continue;
    } else if ((c & 0xE0) == 0xC0) {
      extra = 1;
      code = c & 0x1F;
    } else if ((c & 0xF0) == 0xE0) {
      extra = 2;
      code = c & 0x0F;
    } else if ((c & 0xF8) == 0xF0) {
      extra = 3;
      code = c & 0x07;
    } else {
      return i + 1;
    }
    for (int k = 1; k <= extra; ++k) {
      if (i + k >= n) return i + 1;
      const unsigned char cc = static_cast<unsigned char>(text[i + k]);
      if ((cc & 0xC0) != 0x80) return i + 1;
      code = (code << 6) | (cc & 0x3F);
    }
    static const unsigned int kMinCode[] = {0, 0x80, 0x800, 0x10000};
    if (code < kMinCode[extra] || code > 0x10FFFF ||
        (code >= 0xD800 && code <= 0xDFFF)) {
      return i + 1;
    }
    i += extra + 1;
  }
  return 0;
}

}  // namespace armcal::io
