// Private to the library: covariances that are symmetric to the last bit.
#pragma once

namespace armcal::internal {

// (M + Mᵀ)/2 of a square matrix. Products such as J·Σ·Jᵀ or R⁻¹R⁻ᵀ round
// (i, j) and (j, i) differently in the last bit; the mean of the two is
// exactly symmetric, because floating-point addition commutes. M is a
// plain (evaluated) matrix, so that the product is not computed twice.
template <typename Matrix>
Matrix Symmetrized(const Matrix& m) {
  return 0.5 * (m + m.transpose());
}

}  // namespace armcal::internal
