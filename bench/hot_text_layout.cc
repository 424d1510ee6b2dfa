// Which input sections of a program's code a run executed, as lines of a
// GNU ld script (cmake/hot_text.ld), in the order of the program's link
// (so that a list made from a program linked with it comes out the same):
//
//   *libceres.a:problem_impl.cc.o(.text)
//   *libarmcal_program_archive.a:calibrator.cc.o(.text._ZN6armcal9Calibrate…)
//
//   hot_text_layout <program.map> <nm of the program> <callgrind.out>
//
// Inputs: the program's link map (ld -Map), its symbols (`nm`), and a run's
// callgrind output with every executed instruction (valgrind
// --tool=callgrind --dump-instr=yes --compress-pos=no --compress-strings=no
// --demangle=no; scripts/hot_text.sh). Callgrind gives some blocks of a
// static PIE program's code as offsets and others at the load address; each
// block's base is found from its first function with a unique symbol name,
// whose entry (the lowest executed address of a called function) is the
// symbol's offset.
//
// Why: on the machines armcal runs on, each first touch of a 64 KB window
// of code is a page fault of ~20 µs; a run executes ~1.7 MB of code spread
// over 8 MB. Linked together, that code is reached with half the faults
// (docs/PERFORMANCE.md).
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

namespace {

struct InputSection {
  std::string name;  // ".text._ZN…"
  uint64_t address = 0;
  uint64_t size = 0;
  std::string file;  // "/usr/lib/…/libceres.a(problem_impl.cc.o)" or "….o"
  bool executed = false;
};

// Hexadecimal with or without 0x.
bool ParseHex(const std::string& text, uint64_t* value) {
  if (text.empty()) return false;
  size_t used = 0;
  try {
    *value = std::stoull(text, &used, 16);
  } catch (const std::exception&) {
    return false;
  }
  return used == text.size();
}

// The input sections of the map's code output sections (.text and one
// earlier hot-code section, if the program was linked with one).
std::vector<InputSection> ReadMap(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::vector<InputSection> sections;
  std::string line, pending;
  bool in_code = false;
  while (std::getline(in, line)) {
    if (!line.empty() && line[0] == '.') {  // an output section starts
      in_code =
          line.rfind(".text ", 0) == 0 || line.rfind(".text.armcal_hot", 0) == 0 || line == ".text";
      pending.clear();
      continue;
    }
    if (!in_code || line.size() < 2 || line[0] != ' ') continue;
    std::istringstream fields(line);
    std::string first;
    fields >> first;
    InputSection s;
    std::string address, size;
    if (first.rfind(".text", 0) == 0) {
      if (!(fields >> address)) {  // a long name: the numbers follow on the next line
        pending = first;
        continue;
      }
      s.name = first;
      fields >> size;
    } else if (!pending.empty() && first.rfind("0x", 0) == 0) {
      s.name = pending;
      address = first;
      fields >> size;
    } else {
      pending.clear();
      continue;
    }
    pending.clear();
    std::getline(fields >> std::ws, s.file);
    if (s.file.empty() || !ParseHex(address.substr(2), &s.address) ||
        !ParseHex(size.substr(2), &s.size) || s.size == 0) {
      continue;
    }
    sections.push_back(s);
  }
  std::sort(sections.begin(), sections.end(),
            [](const InputSection& a, const InputSection& b) { return a.address < b.address; });
  return sections;
}

// "*libceres.a:problem_impl.cc.o" or "*calibrator.cc.o": the file part of a
// linker-script input section description.
std::string FilePattern(const std::string& file) {
  const size_t open = file.rfind('(');
  if (open != std::string::npos && file.back() == ')') {
    const std::string archive = file.substr(0, open);
    const std::string member = file.substr(open + 1, file.size() - open - 2);
    return "*" + archive.substr(archive.find_last_of('/') + 1) + ":" + member;
  }
  return "*" + file.substr(file.find_last_of('/') + 1);
}

// The run took one variant of each function chosen by the CPU (an IFUNC);
// another machine takes another (valgrind's CPU has no AVX-512): all
// variants count as executed. glibc's are archive members named
// <function>-<variant>.o (strlen-avx2.o, strlen-evex.o, …), GCC's
// target_clones are sections <name>.<target> beside <name>.resolver.
void MarkVariants(std::vector<InputSection>* sections) {
  std::set<std::string> families;  // keys of the families a run entered
  auto family = [](const InputSection& s) -> std::string {
    const std::string resolver = ".resolver";
    if (s.name.size() > resolver.size() &&
        s.name.compare(s.name.size() - resolver.size(), resolver.size(), resolver) == 0) {
      return s.file + "|" + s.name.substr(0, s.name.size() - resolver.size() + 1);
    }
    const size_t open = s.file.rfind('(');
    if (open == std::string::npos || s.file.back() != ')') return "";
    const std::string archive = s.file.substr(s.file.find_last_of('/', open) + 1,
                                              open - s.file.find_last_of('/', open) - 1);
    if (archive.rfind("libc.", 0) != 0 && archive.rfind("libm", 0) != 0) return "";
    const std::string member = s.file.substr(open + 1);
    const size_t dash = member.find('-');
    return dash == std::string::npos ? "" : s.file.substr(0, open + 1) + member.substr(0, dash + 1);
  };
  for (const InputSection& s : *sections) {
    const std::string key = s.executed ? family(s) : "";
    if (!key.empty()) families.insert(key);
  }
  for (InputSection& s : *sections) {
    if (s.executed) continue;
    for (const std::string& key : families) {
      const size_t bar = key.find('|');
      const bool match = bar != std::string::npos ? s.file == key.substr(0, bar) &&
                                                        s.name.rfind(key.substr(bar + 1), 0) == 0
                                                  : s.file.rfind(key, 0) == 0;
      if (match) {
        s.executed = true;
        break;
      }
    }
  }
}

// name → offset of the symbols that occur once in `nm` output ("addr type name").
std::map<std::string, uint64_t> UniqueSymbols(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::map<std::string, uint64_t> offsets;
  std::map<std::string, int> count;
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream fields(line);
    std::string address, type, name;
    uint64_t offset = 0;
    if (!(fields >> address >> type >> name) || !ParseHex(address, &offset)) continue;
    offsets[name] = offset;
    ++count[name];
  }
  for (const auto& [name, n] : count) {
    if (n > 1) offsets.erase(name);
  }
  return offsets;
}

