"""An arrival row of a unicycle refers to its reference point p = (x + L cos th, y + L sin th): the
summary's |p - target| - radius is computed there (by hand below), and agrees with the row's own error."""
from __future__ import annotations

import math

import ukgen

SPEC = """\
version: 1
name: unicycle_arrive
formation:
  dim: 2
  robots:
    - {name: r1, model: unicycle, mass: 4.0, inertia: 0.06, wheel_radius: 0.05, half_axle: 0.12,
       lookahead: 0.15, torque_limit: 0.8, damping: 0.5, yaw_damping: 0.01,
       position: [0.0, 0.0], heading: 1.2, speed: 0, yaw_rate: 0}
    - {name: r2, mass: 1.0, position: [3.0, 0.0], force_limit: 50.0}
constraints:
  - name: arrive
    arrival: {robot: r1, target: [1.0, 1.5], radius: 0.2, gain: 1.0}
  - name: arrive2
    arrival: {robot: r2, target: [2.0, 1.0], radius: 0.1, gain: 1.0}
controller: {kappa: 2.0, lambda: 0.1, k1: 1.0, k2: 0.5, alpha0: 0.2}
simulation: {t_final: 1.0, dt: 0.002}
"""


def test_arrival_error_is_at_the_reference_point():
    system = ukgen.System.from_text(SPEC, "unicycle_arrive.yaml")
    res = system.simulate(controller="c")
    s = res.summary or __import__("ukgen.sim.report", fromlist=["summarize"]).summarize(res)
    names = list(res.coordinates)
    q = dict(zip(names, res.q[-1]))
    x, y, th = q["x1"], q["y1"], q["th1"]
    p = (x + 0.15 * math.cos(th), y + 0.15 * math.sin(th))  # the reference point, by hand
    expected = math.hypot(p[0] - 1.0, p[1] - 1.5) - 0.2
    assert abs(s["arrival_error_final"]["arrive"] - expected) <= 1e-9
    # the point-mass robot after the unicycle: its own x, y (not columns shifted by the unicycle's th)
    p2 = (q["x2"], q["y2"])
    assert abs(s["arrival_error_final"]["arrive2"] - (math.hypot(p2[0] - 2.0, p2[1] - 1.0) - 0.1)) <= 1e-9
    # and the same distance as the row's own error e = |p - target|^2 - radius^2
    e = s["constraint_error_final"]["arrive"]
    assert abs(math.sqrt(e + 0.2 ** 2) - 0.2 - expected) <= 1e-9
