lengths:
  - {from: A, to: B, length_mm: 500.0123, sigma_mm: 0.001}
  - {from: B, to: C, length_mm: 300, sigma_mm: 0.002}
