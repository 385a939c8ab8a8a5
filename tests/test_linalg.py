"""The straight-line k x k solves (ukgen/linalg.py) against NumPy: order, fill-in, rank test, result."""
from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from ukgen.linalg import RANK_TOL, ZERO_TOL, fill_reducing_order, solve_program

TOLS = {RANK_TOL: 1e-10, ZERO_TOL: 1e-14}


def _pattern(kind: str, k: int) -> set[tuple[int, int]]:
    """Lower-triangle pattern (diagonal included) of a few constraint graphs."""
    off = {
        "chain": {(i + 1, i) for i in range(k - 1)},
        "ring": {(i + 1, i) for i in range(k - 1)} | {(k - 1, 0)},
        "arrow": {(i, 0) for i in range(1, k)},
        "dense": {(i, j) for i in range(k) for j in range(i)},
        "grid": {(i + 1, i) for i in range(k - 1) if (i + 1) % 3} | {(i + 3, i) for i in range(k - 3)},
    }[kind]
    return off | {(i, i) for i in range(k)}


def _program(pattern: set[tuple[int, int]], k: int):
    S = {ij: sp.Symbol(f"S_{ij[0]}_{ij[1]}") for ij in sorted(pattern)}
    rhs = [sp.Symbol(f"x_{i}") for i in range(k)]
    order = fill_reducing_order(S, k)
    return S, rhs, order, solve_program("f_", S, rhs, order)


def _compile(prog):
    """Each statement and the test as a NumPy function of its free symbols (in name order)."""
    def fn(e):
        args = sorted(e.free_symbols, key=lambda s: s.name)
        return args, sp.lambdify(args, e, "numpy")
    return ([(lhs, *fn(e)) for lhs, e in prog.factor], fn(prog.test), [(lhs, *fn(e)) for lhs, e in prog.solve])


def _run(S, rhs, compiled, Snum: np.ndarray, b: np.ndarray) -> tuple[bool, np.ndarray]:
    """Evaluate the statements in double precision, in order."""
    env = {s: np.float64(Snum[i, j]) for (i, j), s in S.items()}
    env.update({s: np.float64(v) for s, v in zip(rhs, b)})
    env.update({s: np.float64(v) for s, v in TOLS.items()})
    factor, (targs, test), solve = compiled
    with np.errstate(all="ignore"):
        for lhs, args, f in factor:
            env[lhs] = np.float64(f(*[env[a] for a in args]))
        ok = bool(test(*[env[a] for a in targs]))
        for lhs, args, f in solve:
            env[lhs] = np.float64(f(*[env[a] for a in args]))
    return ok, np.array([env[s] for s in rhs])


def _fill(prog) -> int:
    return sum(1 for lhs, _ in prog.factor if lhs.name.startswith("f_L"))


@pytest.mark.parametrize("kind,k", [("chain", 7), ("ring", 6), ("arrow", 5), ("grid", 9)])
def test_order_creates_little_fill(kind, k):
    """Chains and arrows factor without fill-in; a ring gets one fill entry per row, a 3 x 3 grid
    no more than its natural order."""
    pattern = _pattern(kind, k)
    _, _, order, prog = _program(pattern, k)
    assert sorted(order) == list(range(k))
    nnz_off = len(pattern) - k
    natural = _program_fill_natural(pattern, k)
    if kind in ("chain", "arrow"):
        assert _fill(prog) == nnz_off
    elif kind == "ring":
        assert _fill(prog) <= nnz_off + k - 3
    assert _fill(prog) <= natural


def _program_fill_natural(pattern, k) -> int:
    S = {ij: sp.Symbol(f"S_{ij[0]}_{ij[1]}") for ij in sorted(pattern)}
    return _fill(solve_program("f_", S, [sp.Symbol(f"x_{i}") for i in range(k)], list(range(k))))


def test_arrow_leaves_first():
    """The hub of an arrow (a spacing row shared by two arrival rows) is eliminated last, so the
    leaves' pivots do not depend on each other."""
    _, _, order, _ = _program(_pattern("arrow", 4), 4)
    assert order[-1] == 0


@pytest.mark.parametrize("kind,k", [("arrow", 3), ("dense", 3), ("chain", 5), ("ring", 5), ("dense", 2), ("dense", 1)])
def test_test_agrees_with_routine_and_solution_with_numpy(kind, k):
    """Random symmetric positive semi-definite matrices with the pattern, from well to badly
    conditioned: when the straight-line test passes, the looped routine's tests (Cholesky in the
    same order, pivot L_jj^2 > RANK_TOL S_jj, diagonal > ZERO_TOL max diagonal) pass too, and the
    result equals numpy.linalg.solve. Whenever the routine's tests pass by a margin, so does it."""
    pattern = _pattern(kind, k)
    S, rhs, order, prog = _program(pattern, k)
    compiled = _compile(prog)
    P = np.eye(k)[order]
    rng = np.random.default_rng(k * 7 + len(kind))
    seen = {True: 0, False: 0}
    for trial in range(400):
        d = rng.uniform(0.5, 2.0, k) * 10.0 ** rng.uniform(-3, 3)
        Snum = np.diag(d)
        for i, j in pattern:
            if i != j:
                Snum[i, j] = Snum[j, i] = rng.uniform(-1, 1) * np.sqrt(d[i] * d[j])
        w, V = np.linalg.eigh(Snum)
        w[0] = max(w[-1] * 10.0 ** rng.uniform(-14, -6), 0.0) if trial % 2 else abs(w[0])  # near-singular half
        Snum = (V * w) @ V.T
        Snum = np.where(np.array([[(max(i, j), min(i, j)) in pattern for j in range(k)] for i in range(k)]), Snum, 0)
        b = rng.normal(size=k)
        ok, x = _run(S, rhs, compiled, Snum, b)
        Sp = P @ Snum @ P.T
        diag = np.diag(Sp)
        try:
            Lc = np.linalg.cholesky(Sp)
            piv = np.diag(Lc) ** 2 / diag
        except np.linalg.LinAlgError:
            piv = np.full(k, -1.0)
        routine_ok = bool(np.all(diag > 1e-14 * diag.max()) and np.all(piv > 1e-10))
        if ok:
            assert routine_ok
            ref = np.linalg.solve(Snum, b)
            assert np.linalg.norm(x - ref) <= 1e-15 * np.linalg.cond(Snum) * 10 * np.linalg.norm(ref) + 1e-300
        elif np.all(piv > 1e-9) and np.all(diag > 1e-13 * diag.sum()):
            pytest.fail(f"straight-line test rejected a well-posed matrix:\n{Snum}")
        seen[ok] += 1
    assert seen[True] > 50 and (seen[False] > 20 or k == 1)
