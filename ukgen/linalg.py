"""Straight-line solves of the k x k systems, as SymPy statements for the emitters.

The structural zeros of the symmetric matrix are known at build time, so the
solve is written out entry by entry and zeros propagate symbolically:

* ``k <= 3``: the adjugate (cofactor) formula, one division for the whole solve;
* larger ``k``: ``S = L D L^T`` with unit lower ``L`` (only the real fill-in is
  computed, no square roots), one division per pivot.

Each program carries a cheap, conservative rank test (``test``). Only when it
passes is the straight-line result used; otherwise the emitted code runs the
general looped Cholesky routine, whose scale-invariant tests define the
semantics (row dropping, damping, the status bits). The tests here are
stricter than the routine's, so they never accept a system it would flag.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

#: Beyond this many factor statements the looped routine alone is used (code size).
MAX_STATEMENTS = 4000
#: Up to this size the adjugate formula is used.
MAX_ADJUGATE = 3
RANK_TOL = sp.Symbol("RANK_TOL")
ZERO_TOL = sp.Symbol("ZERO_TOL")


@dataclass
class SolveProgram:
    """``factor`` statements, then ``if test: solve`` (which overwrites ``rhs``)."""

    factor: list[tuple[sp.Symbol, sp.Expr]]
    test: sp.Basic
    solve: list[tuple[sp.Symbol, sp.Expr]]
    temps: list[sp.Symbol]


def solve_program(prefix: str, S: dict[tuple[int, int], sp.Symbol], rhs: list[sp.Symbol]) -> SolveProgram | None:
    """``S[(i, l)]`` for ``i >= l`` names the structurally non-zero lower entries; ``rhs`` the
    right-hand side, overwritten by the solution. None when the program would be too large."""
    if len(rhs) <= MAX_ADJUGATE:
        return _adjugate(prefix, S, rhs)
    return _ldl(prefix, S, rhs)


def _entry(S: dict[tuple[int, int], sp.Symbol], i: int, j: int) -> sp.Expr:
    return S.get((max(i, j), min(i, j)), sp.S.Zero)


def _zero_test(S: dict[tuple[int, int], sp.Symbol], k: int) -> list[sp.Basic]:
    """Every diagonal above ZERO_TOL times the trace (the routine compares with the largest
    diagonal, which is at most the trace: this is the stricter test)."""
    trace = sp.Add(*[_entry(S, j, j) for j in range(k)])
    return [sp.StrictGreaterThan(_entry(S, j, j), ZERO_TOL * trace) for j in range(k)]


def _adjugate(prefix: str, S: dict[tuple[int, int], sp.Symbol], rhs: list[sp.Symbol]) -> SolveProgram:
    k = len(rhs)
    M = sp.Matrix(k, k, lambda i, j: _entry(S, i, j))
    fact: list[tuple[sp.Symbol, sp.Expr]] = []
    temps: list[sp.Symbol] = []
    cof: dict[tuple[int, int], sp.Expr] = {}
    for i in range(k):
        for j in range(i + 1):
            c = M.cofactor(i, j) if k > 1 else sp.S.One
            if c != 0:
                s = sp.Symbol(f"{prefix}c{i}_{j}")
                fact.append((s, c))
                temps.append(s)
                cof[i, j] = cof[j, i] = s
    det = sp.Symbol(f"{prefix}det")
    fact.append((det, sp.Add(*[M[0, j] * cof[0, j] for j in range(k) if (0, j) in cof])))
    temps.append(det)
    # det = prod of the LDL pivots <= prod of the diagonals (Hadamard), and each pivot ratio
    # d_j / S_jj <= 1: det > RANK_TOL * prod S_jj implies every pivot passes the routine's test.
    diag = sp.Mul(*[M[j, j] for j in range(k)])
    for j in range(k):  # a cofactor that is the product of the other diagonals (zeros between them)
        others = sp.Mul(*[M[i, i] for i in range(k) if i != j])
        if k > 2 and (j, j) in cof and sp.expand(M.cofactor(j, j) - others) == 0:
            diag = M[j, j] * cof[j, j]
            break
    test = sp.And(sp.StrictGreaterThan(det, RANK_TOL * diag), *_zero_test(S, k))
    inv = sp.Symbol(f"{prefix}inv")
    sol = [sp.Symbol(f"{prefix}y{i}") for i in range(k)]
    solve: list[tuple[sp.Symbol, sp.Expr]] = [(inv, 1 / det)]
    solve += [(sol[i], inv * sp.Add(*[cof[i, j] * rhs[j] for j in range(k) if (i, j) in cof])) for i in range(k)]
    solve += [(rhs[i], sol[i]) for i in range(k)]
    return SolveProgram(fact, test, solve, temps + [inv] + sol)


def fill_reducing_order(S: dict[tuple[int, int], object], k: int) -> list[int]:
    """Reverse Cuthill-McKee order of the symmetric pattern: chains, rings and grids of
    constraints then factor with little or no fill-in (the order is fixed at build time)."""
    import numpy as np
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    rows, cols = [], []
    for i, j in S:
        rows += [i, j]
        cols += [j, i]
    pattern = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(k, k))
    return [int(i) for i in reverse_cuthill_mckee(pattern, symmetric_mode=True)]


def _ldl(prefix: str, S0: dict[tuple[int, int], sp.Symbol], rhs0: list[sp.Symbol]) -> SolveProgram | None:
    """LDL^T of P S P^T for a fill-reducing permutation P; rhs and solution are permuted alike."""
    k = len(rhs0)
    perm = fill_reducing_order(S0, k)
    where = {old: new for new, old in enumerate(perm)}
    S = {(max(where[i], where[j]), min(where[i], where[j])): v for (i, j), v in S0.items()}
    rhs = [rhs0[perm[i]] for i in range(k)]
    pivot = [sp.Symbol(f"{prefix}d{j}") for j in range(k)]
    inv = [sp.Symbol(f"{prefix}r{j}") for j in range(k)]  # 1/d_j: one division per pivot
    L: dict[tuple[int, int], sp.Symbol] = {}
    fact: list[tuple[sp.Symbol, sp.Expr]] = []
    temps: list[sp.Symbol] = list(pivot)
    for j in range(k):
        dj = _entry(S, j, j) - sp.Add(*[L[j, m] ** 2 * pivot[m] for m in range(j) if (j, m) in L])
        fact.append((pivot[j], dj))
        fact.append((inv[j], 1 / pivot[j]))
        for i in range(j + 1, k):
            e = _entry(S, i, j) - sp.Add(*[L[i, m] * L[j, m] * pivot[m]
                                           for m in range(j) if (i, m) in L and (j, m) in L])
            if e != 0:
                s = sp.Symbol(f"{prefix}L{i}_{j}")
                fact.append((s, e * inv[j]))
                temps.append(s)
                L[i, j] = s
        if len(fact) > MAX_STATEMENTS:
            return None
    test = sp.And(*[sp.StrictGreaterThan(pivot[j], RANK_TOL * _entry(S, j, j)) for j in range(k)], *_zero_test(S, k))
    solve: list[tuple[sp.Symbol, sp.Expr]] = []
    z = [sp.Symbol(f"{prefix}z{i}") for i in range(k)]
    for i in range(k):
        solve.append((z[i], rhs[i] - sp.Add(*[L[i, m] * z[m] for m in range(i) if (i, m) in L])))
    sol = [sp.Symbol(f"{prefix}y{i}") for i in range(k)]
    for i in reversed(range(k)):
        solve.append((sol[i], z[i] * inv[i] - sp.Add(*[L[m, i] * sol[m] for m in range(i + 1, k) if (m, i) in L])))
    solve += [(rhs[i], sol[i]) for i in range(k)]
    return SolveProgram(fact, test, solve, temps + inv + z + sol)
