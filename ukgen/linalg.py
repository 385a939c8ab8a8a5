"""Straight-line sparse LDL^T factorisation and solve, as SymPy statements for the emitters.

For a symmetric k x k matrix whose structural zeros are known at build time, the
factorisation ``S = L D L^T`` (unit lower ``L``) is written out entry by entry;
zeros propagate symbolically, so only the real fill-in is computed. No square
roots. The pivots ``d_j`` equal the squared pivots of the Cholesky factorisation,
so the emitted code applies the same rank tests to them (see the templates) and
falls back to the general looped routine when a test fails.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

#: Beyond this many factor statements the looped routine alone is used (code size).
MAX_STATEMENTS = 4000


@dataclass
class LDLProgram:
    """Statements computing the pivots ``d`` (written to an array) and the solve into ``rhs``."""

    pivots: list[sp.Symbol]
    factor: list[tuple[sp.Symbol, sp.Expr]]
    solve: list[tuple[sp.Symbol, sp.Expr]]
    temps: list[sp.Symbol]


def ldl_program(prefix: str, S: dict[tuple[int, int], sp.Symbol], rhs: list[sp.Symbol],
                pivot: list[sp.Symbol]) -> LDLProgram | None:
    """``S[(i, l)]`` for ``i >= l`` names the structurally non-zero lower entries; ``rhs`` the
    right-hand side, overwritten by the solution; ``pivot`` the names the pivots are stored under."""
    k = len(rhs)
    L: dict[tuple[int, int], sp.Symbol] = {}
    fact: list[tuple[sp.Symbol, sp.Expr]] = []
    temps: list[sp.Symbol] = []
    inv = [sp.Symbol(f"{prefix}r{j}") for j in range(k)]  # 1/d_j: one division per pivot
    for j in range(k):
        dj = S.get((j, j), sp.S.Zero) - sp.Add(*[L[j, m] ** 2 * pivot[m] for m in range(j) if (j, m) in L])
        fact.append((pivot[j], dj))
        fact.append((inv[j], 1 / pivot[j]))
        for i in range(j + 1, k):
            e = S.get((i, j), sp.S.Zero) - sp.Add(*[L[i, m] * L[j, m] * pivot[m]
                                                    for m in range(j) if (i, m) in L and (j, m) in L])
            if e != 0:
                s = sp.Symbol(f"{prefix}L{i}_{j}")
                fact.append((s, e * inv[j]))
                temps.append(s)
                L[i, j] = s
        if len(fact) > MAX_STATEMENTS:
            return None
    solve: list[tuple[sp.Symbol, sp.Expr]] = []
    z = [sp.Symbol(f"{prefix}z{i}") for i in range(k)]
    for i in range(k):
        solve.append((z[i], rhs[i] - sp.Add(*[L[i, m] * z[m] for m in range(i) if (i, m) in L])))
    sol = [sp.Symbol(f"{prefix}y{i}") for i in range(k)]
    for i in reversed(range(k)):
        solve.append((sol[i], z[i] * inv[i] - sp.Add(*[L[m, i] * sol[m] for m in range(i + 1, k) if (m, i) in L])))
    solve += [(rhs[i], sol[i]) for i in range(k)]
    temps += inv + z + sol
    return LDLProgram(list(pivot), fact, solve, temps)
