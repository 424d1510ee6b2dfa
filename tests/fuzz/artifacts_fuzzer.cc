// Artifact and seat-position YAML readers: parse or throw armcal::InputError.
#include <cstddef>
#include <cstdint>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "armcal/io/artifacts.h"
#include "armcal/io/input_error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  static const std::set<std::string> seats = {"A", "B", "C"};
  try {
    std::vector<std::string> warnings;
    for (const auto& length : armcal::io::ParseArtifacts(text, "fuzz.yaml", &seats, &warnings)) {
      if (!(length.length_mm > 0) || !(length.sigma_mm > 0)) __builtin_trap();
    }
  } catch (const armcal::InputError&) {
  }
  // The simulator's seat-positions file shares the YAML front end.
  try {
    std::map<std::string, armcal::io::SeatPlace> places;
    for (const auto& [name, c] : armcal::io::ParseSeatPositions(text, "fuzz.yaml", &places)) {
      if (name.empty() || !c.allFinite() || places.at(name).line < 1) __builtin_trap();
    }
  } catch (const armcal::InputError&) {
  }
  return 0;
}
