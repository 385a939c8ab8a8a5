version: 1
name: unicycle_triangle
description: >-
  Three differential-drive robots (wheel torques limited to 0.1 N m) keep a triangle of side 0.8 m
  (bands with gains and targets) behind a virtual leader moving on a line at 0.2 m/s, under a 10 %
  mass and inertia error and a sinusoidal disturbance force the controller does not know.
parameters:
  v: 0.2
formation:
  dim: 2
  robots:
    - {name: r1, model: unicycle, mass: 4.0, inertia: 0.06, wheel_radius: 0.05, half_axle: 0.12,
       lookahead: 0.15, torque_limit: 0.1, damping: 0.5, yaw_damping: 0.01,
       position: [-0.35, 0.2], heading: 0.0}
    - {name: r2, model: unicycle, mass: 4.0, inertia: 0.06, wheel_radius: 0.05, half_axle: 0.12,
       lookahead: 0.15, torque_limit: 0.1, damping: 0.5, yaw_damping: 0.01,
       position: [-1.15, 0.6], heading: 0.4}
    - {name: r3, model: unicycle, mass: 4.0, inertia: 0.06, wheel_radius: 0.05, half_axle: 0.12,
       lookahead: 0.15, torque_limit: 0.1, damping: 0.5, yaw_damping: 0.01,
       position: [-1.05, -0.3], heading: -0.3}
uncertainty:
  dM: {diag: [0.4, 0.4, 0.006, 0.4, 0.4, 0.006, -0.4, -0.4, -0.006]}
  df: [0.2*sin(1.3*t), 0.1*cos(0.7*t), 0, 0, -0.15*sin(t), 0, 0.1, 0, 0.002*sin(2*t)]
constraints:
  - name: lead_x
    servo: {h: x1 - v*t, gain: 0.8}
  - name: lead_y
    servo: {h: y1, gain: 0.8}
  - name: side_12
    band: {d: (x1 - x2)**2 + (y1 - y2)**2, lower: 0.5, upper: 1.5, gain: 0.8, target: -0.465241}
  - name: side_13
    band: {d: (x1 - x3)**2 + (y1 - y3)**2, lower: 0.5, upper: 1.5, gain: 0.8, target: -0.465241}
  - name: side_23
    band: {d: (x2 - x3)**2 + (y2 - y3)**2, lower: 0.5, upper: 1.5, gain: 0.8, target: -0.465241}
  - name: behind
    servo: {h: (y2 + y3)/2 - y1, gain: 0.8}
controller: {kappa: 3.0, lambda: 0.02, k1: 4.0, k2: 0.2, alpha0: 0.2}
simulation: {t_final: 30, dt: 0.002}
