#include "app_common.h"

#include <gflags/gflags.h>
#include <glog/logging.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <exception>
#include <iostream>
#include <new>
#include <thread>

#include "armcal/data/observations.h"
#include "armcal/io/input_error.h"
#include "armcal/io/number_format.h"
#include "armcal/version.h"

namespace armcal::app {
namespace {

// gflags prints a double's default with 17 digits (0.05 as
// 0.050000000000000003); 15 give back the literal in the source.
std::string DefaultText(const gflags::CommandLineFlagInfo& flag) {
  if (flag.default_value.empty()) return "none";
  if (flag.type != "double") return flag.default_value;
  char text[32];
  std::snprintf(text, sizeof(text), "%.15g", std::strtod(flag.default_value.c_str(), nullptr));
  return text;
}

void PrintHelp(const char* program, const std::string& usage, const char* flags_file) {
  std::cout << usage << "\n\nFlags:\n";
  std::vector<gflags::CommandLineFlagInfo> flags;
  gflags::GetAllFlags(&flags);
  for (const auto& flag : flags) {
    if (flag.filename != flags_file) continue;
    std::cout << "  --" << flag.name;
    if (flag.type != "bool") std::cout << "=<" << flag.type << ">";
    std::cout << "\n      " << flag.description << "\n      (default: " << DefaultText(flag)
              << ")\n";
  }
  std::cout << "  --help\n      Print this text and exit.\n  --version\n"
               "      Print the version and exit.\n\n"
            << program
            << " exits 0 on success and 1 on bad input or usage, with one "
               "line on stderr.\n";
}

// What a flag of gflags' `type` accepts, for the error line.
std::string Expected(const std::string& type) {
  if (type == "bool") return "true or false";
  if (type == "int32") return "an integer from -2147483648 to 2147483647";
  if (type == "uint32") return "an integer from 0 to 4294967295";
  if (type == "int64") return "an integer from -9223372036854775808 to 9223372036854775807";
  if (type == "uint64") return "an integer from 0 to 18446744073709551615";
  if (type == "double") return "a number";
  return "a value the flag accepts";
}

// gflags reports command-line mistakes in its own words ("ERROR: unknown
// command line flag 'x'") and exits; the programs' rule is one
// "<program>: error: ..." line. So the arguments are first walked the way
// gflags walks them (gflags.cc, ParseNewCommandLineFlags: "-x" or "--x",
// "=value" or the next argument as a non-bool flag's value, "--nox" for a
// bool x, "--" ends the flags), each value tried with SetCommandLineOption
// (gflags' own parsing and validators; gflags sets the same values again
// afterwards). Returns the first mistake, or "" when gflags will accept the
// line. --flagfile, --fromenv, --tryfromenv and --undefok change what is
// allowed and are left to gflags.
std::string CommandLineMistake(int argc, char** argv) {
  // "-x" or "--x" → "x".
  auto without_dashes = [](const char* arg) { return arg + (arg[1] == '-' ? 2 : 1); };
  for (int i = 1; i < argc; ++i) {
    if (argv[i][0] != '-') continue;
    const char* name = without_dashes(argv[i]);
    if (!std::strncmp(name, "flagfile", 8) || !std::strncmp(name, "fromenv", 7) ||
        !std::strncmp(name, "tryfromenv", 10) || !std::strncmp(name, "undefok", 7)) {
      return "";
    }
  }
  for (int i = 1; i < argc; ++i) {
    const char* arg = argv[i];
    if (arg[0] != '-' || arg[1] == '\0') continue;  // an argument, reported later
    const std::string text = arg;
    arg = without_dashes(arg);
    if (*arg == '\0') break;  // "--"
    const char* equals = std::strchr(arg, '=');
    const std::string key = equals ? std::string(arg, equals) : std::string(arg);
    gflags::CommandLineFlagInfo info;
    if (!gflags::GetCommandLineFlagInfo(key.c_str(), &info)) {
      if (key.rfind("no", 0) == 0 && gflags::GetCommandLineFlagInfo(key.c_str() + 2, &info)) {
        if (info.type == "bool") continue;  // --nox: x = false
        return text + ": --" + info.name + " takes a value (--" + info.name + "=<" + info.type +
               ">), it is not switched on or off";
      }
      return "unknown flag " + std::string(argv[i], arg - argv[i]) + key + " (see --help)";
    }
    std::string value;
    if (equals) {
      value = equals + 1;
    } else if (info.type == "bool") {
      continue;
    } else if (i + 1 < argc) {
      value = argv[++i];
    } else {
      return text + " needs a value (--" + info.name + "=<" + info.type + ">)";
    }
    if (gflags::SetCommandLineOption(info.name.c_str(), value.c_str()).empty()) {
      return "--" + info.name + ": expected " + Expected(info.type) + ", got \"" + value + "\"";
    }
  }
  return "";
}

// The console output is part of the result (a plan's table, a calibration's
// summary, armcal_apply --out=-): a program whose standard output could not
// be written says so and fails, as `> /dev/full` should.
int FlushStandardOutput(const char* program, int status) {
  if (status != 0) return status;  // its error is said already
  std::cout.flush();
  errno = 0;
  if (std::fflush(stdout) == 0 && !std::ferror(stdout) && std::cout.good()) return status;
  std::cerr << program << ": error: cannot write to standard output"
            << (errno ? std::string(": ") + std::strerror(errno) : std::string()) << "\n";
  return 1;
}

int RunBody(const char* program, const std::string& usage, const char* flags_file, int argc,
            char** argv, const std::function<int()>& body) {
  for (int i = 1; i < argc; ++i) {
    const char* a = argv[i];
    if (!std::strcmp(a, "--help") || !std::strcmp(a, "-help") || !std::strcmp(a, "-h") ||
        !std::strcmp(a, "--helpfull") || !std::strcmp(a, "--helpshort")) {
      PrintHelp(program, usage, flags_file);
      return 0;
    }
    if (!std::strcmp(a, "--version") || !std::strcmp(a, "-version")) {
      std::cout << program << " " << kVersion << "\n";
      return 0;
    }
  }
  // Ceres reports failures through glog as well as through return values; the
  // programs report them in words, so glog stays quiet below FATAL.
  FLAGS_minloglevel = google::GLOG_FATAL;
  FLAGS_logtostderr = true;
  google::InitGoogleLogging(program);
  gflags::SetUsageMessage(usage);
  gflags::SetVersionString(kVersion);
  if (const std::string mistake = CommandLineMistake(argc, argv); !mistake.empty()) {
    std::cerr << program << ": error: " << mistake << "\n";
    return 1;
  }
  gflags::ParseCommandLineFlags(&argc, &argv, true);
  if (argc > 1) {
    std::cerr << program << ": error: unexpected argument \"" << argv[1]
              << "\" (flags are written --name=value; see --help)\n";
    return 1;
  }
  try {
    return body();
  } catch (const std::bad_alloc&) {
    std::cerr << program << ": error: out of memory: the inputs are too large for this machine\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << program << ": error: " << e.what() << "\n";
    return 1;
  }
}

}  // namespace

int RunMain(const char* program, const std::string& usage, const char* flags_file, int argc,
            char** argv, const std::function<int()>& body) {
  return FlushStandardOutput(program, RunBody(program, usage, flags_file, argc, argv, body));
}

void RequireFlag(const char* name, const std::string& value) {
  if (value.empty()) {
    throw InputError("", std::string("--") + name + " is required (see --help)");
  }
}

void ThrowInvalidOptions(const std::string& why) {
  const std::string word = why.substr(0, why.find(' '));
  gflags::CommandLineFlagInfo flag;
  const bool is_flag = !word.empty() && gflags::GetCommandLineFlagInfo(word.c_str(), &flag);
  throw InputError("", (is_flag ? "--" : "") + why);
}

double PriorSigmaFlag(const char* name, double value, const char* unit) {
  if (value != 0.0 && !IsSigmaMm(value)) {  // the same numbers in deg for an angle
    throw InputError("", std::string("--") + name + " must be a σ of 1e-6 to 1e6 " + unit +
                             " (0: the model's), got " + io::FormatShortest(value));
  }
  return value;
}

int ThreadsFlag(int value, int jobs) {
  if (value < 0 || value > 256) {
    throw InputError("",
                     "--num_threads must be 0 (one per core) to 256, got " + std::to_string(value));
  }
  if (value > 0) return value;
  const int cores = std::max(1u, std::thread::hardware_concurrency());
  return std::max(1, std::min(256, cores / std::max(1, jobs)));
}

std::vector<std::string> SplitList(const std::string& list) {
  std::vector<std::string> items;
  std::string item;
  auto flush = [&] {
    const size_t b = item.find_first_not_of(" \t");
    const size_t e = item.find_last_not_of(" \t");
    if (b != std::string::npos) items.push_back(item.substr(b, e - b + 1));
    item.clear();
  };
  for (char c : list) {
    if (c == ',')
      flush();
    else
      item += c;
  }
  flush();
  return items;
}

void PrintWarnings(const char* program, const std::vector<std::string>& warnings) {
  // One write per line: stderr is unbuffered, and each piece streamed to it
  // would be a system call of its own.
  for (const std::string& w : warnings) {
    std::cerr << (std::string(program) + ": warning: " + w + "\n") << std::flush;
  }
}

}  // namespace armcal::app
