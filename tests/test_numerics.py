"""Issue 13: the k x k solves near rank loss and in float, as properties.

Every expected value comes from an independent source: tests/reference_controller.py (SymPy's
A, b, c, M, ... with numpy.linalg.pinv of the row-equilibrated system), NumPy recomputations of
the documented decision (numerics_specs.decision), bounds derived from the documented damping,
the same controller in the other language or precision, or the maths (a row's scale cannot
change p1 and p2). Specs: the examples and specs written by tests/numerics_specs.py.
"""
from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st

from conftest import ROOT
from numerics_specs import (TOLS, arm3_spec, build_spec, cartpole_spec, crash_spec, decision, inv3_spec,
                            tau_bound, two_rows_spec, write_spec)
from ukgen.symbolic.casadi_check import relative_error, valid_states

#: derandomized (reproducible in CI), no shrinking (a failure reports the first failing example)
SETTINGS = settings(max_examples=40, deadline=None, derandomize=True,
                    phases=[Phase.explicit, Phase.reuse, Phase.generate],
                    suppress_health_check=[HealthCheck.too_slow])
#: row scales s tried (issue 13: [1e-6, 1e6] double, [1e-3, 1e3] float); 1 is the baseline
SCALES_DOUBLE = (1e-6, 1e-3, 1.0, 1e3, 1e6)
SCALES_FLOAT = (1e-3, 1.0, 1e3)
EXAMPLES = ("zhu_yang_2022", "formation_well_posed", "two_link_arm_circle", "coupled_carts")


def _spec_text(key: str) -> tuple[str, bool]:
    """(YAML text, build float too) of a generated spec key such as 'inv3:1000.0'."""
    kind, _, arg = key.partition(":")
    s = float(arg) if arg else 1.0
    tag = kind + "_" + re.sub(r"[^0-9a-z]", "_", repr(s))
    if kind == "dep3":
        return crash_spec(), True
    if kind == "inv3":
        return inv3_spec(s, tag), s in SCALES_FLOAT
    if kind == "two_rows":
        return two_rows_spec(s, tag), s <= 1e4
    if kind == "arm3":
        return arm3_spec(s, tag), s == 1.0
    if kind == "cartpole":
        return cartpole_spec(), True
    if kind == "two_link_arm_circle":  # the example with its ee_x error function times s
        text = (ROOT / "specs" / "two_link_arm_circle.yaml").read_text(encoding="utf-8")
        h = "h: l1*cos(q1) + l2*cos(q1 + q2) - (xc + rc*cos(w*t)),"
        assert text.count(h) == 1
        text = text.replace(h, f"h: {s!r}*(l1*cos(q1) + l2*cos(q1 + q2) - (xc + rc*cos(w*t))),")
        return text.replace("name: two_link_arm_circle", f"name: {tag}"), True
    if kind in ("r3", "r4"):  # the pre-issue-19 scaffold: arrival rows, which vanish at their centres
        return (ROOT / "tests" / "specs" / f"ring{kind[1]}_arrivals.yaml").read_text(encoding="utf-8"), True
    raise KeyError(key)


@pytest.fixture(scope="module")
def make(tmp_path_factory):
    """``make(key)`` -> numerics_specs.Built, each spec derived and compiled once per module."""
    cache: dict[str, object] = {}
    root = tmp_path_factory.mktemp("numerics")

    def get(key: str):
        if key not in cache:
            out = root / f"b{len(cache)}"
            out.mkdir()
            try:
                if key in EXAMPLES:
                    cache[key] = build_spec(ROOT / "specs" / f"{key}.yaml", out)
                else:
                    text, float_too = _spec_text(key)
                    cache[key] = build_spec(write_spec(text, out, key.partition(":")[0]), out, float_too)
            except Exception as exc:  # noqa: BLE001 - a failed build fails every test that needs it
                cache[key] = exc
        if isinstance(cache[key], Exception):
            raise cache[key]
        return cache[key]

    return get


