"""Contracts of the generated code over generated specs (issue 12 items 9-12).

Item 9: the C is -Werror clean (gcc and clang, double and float) for every kind of mass matrix
crossed with every kind of constraint row and the coordinates the rows touch: a diagonal Mb with
one servo on q1 used to leave ``unused variable 'gm_1'``.
"""
from __future__ import annotations

import itertools
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from conftest import have

WARN = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wshadow", "-Wunused", "-fsyntax-only"]
FLOAT = ["-Wdouble-promotion", "-Wfloat-conversion"]

#: mass matrices of 4 coordinates: how ukgen builds Mb^-1 (diag / symbolic block / run-time Cholesky)
M_KINDS = {
    "diag_const": "{diag: [m1, m2, m3, m4]}",
    "diag_q": "{diag: [m1 + m2*cos(q2)**2, m2, m3, m4]}",
    "diag_t": "{diag: [m1*(2 + sin(t)), m2, m1, m4]}",
    "full_const": "[[m1 + m2, m2, 0, 0], [m2, m2, 0, 0], [0, 0, m3, 0], [0, 0, 0, m4]]",
    "full_q": "[[m1 + m2*cos(q2), m2, 0, 0], [m2, m2, 0, 0], [0, 0, m3, 0], [0, 0, 0, m4*(2 + sin(t))]]",
    # m1 I + m2 v v^T with v = (1, cos q1, 1, sin q2): one 4 x 4 q-dependent block -> run-time Cholesky
    "runtime": "[[m1 + m2, m2*cos(q1), m2, m2*sin(q2)], [m2*cos(q1), m1 + m2*cos(q1)**2, m2*cos(q1), "
               "m2*cos(q1)*sin(q2)], [m2, m2*cos(q1), m1 + m2, m2*sin(q2)], [m2*sin(q2), m2*cos(q1)*sin(q2), "
               "m2*sin(q2), m1 + m2*sin(q2)**2]]",
}
SERVO_Q1 = "  - name: s1\n    servo: {h: q1 - a*sin(t), gain: 2}\n"
SERVO_Q12 = "  - name: s12\n    servo: {h: q1 + q2 - a, gain: 2}\n"
SERVO_Q4 = "  - name: s4\n    servo: {h: q4 - a*sin(2*t), gain: 1}\n"
VEL_Q23 = "  - name: v23\n    velocity: {A: {q2: 1, q3: 2}, c: -q2}\n"
VEL_Q2 = "  - name: v2\n    velocity: {A: {q2: 1}, c: -a*q2}\n"
BAND_Q13 = "  - name: b13\n    band: {d: (q1 - q3)**2, lower: 0.5, upper: 3, gain: 1, target: 0.5}\n"
BAND_Q34 = "  - name: b34\n    band: {d: (q3 - q4)**2 + q3**2, lower: 0.1, upper: 4}\n"
#: row sets: which kinds of rows and which coordinates they touch (some coordinates untouched)
ROWS = {
    "servo_q1": SERVO_Q1,
    "servo_q12": SERVO_Q12,
    "velocity_q23": VEL_Q23,
    "band_q13_servo_q4": BAND_Q13 + SERVO_Q4,
    "all_kinds": SERVO_Q1 + VEL_Q2 + BAND_Q34,
}


def mechanical_spec(name: str, mass: str, rows: str) -> str:
    return f"""version: 1
name: {name}
parameters: {{m1: 2.0, m2: 0.5, m3: 1.5, m4: 0.7, a: 0.3}}
system:
  coordinates: [q1, q2, q3, q4]
  M: {mass}
  C: {{diag: [0.1, 0.1, 0.1, 0.1]}}
  G: [0, sin(q2), 0, q4]
constraints:
{rows}controller: {{kappa: 5, lambda: 0.05, k1: 1, k2: 0.5, alpha0: 1, phi_hat: [1, q1_dot**2]}}
simulation:
  initial: {{q: [0.1, 0.2, 1.2, 0.3], qd: [0, 0, 0, 0]}}
"""


