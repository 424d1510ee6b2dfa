#include "armcal/io/number_format.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>

namespace armcal::io {
namespace {

constexpr double kPow10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                               1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                               1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
constexpr uint64_t kPow10Int[17] = {1ull,
                                    10ull,
                                    100ull,
                                    1000ull,
                                    10000ull,
                                    100000ull,
                                    1000000ull,
                                    10000000ull,
                                    100000000ull,
                                    1000000000ull,
                                    10000000000ull,
                                    100000000000ull,
                                    1000000000000ull,
                                    10000000000000ull,
                                    100000000000000ull,
                                    1000000000000000ull,
                                    10000000000000000ull};

// round(magnitude · 10^shift) into *n when that rounding is certain in
// double arithmetic: 10^|shift| ≤ 10^22 is exact, so the one product or
// quotient carries an error of at most half an ulp, and the result is
// refused when its fraction is that close to ½ (a tie, or nearly one) or it
// is too large for exact integers. Refusals go to std::to_chars.
bool RoundScaled(double magnitude, int shift, uint64_t* n) {
  if (shift > 22 || shift < -22) return false;
  const double y = shift >= 0 ? magnitude * kPow10[shift] : magnitude / kPow10[-shift];
  if (!(y < 4e15)) return false;
  const double whole = std::floor(y);
  const double fraction = y - whole;  // exact below 2^52
  if (std::abs(fraction - 0.5) <= y * 0x1p-51) return false;
  *n = static_cast<uint64_t>(whole) + (fraction > 0.5 ? 1 : 0);
  return true;
}

// Writes n (< 10^17) with exactly `digits` digits (leading zeros), returns the end.
char* WriteDigits(uint64_t n, int digits, char* out) {
  for (int i = digits - 1; i >= 0; --i) {
    out[i] = static_cast<char>('0' + n % 10);
    n /= 10;
  }
  return out + digits;
}

int CountDigits(uint64_t n) {
  int digits = 1;
  while (digits < 17 && n >= kPow10Int[digits]) ++digits;
  return digits;
}

// n / 10^decimals as fixed-point text.
char* WriteFixed(uint64_t n, int decimals, char* out) {
  const int digits = std::max(CountDigits(n), decimals + 1);
  char* end = WriteDigits(n, digits, out);
  if (decimals == 0) return end;
  std::memmove(end - decimals + 1, end - decimals, static_cast<size_t>(decimals));
  end[-decimals] = '.';
  return end + 1;
}

char* StripZeros(char* begin, char* end) {
  if (std::find(begin, end, '.') == end) return end;
  while (end[-1] == '0') --end;
  if (end[-1] == '.') --end;
  return end;
}

// printf's %.<precision>(f|e|g) of a finite value into out (64 bytes are
// enough), fast for the usual magnitudes and precisions; nullptr when the
// value needs the general algorithm (std::to_chars).
char* FastFormat(double value, char conversion, int precision, char* out) {
  const double magnitude = std::abs(value);
  if (std::signbit(value)) *out++ = '-';
  uint64_t n = 0;
  if (conversion == 'f') {
    if (!RoundScaled(magnitude, precision, &n)) return nullptr;
    return WriteFixed(n, precision, out);
  }
  // e and g: `significant` digits and the decimal exponent x of the value
  // rounded to them (the one with 10^(significant−1) ≤ n < 10^significant).
  const int significant = conversion == 'e' ? precision + 1 : std::max(precision, 1);
  if (significant > 16) return nullptr;
  int x = 0;
  if (magnitude != 0.0) {
    x = static_cast<int>(std::floor(std::log10(magnitude)));
    for (int attempt = 0;; ++attempt) {
      if (attempt == 3 || !RoundScaled(magnitude, significant - 1 - x, &n)) return nullptr;
      if (n >= kPow10Int[significant]) {
        ++x;
      } else if (n < kPow10Int[significant - 1]) {
        --x;
      } else {
        break;
      }
    }
  }
  char* const begin = out;  // after the sign
  if (conversion == 'g' && x >= -4 && x < significant) {
    return StripZeros(begin, WriteFixed(n, significant - 1 - x, out));
  }
  out = WriteFixed(n, significant - 1, out);
  if (conversion == 'g') out = StripZeros(begin, out);
  *out++ = 'e';
  *out++ = x < 0 ? '-' : '+';
  return WriteDigits(static_cast<uint64_t>(std::abs(x)), std::abs(x) >= 100 ? 3 : 2, out);
}

// std::to_chars(value, format, precision) with the fast path first.
char* ToChars(double value, std::chars_format format, int precision, char* out, char* end) {
  const char conversion = format == std::chars_format::fixed        ? 'f'
                          : format == std::chars_format::scientific ? 'e'
                                                                    : 'g';
  if (end - out >= 64 && std::isfinite(value)) {
    if (char* fast = FastFormat(value, conversion, precision, out)) return fast;
  }
  const auto result = std::to_chars(out, end, value, format, precision);
  return result.ec == std::errc() ? result.ptr : nullptr;
}

}  // namespace

char* AppendFixed(double value, int decimals, char* out, char* end) {
  char* p = ToChars(value, std::chars_format::fixed, decimals, out, end);
  if (p == nullptr) return out;
  p = StripZeros(out, p);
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
  const size_t length =
      static_cast<size_t>(ToChars(value, format, precision, out, buffer + sizeof(buffer)) - buffer);
  if (static_cast<int>(length) >= width) return std::string(buffer, length);
  return std::string(static_cast<size_t>(width) - length, ' ') + std::string(buffer, length);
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
    const char* end =
        ToChars(value, std::chars_format::general, static_cast<int>(stream.precision()), buffer,
                buffer + sizeof(buffer));
    if (end == nullptr) return std::num_put<char>::do_put(out, stream, fill, value);
    return std::copy(static_cast<const char*>(buffer), end, out);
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
