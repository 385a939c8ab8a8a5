# ukgen check test, feasible near the edge: targets 2.9 apart with arrival radii 0.5, so on the two
# circles the robots are 1.9 to 3.9 apart; the band (1, 4) steers the distance to D* = 3.85, 0.05
# inside that range (robots and targets nearly collinear at rest).
version: 1
name: check_edge_arrivals
parameters:
  m: 10
  D_star: 3.85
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
