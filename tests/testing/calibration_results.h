// Looking up a calibration's results in tests.
#pragma once

#include <stdexcept>
#include <string>

#include "armcal/calib/calibrator.h"

namespace armcal::testing {

/// The estimate of parameter `name`; throws when the result has none.
inline const ParameterEstimate& Find(const CalibrationResult& r, const std::string& name) {
  for (const ParameterEstimate& p : r.parameters) {
    if (p.name == name) return p;
  }
  throw std::runtime_error("no parameter " + name);
}

}  // namespace armcal::testing