def _f32(*xs):
    """Inputs rounded to float (what a float build receives), as float64 arrays."""
    return [np.asarray(np.asarray(x, dtype=float).astype(np.float32), dtype=float) for x in xs]


finite = st.floats(-4.0, 4.0, allow_nan=False)


# -- 1. crash regression: two exactly dependent constant rows -----------------------------------

@SETTINGS
@given(q=st.lists(finite, min_size=3, max_size=3), qd=st.lists(finite, min_size=3, max_size=3),
       alpha=st.floats(0.0, 5.0))
def test_dependent_rows_numpy_never_raises_and_is_the_pinv(make, q, qd, alpha):
    """Rows x - 1 and 2 (x - 1): NumPy single and batched return (no ZeroDivisionError), the same
    status as the C, which flags the rank loss; tau is the pinv of the equilibrated system."""
    b = make("dep3")
    single = b.npm.control(0.2, q, qd, [alpha])
    Q = np.array([q, [0.5, 0.2, 0.1]]).T
    batch = b.npm.control(np.array([0.2, 0.2]), Q, np.array([qd, [0.0, 0.1, 0.0]]).T, [alpha])
    tc, _, _, sc = b.cd.control(0.2, q, qd, [alpha])
    assert single[3] == sc == int(batch[3][0])
    assert sc & 3 == 3  # an exactly singular A A^T: regularised, and said so
    np.testing.assert_array_equal(batch[0][:, 0], single[0])
    tr, _, _ = b.ref.control(0.2, q, qd, [alpha])
    assert relative_error(tr, single[0]) <= 1e-8
    assert relative_error(tc, single[0]) <= 1e-12


# -- 2. row-scale invariance --------------------------------------------------------------------

@SETTINGS
@given(q=st.lists(finite, min_size=3, max_size=3), qd=st.lists(finite, min_size=3, max_size=3),
       t=st.floats(0.0, 5.0))
@pytest.mark.parametrize("precision", ["double", "float"])
def test_row_scale_invariance(make, precision, q, qd, t):
    """h: s*(x*y - 1): same status bits, and tau = p1 + p2 (alpha_hat = 0, so p3 = 0) unchanged to
    1e-10 (double) / 1e-4 (float) relative, or to 30 eps kappa where the equilibrated systems'
    condition number kappa leaves fewer digits (any implementation loses them)."""
    scales = SCALES_DOUBLE if precision == "double" else SCALES_FLOAT
    eps = 1e-16 if precision == "double" else 6e-8
    tol = 1e-10 if precision == "double" else 1e-4
    base = make("inv3:1.0")
    c0 = base.cd if precision == "double" else base.cf
    if precision == "float":
        t, q, qd = _f32(t, q, qd)
    dec = decision(base, t, q, qd, precision)
    tol = max(tol, 30 * eps * dec["kappa"])
    tau0, _, _, s0 = c0.control(t, q, qd, [0.0])
    n0 = base.npm.control(t, q, qd, [0.0]) if precision == "double" else None
    for s in scales:
        b = make(f"inv3:{s!r}")
        c = b.cd if precision == "double" else b.cf
        tau, _, _, st_ = c.control(t, q, qd, [0.0])
        assert st_ == s0, (s, st_, s0, dec["rho2"])
        assert relative_error(tau, tau0) <= tol, (s, tau, tau0)
        if n0 is not None:
            tn, _, _, sn = b.npm.control(t, q, qd, [0.0])
            assert sn == n0[3] and relative_error(tn, n0[0]) <= tol


