# The identified AACMM of Gao et al. (2016), Table 3 (l = 97.866 mm): used as
# the "true" arm of the shipped simulated datasets. Same joint limits as
# gao2016_nominal.yaml.
name: gao2016-table3
convention: dh
links:
  - {theta: 0.087,  d: 376.500, a: -0.121,  alpha: -89.986}
  - {theta: 0.066,  d: 0.016,   a: 61.942,  alpha: -90.026}
  - {theta: 0.001,  d: 750.658, a: 0.0324,  alpha: -89.997}
  - {theta: -0.021, d: -0.795,  a: 62.225,  alpha: -89.931}
  - {theta: 0.071,  d: 500.287, a: -0.036,  alpha: -89.956}
  - {theta: 0,      d: 15,      a: 0.057,   alpha: 90}
probe: {l: 97.866}
joint_limits_deg:
  - [-180, 180]
  - [-120, 120]
  - [-180, 180]
  - [-150, 150]
  - [-180, 180]
  - [-110, 110]
fixed: []
