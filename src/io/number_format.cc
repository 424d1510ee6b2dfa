#include "armcal/io/number_format.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>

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

std::string FormatPrintf(const char* spec, double value) {
  // Parse "%[+][width].<precision>(f|e|g)" exactly; anything else (or a
  // non-finite value, which to_chars spells differently) goes to snprintf.
  const char* p = spec;
  bool plus = false;
  int width = 0, precision = -1;
  std::chars_format format = std::chars_format::general;
  bool parsed = *p++ == '%';
  if (parsed && *p == '+') plus = true, ++p;
  if (*p == '0') parsed = false;  // zero padding: snprintf's
  while (parsed && *p >= '0' && *p <= '9') width = width * 10 + (*p++ - '0');
  if (parsed && *p == '.') {
    ++p;
    precision = 0;
    while (*p >= '0' && *p <= '9') precision = precision * 10 + (*p++ - '0');
  }
  switch (parsed ? *p++ : 0) {
    case 'f':
      format = std::chars_format::fixed;
      break;
    case 'e':
      format = std::chars_format::scientific;
      break;
    case 'g':
      format = std::chars_format::general;
      break;
    default:
      parsed = false;
  }
  parsed = parsed && *p == '\0' && precision >= 0 && precision <= 40 && width <= 64 &&
           std::isfinite(value);
  char buffer[512];
  if (!parsed) {
    std::snprintf(buffer, sizeof(buffer), spec, value);
    return buffer;
  }
  char* out = buffer;
  if (plus && !std::signbit(value)) *out++ = '+';
  const auto result = std::to_chars(out, buffer + sizeof(buffer), value, format, precision);
  const size_t length = static_cast<size_t>(result.ptr - buffer);
  if (static_cast<int>(length) >= width) return std::string(buffer, length);
  return std::string(static_cast<size_t>(width) - length, ' ') + std::string(buffer, length);
}

namespace {

class FastNumberPut : public std::num_put<char> {
 protected:
  iter_type do_put(iter_type out, std::ios_base& stream, char fill, double value) const override {
    const auto special = std::ios_base::floatfield | std::ios_base::showpos |
                         std::ios_base::showpoint | std::ios_base::uppercase;
    if ((stream.flags() & special) || stream.width() != 0 || !std::isfinite(value) ||
        stream.precision() > 40) {
      return std::num_put<char>::do_put(out, stream, fill, value);
    }
    char buffer[128];
    const auto result =
        std::to_chars(buffer, buffer + sizeof(buffer), value, std::chars_format::general,
                      static_cast<int>(stream.precision()));
    return std::copy(buffer, result.ptr, out);
  }
};

}  // namespace

const std::locale& FastNumberLocale() {
  static const std::locale locale(std::locale::classic(), new FastNumberPut);
  return locale;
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
