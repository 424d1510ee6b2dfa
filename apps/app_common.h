// Shared front-end plumbing of the armcal programs: --help that lists the
// program's own flags with their defaults, flag parsing, and the rule that any
// error is one line on stderr ("<program>: error: <what>") and exit status 1.
#pragma once

#include <functional>
#include <string>
#include <vector>

namespace armcal::app {

/// Parses flags and runs `body`, turning every exception into one stderr line
/// and exit status 1. `usage` is the text --help prints above the flags;
/// `flags_file` is the app's __FILE__ (its flags are the ones listed).
int RunMain(const char* program, const std::string& usage, const char* flags_file, int argc,
            char** argv, const std::function<int()>& body);

/// Throws a usage error unless `value` is non-empty.
void RequireFlag(const char* name, const std::string& value);

/// Throws a usage error with an Options::IsValid message, whose first word,
/// when it is one of the program's flags, becomes "--word" (the options'
/// fields are named as the flags that set them).
[[noreturn]] void ThrowInvalidOptions(const std::string& why);

/// The value of a prior σ flag (--prior_length_mm, --prior_angle_deg):
/// `value` if finite and ≥ 0 (0: the model's), else a usage error naming it.
double PriorSigmaFlag(const char* name, double value, const char* unit);

/// The threads of a --num_threads flag: `value` when 1 to 256, one per core
/// shared among `jobs` when 0, else a usage error.
int ThreadsFlag(int value, int jobs = 1);

/// "a,b, c" → {"a", "b", "c"}; empty items dropped.
std::vector<std::string> SplitList(const std::string& list);

/// Prints "<program>: warning: <text>" for each.
void PrintWarnings(const char* program, const std::vector<std::string>& warnings);

}  // namespace armcal::app
