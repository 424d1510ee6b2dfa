// Private to the library: the words the console and HTML reports give a
// prediction check's p value in.
#pragma once

#include <cmath>
#include <string>

#include "armcal/eval/point_uncertainty.h"
#include "armcal/io/number_format.h"

namespace armcal::report::internal {

// "; a ratio this large by chance: p = 0.0063, on 341 effective degrees of
// freedom", or for a ratio below 1 "this small" and the lower tail (the
// upper tail of 0.48× is p = 1, which says nothing); "" where the check has
// no p value. report.json's p_value stays the upper tail.
inline std::string ChanceOfRatio(const PredictionCheck& check) {
  if (std::isnan(check.p_value)) return std::string();
  const bool small = check.ratio < 1.0;
  const double p = small ? PredictionLowerPValue(check.ratio, check.effective_dof, check.sigma_dof)
                         : check.p_value;
  return std::string("; a ratio this ") + (small ? "small" : "large") +
         " by chance: " + io::FormatPValue("%.2g", p) + ", on " +
         io::FormatForDisplay("%.3g", check.effective_dof) + " effective degrees of freedom";
}

}  // namespace armcal::report::internal
