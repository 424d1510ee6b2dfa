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

/// ", got " and FormatShortest(value): the end of every message that refuses
/// an option's value ("rank_threshold must be in (0, 1), got 2").
std::string GotValue(double value);

/// `value` as std::snprintf(spec, value) prints it (one double conversion).
std::string FormatPrintf(const char* spec, double value);

/// FormatPrintf for text people read (the console and HTML reports): a
/// negative value that rounds to zero prints as zero does, "0.0000" rather
/// than "-0.0000" (the mean error after a best-fit alignment is zero up to
/// rounding, and a sign on it would claim a direction).
std::string FormatForDisplay(const char* spec, double value);

/// A p value for text people read: "p = " and FormatPrintf(spec, p), or
/// "p < 1e-300" where the computed tail probability underflowed (p < 1e-300,
/// 0 included): "p = 0" would claim an impossibility.
std::string FormatPValue(const char* spec, double p);

/// The whole of `text` (surrounding blanks allowed) as a finite double, or
/// nullopt: no partial parses, no NaN or Inf, no hex.
std::optional<double> ParseFiniteDouble(std::string_view text);

/// Shortens `text` for quoting in a message (at most 40 characters).
std::string QuoteForMessage(std::string_view text);

/// A YAML double-quoted scalar that reads back as `text`: control characters
/// as \xNN escapes, and bytes that are not UTF-8 as U+FFFD.
std::string QuoteYaml(std::string_view text);

/// `text` as a YAML scalar that reads back as the same string: bare when it
/// is a plain name (letters, digits and '_', not a null such as "null"),
/// else QuoteYaml's.
std::string YamlScalar(std::string_view text);

/// Whether `text` holds a control byte (below 0x20, or 0x7f). Seat names
/// may not: they appear in messages, reports and CSV fields, one line each.
bool HasControlBytes(std::string_view text);

/// `text` with each control byte (below 0x20, and 0x7f) written as \xNN, an
/// escape that messages and YAML double-quoted scalars both read.
std::string EscapeControlBytes(std::string_view text);

}  // namespace armcal::io