FORMATIONS = {
    # robot r2 is touched by no row; equal masses share one group
    "arrival_r1_only": ("m1", "m1", "  - name: go\n    arrival: {robot: r1, target: [3, 1], radius: 0.5, gain: 1}\n"),
    "band_arrival": ("2*m1", "m2",
                            "  - name: gap\n    band: {d: (x1 - x2)**2 + (y1 - y2)**2, lower: 0.5, upper: 5, gain: 1,"
                            " target: 1}\n  - name: go\n    arrival: {robot: r2, target: [3, 1], radius: 0.5, gain: 1}\n"),
}


def formation_spec(name: str, mass1: str, mass2: str, rows: str) -> str:
    return f"""version: 1
name: {name}
parameters: {{m1: 2.0, m2: 3.0}}
formation:
  dim: 2
  robots:
    - {{name: r1, mass: {mass1}, damping: 0.5, position: [0, 0]}}
    - {{name: r2, mass: {mass2}, damping: 0.5, position: [1.5, 0.5]}}
constraints:
{rows}controller: {{kappa: 5, lambda: 0.05, k1: 1, k2: 0.5, alpha0: 1}}
"""


CASES = [(f"{m}__{r}", mechanical_spec("g", M_KINDS[m], ROWS[r])) for m, r in itertools.product(M_KINDS, ROWS)]
CASES += [(f"formation__{f}", formation_spec("g", *FORMATIONS[f])) for f in FORMATIONS]


def _compile_all(c_files: list[tuple[Path, str]]) -> list[str]:
    jobs = [(cc, c, prec) for c, prec in c_files for cc in ("gcc", "clang") if have(cc)]

    def run(job: tuple[str, Path, str]) -> str:
        cc, c, prec = job
        res = subprocess.run([cc, *WARN, *(FLOAT if prec == "float" else []), str(c)], capture_output=True, text=True)
        return "" if res.returncode == 0 and not res.stderr else f"{cc} {prec}: {res.stderr}"

    with ThreadPoolExecutor(2) as pool:
        return [e for e in pool.map(run, jobs) if e]


@pytest.mark.parametrize("case", [c[0] for c in CASES])
def test_werror_clean_over_generated_specs(case, tmp_path):
    """Every (M kind, rows) case builds and its C compiles with -Werror -Wextra -Wpedantic -Wshadow,
    gcc and clang, double and float (-Wdouble-promotion -Wfloat-conversion); the NumPy module
    compiles as Python."""
    from ukgen.codegen.build import plan_for
    from ukgen.codegen.c import emit_c
    from ukgen.codegen.numpy_emitter import emit_numpy

    text = dict(CASES)[case]
    spec = tmp_path / "g.yaml"
    spec.write_text(text)
    plan = plan_for(spec)
    files = []
    for prec in ("double", "float"):
        out = tmp_path / prec
        out.mkdir()
        for fname, code in emit_c(plan, prec).items():
            (out / fname).write_text(code)
        files.append((out / "g.c", prec))
    compile(emit_numpy(plan)["g_numpy.py"], "g_numpy.py", "exec")
    errors = _compile_all(files)
    assert not errors, "\n".join(errors)


# ---------------------------------------------------------------------------------------------
# Item 10: NAME_constraints and the NumPy constraints() follow one contract: (A, b, c, status),
# all three zero whenever a zeroing bit (4, 8, 16, 32) is set.
# ---------------------------------------------------------------------------------------------
ZEROING = 4 | 8 | 16 | 32
SPEC_DIR = Path(__file__).resolve().parent.parent / "specs"
FORMATION = SPEC_DIR / "formation_well_posed.yaml"  # a band: d = |p1 - p2|^2 in (1, 16)
CARTS = SPEC_DIR / "coupled_carts.yaml"
NAN, INF = float("nan"), float("inf")
#: (name, t, q, qd, params, expected status): formation states (q = x1, y1, x2, y2)
FORMATION_STATES = [
    ("inside", 0.0, [1, 5, 2, 2], [1, 0, 1, 0], None, 0),
    # outside the band the barrier log[(R^2 - d)(d - r^2)] in c is NaN: OUTSIDE_DOMAIN | NONFINITE_OUTPUT
    ("band_too_far", 0.0, [0, 0, 10, 0], [0, 0, 0, 0], None, 16 | 32),
    ("band_too_close", 0.0, [0, 0, 0.5, 0], [0, 0, 0, 0], None, 16 | 32),
    ("nan_q", 0.0, [NAN, 5, 2, 2], [0, 0, 0, 0], None, 8),
    ("inf_qd", 0.0, [1, 5, 2, 2], [0, INF, 0, 0], None, 8),
    ("nan_t", NAN, [1, 5, 2, 2], [0, 0, 0, 0], None, 8),
    ("nan_param", 0.0, [1, 5, 2, 2], [0, 0, 0, 0], {"xb1": NAN}, 8),
    ("inf_gain", 0.0, [1, 5, 2, 2], [0, 0, 0, 0], {"l1": INF}, 8),
    # |p|^2 overflows: the band's d is inf (outside) and A, b are not finite
    ("overflow", 0.0, [1e300, 5, 2, 2], [1e300, 0, 0, 0], None, 16 | 32),
    # inside the band, but b = -l^2 (|p1 - a1|^2 - s^2) ... overflows: only NONFINITE_OUTPUT
    ("overflow_b", 0.0, [1, 5, 2, 2], [1e200, 0, 1e200, 0], None, 32),
]


