# A generic 6-axis industrial robot (shoulder offset, parallel axes 2 and 3,
# spherical wrist) in standard Denavit–Hartenberg form, as a laser tracker
# calibrates it: the target (SMR) sits on the flange 40 mm off axis 6.
# Axes 2 and 3 are parallel by design (alpha2 = 0), so link 2 carries Hayati's
# beta: a small tilt of axis 3 about y is then beta2, where plain DH would
# need d2 to move far along the common normal. Identifiability holds d2
# (coupled with d3 while the axes are parallel). Angles in degrees, lengths
# in millimetres; the limits are typical of the class, not of one robot.
# config/industrial6_nominal_mdh.yaml is the same arm in Craig's modified DH.
name: industrial6-nominal
convention: dh
links:
  - {theta: 0,   d: 400, a: 25,  alpha: -90}
  - {theta: -90, d: 0,   a: 455, alpha: 0, beta: 0}
  - {theta: 0,   d: 0,   a: 35,  alpha: -90}
  - {theta: 0,   d: 420, a: 0,   alpha: 90}
  - {theta: 0,   d: 0,   a: 0,   alpha: -90}
  - {theta: 0,   d: 80,  a: 0,   alpha: 0}
probe: {l: 50, x: 40}
joint_limits_deg:
  - [-170, 170]
  - [-190, 45]
  - [-120, 156]
  - [-185, 185]
  - [-120, 120]
  - [-350, 350]
fixed: []
