# The example of Zhu & Yang (2022), "Constraint following control for unmanned
# combat platforms based on robot formation systems", section 4.
version: 1
name: zhu_yang_2022
description: >
  Two point-mass robots in the plane (eq. 24) with viscous damping C = 1.1 I.
  Constraints in the paper's order: a spacing band 1 < |p1 - p2| < 4 (eqs. 25-27)
  and arrival of robot 1 at the circle of radius 0.5 around (4, 2) and of
  robot 2 at the circle of radius 0.5 around (4, 3) (eqs. 28-31). The real
  plant carries a disturbance 0.2 sin(5t) on every coordinate.

parameters:
  m1: 20        # robot masses
  m2: 20
  c_d: 1.1      # viscous damping C_k
  r_min: 1      # r: lower spacing bound
  R_max: 4      # R: upper spacing bound
  xb1: 4        # arrival centre of robot 1
  yb1: 2
  xb2: 4        # arrival centre of robot 2
  yb2: 3
  s1: 0.5       # arrival radii
  s2: 0.5
  l1: 0.5       # arrival gains
  l2: 0.5

formation:
  dim: 2
  robots:
    - {name: r1, mass: m1, damping: c_d, position: [1, 5], velocity: [1, 1]}
    - {name: r2, mass: m2, damping: c_d, position: [2, 2], velocity: [0.5, 1]}

uncertainty:
  df: [0.2*sin(5*t), 0.2*sin(5*t), 0.2*sin(5*t), 0.2*sin(5*t)]

constraints:
  - name: spacing
    band: {d: (x1 - x2)**2 + (y1 - y2)**2, lower: r_min, upper: R_max}
  - name: arrive_r1
    arrival: {robot: r1, target: [xb1, yb1], radius: s1, gain: l1}
  - name: arrive_r2
    arrival: {robot: r2, target: [xb2, yb2], radius: s2, gain: l2}

controller:
  kappa: 50
  lambda: 0.1     # the paper's epsilon
  k1: 1
  k2: 0.3
  alpha0: 5
  phi_hat: [1]

simulation:
  t_final: 20
  dt: 0.001
