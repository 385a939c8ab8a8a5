# ukgen check test: arrival targets farther apart than the spacing band allows.
# The band keeps 1 < |p1 - p2| < 4 and steers it to 3 (gain 1, a target); the two arrival circles
# (radius 0.5 around targets 10 apart) put the robots 9 to 11 apart. Infeasible, with every row
# needed: {spacing, arrive_r1, arrive_r2}.
version: 1
name: check_arrivals_beyond_band
parameters:
  m: 10
  D_star: 3
formation:
  dim: 2
  robots:
    - {name: r1, mass: m, damping: 1, position: [0, 0]}
    - {name: r2, mass: m, damping: 1, position: [3, 0]}
constraints:
  - name: spacing
    band:
      d: (x1 - x2)**2 + (y1 - y2)**2
      lower: 1
      upper: 4
      gain: 1
      target: log((16 - D_star**2)*(D_star**2 - 1))
  - name: arrive_r1
    arrival: {robot: r1, target: [0, 5], radius: 0.5, gain: 0.5}
  - name: arrive_r2
    arrival: {robot: r2, target: [10, 5], radius: 0.5, gain: 0.5}
controller: {kappa: 10, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 1}
simulation: {t_final: 10, dt: 0.001}
