# config/industrial6_nominal.yaml in Craig's modified DH: row i holds
# alpha_(i-1), a_(i-1) (from dh link i-1), theta_i and d_i, so
# T_i = Rx(alpha)·Ry(beta)·Tx(a)·Rz(q_i + theta)·Tz(d). Row 1 places axis 1
# in the base frame (alpha1 = a1 = 0: axis 1 is the base z axis, as dh
# assumes); row 3 carries beta for the parallel axes 2 and 3; the dh arm's
# last Tx(a6)·Rx(alpha6) is in the probe offset. Both files predict the same
# probe points (tests/io/model_io_test.cc). Angles in degrees, lengths in mm.
name: industrial6-nominal-mdh
convention: mdh
links:
  - {alpha: 0,   a: 0,   theta: 0,   d: 400}
  - {alpha: -90, a: 25,  theta: -90, d: 0}
  - {alpha: 0,   a: 455, theta: 0,   d: 0, beta: 0}
  - {alpha: -90, a: 35,  theta: 0,   d: 420}
  - {alpha: 90,  a: 0,   theta: 0,   d: 0}
  - {alpha: -90, a: 0,   theta: 0,   d: 80}
probe: {l: 50, x: 40}
joint_limits_deg:
  - [-170, 170]
  - [-190, 45]
  - [-120, 156]
  - [-185, 185]
  - [-120, 120]
  - [-350, 350]
fixed: []
