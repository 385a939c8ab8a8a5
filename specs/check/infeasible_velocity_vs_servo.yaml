# ukgen check test: a raw velocity row x' = 0.5 contradicts the servo x -> 1 (at rest the servo
# asks x' = 0); the servo on y is innocent: {hold, push}.
version: 1
name: check_velocity_vs_servo
system:
  coordinates: [x, y, z]
  M: {diag: [2, 2, 2]}
constraints:
  - name: hold
    servo: {h: x - 1, gain: 2}
  - name: level
    servo: {h: y - 2, gain: 1}
  - name: push
    velocity: {A: {x: 1}, c: 0.5}
controller: {kappa: 10, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 1}
simulation:
  t_final: 5
  dt: 0.001
  initial: {q: [0, 0, 0], qd: [0, 0, 0]}
