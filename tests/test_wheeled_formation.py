"""Issue 17: the unicycle formation shorthand and the example specs in specs/wheeled/.

The shorthand is checked against a general-form spec written by hand from the issue's formulas
(M = diag(m, m, J), the no-slip row, B from wheel radius and half axle, servo rows on the
reference point (x + L cos th, y + L sin th)); the examples in closed loop against the true
plant with natural constraints.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ukgen.codegen.build import generate_files
from ukgen.codegen.runtime import compile_controller
from ukgen.core.errors import SpecError
from ukgen.spec.loader import load_spec, parse_spec
from ukgen.symbolic.derivation import derive
from ukgen.symbolic.model import build_model

ROOT = Path(__file__).resolve().parent.parent
WHEELED = sorted((ROOT / "specs" / "wheeled").glob("*.yaml"))

SHORT = """\
version: 1
name: short_t
parameters: {R: 1.0, w: 0.5}
formation:
  dim: 2
  robots:
    - {name: r1, model: unicycle, mass: 4.0, inertia: 0.06, wheel_radius: 0.05, half_axle: 0.12,
       lookahead: LOOK, torque_limit: 0.8, damping: 0.3, yaw_damping: 0.02,
       position: [0.5, -0.3], heading: 0.2, speed: 0.1, yaw_rate: 0.05}
constraints:
  - name: px
    servo: {h: x1 - R*cos(w*t), gain: 2.0}
  - name: py
    servo: {h: y1 - R*sin(w*t), gain: 2.0}
controller: {kappa: 2.0, lambda: 0.1, k1: 1.0, k2: 0.5, alpha0: 0.3}
"""

GENERAL = """\
version: 1
name: general_t
parameters: {R: 1.0, w: 0.5}
system:
  coordinates: [x1, y1, th1]
  M: {diag: [4.0, 4.0, 0.06]}
  C: {diag: [0.3, 0.3, 0.02]}
plant_constraints:
  - name: r1_no_slip
    velocity: {A: [sin(th1), -cos(th1), 0], c: 0}
actuators:
  B: [[cos(th1)/0.05, cos(th1)/0.05], [sin(th1)/0.05, sin(th1)/0.05], [0.12/0.05, -0.12/0.05]]
  limits: 0.8
  names: [r1_tau_R, r1_tau_L]
constraints:
  - name: px
    servo: {h: x1 + 0.15*cos(th1) - R*cos(w*t), gain: 2.0}
  - name: py
    servo: {h: y1 + 0.15*sin(th1) - R*sin(w*t), gain: 2.0}
controller: {kappa: 2.0, lambda: 0.1, k1: 1.0, k2: 0.5, alpha0: 0.3}
simulation:
  initial: {q: [0.5, -0.3, 0.2], qd: [0.098006657784, 0.019866933080, 0.05]}
