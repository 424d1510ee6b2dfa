# Nominal structural parameters of the 6-joint AACMM of Gao, Zhang, Wu, Guo,
# "Structural Parameter Identification of Articulated Arm Coordinate Measuring
# Machines", Table 1 (l = 98 mm). Angles in degrees, lengths in millimetres.
# Joints 1, 3, 5 are roll (swivel) joints, 2, 4, 6 hinges; the limits are
# typical of a portable arm, not taken from the paper.
name: gao2016-nominal
convention: dh
links:
  - {theta: 0, d: 376, a: 0,  alpha: -90}
  - {theta: 0, d: 0,   a: 62, alpha: -90}
  - {theta: 0, d: 751, a: 0,  alpha: -90}
  - {theta: 0, d: 0,   a: 62, alpha: -90}
  - {theta: 0, d: 500, a: 0,  alpha: -90}
  - {theta: 0, d: 15,  a: 0,  alpha: 90}
probe: {l: 98}
joint_limits_deg:
  - [-180, 180]
  - [-120, 120]
  - [-180, 180]
  - [-150, 150]
  - [-180, 180]
  - [-110, 110]
fixed: []
