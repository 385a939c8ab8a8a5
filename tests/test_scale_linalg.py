"""The sparse LDL^T program builder (linalg._ldl, fill_reducing_order) equals the plain definitions.

The reference below is the textbook scan (every (i, j, m) visited, O(k^3)) and a minimum-degree
order that takes the min over all rows left at each step; the builder in ukgen visits only the
structural candidates and keeps a heap. Both must give the same statements in the same order
(the generated code of every spec stays byte-identical).
"""
from __future__ import annotations

import random

import pytest
import sympy as sp

from ukgen.synthesis import linalg


def _ref_order(S, k):
    adj = {i: set() for i in range(k)}
    for i, j in S:
        if i != j:
            adj[i].add(j)
            adj[j].add(i)
    degree0 = {i: len(a) for i, a in adj.items()}
    order, left = [], set(range(k))
    while left:
        v = min(left, key=lambda i: (len(adj[i]), degree0[i], i))
        for a in adj[v]:
            adj[a] |= adj[v] - {a}
            adj[a].discard(v)
        left.discard(v)
        order.append(v)
    return order


def _ref_ldl(prefix, S0, rhs0, perm, floor0):
    k = len(rhs0)
    S = linalg.permute(S0, perm)
    rhs = [rhs0[perm[i]] for i in range(k)]
    floor = None if floor0 is None else [linalg._exact(floor0[perm[i]]) for i in range(k)]
    pivot = [sp.Symbol(f"{prefix}d{j}") for j in range(k)]
    inv = [sp.Symbol(f"{prefix}r{j}") for j in range(k)]
    L, U, fact, temps, tests = {}, {}, [], list(pivot), []
    for j in range(k):
        dj = linalg._entry(S, j, j) - sp.Add(*[L[j, m] * U[j, m] for m in range(j) if (j, m) in L])
        fact += [(pivot[j], dj), (inv[j], 1 / pivot[j])]
        if dj != linalg._entry(S, j, j):
            tests.append(sp.StrictGreaterThan(pivot[j], linalg.COND_TOL * linalg._entry(S, j, j)))
        if floor is not None:
            tests.append(sp.StrictGreaterThan(pivot[j], linalg.COND_TOL * floor[j]))
        for i in range(j + 1, k):
            e = linalg._entry(S, i, j) - sp.Add(*[L[i, m] * U[j, m] for m in range(j) if (i, m) in L and (j, m) in L])
            if e != 0:
                if not isinstance(e, sp.Symbol):
                    u = sp.Symbol(f"{prefix}U{i}_{j}")
                    fact.append((u, e))
                    temps.append(u)
                    e = u
                s = sp.Symbol(f"{prefix}L{i}_{j}")
                fact.append((s, e * inv[j]))
                temps.append(s)
                L[i, j], U[i, j] = s, e
    z = [sp.Symbol(f"{prefix}z{i}") for i in range(k)]
    solve = [(z[i], rhs[i] - sp.Add(*[L[i, m] * z[m] for m in range(i) if (i, m) in L])) for i in range(k)]
    sol = [sp.Symbol(f"{prefix}y{i}") for i in range(k)]
    for i in reversed(range(k)):
        solve.append((sol[i], z[i] * inv[i] - sp.Add(*[L[m, i] * sol[m] for m in range(i + 1, k) if (m, i) in L])))
    solve += [(rhs[i], sol[i]) for i in range(k)]
    return fact, sp.And(*tests), solve, temps + inv + z + sol


def _pattern(rng, k, p):
    S = {(i, i): sp.Symbol(f"S{i}_{i}") for i in range(k)}
    S.update({(i, j): sp.Symbol(f"S{i}_{j}") for i in range(k) for j in range(i) if rng.random() < p})
    return S


@pytest.mark.parametrize("seed", range(3))
def test_sparse_ldl_equals_the_scan(seed, monkeypatch):
    monkeypatch.setattr(linalg, "MAX_STATEMENTS", 10 ** 9)
    rng = random.Random(seed)
    for _ in range(5):
        k, p = rng.randint(1, 18), rng.choice([0.03, 0.1, 0.3, 0.7])
        S = _pattern(rng, k, p)
        order = linalg.fill_reducing_order(S, k)
        assert order == _ref_order(S, k)
        rhs = [sp.Symbol(f"b{i}") for i in range(k)]
        floor = [rng.choice([1.0, 0.25, 2.5]) for _ in range(k)] if rng.random() < 0.5 else None
        prog = linalg.solve_program("f_", S, rhs, order, floor)
        fact, test, solve, temps = _ref_ldl("f_", S, rhs, order, floor)
        assert prog.factor == fact and prog.test == test and prog.solve == solve and prog.temps == temps


def test_too_large_is_none(monkeypatch):
    monkeypatch.setattr(linalg, "MAX_STATEMENTS", 10)
    S = {(i, i): sp.Symbol(f"S{i}") for i in range(20)}
    assert linalg.solve_program("f_", S, [sp.Symbol(f"b{i}") for i in range(20)], list(range(20))) is None
