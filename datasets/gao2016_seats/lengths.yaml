lengths:
  - {from: A, to: B, length_mm: 848.5281374239, sigma_mm: 0.001}
  - {from: B, to: C, length_mm: 1363.8181696986, sigma_mm: 0.001}
