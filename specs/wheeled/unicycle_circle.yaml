version: 1
name: unicycle_circle
description: One differential-drive robot whose reference point follows a moving circle.
parameters: {R: 1.0, w: 0.4}
formation:
  dim: 2
  robots:
    - {name: r1, model: unicycle, mass: 4.0, inertia: 0.06, wheel_radius: 0.05, half_axle: 0.12,
       lookahead: 0.15, torque_limit: 0.8, damping: 0.5, yaw_damping: 0.01,
       position: [0.4, -0.5], heading: 0.3, speed: 0, yaw_rate: 0}
constraints:
  - name: track_x
    servo: {h: x1 - R*cos(w*t), gain: 1.5}
  - name: track_y
    servo: {h: y1 - R*sin(w*t), gain: 1.5}
controller: {kappa: 2.0, lambda: 0.1, k1: 1.0, k2: 0.5, alpha0: 0.2}
simulation: {t_final: 20, dt: 0.002}
