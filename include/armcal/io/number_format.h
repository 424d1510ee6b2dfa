// Number formatting and strict parsing shared by every writer and reader.
//
// Thread safety: pure functions (no locale dependence); safe to call concurrently.
#pragma once

#include <optional>
#include <string>
#include <string_view>

namespace armcal::io {

/// Fixed-point with `decimals` digits, trailing zeros (and a bare point)
/// removed: 376 → "376", -89.986 → "-89.986". -0 prints as "0".
std::string FormatFixed(double value, int decimals);

/// FormatFixed into [out, end) (no terminator); returns the end of the text.
/// 350 bytes always suffice for |value| < 1e300 and decimals ≤ 15.
char* AppendFixed(double value, int decimals, char* out, char* end);

/// Shortest text that parses back to exactly `value` (std::to_chars).
std::string FormatShortest(double value);

/// The whole of `text` (surrounding blanks allowed) as a finite double, or
/// nullopt: no partial parses, no NaN or Inf, no hex.
std::optional<double> ParseFiniteDouble(std::string_view text);

/// Shortens `text` for quoting in a message (at most 40 characters).
std::string QuoteForMessage(std::string_view text);

}  // namespace armcal::io