"""


def states(count: int, n: int, seed: int = 4):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(0, 5), rng.uniform(-2, 2, n), rng.uniform(-1, 1, n)


def test_shorthand_equals_the_hand_written_general_form():
    short = parse_spec(SHORT.replace("LOOK", "0.15"), "short.yaml")
    assert short.coordinates == ["x1", "y1", "th1"]
    assert short.simulation.q0 == [0.5, -0.3, 0.2]
    np.testing.assert_allclose(short.simulation.qd0, [0.1 * np.cos(0.2), 0.1 * np.sin(0.2), 0.05])
    a = [compile_controller(generate_files(short), k) for k in ("numpy", "c")]
    b = [compile_controller(generate_files(parse_spec(GENERAL, "general.yaml")), k) for k in ("numpy", "c")]
    assert tuple(a[0].INPUTS) == ("r1_tau_R", "r1_tau_L") and a[0].CONSTRAINTS[0] == "r1_no_slip"
    for t, q, qd in states(40, 3):
        for x, y in zip(a, b):
            for got, want in zip(x.constraints(t, q, qd), y.constraints(t, q, qd)):
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
            for got, want in zip(x.control(t, q, qd, np.array([0.3])), y.control(t, q, qd, np.array([0.3]))):
                np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("edit,message", [
    (("lookahead: LOOK", "lookahead: 0"), "loses rank"),
    (("lookahead: LOOK", "lookahead: -0.1"), "lookahead L > 0"),
    (("model: unicycle", "model: tank"), "unknown robot model 'tank'"),
    (("dim: 2", "dim: 3"), "use dim: 2"),
    (("half_axle: 0.12", "half_axle: 0"), "half_axle must be > 0"),
    (("lookahead: LOOK,", "lookahead: LOOK, wheels: 2,"), "wheels"),
    (("constraints:", "actuators: {B: [[1], [0], [0]]}\nconstraints:"), "defines its actuators itself"),
])
def test_shorthand_errors(edit, message):
    text = SHORT
    assert edit[0] in text
    text = text.replace(*edit).replace("LOOK", "0.15")
    with pytest.raises(SpecError) as exc:
        derive(build_model(parse_spec(text, "bad.yaml")))
    assert message in str(exc.value), str(exc.value)
    assert "bad.yaml:" in str(exc.value)


def test_mixed_formation_limits_for_all_or_none():
    text = (ROOT / "specs" / "wheeled" / "diffdrive_mixed.yaml").read_text()
    with pytest.raises(SpecError, match="for every robot or for none"):
        parse_spec(text.replace("force_limit: 3.0, ", ""), "mixed.yaml")


def test_mixed_formation_allocation_is_exact():
    """Two unicycles and a point mass: K = [B, A_n^T] built here from the robots' parameters;
    B u + A_n^T lambda = tau wherever not saturated, and the point robot's forces are its tau."""
    spec = load_spec(ROOT / "specs" / "wheeled" / "diffdrive_mixed.yaml")
    assert spec.coordinates == ["x1", "y1", "th1", "x2", "y2", "th2", "x3", "y3"]
    ctrls = [compile_controller(generate_files(spec), k) for k in ("numpy", "c")]
    q0 = np.array(spec.simulation.q0)
    for t, dq, qd in states(100, 8, seed=9):
        q = q0 + 0.1 * dq  # near the initial state: inside the spacing band
        K = np.zeros((8, 8))
        for r, base in enumerate((0, 3)):
            th = q[base + 2]
            K[base:base + 3, 2 * r] = [np.cos(th) / 0.05, np.sin(th) / 0.05, 0.12 / 0.05]
            K[base:base + 3, 2 * r + 1] = [np.cos(th) / 0.05, np.sin(th) / 0.05, -0.12 / 0.05]
            K[base:base + 3, 6 + r] = [np.sin(th), -np.cos(th), 0.0]
        K[6, 4] = K[7, 5] = 1.0
        outs = [c.control(t, q, qd, np.array([0.2])) for c in ctrls]
        np.testing.assert_allclose(outs[0][0], outs[1][0], rtol=1e-10, atol=1e-10)
        u, tau, beta, ahd, st = outs[0]
        z = np.linalg.lstsq(K, tau, rcond=None)[0]
        if st & 64:
            s = min(1.0, min(lim / abs(v) for lim, v in zip([0.12] * 4 + [3.0] * 2, z[:6]) if v))
            np.testing.assert_allclose(u, s * z[:6], rtol=1e-9, atol=1e-12)
        else:
            assert st == 0
            np.testing.assert_allclose(u, z[:6], rtol=1e-9, atol=1e-9 * max(1.0, np.abs(z).max()))
            np.testing.assert_allclose(u[4:], tau[6:], rtol=1e-9, atol=1e-9)


def test_committed_generated_code_of_the_examples_is_up_to_date():
    res = subprocess.run([sys.executable, "-m", "ukgen", "build", "--check", *map(str, WHEELED)],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    assert len(WHEELED) == 3


def test_triangle_example_saturates_in_the_transient_and_keeps_no_slip():
    from ukgen.sim.simulation import simulate

    res = simulate(ROOT / "specs" / "wheeled" / "unicycle_triangle.yaml", controller="c", t_final=2.0)
    s = res.summary
    assert s["completed"]
    assert s["plant_constraint_residual_max"] < 1e-8
    sat = (res.status & 64) != 0
    assert sat[:50].any() and not sat[-200:].any()  # SATURATED seen, then cleared
    assert np.all(np.abs(res.u) <= 0.1)  # the torque limit, exactly
    assert np.all(np.isfinite(res.beta)) and np.all(np.isfinite(res.alpha_hat))
    assert not ((res.status & ~64) != 0).any()  # no other status bit


def test_circle_example_converges_numpy_controller():
    from ukgen.sim.simulation import simulate

    res = simulate(ROOT / "specs" / "wheeled" / "unicycle_circle.yaml", controller="numpy", t_final=3.0)
    s = res.summary
    assert s["completed"] and not s["events"]
    assert s["plant_constraint_residual_max"] < 1e-8
    nb = np.linalg.norm(res.beta, axis=1)
    assert nb[-1] < 1e-2 * nb[0]
    assert np.max(np.abs(res.u)) <= 0.8
