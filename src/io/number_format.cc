#include "armcal/io/number_format.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "armcal/io/text_table.h"

namespace armcal::io {
namespace {

// "12.3400" → "12.34", "5.000" → "5"; text without a point is left alone.
char* StripZeros(char* begin, char* end) {
  if (std::find(begin, end, '.') == end) return end;
  while (end[-1] == '0') --end;
  if (end[-1] == '.') --end;
  return end;
}

}  // namespace

char* AppendFixed(double value, int decimals, char* out, char* end) {
  const auto result = std::to_chars(out, end, value, std::chars_format::fixed, decimals);
  if (result.ec != std::errc()) return out;
  char* p = StripZeros(out, result.ptr);
  if (p - out == 2 && out[0] == '-' && out[1] == '0') {
    out[0] = '0';
    p = out + 1;
  }
  return p;
}

std::string FormatFixed(double value, int decimals) {
  char buffer[512];
  return std::string(buffer, AppendFixed(value, decimals, buffer, buffer + sizeof(buffer)));
}

std::string FormatShortest(double value) {
  char buffer[64];
  auto result = std::to_chars(buffer, buffer + sizeof(buffer), value);
  return std::string(buffer, result.ptr);
}

std::string GotValue(double value) { return ", got " + FormatShortest(value); }

std::string FormatPrintf(const char* spec, double value) {
  char buffer[512];
  std::snprintf(buffer, sizeof(buffer), spec, value);
  return buffer;
}

std::string FormatForDisplay(const char* spec, double value) {
  std::string text = FormatPrintf(spec, value);
  if (!std::signbit(value) || !std::isfinite(value)) return text;
  // The digits before any exponent: all zero means the value rounded to 0.
  const size_t sign = text.find('-');
  if (sign == std::string::npos) return text;
  for (size_t i = sign + 1; i < text.size() && text[i] != 'e' && text[i] != 'E'; ++i) {
    if (text[i] >= '1' && text[i] <= '9') return text;
  }
  return FormatPrintf(spec, 0.0);
}

std::string FormatPValue(const char* spec, double p) {
  return p < 1e-300 ? "p < 1e-300" : "p = " + FormatPrintf(spec, p);
}

std::optional<double> ParseFiniteDouble(std::string_view text) {
  while (!text.empty() && (text.front() == ' ' || text.front() == '\t')) {
    text.remove_prefix(1);
  }
  while (!text.empty() && (text.back() == ' ' || text.back() == '\t')) {
    text.remove_suffix(1);
  }
  if (!text.empty() && text.front() == '+') text.remove_prefix(1);
  if (text.empty()) return std::nullopt;
  // from_chars accepts "inf"/"nan"; only digits, sign, point and exponent may
  // start a number here.
  const char c = text.front();
  if (!((c >= '0' && c <= '9') || c == '-' || c == '.')) return std::nullopt;
  double value = 0.0;
  auto result =
      std::from_chars(text.data(), text.data() + text.size(), value, std::chars_format::general);
  if (result.ec != std::errc() || result.ptr != text.data() + text.size()) {
    return std::nullopt;
  }
  if (!std::isfinite(value)) return std::nullopt;
  return value;
}

std::string QuoteForMessage(std::string_view text) {
  // At most 40 bytes, cut before a UTF-8 continuation byte so that no
  // character is split.
  size_t limit = std::min<size_t>(40, text.size());
  while (limit < text.size() && limit > 0 &&
         (static_cast<unsigned char>(text[limit]) & 0xC0) == 0x80) {
    --limit;
  }
  std::string quoted;
  for (const char c : text.substr(0, limit)) {
    if (c == '"') quoted += '\\';
    quoted += c;
  }
  return "\"" + EscapeControlBytes(quoted) + (text.size() > limit ? "...\"" : "\"");
}

std::string QuoteYaml(std::string_view text) {
  std::string quoted;
  for (const char c : ReplaceInvalidUtf8(std::string(text))) {
    if (c == '"' || c == '\\') quoted += '\\';
    quoted += c;
  }
  return "\"" + EscapeControlBytes(quoted) + "\"";
}

std::string YamlScalar(std::string_view text) {
  const bool plain = !text.empty() && text != "null" && text != "Null" && text != "NULL" &&
                     std::all_of(text.begin(), text.end(), [](char c) {
                       return std::isalnum(static_cast<unsigned char>(c)) || c == '_';
                     });
  return plain ? std::string(text) : QuoteYaml(text);
}

bool HasControlBytes(std::string_view text) {
  return std::any_of(text.begin(), text.end(), [](char c) {
    const unsigned char u = static_cast<unsigned char>(c);
    return u < 0x20 || u == 0x7f;
  });
}

std::string EscapeControlBytes(std::string_view text) {
  static const char kHex[] = "0123456789abcdef";
  std::string out;
  out.reserve(text.size());
  for (const char c : text) {
    const unsigned char u = static_cast<unsigned char>(c);
    if (u < 0x20 || u == 0x7f) {
      out += "\\x";
      out += kHex[u >> 4];
      out += kHex[u & 15];
    } else {
      out += c;
    }
  }
  return out;
}

}  // namespace armcal::io
