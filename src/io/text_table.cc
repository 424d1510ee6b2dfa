#include "armcal/io/text_table.h"

#include <sys/stat.h>

#include <algorithm>
#include <cerrno>
#include <cstdint>
#include <cstring>

#include "armcal/io/input_error.h"

namespace armcal::io {
namespace {

bool IsBlank(char c) { return c == ' ' || c == '\t'; }

}  // namespace

CsvReader::CsvReader(const std::string& path, size_t max_line_bytes)
    : path_(path == "-" ? "<stdin>" : path), max_line_bytes_(max_line_bytes) {
  if (path == "-") {
    file_ = stdin;
  } else {
    file_ = std::fopen(path.c_str(), "rb");
    if (!file_) {
      throw InputError(path, std::string("cannot open for reading: ") + std::strerror(errno));
    }
    owns_file_ = true;
    struct stat info;
    if (fstat(fileno(file_), &info) == 0 && S_ISDIR(info.st_mode)) {
      std::fclose(file_);
      file_ = nullptr;
      throw InputError(path, "is a directory, expected a CSV file");
    }
  }
  // The buffer grows from 64 KiB as lines need it (ReadLine): a small file
  // touches a few pages, not max_line_bytes of zeroed memory.
}

CsvReader CsvReader::FromText(const std::string& text, const std::string& source,
                              size_t max_line_bytes) {
  CsvReader reader;
  reader.path_ = source;
  reader.max_line_bytes_ = max_line_bytes;
  reader.buffer_.assign(text.begin(), text.end());
  reader.end_ = reader.buffer_.size();
  reader.eof_ = true;
  return reader;
}

CsvReader::CsvReader(CsvReader&& other) noexcept
    : path_(std::move(other.path_)),
      max_line_bytes_(other.max_line_bytes_),
      file_(other.file_),
      owns_file_(other.owns_file_),
      buffer_(std::move(other.buffer_)),
      begin_(other.begin_),
      end_(other.end_),
      eof_(other.eof_),
      line_number_(other.line_number_) {
  other.file_ = nullptr;
  other.owns_file_ = false;
}

CsvReader::~CsvReader() {
  if (owns_file_) std::fclose(file_);
}

bool CsvReader::ReadLine() {
  while (true) {
    const char* data = buffer_.data();
    // An empty buffer may have no storage at all: memchr must not see null.
    const void* newline = end_ > begin_ ? std::memchr(data + begin_, '\n', end_ - begin_) : nullptr;
    if (newline) {
      const size_t stop = static_cast<const char*>(newline) - data;
      line_.assign(data + begin_, stop - begin_);
      begin_ = stop + 1;
      return true;
    }
    if (eof_) {
      if (begin_ == end_) return false;
      line_.assign(data + begin_, end_ - begin_);  // last line without LF
      begin_ = end_;
      return true;
    }
    if (end_ - begin_ > max_line_bytes_ + 1) {
      throw InputError(
          path_, line_number_ + 1, 0,
          "line is longer than the limit of " + std::to_string(max_line_bytes_) + " bytes");
    }
    // Move the partial line to the front and read more; a full buffer
    // doubles, up to max_line_bytes + 64 KiB (the check above stops a
    // longer line before that).
    if (end_ > begin_) std::memmove(buffer_.data(), buffer_.data() + begin_, end_ - begin_);
    end_ -= begin_;
    begin_ = 0;
    if (end_ == buffer_.size()) {
      const size_t limit = max_line_bytes_ + (64 << 10);
      buffer_.resize(std::min(limit, std::max<size_t>(2 * buffer_.size(), 64 << 10)));
    }
    const size_t got = std::fread(buffer_.data() + end_, 1, buffer_.size() - end_, file_);
    if (got == 0) {
      if (std::ferror(file_)) {
        throw InputError(path_, line_number_ + 1, 0,
                         std::string("cannot read: ") + std::strerror(errno));
      }
      eof_ = true;
    }
    end_ += got;
  }
}

bool CsvReader::Next(CsvRecord* record) {
  while (ReadLine()) {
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
      throw InputError(path_, line_number_, static_cast<int>(bad), "bytes that are not UTF-8 text");
    }
    size_t first = 0;
    while (first < line_.size() && IsBlank(line_[first])) ++first;
    if (first == line_.size() || line_[first] == '#') continue;
    SplitCsvLine(line_, path_, line_number_, record);
    return true;
  }
  return false;
}

std::string CsvField(std::string_view text) {
  std::string field;
  AppendCsvField(text, &field);
  return field;
}

void SplitCsvLine(const std::string& line, const std::string& path, int line_number,
                  CsvRecord* record) {
  // Fields are assigned into the record's existing strings so that a reader
  // loop allocates nothing once the strings have grown.
  record->line = line_number;
  size_t count = 0;
  auto next_field = [record, &count]() -> std::string& {
    if (count == record->fields.size()) {
      record->fields.emplace_back();
      record->columns.push_back(0);
    }
    return record->fields[count++];
  };
  size_t i = 0;
  const size_t n = line.size();
  while (true) {
    while (i < n && IsBlank(line[i])) ++i;
    const int column = static_cast<int>(i + 1);
    std::string& field = next_field();
    record->columns[count - 1] = column;
    if (i < n && line[i] == '"') {
      const size_t open = i;
      ++i;
      bool closed = false;
      field.clear();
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
        throw InputError(
            path, line_number, static_cast<int>(i + 1),
            "expected ',' after a quoted field, got '" + std::string(1, line[i]) + "'");
      }
    } else {
      const size_t start = i;
      while (i < n && line[i] != ',') ++i;
      size_t end = i;
      while (end > start && IsBlank(line[end - 1])) --end;
      field.assign(line, start, end - start);
    }
    if (i >= n) break;
    ++i;  // the comma
  }
  record->fields.resize(count);
  record->columns.resize(count);
}

size_t FindInvalidUtf8(std::string_view text) {
  const size_t n = text.size();
  size_t i = 0;
  // ASCII fast path, eight bytes at a time.
  while (i + 8 <= n) {
    uint64_t word;
    std::memcpy(&word, text.data() + i, 8);
    if (word & 0x8080808080808080ULL) break;
    i += 8;
  }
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
    if (code < kMinCode[extra] || code > 0x10FFFF || (code >= 0xD800 && code <= 0xDFFF)) {
      return i + 1;
    }
    i += extra + 1;
  }
  return 0;
}

std::string ReplaceInvalidUtf8(std::string text) {
  size_t bad = FindInvalidUtf8(text);
  if (bad == 0) return text;
  std::string out;
  out.reserve(text.size() + 8);
  size_t begin = 0;  // the part of `text` not yet copied
  while (bad != 0) {
    out.append(text, begin, bad - 1);
    out += "\xEF\xBF\xBD";  // U+FFFD
    begin += bad;
    bad = FindInvalidUtf8(std::string_view(text).substr(begin));
  }
  out.append(text, begin, std::string::npos);
  return out;
}

}  // namespace armcal::io
