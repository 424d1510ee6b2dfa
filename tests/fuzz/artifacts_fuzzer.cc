// Artifact YAML reader: parses or throws armcal::InputError.
#include <cstddef>
#include <cstdint>
#include <set>
#include <string>

#include "armcal/io/artifacts.h"
#include "armcal/io/input_error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  static const std::set<std::string> seats = {"A", "B", "C"};
  try {
    for (const auto& length : armcal::io::ParseArtifacts(text, "fuzz.yaml", &seats)) {
      if (!(length.length_mm > 0) || !(length.sigma_mm > 0)) __builtin_trap();
    }
  } catch (const armcal::InputError&) {
  }
  return 0;
}
