"""The faster paths of ``ukgen simulate`` (issue 19 item 6) give the same numbers and bytes as the plain ones:

* ukgen.sim.vector_eval: the true plant's F by array operations across its entries is bit-identical to the
  lambdified function, on every spec in specs/ and on expressions with powers, per-entry constants,
  t-only entries and functions it does not vectorise; the run without constraints is the same arrays;
* ukgen.sim.quantities.pair_extremes against a pair-by-pair reference in Python floats (ties included);
* ukgen.sim.csv_format against Python's own ``"%.12g" %`` on edge and random values, and write_csv with
  the C formatter against write_csv without it.
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import ukgen
from ukgen.sim import report
from ukgen.sim.plant import Plant
from ukgen.sim.quantities import pair_extremes
from ukgen.sim.vector_eval import vectorize_lambdified

ROOT = Path(__file__).resolve().parents[1]
SPECS = sorted(p.relative_to(ROOT).as_posix() for p in [*ROOT.glob("specs/*.yaml"), *ROOT.glob("specs/wheeled/*.yaml")])


def _bits(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64)).reshape(-1).view(np.int64)


def _same_bits(fn, fv, n: int, seed: int = 0, states: int = 200) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(states):
        q, qd = rng.normal(size=n) * 3.0, rng.normal(size=n)
        t = float(rng.uniform(0.0, 20.0))
        with np.errstate(all="ignore"):
            ref = np.asarray(fn(t, *q, *qd), dtype=float)
            got = fv(t, q, qd)
        assert np.array_equal(_bits(ref), _bits(got)), (t, q, qd)


@pytest.mark.parametrize("spec", SPECS)
def test_vectorized_forces_are_the_lambdified_bits(spec):
    d = ukgen.load(ROOT / spec).derive()
    plant = Plant(d)
    fv = plant.vectorized()._Fv
    assert fv is not None, "the plant's F should be of the form vector_eval reads"
    _same_bits(plant._F, fv, plant.n)


def test_vectorized_expressions_with_powers_constants_and_other_functions():
    t, x, y, z, xd, yd, zd = sp.symbols("t x y z x_dot y_dot z_dot")
    F = sp.Matrix([
        x ** 2 * sp.sin(t) + xd / 3, y ** 2 * sp.sin(t) + yd / 5, z ** 2 * sp.sin(t) + zd / 7,   # Pow, folded 1/k
        sp.sqrt(x ** 2 + 1) * 2.5 + sp.cos(x * y), sp.sqrt(y ** 2 + 1) * 3.5 + sp.cos(y * z),
        (x - y) ** -1, t ** 2 + t ** sp.Rational(3, 2), 0, sp.Float(1.25), sp.floor(x) * xd, sp.floor(y) * yd,
        1.1 * xd + sp.sin(5 * t) / 5, 1.1 * yd + sp.sin(5 * t) / 5, 2.2 * zd + sp.sin(5 * t) / 5,
        xd ** 1.5 * sp.exp(-x), -yd * sp.tanh(y) + sp.atan2(y, x), x ** 2 + xd, y ** 2 + yd, z ** 3 + zd,
    ])
    args = [t, x, y, z, xd, yd, zd]
    fn = sp.lambdify(args, F, "numpy", cse=True)
    fv = vectorize_lambdified(fn, 6)
    assert fv is not None
    assert "_ew_call(" in fv.source  # floor element by element (not in VECTOR_UFUNCS)
    _same_bits(fn, fv, 3, seed=1)
    small = sp.lambdify(args, sp.Matrix([x ** 2 + xd, y ** 2 + yd, z ** 3 + zd]), "numpy", cse=True)
    fs = vectorize_lambdified(small, 6)
    assert "_ew_binop('**'" in fs.source  # x**2, y**2 together, element by element (NumPy's array ** differs)
    _same_bits(small, fs, 3, seed=3)
    M = sp.Matrix([[x ** 2 + 1, x * y], [x * y, y ** 2 + 2]])  # a matrix: entries row by row
    fm = sp.lambdify(args, M, "numpy", cse=True)
    _same_bits(fm, vectorize_lambdified(fm, 6), 3, seed=2)


def test_unsupported_forms_keep_the_scalar_function():
    t, x, xd = sp.symbols("t x x_dot")
    pw = sp.lambdify([t, x, xd], sp.Matrix([sp.Piecewise((x, x > 0), (xd, True))]), "numpy", cse=True)
    assert vectorize_lambdified(pw, 2) is None
    assert vectorize_lambdified(lambda t, x, xd: np.array([[x]]), 2) is None  # not a lambdify source form


def test_run_without_constraints_is_the_same_with_the_vectorized_plant():
    system = ukgen.load(ROOT / "specs" / "formation_well_posed.yaml")
    drop = [c.name for c in system.spec.constraints]
    a = system.simulate(t_final=0.5, drop=drop)
    b = system.simulate(t_final=0.5, drop=drop, vectorized_plant=True)
    assert b.summary["wall_time_phases_s"]["integration"] >= 0
    for key in ("t", "q", "qd", "tau", "alpha_hat", "status"):
        assert np.array_equal(getattr(a, key), getattr(b, key)), key
    assert a.summary["distance_all_pairs"] == b.summary["distance_all_pairs"]


# ---------------------------------------------------------------------------------------------------------
def _extremes_reference(t, Q, robots, dim):
    """Pair by pair in Python floats: the first (sample, pair in i < j order) reaching the extreme."""
    best_min, best_max = None, None
    for s in range(len(t)):
        for p, (i, j) in enumerate(itertools.combinations(range(len(robots)), 2)):
            d2 = 0.0
            for k in range(dim):
                diff = float(Q[s, i * dim + k]) - float(Q[s, j * dim + k])
                d2 = d2 + diff * diff
            if best_min is None or d2 < best_min[0]:
                best_min = (d2, s, i, j)
            if best_max is None or d2 > best_max[0]:
                best_max = (d2, s, i, j)
    out = {"pairs": len(robots) * (len(robots) - 1) // 2}
    for key, (d2, s, i, j) in (("min", best_min), ("max", best_max)):
        out[key] = math.sqrt(d2)
        out[f"{key}_pair"] = f"{robots[i]}_{robots[j]}"
        out[f"{key}_t"] = float(t[s])
    return out


@pytest.mark.parametrize("case", ["random", "ties", "3d", "two"])
def test_pair_extremes_match_a_pair_by_pair_reference(case, monkeypatch):
    import ukgen.sim.quantities as qty

    rng = np.random.default_rng(3)
    r, N, dim = {"random": (12, 60, 2), "ties": (9, 40, 2), "3d": (7, 30, 3), "two": (2, 25, 2)}[case]
    Q = (rng.integers(0, 3, (N, r * dim)).astype(float) if case == "ties"
         else rng.normal(size=(N, r * dim)).cumsum(axis=0))
    t = np.arange(N) * 0.01
    robots = [f"r{i + 1}" for i in range(r)]
    ref = _extremes_reference(t, Q, robots, dim)
    assert pair_extremes(t, Q, robots, dim) == ref
    monkeypatch.setattr(qty, "_CHUNK_BYTES", 8 * 40)  # chunks of a few samples: ties across chunks
    assert pair_extremes(t, Q, robots, dim) == ref


def test_pair_extremes_with_a_nan_sample_use_the_finite_ones():
    rng = np.random.default_rng(4)
    Q = rng.normal(size=(30, 10))
    t = np.arange(30) * 0.1
    robots = [f"r{i + 1}" for i in range(5)]
    Q[17, 3] = np.nan
    finite = np.ones(30, dtype=bool)
    finite[17] = False
    ref = _extremes_reference(t[finite], Q[finite], robots, 2)
    assert pair_extremes(t, Q, robots, 2) == ref


# ---------------------------------------------------------------------------------------------------------
EDGE = [0.0, -0.0, math.nan, -math.nan, math.inf, -math.inf, 1e-8, 9.99999999999e-9, 1e12, 999999999999.5,
        999999999999.4, 123456789012.5, 123456789013.5, 0.5, 1.5, 2.5, 1e-4, 9.99999999999949e-5,
        9.9999999999995e-5, 1e-5, 0.1, 1 / 3, 2 / 3, 1e100, -1e-300, 5e-324, 2.2250738585072014e-308,
        1.7976931348623157e308, 1e11, 99999999999.99999, 12345678901234567890.0, 0.000123456789012345, 1e16, 1e-320]


def test_c_formatter_writes_what_python_writes():
    from ukgen.sim.csv_format import format_g12, format_rows, formatter

    lib = formatter()
    if lib is None:
        pytest.skip("no C compiler: write_csv formats in Python (the reference itself)")
    rng = np.random.default_rng(5)
    x = np.concatenate([np.array(EDGE), rng.normal(size=20000) * 10.0 ** rng.integers(-14, 16, 20000),
                        rng.integers(-10 ** 6, 10 ** 6, 5000) / 8.0,
                        (rng.integers(0, 10 ** 12, 5000) + 0.5) * 10.0 ** rng.integers(-15, 3, 5000),
                        np.frombuffer(rng.bytes(8 * 5000), dtype=np.float64)])
    assert [format_g12(lib, v) for v in x] == ["%.12g" % v for v in x]
    B = x[: len(x) // 7 * 7].reshape(-1, 7)
    ints = rng.integers(-3, 2 ** 40, len(B))
    line = ",".join(["%.12g"] * 2 + ["%d"] + ["%.12g"] * 4) + "\n"
    ref = "".join(line % tuple(r[:2] + [int(i)] + r[3:]) for r, i in zip(B.tolist(), ints.tolist()))
    assert format_rows(lib, B, 2, ints) == ref


@pytest.mark.parametrize("chunk", [1, 3, 1000])
def test_write_csv_with_and_without_the_c_formatter(tmp_path, chunk):
    system = ukgen.load(ROOT / "specs" / "formation_well_posed.yaml")
    res = system.simulate(t_final=0.05)
    res.q[2, 1] = np.nan
    res.q[3, 0] = -0.0
    res.tau[1, 0] = -np.inf
    res.beta[4, 0] = 1e-300
    report.write_csv(res, tmp_path / "fast.csv", chunk_rows=chunk)
    report.write_csv(res, tmp_path / "slow.csv", chunk_rows=chunk, fast=False)
    assert (tmp_path / "fast.csv").read_bytes() == (tmp_path / "slow.csv").read_bytes()