@pytest.mark.parametrize("precision", ["double", "float"])
def test_row_scale_invariance_on_an_example(make, precision):
    """specs/two_link_arm_circle.yaml with its ee_x error function times 1e3: at 300 random valid
    states (alpha_hat = 0) the same status and the same tau as the example itself."""
    b0, b = make("two_link_arm_circle"), make("two_link_arm_circle:1000.0")
    eps = 1e-16 if precision == "double" else 6e-8
    tol0 = 1e-10 if precision == "double" else 1e-4
    for t, q, qd in valid_states(b0.d, 300, 3):
        if precision == "float":
            t, q, qd = _f32(t, q, qd)
        c0, c = (b0.cd, b.cd) if precision == "double" else (b0.cf, b.cf)
        tol = max(tol0, 30 * eps * decision(b0, t, q, qd, precision)["kappa"])
        t0, _, _, s0 = c0.control(t, q, qd, [0.0])
        t1, _, _, s1 = c.control(t, q, qd, [0.0])
        assert s1 == s0 and relative_error(t1, t0) <= tol, (q, qd, s0, s1, t0, t1)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_row_scale_invariance_of_the_decisions_along_a_path(make, precision):
    """Along x = y = e -> 0 (row s*(x*y - 1) vanishes) every s gives the same status at every point."""
    es = np.geomspace(1.0, 1e-9 if precision == "double" else 1e-4, 600)
    scales = SCALES_DOUBLE if precision == "double" else SCALES_FLOAT
    runs = {}
    for s in scales:
        b = make(f"inv3:{s!r}")
        c = b.cd if precision == "double" else b.cf
        runs[s] = [c.control(0.0, [e, e, 0.3], [0.2, -0.1, 0.3], [0.0])[3] for e in es]
    for s in scales:
        diff = [(float(e), a, r) for e, a, r in zip(es, runs[s], runs[1.0]) if a != r]
        assert not diff, (s, diff[:5])


@pytest.mark.parametrize("precision", ["double", "float"])
def test_issue_case_large_row_does_not_hide_a_small_one(make, precision):
    """x, y, M = I, rows 1e4*(x - 1) and y - 1 at q = (1, 0), qd = 0: the y row is honoured (the
    reference's tau), with the status of the unscaled spec; double also with 1e8."""
    for s in (1e4, 1e8) if precision == "double" else (1e4,):
        b, b1 = make(f"two_rows:{s!r}"), make("two_rows:1.0")
        c, c1 = (b.cd, b1.cd) if precision == "double" else (b.cf, b1.cf)
        tr, br, _ = b.ref.control(0.0, [1.0, 0.0], [0.0, 0.0], [1.0])
        tau, beta, _, st_ = c.control(0.0, [1.0, 0.0], [0.0, 0.0], [1.0])
        assert st_ == c1.control(0.0, [1.0, 0.0], [0.0, 0.0], [1.0])[3] == 0
        assert abs(tr[1]) > 1 and relative_error(tau, tr) <= (1e-12 if precision == "double" else 1e-6)
        tau0, _, _, _ = c.control(0.0, [1.0, 0.0], [0.0, 0.0], [0.0])
        tau1, _, _, _ = c1.control(0.0, [1.0, 0.0], [0.0, 0.0], [0.0])
        assert relative_error(tau0, tau1) <= (1e-10 if precision == "double" else 1e-4)


# -- 3. pseudo-inverse consistency at exactly rank-deficient states -----------------------------

def _vanished(key: str, make, u: list[float]):
    """A state of spec ``key`` at which one row of A is exactly zero, varied by u."""
    b = make(key)
    p = b.npm.default_params()
    if key == "zhu_yang_2022":  # robot 1 exactly at its arrival centre
        return b, [p["xb1"], p["yb1"], 2.0 + 0.3 * u[0], 2.5 + 0.3 * u[1]], u[2:6]
    if key == "r3":  # the formation at its targets (inside every band), robot 2 exactly there and
        # robots 1, 3 from 0.05 to 0.25 away from theirs (their rows healthy, not vanishing)
        shift = [0.15 + 0.1 * u[0], 0.15 + 0.1 * u[1], 0.0, 0.0, 0.15 + 0.1 * u[2], 0.15 + 0.1 * u[3]]
        return b, [p[f"{ax}t{i}"] + shift[2 * i - 2 + j] for i in (1, 2, 3) for j, ax in enumerate("xy")], u[:6]
    if key == "cartpole":  # band centre: d = x + 2.5 = (1 + 4) / 2
        return b, [0.0, 0.3 * u[0]], u[1:3]
    raise KeyError(key)


