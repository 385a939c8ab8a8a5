"""Issue 17, general form: plant_constraints, actuators, allocation, saturation (independent checks).

The expected values here come from formulas written in this file (the no-slip and reference-point
rows of a unicycle by hand, the stacked controller from tests/reference_controller.py, the
allocation from numpy.linalg.lstsq), never from ukgen's derivation or emitted code.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from reference_controller import ReferenceController
from ukgen.codegen.build import generate_files
from ukgen.codegen.runtime import compile_controller
from ukgen.core.errors import SpecError
from ukgen.spec.loader import parse_spec
from ukgen.symbolic.derivation import derive
from ukgen.symbolic.model import build_model

P = dict(m=4.0, J=0.06, rw=0.05, hb=0.12, L=0.15, R=1.0, w=0.5, g=2.0)
UNI = """\
version: 1
name: uni_t
parameters: {m: 4.0, J: 0.06, rw: 0.05, hb: 0.12, L: 0.15, R: 1.0, w: 0.5}
system:
  coordinates: [x, y, th]
  M: {diag: [m, m, J]}
plant_constraints:
  - name: no_slip
    velocity: {A: [sin(th), -cos(th), 0], c: 0}
actuators:
  B: [[cos(th)/rw, cos(th)/rw], [sin(th)/rw, sin(th)/rw], [hb/rw, -hb/rw]]
  limits: LIMITS
  names: [tau_R, tau_L]
constraints:
  - name: px
    servo: {h: x + L*cos(th) - R*cos(w*t), gain: 2.0}
  - name: py
    servo: {h: y + L*sin(th) - R*sin(w*t), gain: 2.0}
controller: {kappa: 2.0, lambda: 0.1, k1: 1.0, k2: 0.5, alpha0: 0.3ANTI}
simulation:
  t_final: 3
  dt: 0.002
  initial: {q: [0.5, -0.3, 0.0], qd: [0, 0, 0]}
"""


def spec_text(limits: str = "100.0", anti: str = "") -> str:
    return UNI.replace("LIMITS", limits).replace("ANTI", anti)


def hand_rows(t: float, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A, b, c of [no_slip; px; py] written out by hand (servo: e = h, beta = e' + g e)."""
    x, y, th = q
    xd, yd, thd = qd
    L, R, w, g = P["L"], P["R"], P["w"], P["g"]
    s, c = math.sin(th), math.cos(th)
    A = np.array([[s, -c, 0.0], [1.0, 0.0, -L * s], [0.0, 1.0, L * c]])
    hx = x + L * c - R * math.cos(w * t)
    hy = y + L * s - R * math.sin(w * t)
    hx_t, hy_t = R * w * math.sin(w * t), -R * w * math.cos(w * t)
    cc = np.array([0.0, -(hx_t + g * hx), -(hy_t + g * hy)])
    hxd = xd - L * s * thd + hx_t  # e'
    hyd = yd + L * c * thd + hy_t
    hx2 = -L * c * thd ** 2 + R * w * w * math.cos(w * t)  # e'' with q'' = 0
    hy2 = -L * s * thd ** 2 + R * w * w * math.sin(w * t)
    b = np.array([-(c * thd * xd + s * thd * yd), -(hx2 + g * hxd), -(hy2 + g * hyd)])
    return A, b, cc


def hand_K(q: np.ndarray) -> np.ndarray:
    th = q[2]
    rw, hb = P["rw"], P["hb"]
    B = np.array([[math.cos(th) / rw] * 2, [math.sin(th) / rw] * 2, [hb / rw, -hb / rw]])
    return np.column_stack([B, [math.sin(th), -math.cos(th), 0.0]])


@pytest.fixture(scope="module")
def uni():
    spec = parse_spec(spec_text(), "uni_t.yaml")
    d = derive(build_model(spec))
    files = generate_files(spec)
    return d, compile_controller(files, "numpy"), compile_controller(files, "c")


