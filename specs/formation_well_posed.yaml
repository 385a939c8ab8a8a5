# A well-posed variant of the two-robot formation of Zhu & Yang (2022): every
# constraint can hold at the same time, so beta -> 0 is achievable.
version: 1
name: formation_well_posed
description: >
  Two point-mass robots in the plane (eq. 24 of Zhu & Yang 2022) with the paper's
  masses, damping, initial state, controller gains and disturbance 0.2 sin(5t),
  plus a mass uncertainty in the real plant: robot 1 is 15 % heavier and robot 2
  10 % lighter than the nominal model the controller uses (uncertainty.dM).
  Why this constraint set is feasible, unlike the paper's: (1) Targets. The arrival
  rows drive |p_i - a_i|^2 to s^2, i.e. each robot onto the circle of radius
  s = 0.5 around its target; the targets a1 = (5, 5), a2 = (5, 2) are L = 3 apart,
  so on the two circles the inter-robot distance D ranges over [L - 2s, L + 2s]
  = [2, 4]. (2) Spacing. A band row with gain 0 (the paper's eq. 11, c = 0) only
  makes the barrier e1 = ln[(R^2 - d)(d - r^2)] constant, i.e. it freezes d at its
  initial value; here the band has a gain and a target, beta_1 = e1' + g (e1 - e1*),
  with e1* = ln[(R^2 - D*^2)(D*^2 - r^2)] for D* = 3.5, so d converges to D*^2 and
  stays inside (r^2, R^2) = (1, 16) all the time (barrier). D* = 3.5 lies strictly
  inside [2, 4], so the set {|p1 - a1| = s, |p2 - a2| = s, |p1 - p2| = D*} is a
  non-empty closed curve. (3) Rank. On that set A (3 x 4) has full rank: the band
  row is F'(d) grad d with F'(d) = (R^2 + r^2 - 2d) / ((R^2 - d)(d - r^2)), which is
  non-zero because D*^2 = 12.25 differs from (R^2 + r^2)/2 = 8.5 (the maximum of
  the barrier, where the row vanishes), and the three gradients are dependent only
  at the critical points of |p1 - p2| on the two circles (robots and targets
  collinear), whose critical values are L - 2s, L and L + 2s = 2, 3, 4, all
  different from D* = 3.5. The initial d = 10 is on the same side of 8.5 as D*^2,
  so e1 moves monotonically to e1* without crossing the barrier's maximum.
  (4) Tangential motion. An arrival row only prescribes the radial distance to the
  target: the motion around the circle lies in the null space of A and is left to
  the plant, so the angular momentum about the target is (up to damping and the
  band coupling) conserved and the tangential speed grows like rho(0)/rho as the
  circle radius rho shrinks to s (a figure skater). With the paper's initial
  velocities robot 1 would end up circling at about 8 m/s, and a zero-order-hold
  controller at dt = 1e-3 feeds energy into such a whirl (the held centripetal
  force lags and gets a forward tangential component); hence the robots start
  here with velocities (1, 0) pointing straight at their targets (zero angular
  momentum about them). Same positions, masses and gains as the paper.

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
  dM: {diag: [0.15*m1, 0.15*m1, -0.1*m2, -0.1*m2]}
  df: [0.2*sin(5*t), 0.2*sin(5*t), 0.2*sin(5*t), 0.2*sin(5*t)]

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
