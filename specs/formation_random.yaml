# formation_well_posed with a random uncertainty set for `ukgen sweep` (issue 16): the masses,
# the disturbance amplitude and frequency, an extra damping and the initial state vary per plant.
# `ukgen simulate` runs the nominal plant (each variable's nominal value, no initial perturbation).
version: 1
name: formation_random
description: >
  The two-robot formation of specs/formation_well_posed.yaml (see there why the constraint set is
  feasible) with random uncertainty: each robot's true mass is m (1 + dm) with dm uniform in
  [-0.10, 0.20]; a disturbance amp sin(w t), amp cos(w t) on robot 1 with amp normal (mean 0.2,
  std 0.05, truncated to [0, 0.4]) and w uniform in [3, 8] rad/s; an unmodelled extra viscous
  damping mu in {0, 0.1, 0.3} on both robots; and the initial positions and velocities perturbed
  by normal noise (std 0.05 m and 0.02 m/s).

parameters:
  m1: 20        # nominal robot masses (the plant has dM on top)
  m2: 20
  c_d: 1.1      # viscous damping C_k
  r_min: 1      # r: lower spacing bound
  R_max: 4      # R: upper spacing bound
  D_star: 3.5   # desired spacing inside (r_min, R_max)
  g_band: 1     # gain of the spacing row
  xb1: 5        # arrival centre of robot 1
  yb1: 5
  xb2: 5        # arrival centre of robot 2
  yb2: 2
  s1: 0.5       # arrival radii
  s2: 0.5
  l1: 0.5       # arrival gains
  l2: 0.5

formation:
  dim: 2
  robots:
    - {name: r1, mass: m1, damping: c_d, position: [1, 5], velocity: [1, 0]}
    - {name: r2, mass: m2, damping: c_d, position: [2, 2], velocity: [1, 0]}

uncertainty:
  random:                       # sampled per plant by `ukgen sweep`
    dm1: {uniform: [-0.10, 0.20], nominal: 0.15}
    dm2: {uniform: [-0.10, 0.20], nominal: -0.1}
    amp: {normal: {mean: 0.2, std: 0.05, truncate: [0, 0.4]}}
    w:   {uniform: [3, 8], nominal: 5}
    mu:  {choice: [0.0, 0.1, 0.3]}
  dM: {diag: [dm1*m1, dm1*m1, dm2*m2, dm2*m2]}
  dC: {diag: [mu, mu, mu, mu]}
  df: [amp*sin(w*t), amp*cos(w*t), 0, 0]
  initial: {q: {normal_std: 0.05}, qd: {normal_std: 0.02}}   # perturbation of the initial state

constraints:
  - name: spacing
    band:
      d: (x1 - x2)**2 + (y1 - y2)**2
      lower: r_min
      upper: R_max
      gain: g_band
      target: log((R_max**2 - D_star**2)*(D_star**2 - r_min**2))
  - name: arrive_r1
    arrival: {robot: r1, target: [xb1, yb1], radius: s1, gain: l1}
  - name: arrive_r2
    arrival: {robot: r2, target: [xb2, yb2], radius: s2, gain: l2}

controller:
  kappa: 50
  lambda: 0.1
  k1: 1
  k2: 0.3
  alpha0: 5
  phi_hat: [1]

simulation:
  t_final: 20
  dt: 0.001