def _check_zeroed(A, b, c, status) -> None:
    if status & ZEROING:
        assert not np.any(A) and not np.any(b) and not np.any(c), (status, A, b, c)


@pytest.mark.parametrize("case", FORMATION_STATES, ids=[s[0] for s in FORMATION_STATES])
def test_constraints_zero_outputs_on_zeroing_bits(case, generated):
    """C (double and float) and NumPy give the same status for each state; A, b and c are zero
    whenever a zeroing bit is set, and finite otherwise. The expected bits come from the band's
    definition and IEEE overflow, not from the code."""
    from ukgen.codegen.runtime import CController, load_numpy_module

    _, t, q, qd, params, expected = case
    folder = generated(FORMATION)
    npm = load_numpy_module(folder / "formation_well_posed_numpy.py")
    cc = CController(folder / "formation_well_posed.c")
    A, b, c, st = npm.constraints(t, q, qd, params)
    assert st == expected
    _check_zeroed(A, b, c, st)
    Ac, bc, ccv, stc = cc.constraints(t, q, qd, params)
    assert stc == expected
    _check_zeroed(Ac, bc, ccv, stc)
    if expected == 0:
        np.testing.assert_allclose(Ac, A, rtol=1e-14)
        assert np.isfinite(A).all() and np.isfinite(b).all() and np.isfinite(c).all()
    ffolder = generated(FORMATION, "float")
    fc = CController(ffolder / "formation_well_posed.c")
    Af, bf, cf, stf = fc.constraints(t, q, qd, params)
    _check_zeroed(Af, bf, cf, stf)  # float overflows earlier (1e200 is inf as a float input: 8)
    assert (stf == 0) == (expected == 0)


def test_constraints_batch_equals_single_states(generated):
    """The batched NumPy constraints() gives, per column, the single-state status and outputs."""
    from ukgen.codegen.runtime import load_numpy_module

    npm = load_numpy_module(generated(FORMATION) / "formation_well_posed_numpy.py")
    states = [s for s in FORMATION_STATES if s[4] is None]
    T = np.array([s[1] for s in states])
    Q = np.array([s[2] for s in states], dtype=float).T
    QD = np.array([s[3] for s in states], dtype=float).T
    A, b, c, st = npm.constraints(T, Q, QD)
    assert list(st) == [s[5] for s in states]
    for i, (_, t, q, qd, _, _) in enumerate(states):
        A1, b1, c1, s1 = npm.constraints(t, q, qd)
        np.testing.assert_array_equal(A[:, :, i], A1)
        np.testing.assert_array_equal(b[:, i], b1)
        np.testing.assert_array_equal(c[:, i], c1)


