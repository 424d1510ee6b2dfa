// Model YAML reader: parses or throws armcal::InputError; a parsed model must
// save and load back to the same text (round trip).
#include <cstddef>
#include <cstdint>
#include <string>

#include "armcal/io/input_error.h"
#include "armcal/io/model_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  armcal::ArmModel model;
  try {
    model = armcal::io::ParseModel(text, "fuzz.yaml");
  } catch (const armcal::InputError&) {
    return 0;
  }
  const std::string saved = armcal::io::ModelToYaml(model);
  const armcal::ArmModel back = armcal::io::ParseModel(saved, "saved.yaml");  // must not throw
  if (armcal::io::ModelToYaml(back) != saved) __builtin_trap();
  return 0;
}
