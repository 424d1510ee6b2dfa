#include "armcal/calib/distributions.h"

#include <cmath>
#include <limits>
#include <unsupported/Eigen/SpecialFunctions>

namespace armcal {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInfinity = std::numeric_limits<double>::infinity();

// P(T > t) for T ~ t(ν), t ≥ 0: ½·I_{ν/(ν+t²)}(ν/2, ½).
double StudentTUpperTail(double t, double dof) {
  return 0.5 * Eigen::numext::betainc(0.5 * dof, 0.5, dof / (dof + t * t));
}

// The density of t(ν) at t. Eigen's lgamma is lgamma_r where the C library
// has it: std::lgamma writes the global signgam, a data race between
// calibrations on threads of their own (ThreadSanitizer found it).
double StudentTDensity(double t, double dof) {
  using Eigen::numext::lgamma;
  const double log_norm =
      lgamma(0.5 * (dof + 1.0)) - lgamma(0.5 * dof) - 0.5 * std::log(dof * M_PI);
  return std::exp(log_norm - 0.5 * (dof + 1.0) * std::log1p(t * t / dof));
}

}  // namespace

double FUpperTail(double f, double d1, double d2) {
  if (!(d1 > 0.0) || !(d2 > 0.0) || std::isnan(f)) return kNaN;
  if (f <= 0.0) return 1.0;
  if (std::isinf(f)) return 0.0;
  return Eigen::numext::betainc(0.5 * d2, 0.5 * d1, d2 / (d2 + d1 * f));
}

double FLowerTail(double f, double d1, double d2) {
  if (!(d1 > 0.0) || !(d2 > 0.0) || std::isnan(f)) return kNaN;
  if (f <= 0.0) return 0.0;
  if (std::isinf(f)) return 1.0;
  return Eigen::numext::betainc(0.5 * d1, 0.5 * d2, d1 * f / (d1 * f + d2));
}

namespace {

// P(X ≥ x) (upper) or P(X < x) for X ~ χ²(k), each computed directly, so
// that a tail near 0 keeps its digits.
double ChiSquareTail(double x, double dof, bool upper) {
  if (!(dof > 0.0) || std::isnan(x)) return kNaN;
  if (x <= 0.0) return upper ? 1.0 : 0.0;
  const double a = 0.5 * dof, h = 0.5 * x;
  if (dof <= 2e5) return upper ? Eigen::numext::igammac(a, h) : Eigen::numext::igamma(a, h);
  // Eigen's series below the mean stops after 2,000 terms, which is too few
  // beyond 2·10⁵ degrees of freedom (an error of 3e-8 at 3·10⁵, 6e-5 at
  // 10⁶). There Wilson and Hilferty's normal approximation of (X/k)^⅓ is
  // better: its error is about 0.009/k, below 5e-8.
  const double spread = 2.0 / (9.0 * dof);
  const double z = (std::cbrt(x / dof) - (1.0 - spread)) / std::sqrt(spread);
  return 0.5 * std::erfc((upper ? z : -z) / std::sqrt(2.0));
}

}  // namespace

double ChiSquareUpperTail(double x, double dof) { return ChiSquareTail(x, dof, true); }

double ChiSquareLowerTail(double x, double dof) { return ChiSquareTail(x, dof, false); }

double NormalQuantile(double p) {
  if (!(p >= 0.0 && p <= 1.0)) return kNaN;  // no probability (NaN too)
  if (p == 0.0) return -kInfinity;
  if (p == 1.0) return kInfinity;
  return Eigen::numext::ndtri(p);
}

double StudentTQuantile(double p, double dof) {
  if (!(dof > 0.0) || !(p >= 0.0 && p <= 1.0)) return kNaN;
  // Beyond 10⁷ the t quantile is the normal one to 1.3e-7 (relative), and
  // Eigen's incomplete beta with so large a parameter loses digits.
  if (dof > 1e7) return NormalQuantile(p);
  if (p <= 0.0) return -kInfinity;
  if (p >= 1.0) return kInfinity;
  if (p < 0.5) return -StudentTQuantile(1.0 - p, dof);
  // Newton's method on the upper tail, which is convex and falling for
  // t ≥ 0: from a start below the root every step stays below it and the
  // steps shrink quadratically. The normal quantile is such a start (the t
  // distribution's tails are heavier); a step that would pass below 0
  // (only from a start above the root) is halved instead.
  const double tail = 1.0 - p;
  double t = NormalQuantile(p);
  for (int i = 0; i < 200; ++i) {
    const double step = (StudentTUpperTail(t, dof) - tail) / StudentTDensity(t, dof);
    const double next = t + step > 0.0 ? t + step : 0.5 * t;
    if (!std::isfinite(next)) break;
    const bool converged = std::abs(next - t) <= 1e-14 * next;
    t = next;
    if (converged) break;
  }
  return t;
}

}  // namespace armcal
