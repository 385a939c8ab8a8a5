# ukgen check test: a two-link arm (reach |l1 - l2| .. l1 + l2 = 0.2 .. 1.8) whose end effector
# must follow a circle of radius 0.6 around (1.1, 0.7): its far side is up to 1.304 + 0.6 = 1.904
# from the shoulder, out of reach while |t - 0.567| < 0.716 (mod 2 pi), 23 % of each turn. Each servo alone can hold; both together cannot while
# the reference point is more than 1.8 from the shoulder: {ee_x, ee_y} at those times.
version: 1
name: check_arm_out_of_reach
parameters: {l1: 1.0, l2: 0.8, xc: 1.1, yc: 0.7, rc: 0.6, w: 1.0, gs: 2.0}
system:
  coordinates: [q1, q2]
  M: [[2 + cos(q2), 0.3 + 0.4*cos(q2)], [0.3 + 0.4*cos(q2), 0.3]]
constraints:
  - name: ee_x
    servo: {h: l1*cos(q1) + l2*cos(q1 + q2) - (xc + rc*cos(w*t)), gain: gs}
  - name: ee_y
    servo: {h: l1*sin(q1) + l2*sin(q1 + q2) - (yc + rc*sin(w*t)), gain: gs}
controller: {kappa: 50, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 1}
simulation:
  t_final: 6.283
  dt: 0.001
  initial: {q: [0.2, 1.0], qd: [0, 0]}
