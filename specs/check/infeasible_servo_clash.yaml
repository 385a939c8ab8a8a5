# ukgen check test: two servo rows ask for different values of the same coordinate (x = 1 and
# x = 2); a third row (z follows y) is innocent and must not be in the conflict: {hold_a, hold_b}.
version: 1
name: check_servo_clash
system:
  coordinates: [x, y, z]
  M: {diag: [1, 1, 1]}
constraints:
  - name: hold_a
    servo: {h: x - 1, gain: 1}
  - name: follow
    servo: {h: z - y, gain: 2}
  - name: hold_b
    servo: {h: 2*x - 4, gain: 1}
controller: {kappa: 10, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 1}
simulation:
  t_final: 5
  dt: 0.001
  initial: {q: [0, 0, 0], qd: [0, 0, 0]}
