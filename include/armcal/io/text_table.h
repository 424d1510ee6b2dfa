// A streaming reader of comma-separated text, shared by every CSV input.
//
// Rules: a UTF-8 byte-order mark at the start is skipped; lines end in LF or
// CRLF; blank lines and lines whose first non-blank character is '#' are
// skipped; fields are separated by ',' and trimmed of blanks; a field may be
// double-quoted ("a, b" and "" for a quote) but may not span lines; a line
// longer than max_line_bytes or bytes that are not UTF-8 are errors. Memory is
// constant in the length of the file (one block of 64 KiB, growing to at most
// max_line_bytes + 64 KiB for long lines).
//
// Thread safety: one reader per thread.
//
//   armcal::io::CsvReader reader("poses.csv");
//   armcal::io::CsvRecord record;
//   while (reader.Next(&record)) use(record.fields);
#pragma once

#include <cstdio>
#include <memory>
#include <new>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace armcal::io {

struct CsvRecord {
  int line = 0;                     // 1-based line number in the file
  std::vector<std::string> fields;  // trimmed, unquoted
  std::vector<int> columns;         // 1-based character column of each field
};

class CsvReader {
 public:
  static constexpr size_t kDefaultMaxLineBytes = 1 << 20;  // 1 MiB

  /// Opens `path` ("-" is standard input); throws InputError when it cannot.
  explicit CsvReader(const std::string& path, size_t max_line_bytes = kDefaultMaxLineBytes);
  /// Reads text in memory (copied); `source` names it in messages.
  static CsvReader FromText(const std::string& text, const std::string& source,
                            size_t max_line_bytes = kDefaultMaxLineBytes);
  CsvReader(CsvReader&& other) noexcept;
  ~CsvReader();
  CsvReader(const CsvReader&) = delete;
  CsvReader& operator=(CsvReader&&) = delete;
  CsvReader& operator=(const CsvReader&) = delete;

  /// Reads the next non-blank, non-comment line; false at end of input.
  /// Throws InputError naming the line and column of a malformed line.
  bool Next(CsvRecord* record);

  const std::string& path() const { return path_; }

 private:
  CsvReader() = default;
  // Reads the next physical line (without its LF) into line_; false at end.
  bool ReadLine();

  std::string path_;
  size_t max_line_bytes_ = kDefaultMaxLineBytes;
  FILE* file_ = nullptr;  // null when reading text in memory
  bool owns_file_ = false;
  // Growing leaves the new bytes uninitialised: fread writes them, and a
  // short file touches only the pages it fills (fresh memory is slow).
  template <typename T>
  struct UninitialisedAllocator : std::allocator<T> {
    template <typename U>
    struct rebind {
      using other = UninitialisedAllocator<U>;
    };
    template <typename U>
    void construct(U* p) noexcept {
      ::new (static_cast<void*>(p)) U;
    }
    template <typename U, typename... Args>
    void construct(U* p, Args&&... args) {
      ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
    }
  };
  // Grows from 64 KiB to max_line_bytes + 64 KiB.
  std::vector<char, UninitialisedAllocator<char>> buffer_;
  size_t begin_ = 0, end_ = 0;
  bool eof_ = false;
  int line_number_ = 0;
  std::string line_;
};

/// Splits one line into fields by the rules above; throws InputError naming
/// `path`:`line_number` for an unterminated quote.
void SplitCsvLine(const std::string& line, const std::string& path, int line_number,
                  CsvRecord* record);

/// `text` as one field that SplitCsvLine reads back: double-quoted, quotes
/// doubled, when it holds a comma, a quote or blanks at either end (RFC
/// 4180); a line break, which no field may span, becomes a space.
std::string CsvField(std::string_view text);
/// The same appended to *out (no allocation of its own).
inline void AppendCsvField(std::string_view text, std::string* out) {
  // armcal_apply calls this for every field it keeps, a million rows a
  // second. Commas, quotes, blanks and line breaks all sort before '-', so
  // one comparison per byte clears the usual field (numbers, names).
  bool plain = true;
  for (char c : text) plain &= static_cast<unsigned char>(c) > ',';
  if (plain) {
    *out += text;
    return;
  }
  bool quote = !text.empty() && (text.front() == ' ' || text.front() == '\t' ||
                                 text.back() == ' ' || text.back() == '\t');
  for (char c : text) quote |= c == ',' || c == '"';
  if (quote) *out += '"';
  for (char c : text) {
    if (c == '\n' || c == '\r') c = ' ';
    *out += c;
    if (c == '"') *out += '"';
  }
  if (quote) *out += '"';
}

/// 0 when `text` is valid UTF-8, else the 1-based byte offset of the first
/// invalid byte.
size_t FindInvalidUtf8(std::string_view text);

/// `text` with every byte that is not part of valid UTF-8 replaced by U+FFFD:
/// for file paths (bytes on Linux) written into UTF-8 reports. Valid text is
/// returned unchanged.
std::string ReplaceInvalidUtf8(std::string text);

}  // namespace armcal::io
