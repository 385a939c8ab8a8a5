"""A unicycle's heading as a constraint (issue 17: "a heading constraint kind ... is welcome").

No new kind is needed: in the formation shorthand only ``x_i``, ``y_i`` stand for the reference point, so
``servo: {h: th_i - target(t), gain: g}`` is a servo on the heading itself. Checked here against a hand
derivation of the stacked rows (no-slip, a line for the reference point, the heading) and in closed loop
on the true plant: the heading reaches its target, the reference point its line, and the no-slip
residual stays at rounding level.
"""
from __future__ import annotations

import math

import numpy as np
import sympy as sp

import ukgen

L, G_LINE, G_HEAD, TH_TARGET, X_LINE = 0.15, 1.0, 2.0, 0.5, 1.0

SPEC = f"""version: 1
name: heading_demo
description: One unicycle; its reference point goes to the line x = {X_LINE} while it turns to {TH_TARGET} rad.
formation:
  dim: 2
  robots:
    - {{name: r1, model: unicycle, mass: 4.0, inertia: 0.06, wheel_radius: 0.05, half_axle: 0.12,
       lookahead: {L}, torque_limit: 0.8, damping: 0.5, yaw_damping: 0.01,
       position: [0.4, -0.5], heading: 0.3, speed: 0, yaw_rate: 0}}
constraints:
  - name: line
    servo: {{h: x1 - {X_LINE}, gain: {G_LINE}}}
  - name: heading
    servo: {{h: th1 - {TH_TARGET}, gain: {G_HEAD}}}
controller: {{kappa: 2.0, lambda: 0.1, k1: 1.0, k2: 0.5, alpha0: 0.2}}
simulation: {{t_final: 6, dt: 0.004}}
"""


def _system(tmp_path):
    path = tmp_path / "heading_demo.yaml"
    path.write_text(SPEC, encoding="utf-8")
    return ukgen.load(path)


def test_heading_rows_match_a_hand_derivation(tmp_path):
    d = _system(tmp_path).derive()
    x, y, th = d.q
    xd, yd, thd = d.qd
    # rows by hand: no-slip x' sin th - y' cos th = 0; line (x + L cos th - X)' = -g (x + L cos th - X);
    # heading (th - TH)' = -g (th - TH); b = -A' q' + c'
    A = sp.Matrix([[sp.sin(th), -sp.cos(th), 0], [1, 0, -L * sp.sin(th)], [0, 0, 1]])
    c = sp.Matrix([0, -G_LINE * (x + L * sp.cos(th) - X_LINE), -G_HEAD * (th - TH_TARGET)])
    qd = sp.Matrix([xd, yd, thd])
    Adot = A.applyfunc(lambda e: sp.diff(e, th) * thd)
    cdot = c.applyfunc(lambda e: sum(sp.diff(e, q) * v for q, v in zip((x, y, th), (xd, yd, thd))))
    b = -Adot * qd + cdot
    for mine, hand in ((d.A, A), (d.c, c), (d.b, b)):
        assert all(sp.simplify(sp.nsimplify(e)) == 0 for e in (sp.Matrix(mine) - hand))


def test_heading_servo_converges_on_the_true_plant(tmp_path):
    r = _system(tmp_path).simulate(controller="c")
    assert r.completed
    q = np.asarray(r.q)
    th = q[-1, 2]
    px = q[-1, 0] + L * math.cos(th)
    # e' = -g e from the initial errors (0.2 rad; 0.4 + 0.15 cos 0.3 - 1 m): after 6 s the ideal errors
    # are 0.2 e^-12 = 1.2e-6 rad and 0.46 e^-6 = 1.1e-3 m; allow the adaptive transient a margin
    assert abs(th - TH_TARGET) < 1e-4
    assert abs(px - X_LINE) < 3 * 0.46 * math.exp(-G_LINE * 6)
    assert float(np.max(np.abs(r.plant_residual))) < 1e-8