def states(count: int, seed: int = 3):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(0, 5), rng.uniform(-2, 2, 3), rng.uniform(-1.5, 1.5, 3)


def test_stacked_rows_match_a_hand_derivation(uni):
    d, mod, c = uni
    for t, q, qd in states(50):
        A, b, cc = hand_rows(t, q, qd)
        for ctrl in (mod, c):
            A2, b2, c2, st = ctrl.constraints(t, q, qd)
            assert st == 0
            np.testing.assert_allclose(A2, A, rtol=0, atol=1e-12)
            np.testing.assert_allclose(b2, b, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(c2, cc, rtol=1e-12, atol=1e-12)


def test_allocation_matches_lstsq_and_realises_the_force(uni):
    d, mod, c = uni
    ref = ReferenceController(d)
    alpha = np.array([0.3])
    worst = 0.0
    for t, q, qd in states(300):
        Q, beta_ref, ahd_ref = ref.control(t, q, qd, alpha)
        K = hand_K(q)
        z = np.linalg.lstsq(K, Q, rcond=None)[0]
        # B u + A_n^T lambda_n = Q: the split is exact (K is square and invertible for hb != 0)
        np.testing.assert_allclose(K @ z, Q, rtol=1e-12, atol=1e-12 * np.linalg.norm(Q))
        for ctrl in (mod, c):
            u, tau, beta, ahd, st = ctrl.control(t, q, qd, alpha)
            assert st == 0, st
            scale = max(1.0, np.linalg.norm(Q))
            worst = max(worst, np.max(np.abs(tau - Q)) / scale, np.max(np.abs(u - z[:2])) / max(1.0, np.linalg.norm(z)))
            np.testing.assert_allclose(beta, beta_ref, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(ahd, ahd_ref, rtol=1e-10, atol=1e-12)
            # the actuators' force plus a natural force along A_n^T give the controller's force
            lam = np.dot(K[:, 2], tau - K[:, :2] @ u) / np.dot(K[:, 2], K[:, 2])
            np.testing.assert_allclose(K[:, :2] @ u + K[:, 2] * lam, tau, rtol=0, atol=1e-10 * scale)
    assert worst < 1e-9, worst


def test_c_and_numpy_agree_on_u(uni):
    d, mod, c = uni
    for t, q, qd in states(200, seed=8):
        a = mod.control(t, q, qd, np.array([0.7]))
        b = c.control(t, q, qd, np.array([0.7]))
        assert a[-1] == b[-1]
        np.testing.assert_allclose(a[0], b[0], rtol=1e-12, atol=1e-12 * max(1.0, np.abs(a[0]).max()))


@pytest.mark.parametrize("anti", ["", "\n  anti_windup: none"])
def test_saturation_scales_by_one_factor_and_freezes_growth(anti):
    text = spec_text("0.2", "").replace("alpha0: 0.3}", "alpha0: 0.3" + ("" if not anti else ", anti_windup: none") + "}")
    spec = parse_spec(text, "uni_sat.yaml")
    free = parse_spec(spec_text("1e9"), "uni_free.yaml")
    files = generate_files(spec)
    ctrls = [compile_controller(files, "numpy"), compile_controller(files, "c")]
    refs = [compile_controller(generate_files(free), k) for k in ("numpy", "c")]
    seen = 0
    alpha = np.array([0.3])
    for t, q, qd in states(200, seed=11):
        for ctrl, ref in zip(ctrls, refs):
            u, tau, beta, ahd, st = ctrl.control(t, q, qd, alpha)
            u0, tau0, beta0, ahd0, st0 = ref.control(t, q, qd, alpha)
            assert st0 == 0
            np.testing.assert_allclose(tau, tau0, rtol=1e-12, atol=1e-12)
            assert np.all(np.abs(u) <= 0.2), u  # exactly, after the clamp
            s = min(1.0, min(0.2 / abs(v) for v in u0 if v != 0))
            if s < 1:
                seen += 1
                assert st & 64
                np.testing.assert_allclose(u, s * u0, rtol=1e-12, atol=1e-15)
                grow = 0.0 if not anti else 1.0
                nb = np.linalg.norm(beta0)
                np.testing.assert_allclose(ahd, 1.0 * grow * nb - 0.5 * alpha, rtol=1e-12)
            else:
                assert not st & 64
                np.testing.assert_allclose(u, u0, rtol=1e-12)
                np.testing.assert_allclose(ahd, ahd0, rtol=1e-12)
    assert seen > 50


def test_float_build_within_1e_3_of_double(uni):
    spec = parse_spec(spec_text(), "uni_t.yaml")
    cf = compile_controller(generate_files(spec, targets=("c",), precision="float"), "c")
    d, mod, c = uni
    for t, q, qd in states(100, seed=5):
        ud = c.control(t, q, qd, np.array([0.3]))
        uf = cf.control(t, q, qd, np.array([0.3]))
        if uf[-1] != 0:
            continue
        assert ud[-1] == 0
        np.testing.assert_allclose(uf[0], ud[0], rtol=0, atol=1e-3 * max(1.0, np.abs(ud[0]).max()))


UNDER = """\
version: 1
name: under_t
system:
  coordinates: [x, y]
  M: {diag: [2.0, 3.0]}
actuators:
  B: [[1], [0.5]]
constraints:
  - name: sx
    servo: {h: x - sin(t), gain: 1.0}
controller: {kappa: 1.0, lambda: 0.1, k1: 1.0, k2: 0.5, alpha0: 0.1}
simulation:
  initial: {q: [0.2, 0.1]}
"""

REDUNDANT = """\
version: 1
name: redundant_t
system:
  coordinates: [x, y]
  M: {diag: [2.0, 3.0]}
actuators:
  B: [[1, 0, 1], [0, 1, 1]]
constraints:
  - name: sx
    servo: {h: x - sin(t), gain: 1.0}
  - name: sy
    servo: {h: y + x*y - cos(t), gain: 1.0}
controller: {kappa: 1.0, lambda: 0.1, k1: 1.0, k2: 0.5, alpha0: 0.1}
simulation:
  initial: {q: [0.2, 0.1]}
"""


@pytest.mark.parametrize("text,K", [(UNDER, np.array([[1.0], [0.5]])),
                                    (REDUNDANT, np.array([[1.0, 0, 1], [0, 1, 1]]))])
def test_underactuated_and_redundant_inputs_are_the_pseudo_inverse(text, K, capsys):
    spec = parse_spec(text, "t.yaml")
    d = derive(build_model(spec))
    ref = ReferenceController(d)
    files = generate_files(spec)
    unreal = 0
    for kind in ("numpy", "c"):
        ctrl = compile_controller(files, kind)
        for t, q, qd in states(100, seed=2):
            q, qd = q[:2], qd[:2]
            Q = ref.control(t, q, qd, np.array([0.1]))[0]
            u_ref = np.linalg.pinv(K) @ Q  # minimum norm least squares
            u, tau, beta, ahd, st = ctrl.control(t, q, qd, np.array([0.1]))
            np.testing.assert_allclose(u, u_ref, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(Q).max()))
            realisable = np.linalg.norm(K @ u_ref - Q) <= 1e-8 * np.linalg.norm(Q)
            assert bool(st & 128) == (not realisable), (st, Q)
            unreal += not realisable
    assert (unreal > 0) == (K.shape[1] < 2)
    if K.shape[1] < 2:
        assert "underactuated" in capsys.readouterr().err


@pytest.mark.parametrize("edit,message", [
    (("  B: [[cos(th)/rw, cos(th)/rw], [sin(th)/rw, sin(th)/rw], [hb/rw, -hb/rw]]",
      "  B: [[cos(th)/rw, cos(th)/rw], [sin(th)/rw, sin(th)/rw]]"), "B has 2 rows"),
    (("[hb/rw, -hb/rw]]", "[hb/rw]]"), "row of B has 1 entries"),
    (("limits: 100.0", "limits: 0"), "a limit must be a finite number > 0"),
    (("limits: 100.0", "limits: [1.0, -2.0]"), "a limit must be a finite number > 0"),
    (("  - name: px\n", "  - name: no_slip\n"), "has the name of a control constraint"),
    (("  - name: px\n    servo: {h: x + L*cos(th) - R*cos(w*t), gain: 2.0}",
      "  - name: px\n    velocity: {A: [sin(th), -cos(th), 0], c: 0}"), "is also the control constraint"),
    (("names: [tau_R, tau_L]", "names: [a, a]"), "duplicate input name"),
    (("alpha0: 0.3}", "alpha0: 0.3, anti_windup: sometimes}"), "anti_windup must be one of"),
    # the wheels pushing only sideways: B's columns along the no-slip row's A_n^T
    (("  B: [[cos(th)/rw, cos(th)/rw], [sin(th)/rw, sin(th)/rw], [hb/rw, -hb/rw]]",
      "  B: [[sin(th), 2*sin(th)], [-cos(th), -2*cos(th)], [0, 0]]"), "rank"),
])
def test_bad_actuator_specs_are_located_errors(edit, message):
    text = spec_text()
    assert edit[0] in text
    text = text.replace(*edit)
    with pytest.raises(SpecError) as exc:
        derive(build_model(parse_spec(text, "bad.yaml")))
    assert message in str(exc.value), str(exc.value)
    assert "bad.yaml:" in str(exc.value)


def test_closed_loop_keeps_no_slip_and_limits():
    from ukgen.sim.simulation import simulate

    spec = parse_spec(spec_text("0.3"), "uni_loop.yaml")
    res = simulate(spec, controller="c", t_final=3.0)
    s = res.summary
    assert s["completed"]
    assert s["plant_constraint_residual_max"] < 1e-8
    assert np.all(np.abs(res.u) <= 0.3)
    assert s["saturated_steps"] > 0  # the limit is active in the transient
    assert not res.status[-1] & 64  # and cleared by the end
    assert np.all(np.isfinite(res.beta))
    assert np.linalg.norm(res.beta[-1]) < 0.05 * np.linalg.norm(res.beta[0])


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("text", [UNDER, spec_text("0.5")], ids=["no_limits", "limits"])
def test_generated_c_compiles_clean(text, precision, tmp_path):
    import shutil
    import subprocess

    for cc in ("gcc", "clang"):
        assert shutil.which(cc), f"{cc} is needed (README: apt-get install gcc clang)"
    files = generate_files(parse_spec(text, "t.yaml"), targets=("c",), precision=precision)
    for name, body in files.items():
        (tmp_path / name).write_text(body, encoding="utf-8")
    src = next(tmp_path.glob("*.c"))
    flags = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror"] + (["-Wdouble-promotion"] if precision == "float" else [])
    for cc in ("gcc", "clang"):
        res = subprocess.run([cc, *flags, "-c", str(src), "-o", str(tmp_path / "o.o")], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr


def test_numpy_batch_equals_single_states(uni):
    d, mod, c = uni
    rng = np.random.default_rng(21)
    B = 64
    t = rng.uniform(0, 5, B)
    q, qd = rng.uniform(-2, 2, (3, B)), rng.uniform(-1.5, 1.5, (3, B))
    alpha = rng.uniform(0.1, 1.0, (1, B))
    q[:, 5] = np.nan  # a zeroing bit in the batch leaves the other columns alone
    batch = mod.control(t, q, qd, alpha)
    for b in range(B):
        single = mod.control(t[b], q[:, b], qd[:, b], alpha[:, b])
        assert batch[-1][b] == single[-1]
        for x, y in zip(batch[:-1], single[:-1]):
            np.testing.assert_allclose(x[:, b], y, rtol=1e-13, atol=1e-13)
    assert batch[-1][5] == 8 and not np.any(batch[0][:, 5])