# ---------------------------------------------------------------------------------------------
# Item 11: NAME_step rejects a dt that is not positive and finite, and an update of alpha_hat
# that is not finite (alpha_hat unchanged, outputs zero).
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("precision", ["double", "float"])
def test_step_rejects_bad_dt_and_nonfinite_updates(precision, generated):
    from ukgen.codegen.runtime import CController

    cc = CController(generated(CARTS, precision) / "coupled_carts.c")
    t, q, qd = 0.3, [0.2, 0.1], [5.0, -3.0]
    alpha = np.array([1.0, 2.0])
    tau0, beta0, ahd, st0 = cc.control(t, q, qd, alpha)
    dtype = np.float32 if precision == "float" else np.float64
    huge = float(np.finfo(dtype).max)
    assert st0 == 0 and np.max(np.abs(ahd)) > 2  # so huge * alpha_hat_dot overflows
    for dt in (0.0, -5.0, -1e-3, NAN, INF, -INF):
        tau, beta, new_alpha, st = cc.step(t, dt, q, qd, alpha)
        assert st == 8, dt
        np.testing.assert_array_equal(new_alpha, alpha)
        assert not np.any(tau) and not np.any(beta)
    tau, beta, new_alpha, st = cc.step(t, huge, q, qd, alpha)
    assert st == 32
    np.testing.assert_array_equal(new_alpha, alpha)
    assert not np.any(tau) and not np.any(beta)
    dt = 1e-3
    tau, beta, new_alpha, st = cc.step(t, dt, q, qd, alpha)
    assert st == 0
    np.testing.assert_array_equal(tau, tau0)
    expected = (alpha.astype(dtype) + dtype(dt) * ahd.astype(dtype)).astype(float)
    np.testing.assert_array_equal(new_alpha, expected)


# ---------------------------------------------------------------------------------------------
# Item 12: the NumPy API rejects inputs that are not real arrays of the right shape with a
# ValueError, never an IndexError, OverflowError, TypeError or a silent cast.
# ---------------------------------------------------------------------------------------------
GOOD_Q, GOOD_QD, GOOD_A = [0.2, 0.1], [0.0, 0.0], [1.0, 1.0]
BAD_INPUTS = [
    ("scalar_q", 0.0, 1.0, 1.0, GOOD_A, None),
    ("short_q", 0.0, [0.2], [0.0], GOOD_A, None),
    ("long_q", 0.0, [0.2, 0.1, 0.0], [0.0, 0.0, 0.0], GOOD_A, None),
    ("q_3d", 0.0, np.zeros((2, 1, 1)), np.zeros((2, 1, 1)), GOOD_A, None),
    ("qd_other_shape", 0.0, GOOD_Q, [0.0], GOOD_A, None),
    ("t_vector_single", [0.0, 1.0], GOOD_Q, GOOD_QD, GOOD_A, None),
    ("t_wrong_batch", np.zeros(2), np.zeros((2, 3)), np.zeros((2, 3)), GOOD_A, None),
    ("t_matrix_batch", np.zeros((3, 3)), np.zeros((2, 3)), np.zeros((2, 3)), GOOD_A, None),
    ("complex_q", 0.0, [0.2 + 1j, 0.1], GOOD_QD, GOOD_A, None),
    ("complex_t", 1j, GOOD_Q, GOOD_QD, GOOD_A, None),
    ("complex_array_q", 0.0, np.array([0.2, 0.1], dtype=complex), GOOD_QD, GOOD_A, None),
    ("bool_q", 0.0, [True, False], GOOD_QD, GOOD_A, None),
    ("bool_array_qd", 0.0, GOOD_Q, np.array([True, False]), GOOD_A, None),
    ("bool_t", True, GOOD_Q, GOOD_QD, GOOD_A, None),
    ("huge_int_q", 0.0, [10 ** 400, 0.1], GOOD_QD, GOOD_A, None),
    ("huge_int_t", 10 ** 400, GOOD_Q, GOOD_QD, GOOD_A, None),
    ("string_q", 0.0, ["0.2", "0.1"], GOOD_QD, GOOD_A, None),
    ("string_whole_q", 0.0, "12", GOOD_QD, GOOD_A, None),
    ("string_t", "0.5", GOOD_Q, GOOD_QD, GOOD_A, None),
    ("none_q", 0.0, None, GOOD_QD, GOOD_A, None),
    ("ragged_q", 0.0, [[0.2, 0.1], [0.1]], GOOD_QD, GOOD_A, None),
    ("bool_alpha", 0.0, GOOD_Q, GOOD_QD, [True, True], None),
    ("short_alpha", 0.0, GOOD_Q, GOOD_QD, [1.0], None),
    ("complex_param", 0.0, GOOD_Q, GOOD_QD, GOOD_A, {"m1": 2 + 1j}),
    ("string_param", 0.0, GOOD_Q, GOOD_QD, GOOD_A, {"m1": "2"}),
    ("bool_param", 0.0, GOOD_Q, GOOD_QD, GOOD_A, {"kappa": True}),
    ("huge_param", 0.0, GOOD_Q, GOOD_QD, GOOD_A, {"m2": 10 ** 400}),
]