@SETTINGS
@given(u=st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6), alpha=st.floats(0.0, 5.0))
@pytest.mark.parametrize("key", ["zhu_yang_2022", "r3", "cartpole"])
def test_pinv_at_a_vanished_row(make, key, u, alpha):
    """Arrival row at its centre, band row at its centre: flagged, and tau (C and NumPy) within
    1e-8 of the pinv of the equilibrated system (the zero row dropped)."""
    b, q, qd = _vanished(key, make, u)
    a = [alpha] * b.cd.NALPHA
    assert np.min(np.linalg.norm(b.A(0.4, q, qd), axis=1)) == 0.0
    tn, _, _, sn = b.npm.control(0.4, q, qd, a)
    tc, _, _, sc = b.cd.control(0.4, q, qd, a)
    tr, _, _ = b.ref.control(0.4, q, qd, a)
    assert sn == sc and sc & 3 == 3
    assert relative_error(tr, tn) <= 1e-8
    assert relative_error(tc, tn) <= 1e-12


@SETTINGS
@given(q1=st.floats(-3.0, 3.0), qd=st.lists(finite, min_size=3, max_size=3), alpha=st.floats(0.0, 5.0))
def test_pinv_at_parallel_rows(make, q1, qd, alpha):
    """3-link arm stretched (q2 = q3 = 0): every column of the end-effector Jacobian is a multiple
    of (-sin q1, cos q1), so the rows ee_x and ee_y are parallel; tau = pinv solution."""
    b = make("arm3:1.0")
    q = [q1, 0.0, 0.0]
    A = b.A(0.0, q, qd)
    sv = np.linalg.svd(A, compute_uv=False)
    assume(np.min(np.linalg.norm(A, axis=1)) >= 0.1 * sv[0])  # q1 near k pi/2: a row nearly vanishes
    assert sv[1] <= 1e-15 * sv[0]
    tn, _, _, sn = b.npm.control(0.0, q, qd, [alpha])
    tc, _, _, sc = b.cd.control(0.0, q, qd, [alpha])
    tr, _, _ = b.ref.control(0.0, q, qd, [alpha])
    assert sn == sc and sc & 3 == 3
    assert relative_error(tr, tc) <= 1e-8, (tr, tc)
    assert relative_error(tr, tn) <= 1e-8, (tr, tn)


@pytest.mark.parametrize("s", [1e3])
def test_row_scale_invariance_at_parallel_rows(make, s):
    """At and near the stretched arm (rows parallel), h: s*(px - xc) leaves the status and tau
    (alpha_hat = 0) unchanged: 1e-10 where not regularised; where regularised the damped solve
    keeps ~eps / mu of rounding-level terms, and each build owes the pinv limit 1e-8: 2e-8."""
    b0, b = make("arm3:1.0"), make(f"arm3:{s!r}")
    for e in (0.0, 1e-9, 1e-6, 1e-4, 1e-2, 0.5):
        q, qd = [0.7, e, 0.0], [0.3, -0.2, 0.5]
        t0, _, _, s0 = b0.cd.control(0.0, q, qd, [0.0])
        t1, _, _, s1 = b.cd.control(0.0, q, qd, [0.0])
        n1 = b.npm.control(0.0, q, qd, [0.0])
        assert s1 == s0 == n1[3], (e, s0, s1)
        tol = 2e-8 if s0 & 3 else 1e-10
        assert relative_error(t1, t0) <= tol, (e, t0, t1)
        assert relative_error(n1[0], t0) <= tol, (e, t0, n1[0])

# -- 4./5. continuity, decisions and bounds along paths into singular states --------------------

