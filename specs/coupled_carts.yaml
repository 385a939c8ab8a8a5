# A cart carrying a slider on a spring: a constant but coupled mass matrix (ukgen inverts it
# symbolically), a time-dependent servo constraint and a raw velocity constraint.
version: 1
name: coupled_carts
description: >
  Cart position x and slider offset s (relative to the cart). Kinetic energy
  (m1 + m2) x'^2 / 2 + m2 x' s' + m2 s'^2 / 2 gives the constant, coupled mass matrix
  [[m1 + m2, m2], [m2, m2]]; the slider is held by a spring ks and both coordinates have
  viscous damping. Constraints: the cart follows x = a sin(w t) (servo, gain l), and the
  slider offset decays as s' = -g s (a raw velocity row). The real plant has 15 % more slider
  mass and an unmodelled force on the cart.

parameters:
  m1: 2.0
  m2: 0.5
  c1: 0.3
  c2: 0.1
  ks: 4.0
  a: 0.4
  w: 1.5
  l: 2.0
  g: 1.0

system:
  coordinates: [x, s]
  M: [[m1 + m2, m2], [m2, m2]]
  C: {diag: [c1, c2]}
  G: [0, ks*s]

uncertainty:
  dM: [[0.15*m2, 0.15*m2], [0.15*m2, 0.15*m2]]
  df: [0.1*sin(3*t), 0]

constraints:
  - name: follow
    servo: {h: x - a*sin(w*t), gain: l}
  - name: settle
    velocity: {A: {s: 1}, c: -g*s}

controller:
  kappa: 5
  lambda: 0.05
  k1: 1
  k2: 0.5
  alpha0: 1
  phi_hat: [1, sqrt(x_dot**2 + s_dot**2)]

simulation:
  t_final: 10
  dt: 0.001
  initial: {q: [0.2, 0.1], qd: [0, 0]}