@pytest.mark.parametrize("case", BAD_INPUTS, ids=[c[0] for c in BAD_INPUTS])
def test_numpy_api_rejects_bad_inputs_with_value_error(case, generated):
    from ukgen.codegen.runtime import load_numpy_module

    npm = load_numpy_module(generated(CARTS) / "coupled_carts_numpy.py")
    _, t, q, qd, alpha, params = case
    with pytest.raises(ValueError):
        npm.control(t, q, qd, alpha, params)
    if alpha is GOOD_A:  # constraints() takes no alpha_hat
        with pytest.raises(ValueError):
            npm.constraints(t, q, qd, params)


def test_numpy_api_accepts_plain_numbers(generated):
    """Ints, NumPy float32/int arrays, 0-d arrays and length-1 t all give the float answer."""
    from ukgen.codegen.runtime import load_numpy_module

    npm = load_numpy_module(generated(CARTS) / "coupled_carts_numpy.py")
    ref = npm.control(0.0, [0.25, 0.5], [0.0, 0.0], [1.0, 1.0])
    assert ref[3] == 0
    for t, q, qd, a in ((0, [0.25, 0.5], [0, 0], [1, 1]),
                        (np.float32(0), np.array([0.25, 0.5], np.float32), np.zeros(2, np.int64), np.ones(2)),
                        (np.array(0.0), np.array([0.25, 0.5]), np.zeros(2), np.ones(2, np.int32)),
                        (np.array([0.0]), [0.25, 0.5], [0.0, 0.0], [1.0, 1.0])):
        out = npm.control(t, q, qd, a, {"m1": 2, "kappa": np.float64(5)})
        assert out[3] == 0
        np.testing.assert_allclose(out[0], ref[0], rtol=1e-15)
        assert npm.constraints(t, q, qd)[3] == 0


# ---------------------------------------------------------------------------------------------
# Sibling of item 9: float builds with constants outside float's range.
# ---------------------------------------------------------------------------------------------
def test_float_literals_out_of_range(tmp_path):
    """A constant that rounds to zero in float (1e-50, a nominal value 1e-60) or beyond FLT_MAX (1e300, as a
    constant or a nominal value) is a clear build error for float (review F10: 0.0F was a silent wrong
    value) and fine in double."""
    from ukgen.codegen.build import build
    from ukgen.core.errors import UkgenError

    base = CARTS.read_text()
    tiny = base.replace("  g: 1.0\n", "  g: 1.0\n  tiny: 1e-60\n").replace("G: [0, ks*s]", "G: [0, ks*s + 1e-50*s + tiny*s]")
    spec = tmp_path / "tiny" / "coupled_carts.yaml"
    spec.parent.mkdir()
    spec.write_text(tiny)
    with pytest.raises(UkgenError, match="below the range of float"):
        build(spec, tmp_path / "tiny-out", targets=("c",), precision="float")
    folder, _ = build(spec, tmp_path / "tiny-double", targets=("c",))
    assert not _compile_all([(folder / "coupled_carts.c", "double")])
    for label, text in (("constant", base.replace("G: [0, ks*s]", "G: [0, ks*s + 1e300*s**3]")),
                        ("nominal value", base.replace("  g: 1.0\n", "  g: 1.0\n  big: 1e300\n")
                         .replace("G: [0, ks*s]", "G: [0, ks*s + big*s]"))):
        spec = tmp_path / label / "coupled_carts.yaml"
        spec.parent.mkdir()
        spec.write_text(text)
        with pytest.raises(UkgenError, match="beyond the range of float"):
            build(spec, tmp_path / f"{label}-out", targets=("c",), precision="float")
        folder, _ = build(spec, tmp_path / f"{label}-double", targets=("c",))
        assert not _compile_all([(folder / "coupled_carts.c", "double")])