def _sqrt85(e: float) -> float:
    return float(np.sqrt(8.5 + e))


#: name -> (spec key, e -> (q, qd), alpha_hat, q -> e): e -> 0 is the singular state
PATHS = {
    "arrival_centre": ("zhu_yang_2022", lambda e: ([4.0 + e, 2.0, 2.5, 2.0], [0.3, -0.2, 0.1, 0.4]), [5.0],
                       lambda q: q[0] - 4.0),
    "band_centre": ("zhu_yang_2022", lambda e: ([1.0, 5.0, 1.0 + _sqrt85(e), 5.0], [0.3, -0.2, 0.1, 0.4]), [5.0],
                    lambda q: (q[2] - q[0]) ** 2 + (q[3] - q[1]) ** 2 - 8.5),
    "cartpole_band_centre": ("cartpole", lambda e: ([e, 0.1], [0.3, -0.2]), [1.0], lambda q: q[0]),
    "arm_parallel_rows": ("arm3:1.0", lambda e: ([0.7, e, 0.0], [0.3, -0.2, 0.5]), [1.0], lambda q: q[1]),
}


@pytest.fixture(scope="module")
def sweeps(make):
    """``sweeps(path, precision)`` -> (Built, alpha_hat, states, {controller: (tau (N, n), status (N,))},
    decisions (numerics_specs.decision per state)), computed once.

    2000 points, geometric from e = 1 to 1e-12 (each of rho = COND_TOL and RANK_TOL is crossed),
    then e = 0; in float the inputs are rounded to float first and repeated states dropped."""
    cache: dict[tuple, tuple] = {}

    def get(path: str, precision: str):
        if (path, precision) not in cache:
            key, state, alpha, _ = PATHS[path]
            b = make(key)
            states, seen = [], set()
            for e in [*np.geomspace(1.0, 1e-12, 2000), 0.0]:
                q, qd = state(e)
                if precision == "float":
                    q, qd = _f32(q, qd)
                if tuple(q) not in seen:
                    seen.add(tuple(q))
                    states.append((np.asarray(q, dtype=float), np.asarray(qd, dtype=float)))
            runs = {}
            c = b.cd if precision == "double" else b.cf
            out = [c.control(0.3, q, qd, alpha) for q, qd in states]
            runs["C"] = (np.array([o[0] for o in out]), np.array([o[3] for o in out]))
            if precision == "double":
                Q = np.array([s[0] for s in states]).T
                QD = np.array([s[1] for s in states]).T
                tau, _, _, status = b.npm.control(0.3, Q, QD, alpha)
                runs["NumPy"] = (tau.T, np.asarray(status))
            decs = [decision(b, 0.3, q, qd, precision) for q, qd in states]
            cache[(path, precision)] = (b, alpha, states, runs, decs)
        return cache[(path, precision)]

    return get


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("path", sorted(PATHS))
def test_continuity_into_singular_states(sweeps, path, precision):
    """No jump: (a) no step of tau is much larger than its neighbours, |dtau_i| <= 20
    max(|dtau_i-1|, |dtau_i+1|) + noise |tau|; (b) since a neighbour on a steep ramp can hide a
    jump, near the thresholds (rho <= 10 COND_TOL) each step's change is also at most 10 times the
    path's own relative change, |dtau_i| <= (10 |d ln e| + noise) |tau| (|tau| the largest within 5
    steps): the exact force grows at most like 1/e (a singular value linear in e), damping only
    flattens it. noise: rounding, 1e-9 double, 1e-2 float (float near rank loss keeps ~eps_f / rho
    of the force). In the C and (double) the batched NumPy module; single == batched."""
    b, alpha, states, runs, decs = sweeps(path, precision)
    noise = 1e-9 if precision == "double" else 1e-2
    near = np.array([dec["rho2"] <= 10 * TOLS[precision][1] for dec in decs])
    e = np.abs([PATHS[path][3](q) for q, _ in states])
    with np.errstate(divide="ignore"):
        dlog = np.abs(np.diff(np.log(e)))  # inf on the last step (e = 0): not tested by (b)
    assert near.sum() >= 50
    for who, (tau, status) in runs.items():
        assert np.all(np.isfinite(tau)) and not np.any(status & ~(1 | 2 | 256)), who
        d = np.linalg.norm(np.diff(tau, axis=0), axis=1)
        norm = np.linalg.norm(tau, axis=1)
        for i in range(len(d)):
            size = norm[max(0, i - 5):i + 7].max()
            where = (who, i, states[i][0], states[i + 1][0], tau[max(0, i - 1):i + 3], status[max(0, i - 1):i + 3])
            if 0 < i < len(d) - 1:
                assert d[i] <= 20 * max(d[i - 1], d[i + 1]) + noise * size, where
            if near[i] or near[i + 1]:
                assert d[i] <= (10 * dlog[i] + noise) * size, where
    if precision == "double":
        # C == NumPy: to rounding times the condition number; where regularised, a direction
        # singular to within sigma keeps the weight ~2 sigma / mu, so the two roundings of A
        # (sigma ~ eps) differ by ~2 eps / mu = 2e-10 of ||r^||, up to ~100 ||x^|| here: 1e-7
        np.testing.assert_array_equal(runs["NumPy"][1], runs["C"][1])
        for i, dec in enumerate(decs):
            tol = 1e-7 if dec["mu"] > 0 else max(1e-12, 1e-14 * dec["kappa"])
            err = relative_error(runs["NumPy"][0][i], runs["C"][0][i])
            assert err <= tol, (i, states[i], err, dec["rho2"], dec["mu"])
        for i in range(0, len(states), 97):
            t1, _, _, s1 = b.npm.control(0.3, states[i][0], states[i][1], alpha)
            assert s1 == runs["NumPy"][1][i] and relative_error(t1, runs["NumPy"][0][i]) <= 1e-12


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("path", sorted(PATHS))
def test_status_bits_follow_the_documented_rho(sweeps, path, precision):
    """Bits 1, 2 (regularised) set exactly where rho <= RANK_TOL, 256 where rho <= COND_TOL (or an
    S1 pivot is), rho recomputed by NumPy from the SymPy A (numerics_specs.decision); states within
    rounding of a threshold are skipped. Every regime is visited."""
    b, _, states, runs, decs = sweeps(path, precision)
    rank_tol, cond_tol, _ = TOLS[precision]
    # rounding of an equilibrated pivot: absolute, and relative (a vanishing band row is computed
    # from d - (lower^2 + upper^2) / 2, which carries the rounding of d: 5 % in float at the threshold)
    band, rel = (1e-12, 1e-6) if precision == "double" else (1e-6, 5e-2)
    seen = set()
    for i, ((q, qd), dec) in enumerate(zip(states, decs)):
        close = [abs(dec[r] - tol) <= band + rel * tol for r in ("rho1", "rho2") for tol in (rank_tol, cond_tol)]
        if any(close):
            continue
        for who, (_, status) in runs.items():
            assert status[i] & 259 == dec["bits"], (who, q, qd, status[i], dec["bits"], dec["rho2"], dec["rho1"])
        seen.add(dec["bits"])
    assert {0, 256, 259} <= seen, seen


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("path", sorted(PATHS))
def test_bounded_near_singularity(sweeps, path, precision):
    """Where rho <= RANK_TOL / 2 (mu >= DAMPING / 2), ||tau|| obeys the bound derived from the
    documented damping (numerics_specs.tau_bound)."""
    b, alpha, states, runs, decs = sweeps(path, precision)
    checked = 0
    for i, (q, qd) in enumerate(states):
        bound = tau_bound(b, 0.3, q, qd, alpha, precision, decs[i])
        if bound is None:
            continue
        checked += 1
        for who, (tau, _) in runs.items():
            assert np.linalg.norm(tau[i]) <= bound, (who, q, np.linalg.norm(tau[i]), bound)
    assert checked >= 5


