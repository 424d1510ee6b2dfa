lengths:
  - {from: A, to: B, length_mm: 500, sigma_mm: 0.001}
  - {from: B, to: A, length_mm: 500, sigma_mm: 0.001}
  - {from: B, to: C, length_mm: 700, sigma_mm: 0.002}
