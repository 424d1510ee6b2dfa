// Pose CSV readers (calibration poses; a plan's existing poses): any input
// either parses or throws armcal::InputError; anything else (crash, other
// exception, sanitizer report) is a bug.
#include <cstddef>
#include <cstdint>
#include <string>

#include "armcal/io/input_error.h"
#include "armcal/io/pose_csv.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const int joints = 1 + data[0] % 12;  // the first byte picks the model's joints
  const std::string text(reinterpret_cast<const char*>(data) + 1, size - 1);
  try {
    std::vector<std::string> warnings;
    const armcal::Observations obs = armcal::io::ParsePoses(text, "fuzz.csv", joints, &warnings);
    for (const armcal::ReferencePoint& p : obs.points) {
      if (p.joints_rad.size() != joints || !p.position_mm.allFinite()) __builtin_trap();
    }
  } catch (const armcal::InputError&) {
  }
  try {  // armcal_plan --existing: the same rules, positions optional
    const armcal::Observations obs = armcal::io::ParseExistingPoses(text, "fuzz.csv", joints);
    for (const armcal::ReferencePoint& p : obs.points) {
      if (p.joints_rad.size() != joints || !p.joints_rad.allFinite()) __builtin_trap();
    }
    for (const armcal::SeatTouch& t : obs.seat_touches) {
      if (t.joints_rad.size() != joints || t.seat.empty()) __builtin_trap();
    }
  } catch (const armcal::InputError&) {
  }
  return 0;
}