# -- 5. never raises, never NaN ---------------------------------------------------------------

wild = st.one_of(st.floats(-10.0, 10.0), st.floats(allow_nan=False, allow_infinity=False),
                 st.sampled_from([0.0, -0.0, 5e-324, -1e-300, 1e-150, 1e150, -1e300, 1.7e308]))


@pytest.mark.parametrize("key", ["dep3", "inv3:1.0", "cartpole", "arm3:1.0", "zhu_yang_2022"])
def test_never_raises_never_nan(make, key):
    """Any finite input (huge, tiny, subnormal): NumPy single and batched return finite outputs and
    an int status, no exception; the C (double and float) returns a finite tau."""
    b = make(key)
    n, na = b.cd.NQ, b.cd.NALPHA
    q0 = np.array(b.d.model.spec.simulation.q0 if b.d.model.spec.simulation.q0 is not None else [0.0] * n)

    @SETTINGS
    @given(t=wild, q=st.lists(wild, min_size=n, max_size=n), qd=st.lists(wild, min_size=n, max_size=n),
           alpha=st.lists(wild, min_size=na, max_size=na))
    def check(t, q, qd, alpha):
        tau, beta, ahd, status = b.npm.control(t, q, qd, alpha)
        assert isinstance(status, int)
        assert np.all(np.isfinite(tau)) and np.all(np.isfinite(beta)) and np.all(np.isfinite(ahd))
        Q, QD = np.array([q, q0]).T, np.array([qd, np.zeros(n)]).T
        tb, bb, ab, sb = b.npm.control(np.array([t, 0.0]), Q, QD, np.array([alpha, alpha]).T)
        assert np.all(np.isfinite(tb)) and np.all(np.isfinite(bb)) and np.all(np.isfinite(ab))
        assert int(sb[0]) == status
        with np.errstate(over="ignore"):  # a value beyond the float range becomes inf: NONFINITE_INPUT
            for c in (b.cd, b.cf):
                assert np.all(np.isfinite(c.control(t, q, qd, alpha)[0]))

    check()


