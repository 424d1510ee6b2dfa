# The simulated truth of datasets/industrial6_tracker (README.md): config/industrial6_nominal.yaml
# perturbed by armcal_simulate (--perturb_length_mm=0.1 --perturb_angle_deg=0.02 --seed=41),
# then axis 3 tilted 0.05° from parallel to axis 2 (beta2 = 0.05).
name: "industrial6-truth"
convention: dh
links:  # theta, alpha, beta in deg; d, a in mm
  - {theta: 0.021916606677, d: 400.057747341619, a: 24.892293529765, alpha: -89.995836073775}
  - {theta: -90.026587115746, d: -0.065148920195, a: 454.967069950615, alpha: -0.019107331527, beta: 0.05}
  - {theta: 0.014804666091, d: -0.015320267985, a: 35.010074934263, alpha: -89.990271678891}
  - {theta: 0.020464058687, d: 420.156206626489, a: -0.165600950707, alpha: 89.974973631978}
  - {theta: -0.030082661652, d: 0.136387893628, a: -0.101382518707, alpha: -89.992453505837}
  - {theta: 0.005746229574, d: 80.068583961247, a: 0.084840487415, alpha: 0.012395643295}
probe: {l: 50.120226377215, x: 40, y: 0}
joint_limits_deg:
  - [-170, 170]
  - [-190, 45]
  - [-120, 156]
  - [-185, 185]
  - [-120, 120]
  - [-350, 350]
fixed: []
