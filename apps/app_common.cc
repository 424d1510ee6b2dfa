#include "app_common.h"

#include <gflags/gflags.h>
#include <glog/logging.h>

#include <cstring>
#include <exception>
#include <iostream>

#include "armcal/io/input_error.h"
#include "armcal/version.h"
#include "process_heap.h"

namespace armcal::app {
namespace {

void PrintHelp(const char* program, const std::string& usage, const char* flags_file) {
  std::cout << usage << "\n\nFlags:\n";
  std::vector<gflags::CommandLineFlagInfo> flags;
  gflags::GetAllFlags(&flags);
  for (const auto& flag : flags) {
    if (flag.filename != flags_file) continue;
    std::cout << "  --" << flag.name;
    if (flag.type != "bool") std::cout << "=<" << flag.type << ">";
    std::cout << "\n      " << flag.description
              << "\n      (default: " << (flag.default_value.empty() ? "none" : flag.default_value)
              << ")\n";
  }
  std::cout << "  --help\n      Print this text and exit.\n  --version\n"
               "      Print the version and exit.\n\n"
            << program
            << " exits 0 on success and 1 on bad input or usage, with one "
               "line on stderr.\n";
}

}  // namespace

int RunMain(const char* program, const std::string& usage, const char* flags_file, int argc,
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
  // First touches of memory are slow on virtual machines: see process_heap.h.
  ConfigureProcessHeap();
  PopulateStack();
  // Ceres reports failures through glog as well as through return values; the
  // programs report them in words, so glog stays quiet below FATAL.
  FLAGS_minloglevel = google::GLOG_FATAL;
  FLAGS_logtostderr = true;
  google::InitGoogleLogging(program);
  gflags::SetUsageMessage(usage);
  gflags::SetVersionString(kVersion);
  gflags::ParseCommandLineFlags(&argc, &argv, true);
  if (argc > 1) {
    std::cerr << program << ": error: unexpected argument \"" << argv[1]
              << "\" (flags are written --name=value; see --help)\n";
    return 1;
  }
  try {
    return body();
  } catch (const std::exception& e) {
    std::cerr << program << ": error: " << e.what() << "\n";
    return 1;
  }
}

void RequireFlag(const char* name, const std::string& value) {
  if (value.empty()) {
    throw InputError("", std::string("--") + name + " is required (see --help)");
  }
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