# -- 6. honest float ------------------------------------------------------------------------------

@pytest.mark.parametrize("key", [*EXAMPLES, "r3", "r4"])
def test_float_status_0_means_1e_3(make, key):
    """At 1000 random valid states plus the 100 worst-conditioned (equilibrated A) of 2000 more
    (float-rounded inputs), a float status 0 means a relative tau error <= 1e-3 against the
    double C at the same inputs."""
    b = make(key)
    rng = np.random.default_rng(5)
    alpha0 = np.array(b.d.model.spec.controller.alpha0, dtype=float)
    pool = valid_states(b.d, 2000, 17)
    conds = []
    for t, q, qd in pool:
        A = b.A(t, q, qd)
        conds.append(np.linalg.cond(A / np.linalg.norm(A, axis=1, keepdims=True)))
    hard = [pool[i] for i in np.argsort(conds)[::-1][:100]]
    worst, ok, where = 0.0, 0, None
    for t, q, qd in valid_states(b.d, 1000, 13) + hard:
        a = alpha0 * rng.uniform(0.2, 3.0, alpha0.size)
        t, q, qd, a = _f32(t, q, qd, a)
        tf, _, _, sf = b.cf.control(t, q, qd, a)
        if sf != 0:
            continue
        td, _, _, _ = b.cd.control(t, q, qd, a)
        ok += 1
        err = relative_error(tf, td)
        if err > worst:
            worst, where = err, (float(t), q.tolist(), qd.tolist(), a.tolist(), tf.tolist(), td.tolist())
    print(f"{key}: {ok} of 1100 states with float status 0, worst relative tau error {worst:.3g}")
    assert ok >= 50, ok
    assert worst <= 1e-3, (worst, where)
