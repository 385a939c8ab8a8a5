# ukgen check test, feasible near the edge: the same arm and circle centre as
# infeasible_arm_out_of_reach.yaml, radius 0.48: the far side is 1.304 + 0.48 = 1.784 from the
# shoulder, just inside the reach 1.8 (the elbow almost straight there, sin q2 = 0.27).
version: 1
name: check_edge_arm
parameters: {l1: 1.0, l2: 0.8, xc: 1.1, yc: 0.7, rc: 0.48, w: 1.0, gs: 2.0}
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
