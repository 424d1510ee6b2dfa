// The few distribution functions the uncertainty reports need.
//
//   ChiSquareUpperTail(x, k) = P(X ≥ x), X ~ χ²(k): the regularized upper
//     incomplete gamma Q(k/2, x/2); beyond k = 2·10⁵, Wilson and
//     Hilferty's normal approximation of (X/k)^⅓ (error about 0.009/k).
//   ChiSquareLowerTail(x, k) = P(X < x), the same (not 1 − the upper tail,
//     which loses the digits of a small one).
//   FUpperTail(f, d1, d2) = P(X ≥ f), X ~ F(d1, d2): the regularized
//     incomplete beta I_x(d2/2, d1/2) at x = d2/(d2 + d1·f).
//   FLowerTail(f, d1, d2) = P(X < f) = I_x(d1/2, d2/2) at x = d1·f/(d1·f +
//     d2), computed directly as the χ² lower tail is.
//   NormalQuantile(p): the inverse of the normal distribution function.
//   StudentTQuantile(p, ν): the t distribution's quantile, by Newton's method
//     on its tail ½·I_{ν/(ν+t²)}(ν/2, ½) from the normal quantile; the
//     normal quantile itself for ν > 10⁷ (relative error < 1.3e-7).
//
// The special functions are Eigen's (unsupported/Eigen/SpecialFunctions,
// ported from Cephes: igammac, igamma, betainc, ndtri). Measured against
// 50-digit values (mpmath): χ² tails within 6e-14 up to 10³ degrees of
// freedom, 2e-12 at 10⁴, 7e-11 at 2·10⁵ (then Wilson–Hilferty, below 5e-8);
// F tails within 2e-13 up to 10³, 2e-12 at 10⁴ and 2e-9 at 10⁷; t quantiles
// within 4e-13 (relative) up to 10³ and 5e-9 at 10⁷.
//
// Thread safety: pure functions (Eigen's log Γ is lgamma_r, which writes no
// global).
#pragma once

namespace armcal {

double ChiSquareUpperTail(double x, double dof);
double ChiSquareLowerTail(double x, double dof);
double FUpperTail(double f, double d1, double d2);
double FLowerTail(double f, double d1, double d2);
double NormalQuantile(double p);
double StudentTQuantile(double p, double dof);

}  // namespace armcal
