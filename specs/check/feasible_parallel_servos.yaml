# ukgen check test, feasible at the edge of rank: two servo rows ask for the same value of x
# (x = 1 and 2 x = 2): consistent, but A has two parallel rows (sigma_min = 0 at rest, a warning).
version: 1
name: check_parallel_servos
system:
  coordinates: [x, y]
  M: {diag: [1, 1]}
constraints:
  - name: hold_a
    servo: {h: x - 1, gain: 1}
  - name: hold_b
    servo: {h: 2*x - 2, gain: 1}
controller: {kappa: 10, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 1}
simulation:
  t_final: 5
  dt: 0.001
  initial: {q: [0, 0], qd: [0, 0]}
