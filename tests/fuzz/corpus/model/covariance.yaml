name: c
links:
  - {theta: 1, d: 2, a: 3, alpha: 4}
probe: {l: 5, x: 1, y: 2}
fixed: [l]
covariance:
  parameters: [d1, a1]
  matrix:
    - [1e-4, 2e-6]
    - [2e-6, 3e-4]
