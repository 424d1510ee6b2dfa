// Private to the library: the check, at each writer of a CalibrationReport,
// that it points at a model and a result; a report built in code without
// them would be read through null pointers.
#pragma once

#include <stdexcept>
#include <string>

#include "armcal/report/report.h"

namespace armcal::report::internal {

// Throws std::invalid_argument naming `function`.
inline void RequireComplete(const CalibrationReport& report, const char* function) {
  if (!report.nominal || !report.result) {
    throw std::invalid_argument(std::string(function) +
                                ": the report needs its nominal model and its result");
  }
}

}  // namespace armcal::report::internal