// Executed instructions of a callgrind output, as offsets in the program.
std::vector<uint64_t> ExecutedOffsets(const std::string& path,
                                      const std::map<std::string, uint64_t>& symbols) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::vector<uint64_t> offsets, block;  // block: addresses before its base is known
  bool have_base = false, fn_first = false;
  uint64_t base = 0;
  std::string line;
  auto flush_block = [&] {
    if (have_base) {
      for (uint64_t a : block) offsets.push_back(a - base);
    }
    block.clear();
  };
  while (std::getline(in, line)) {
    if (line.rfind("ob=", 0) == 0) {  // a new object: its own base
      flush_block();
      have_base = false;
    } else if (line.rfind("fn=", 0) == 0) {
      const auto it = symbols.find(line.substr(3));
      fn_first = !have_base && it != symbols.end();
      if (fn_first) base = it->second;  // offset, until the entry is seen
    } else if (line.rfind("0x", 0) == 0) {
      uint64_t address = 0;
      if (!ParseHex(line.substr(0, line.find(' ')), &address)) continue;
      if (fn_first) {  // the function's entry: its offset in the program
        base = address - base;
        have_base = true;
        fn_first = false;
        for (uint64_t a : block) offsets.push_back(a - base);
        block.clear();
      }
      if (have_base)
        offsets.push_back(address - base);
      else
        block.push_back(address);
    }
  }
  flush_block();
  return offsets;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr,
                 "usage: hot_text_layout <program.map> <nm of the program> <callgrind.out>\n");
    return 2;
  }
  try {
    std::vector<InputSection> sections = ReadMap(argv[1]);
    const std::vector<uint64_t> executed = ExecutedOffsets(argv[3], UniqueSymbols(argv[2]));
    if (executed.empty()) throw std::runtime_error("no executed instructions placed");
    size_t outside = 0;
    for (uint64_t offset : executed) {
      auto it =
          std::upper_bound(sections.begin(), sections.end(), offset,
                           [](uint64_t value, const InputSection& s) { return value < s.address; });
      if (it == sections.begin() || offset >= std::prev(it)->address + std::prev(it)->size) {
        ++outside;  // not .text: .init, .plt, …
        continue;
      }
      std::prev(it)->executed = true;
    }
    MarkVariants(&sections);
    std::vector<const InputSection*> used;
    uint64_t bytes = 0;
    for (const InputSection& s : sections) {
      if (s.executed) {
        used.push_back(&s);
        bytes += s.size;
      }
    }
    for (const InputSection* s : used) std::cout << FilePattern(s->file) << "(" << s->name << ")\n";
    std::fprintf(stderr,
                 "hot_text_layout: %zu of %zu input sections, %.0f KB of code; %zu of %zu "
                 "executed instructions outside .text\n",
                 used.size(), sections.size(), bytes / 1024.0, outside, executed.size());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hot_text_layout: %s\n", e.what());
    return 1;
  }
  return 0;
}
