#include "armcal/io/number_format.h"

#include <charconv>
#include <cmath>
#include <cstdio>

namespace armcal::io {

char* AppendFixed(double value, int decimals, char* out, char* end) {
  auto result = std::to_chars(out, end, value, std::chars_format::fixed, decimals);
  if (result.ec != std::errc()) return out;
  char* p = result.ptr;
  if (decimals > 0) {
    while (p[-1] == '0') --p;
    if (p[-1] == '.') --p;
  }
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
  auto result = std::from_chars(text.data(), text.data() + text.size(), value,
                                std::chars_format::general);
  if (result.ec != std::errc() || result.ptr != text.data() + text.size()) {
    return std::nullopt;
  }
  if (!std::isfinite(value)) return std::nullopt;
  return value;
}

std::string QuoteForMessage(std::string_view text) {
  std::string out = "\"";
  const size_t limit = 40;
  for (size_t i = 0; i < text.size() && i < limit; ++i) {
    const unsigned char c = static_cast<unsigned char>(text[i]);
    if (c < 0x20 || c == 0x7f) {
      char hex[8];
      std::snprintf(hex, sizeof(hex), "\\x%02x", c);
      out += hex;
    } else if (c == '"') {
      out += "\\\"";
    } else {
      out += static_cast<char>(c);
    }
  }
  if (text.size() > limit) out += "...";
  return out + "\"";
}

}  // namespace armcal::io
