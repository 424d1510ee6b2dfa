// Streaming conversion of joint readings to probe coordinates (the engine of
// armcal_apply): reads a pose CSV in chunks of 4096 rows, converts each chunk
// with BatchKinematics, writes the input's other columns followed by x,y,z
// (and sx,sy,sz). Memory is constant in the length of the input.
//
// Thread safety: ConvertPoseStream keeps no global state; concurrent calls on
// different files are safe.
//
//   armcal::io::PoseStreamOptions options;
//   options.with_sigma = true;                     // needs model.covariance
//   auto summary = armcal::io::ConvertPoseStream(model, "in.csv", "out.csv", options);
#pragma once

#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include "armcal/kinematics/arm_model.h"

namespace armcal::io {

struct PoseStreamOptions {
  int decimals = 6;            // of the written coordinates (mm)
  bool with_sigma = false;     // append sx,sy,sz from the model's covariance
  bool skip_bad_rows = false;  // count bad rows instead of stopping
  int num_threads = 1;         // of the sx,sy,sz (≤ 0: one per core); the same file on any number
  // Called after every chunk with the rows written so far (may be empty).
  std::function<void(size_t rows)> progress;
};

struct PoseStreamSummary {
  size_t rows = 0;            // rows written
  size_t bad_rows = 0;        // rows skipped
  std::string first_bad_row;  // the first skipped row's error
  std::vector<std::string> warnings;
};

/// Converts `in_path` ("-" = stdin) to `out_path` ("-" = stdout; a file is
/// written to a temporary name and renamed when complete). Throws InputError
/// for unreadable input (with file:line:column) or an unwritable output.
PoseStreamSummary ConvertPoseStream(const ArmModel& model, const std::string& in_path,
                                    const std::string& out_path, const PoseStreamOptions& options);

}  // namespace armcal::io
