# ukgen check test, infeasible 1e-4 beyond the edge: as feasible_edge_arrivals.yaml with D* = 3.9001,
# 1e-4 more than the largest distance 2.9 + 0.5 + 0.5 = 3.9 the circles allow:
# {spacing, arrive_r1, arrive_r2}, d = 3.9001^2 = 15.2108 held, d <= 3.9^2 = 15.21 allowed.
version: 1
name: check_beyond_edge_1e4
parameters:
  m: 10
  D_star: 3.9001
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
    arrival: {robot: r2, target: [2.9, 5], radius: 0.5, gain: 0.5}
controller: {kappa: 10, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 1}
simulation: {t_final: 10, dt: 0.001}
