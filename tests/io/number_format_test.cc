// The writers' number formats (std::to_chars, snprintf) and the strict
// reader, on random and awkward values.
#include "armcal/io/number_format.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <random>
#include <vector>

#include "armcal/io/text_table.h"

namespace armcal::io {
namespace {

std::vector<double> AwkwardValues() {
  std::vector<double> values = {0.0,
                                -0.0,
                                1.0,
                                -1.0,
                                0.5,
                                0.05,
                                0.15,
                                0.25,
                                2.5,
                                1e-300,
                                1e300,
                                123456789.0,
                                1e-5,
                                9.9999,
                                99.995,
                                0.000125,
                                -7.45,
                                5e-324,
                                1.0 / 3,
                                2.0 / 3,
                                1e15,
                                1e16,
                                1e17,
                                -97.8661,
                                std::numeric_limits<double>::max(),
                                std::numeric_limits<double>::min()};
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> mantissa(-10.0, 10.0);
  std::uniform_int_distribution<int> exponent(-20, 20);
  for (int i = 0; i < 3000; ++i) values.push_back(mantissa(rng) * std::pow(10.0, exponent(rng)));
  // Decimal ties and their neighbours (…5 at the 1st to 8th decimal, or the
  // 2nd to 9th significant digit), exact binary ties (k/2^j), and the
  // values next to powers of ten, where the digit count and %g's style
  // change: the cases where a scaled-and-rounded shortcut would go wrong.
  std::uniform_int_distribution<int> digits(1, 8);
  std::uniform_int_distribution<long long> integer(0, 99999999);
  for (int i = 0; i < 2000; ++i) {
    const int d = digits(rng);
    const double tie = (static_cast<double>(integer(rng)) + 0.5) / std::pow(10.0, d);
    for (double v : {tie, std::nextafter(tie, 0.0), std::nextafter(tie, 1e300)}) {
      values.push_back(v);
      values.push_back(-v);
    }
  }
  for (int j = 1; j <= 12; ++j) {
    for (int k = 1; k < 40; k += 2) values.push_back(k / std::pow(2.0, j));
  }
  for (int e = -12; e <= 18; ++e) {
    const double power = std::pow(10.0, e);
    for (double v : {power, std::nextafter(power, 0.0), std::nextafter(power, 1e300),
                     power * (1 - 5e-7), power * (1 - 5e-5), power * 0.99995, power * 0.9995}) {
      values.push_back(v);
    }
  }
  return values;
}

// FormatFixed is printf's "%.<d>f" without trailing zeros (nor "-0"), and
// parses back to the value rounded to d decimals.
TEST(NumberFormat, FormatFixedIsPrintfWithoutTrailingZeros) {
  for (int decimals : {0, 1, 4, 6, 9, 12}) {
    for (double v : AwkwardValues()) {
      if (std::abs(v) > 1e20) continue;
      char text[512];
      std::snprintf(text, sizeof(text), "%.*f", decimals, v);
      std::string expected = text;
      if (expected.find('.') != std::string::npos) {
        while (expected.back() == '0') expected.pop_back();
        if (expected.back() == '.') expected.pop_back();
      }
      if (expected == "-0") expected = "0";
      ASSERT_EQ(FormatFixed(v, decimals), expected) << decimals << " decimals of " << v;
      ASSERT_EQ(*ParseFiniteDouble(expected), std::strtod(expected.c_str(), nullptr));
    }
  }
  EXPECT_EQ(FormatFixed(376.0, 9), "376");
  EXPECT_EQ(FormatFixed(-89.986, 9), "-89.986");
  EXPECT_EQ(FormatFixed(-1e-12, 6), "0");
}

TEST(NumberFormat, DisplayedNumbersNeverShowANegativeZero) {
  EXPECT_EQ(FormatForDisplay("%.4f", -1e-9), "0.0000");
  EXPECT_EQ(FormatForDisplay("%.4f", -0.0), "0.0000");
  EXPECT_EQ(FormatForDisplay("%9.4f", -0.00004), "   0.0000");
  EXPECT_EQ(FormatForDisplay("%+.2f", -0.001), "+0.00");
  EXPECT_EQ(FormatForDisplay("%g", -0.0), "0");
  EXPECT_EQ(FormatForDisplay("%.0f", -0.4), "0");
  // Values that do not round to zero keep their sign, exponents included.
  EXPECT_EQ(FormatForDisplay("%.4f", -0.00006), "-0.0001");
  EXPECT_EQ(FormatForDisplay("%.3e", -1e-300), "-1.000e-300");
  EXPECT_EQ(FormatForDisplay("%.2g", -0.000123), "-0.00012");
  EXPECT_EQ(FormatForDisplay("%.4f", -2.5), "-2.5000");
  EXPECT_EQ(FormatForDisplay("%.4f", 1e-9), "0.0000");
  EXPECT_EQ(FormatForDisplay("%.2f", -INFINITY), "-inf");
}

TEST(NumberFormat, QuoteForMessageEscapesAndNeverSplitsACharacter) {
  EXPECT_EQ(io::QuoteForMessage("abc"), "\"abc\"");
  EXPECT_EQ(io::QuoteForMessage("a\"b\x01\x7f"), "\"a\\\"b\\x01\\x7f\"");
  EXPECT_EQ(io::QuoteForMessage(std::string(45, 'x')), "\"" + std::string(40, 'x') + "...\"");
  // 39 ASCII bytes, then a two-byte character across the 40-byte limit.
  const std::string text = std::string(39, 'x') + "\xc3\xa9" + "tail";
  EXPECT_EQ(io::QuoteForMessage(text), "\"" + std::string(39, 'x') + "...\"");
  std::string accents;
  for (int i = 0; i < 30; ++i) accents += "\xc3\xa9";
  EXPECT_EQ(io::FindInvalidUtf8(io::QuoteForMessage(accents)), 0u);
  EXPECT_EQ(io::EscapeControlBytes("tab\tnl\n\xc3\xa9"), "tab\\x09nl\\x0a\xc3\xa9");
}

// A tail probability that underflowed is not an impossibility.
TEST(NumberFormat, PValuesThatUnderflowAreBoundsNotZero) {
  EXPECT_EQ(FormatPValue("%.2g", 3.2e-157), "p = 3.2e-157");
  EXPECT_EQ(FormatPValue("%.2g", 0.44), "p = 0.44");
  EXPECT_EQ(FormatPValue("%.2g", 0.0), "p < 1e-300");
  EXPECT_EQ(FormatPValue("%.2g", 4.9e-324), "p < 1e-300");
}

}  // namespace
}  // namespace armcal::io
