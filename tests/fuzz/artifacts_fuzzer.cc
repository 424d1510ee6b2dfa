// Artifact and seat-position YAML readers: parse or throw armcal::InputError.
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
  // The simulator's seat-positions file shares the YAML front end.
  try {
    for (const auto& [name, c] : armcal::io::ParseSeatPositions(text, "fuzz.yaml")) {
      if (name.empty() || !c.allFinite()) __builtin_trap();
    }
  } catch (const armcal::InputError&) {
  }
  return 0;
}
