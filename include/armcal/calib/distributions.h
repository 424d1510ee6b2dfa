// The few distribution functions the uncertainty reports need.
//
//   ChiSquareUpperTail(x, k) = P(X ≥ x), X ~ χ²(k): the regularized upper
//     incomplete gamma Q(k/2, x/2) (series below a+1, continued fraction
//     above; Numerical Recipes §6.2), accurate to ~1e-12.
//   FUpperTail(f, d1, d2) = P(X ≥ f), X ~ F(d1, d2): the regularized
//     incomplete beta I_x(d2/2, d1/2) at x = d2/(d2 + d1·f) (Lentz's
//     continued fraction; Numerical Recipes §6.4), accurate to ~1e-12.
//   NormalQuantile(p): Acklam's rational approximation refined by one Halley
//     step (|error| < 1e-12).
//   StudentTQuantile(p, ν): Cornish–Fisher expansion in 1/ν around the
//     normal quantile (Abramowitz & Stegun 26.7.5); relative error < 1e-4
//     for ν ≥ 5, the normal quantile for ν → ∞.
//
// Thread safety: pure functions (log Γ by lgamma_r, which writes no global).
#pragma once

namespace armcal {

double ChiSquareUpperTail(double x, double dof);
double FUpperTail(double f, double d1, double d2);
double NormalQuantile(double p);
double StudentTQuantile(double p, double dof);

}  // namespace armcal
