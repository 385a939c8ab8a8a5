"""The straight-line k x k solves (ukgen/synthesis/linalg.py) against NumPy: order, fill-in, rank test, result."""
from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from ukgen.synthesis import conditioning
from ukgen.synthesis.linalg import COND_TOL, fill_reducing_order, solve_program

TOLS = {COND_TOL: float(conditioning.COND_TOL["double"])}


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


def _program(pattern: set[tuple[int, int]], k: int, floor: list[float] | None = None):
    S = {ij: sp.Symbol(f"S_{ij[0]}_{ij[1]}") for ij in sorted(pattern)}
    rhs = [sp.Symbol(f"x_{i}") for i in range(k)]
    order = fill_reducing_order(S, k)
    return S, rhs, order, solve_program("f_", S, rhs, order, floor)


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


def _random_psd(pattern: set[tuple[int, int]], k: int, rng) -> np.ndarray:
    """S = B B^T with the pattern: B has a column per off-diagonal entry (shared by its two rows)
    and a private column per row. Small private entries make the rows nearly dependent wherever
    the pattern has fewer edges than rows (arrow, chain); a dense pattern is made near-singular
    through its smallest eigenvalue instead; a row scaled down almost vanishes."""
    edges = sorted((i, j) for i, j in pattern if i != j)
    B = np.zeros((k, len(edges) + k))
    for c, (i, j) in enumerate(edges):
        B[i, c], B[j, c] = rng.normal(size=2)
    private = 10.0 ** rng.uniform(-7, -1, k) if rng.random() < 0.5 else np.ones(k)
    B[:, len(edges):] = np.diag(rng.normal(size=k) * private)
    B *= 10.0 ** rng.uniform(-3, 3, (k, 1))  # row scales (S is only scale invariant per row)
    if rng.random() < 0.15:
        B[rng.integers(k)] *= 10.0 ** rng.uniform(-12, -5)
    S = B @ B.T
    if len(edges) == k * (k - 1) // 2 and k > 1 and rng.random() < 0.5:
        w, V = np.linalg.eigh(S)
        w[0] = w[-1] * 10.0 ** rng.uniform(-14, -6)
        S = (V * w) @ V.T
    return S


def _equilibrated_pivots(Sp: np.ndarray, floor: np.ndarray | None) -> np.ndarray:
    """Pivots of the row-equilibrated matrix (numpy's Cholesky), as conditioning.py defines them:
    with a floor, rows scaled by 1/sqrt(max(S_jj, floor_j)) and pivots absolute; without, Jacobi
    scaling (pivots relative to their diagonal). -1 where Cholesky fails."""
    diag = np.diag(Sp)
    den = diag if floor is None else np.maximum(diag, floor)
    D = 1.0 / np.sqrt(den)
    try:
        return np.diag(np.linalg.cholesky(D[:, None] * Sp * D[None, :])) ** 2
    except np.linalg.LinAlgError:
        return np.full(len(diag), -1.0)


@pytest.mark.parametrize("floored", [False, True])
@pytest.mark.parametrize("kind,k", [("arrow", 3), ("dense", 3), ("chain", 5), ("ring", 5), ("dense", 2), ("dense", 1)])
def test_test_agrees_with_equilibrated_pivots_and_solution_with_numpy(kind, k, floored):
    """Random symmetric positive semi-definite matrices with the pattern, from well to badly
    conditioned, rows of very different sizes: the straight-line test passes exactly when every
    pivot of the row-equilibrated matrix (numpy's Cholesky in the same order) is above COND_TOL
    (up to rounding at the threshold), and then the result equals numpy.linalg.solve. With a floor
    (the S2 case), a row far below its typical size fails the test although its own pivot ratio is 1."""
    pattern = _pattern(kind, k)
    rng = np.random.default_rng(k * 7 + len(kind) + 100 * floored)
    floor = [float(2.0 ** (2 * e)) for e in rng.integers(-3, 4, k)] if floored else None
    S, rhs, order, prog = _program(pattern, k, floor)
    compiled = _compile(prog)
    P = np.eye(k)[order]
    fl = None if floor is None else (P @ np.array(floor))
    seen = {True: 0, False: 0}
    near = 0
    cond = TOLS[COND_TOL]
    for _ in range(600):
        Snum = _random_psd(pattern, k, rng)
        b = rng.normal(size=k)
        ok, x = _run(S, rhs, compiled, Snum, b)
        piv = _equilibrated_pivots(P @ Snum @ P.T, fl)
        near += bool(1e-3 * cond < piv.min() < 1e3 * cond)
        if ok:
            assert np.all(piv > cond * (1 - 1e-6)), piv
            ref = np.linalg.solve(Snum, b)
            assert np.linalg.norm(x - ref) <= 1e-15 * np.linalg.cond(Snum) * 10 * np.linalg.norm(ref) + 1e-300
        else:
            assert not np.all(piv > cond * (1 + 1e-6)), f"straight-line test rejected a well-posed matrix:\n{Snum}"
        seen[ok] += 1
    # dependent rows come from the generator for arrows, chains and dense patterns (k > 1), and
    # vanishing rows from the floor; a ring's k edges leave its rows independent
    assert seen[True] > 100 and (seen[False] > 20 or not (floored or (kind != "ring" and k > 1)))
    if kind in ("arrow", "chain", "dense") and k > 1:
        assert near >= 10, near
