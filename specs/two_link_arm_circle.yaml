# A non-formation example: a planar two-link arm whose end effector follows a circle.
version: 1
name: two_link_arm_circle
description: >
  Planar two-link arm (uniform links: mass m_i, length l_i, centre of mass at
  l_i/2, inertia m_i l_i^2/12 about it) moving in a vertical plane under gravity g,
  joint angles q1 (shoulder, from the horizontal) and q2 (elbow, relative).
  M(q) is configuration dependent and not diagonal, C(q, q') holds the Coriolis
  and centrifugal terms (h = m2 l1 l2 sin(q2)/2), G(q) the gravity torques.
  Two servo constraints make the end effector (l1 cos q1 + l2 cos(q1+q2),
  l1 sin q1 + l2 sin(q1+q2)) follow the circle of radius rc around (xc, yc) at
  angular rate w: h = p_ee(q) - p_c(t), beta = h' + gain h, so h -> 0 with rate
  gain once beta -> 0. A (2 x 2) is the end-effector Jacobian, full rank while
  sin(q2) != 0; the circle keeps the reach |p_ee| in [0.87, 1.47], inside
  (|l1 - l2|, l1 + l2) = (0.2, 1.8), so |sin q2| >= 0.83 on it (no singularity).
  The real arm is 15 % heavier than the model (dM = 0.15 M, dC = 0.15 C,
  dG = 0.15 G, a payload-like uncertainty) and has unmodelled joint friction
  0.3 q' and a disturbance 0.2 sin(5t) on both joints (df).
  Gains: what the nominal controller cannot cancel enters beta' as a residual
  acceleration Delta = A (M^-1 - Mb^-1)(...) of about 2 m/s^2 here (mostly the
  15 % gravity error), so beta settles where (kappa + phi^2/lambda) ||beta|| ~ Delta
  (uniform ultimate boundedness, not exact convergence). A sampled (zero-order
  hold) controller needs (kappa + phi^2/lambda) dt well below 2, so ||beta|| cannot
  go much below Delta dt: with a 1 kHz loop that is ~2e-3. This spec therefore runs
  the loop at 5 kHz (dt = 2e-4) with kappa = 2500 (kappa dt = 0.5), which puts
  ||beta|| below 1e-3 after the transient; kappa = 500 at dt = 1e-3 gives ~4e-3.

parameters:
  m1: 1.0       # link masses [kg]
  m2: 1.0
  l1: 1.0       # link lengths [m]
  l2: 0.8
  g: 9.81
  xc: 1.0       # circle centre [m]
  yc: 0.6
  rc: 0.3       # circle radius [m]
  w: 1.0        # angular rate on the circle [rad/s]
  gs: 2.0       # servo gain

system:
  coordinates: [q1, q2]
  M:
    - [m1*l1**2/3 + m2*(l1**2 + l2**2/3 + l1*l2*cos(q2)), m2*(l2**2/3 + l1*l2*cos(q2)/2)]
    - [m2*(l2**2/3 + l1*l2*cos(q2)/2), m2*l2**2/3]
  C:
    - [-m2*l1*l2*sin(q2)/2*q2_dot, -m2*l1*l2*sin(q2)/2*(q1_dot + q2_dot)]
    - [m2*l1*l2*sin(q2)/2*q1_dot, 0]
  G:
    - (m1/2 + m2)*g*l1*cos(q1) + m2*g*l2*cos(q1 + q2)/2
    - m2*g*l2*cos(q1 + q2)/2

uncertainty:
  dM:
    - [0.15*(m1*l1**2/3 + m2*(l1**2 + l2**2/3 + l1*l2*cos(q2))), 0.15*m2*(l2**2/3 + l1*l2*cos(q2)/2)]
    - [0.15*m2*(l2**2/3 + l1*l2*cos(q2)/2), 0.15*m2*l2**2/3]
  dC:
    - [-0.15*m2*l1*l2*sin(q2)/2*q2_dot, -0.15*m2*l1*l2*sin(q2)/2*(q1_dot + q2_dot)]
    - [0.15*m2*l1*l2*sin(q2)/2*q1_dot, 0]
  dG:
    - 0.15*((m1/2 + m2)*g*l1*cos(q1) + m2*g*l2*cos(q1 + q2)/2)
    - 0.15*m2*g*l2*cos(q1 + q2)/2
  df: [0.3*q1_dot + 0.2*sin(5*t), 0.3*q2_dot + 0.2*sin(5*t)]

constraints:
  - name: ee_x
    servo: {h: l1*cos(q1) + l2*cos(q1 + q2) - (xc + rc*cos(w*t)), gain: gs}
  - name: ee_y
    servo: {h: l1*sin(q1) + l2*sin(q1 + q2) - (yc + rc*sin(w*t)), gain: gs}

controller:
  kappa: 2500
  lambda: 0.1
  k1: 1
  k2: 0.3
  alpha0: 1
  phi_hat: [1]

simulation:
  t_final: 10
  dt: 0.0002
  initial:
    q: [0.2, 1.0]
    qd: [0, 0]
