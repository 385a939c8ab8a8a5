version: 1
name: diffdrive_mixed
description: >-
  A mixed formation: a point-mass leader (force inputs) drives along a line and two
  differential-drive robots keep their reference points 0.5 m behind it, 0.4 m to either side,
  with a 0.8 m band between them; wheel torques and the leader's forces are limited.
parameters: {v: 0.25}
formation:
  dim: 2
  robots:
    - {name: left, model: unicycle, mass: 4.0, inertia: 0.06, wheel_radius: 0.05, half_axle: 0.12,
       lookahead: 0.15, torque_limit: 0.12, damping: 0.5, yaw_damping: 0.01,
       position: [-0.9, 0.7], heading: -0.4}
    - {name: right, model: unicycle, mass: 4.0, inertia: 0.06, wheel_radius: 0.05, half_axle: 0.12,
       lookahead: 0.15, torque_limit: 0.12, damping: 0.5, yaw_damping: 0.01,
       position: [-0.8, -0.2], heading: 0.5}
    - {name: lead, model: point, mass: 2.0, damping: 0.2, force_limit: 3.0, position: [0.0, 0.1]}
constraints:
  - name: lead_x
    servo: {h: x3 - v*t, gain: 1.0}
  - name: lead_y
    servo: {h: y3, gain: 1.0}
  - name: left_x
    servo: {h: x1 - x3 + 0.5, gain: 1.0}
  - name: left_y
    servo: {h: y1 - y3 - 0.4, gain: 1.0}
  - name: right_x
    servo: {h: x2 - x3 + 0.5, gain: 1.0}
  - name: spacing
    band: {d: (x1 - x2)**2 + (y1 - y2)**2, lower: 0.4, upper: 1.4, gain: 1.0, target: -0.456337}
uncertainty:
  dM: {diag: [0.4, 0.4, 0.006, -0.4, -0.4, -0.006, 0.2, 0.2]}
  df: [0.05*sin(t), 0, 0, 0, 0.05*cos(t), 0, 0.1*sin(0.5*t), 0]
controller: {kappa: 2.0, lambda: 0.05, k1: 2.0, k2: 0.2, alpha0: 0.2}
simulation: {t_final: 30, dt: 0.002}
