"""Straight-line solves of the k x k systems, as SymPy statements for the emitters.

The structural zeros of the symmetric matrix are known at build time, so the
solve is written out entry by entry and zeros propagate symbolically:
``S = L D L^T`` with unit lower ``L`` in a fill-reducing elimination order fixed
at build time (only the real fill-in is computed, no square roots), one
division per pivot.

Each program carries a cheap test (``test``) that the system is well conditioned
in the sense of :mod:`ukgen.synthesis.conditioning`: every pivot of the row-equilibrated
matrix above ``COND_TOL``. For ``S2 = A A^T`` the equilibration divides row ``j``
by ``sqrt(max(S_jj, ROW_SCALE_j^2))``, so the test of pivot ``d_j`` is
``d_j > COND_TOL S_jj`` and ``d_j > COND_TOL ROW_SCALE_j^2`` (the second alone for
an unreduced pivot, ``d_j = S_jj``); for ``S1`` (whose rank is decided by ``S2``)
it is ``d_j > COND_TOL S_jj`` for the reduced pivots. Where the test fails the
emitted code runs the looped routine, which computes the same pivots, decides
the regularisation and sets the status bits; the straight-line result is used
only when no bit would be set, so the two can differ only in rounding.
"""
from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Iterable

import sympy as sp

#: Beyond this many factor statements the looped routine alone is used (code size). The C
#: emitter splits long straight-line code into functions of bounded size (``ukgen.codegen.c``,
#: ``SPLIT_ABOVE``), so compile time no longer limits this: chains and rings up to about 5000
#: robots and grids with up to ~15 000 entries of L stay straight-line (grid 144, 2533 entries:
#: 788 k instructions per call in the looped routine at 4000).
MAX_STATEMENTS = 32000
COND_TOL = sp.Symbol("COND_TOL")


@dataclass
class SolveProgram:
    """``factor`` statements, then ``if test: solve`` (which overwrites ``rhs``)."""

    factor: list[tuple[sp.Symbol, sp.Expr]]
    test: sp.Basic
    solve: list[tuple[sp.Symbol, sp.Expr]]
    temps: list[sp.Symbol]


def solve_program(prefix: str, S: dict[tuple[int, int], sp.Symbol], rhs: list[sp.Symbol],
                  order: list[int], floor: list[float] | None = None) -> SolveProgram | None:
    """``S[(i, l)]`` for ``i >= l`` names the structurally non-zero lower entries; ``rhs`` the
    right-hand side, overwritten by the solution; ``order`` the elimination order (the looped
    routine uses the same one); ``floor[i]`` (``ROW_SCALE_i^2``, for ``S2``) the smallest square
    of row i's equilibration scale. None when the program would be too large."""
    return _ldl(prefix, S, rhs, order, floor)


def _entry(S: dict[tuple[int, int], sp.Symbol], i: int, j: int) -> sp.Expr:
    return S.get((max(i, j), min(i, j)), sp.S.Zero)


def _exact(v: float) -> sp.Expr:
    """A float constant as a SymPy number: an integer where it is one, else a Float of its repr."""
    return sp.Integer(int(v)) if float(v).is_integer() else sp.Float(repr(float(v)), 17)


def fill_reducing_order(S: dict[tuple[int, int], object], k: int) -> list[int]:
    """Greedy minimum-degree order of the symmetric pattern: each step eliminates a row with the
    fewest neighbours left (ties: fewest neighbours at the start, then the lower index), so chains,
    rings, grids and the arrow patterns of a formation factor with little or no fill-in, and the
    leaves go first, which keeps their pivots independent of each other."""
    adj: dict[int, set[int]] = {i: set() for i in range(k)}
    for i, j in S:
        if i != j:
            adj[i].add(j)
            adj[j].add(i)
    degree0 = {i: len(a) for i, a in adj.items()}
    order: list[int] = []
    left = set(range(k))
    # a heap with lazy deletion: an entry is current when its degree is the vertex's degree now
    heap = [(len(adj[i]), degree0[i], i) for i in range(k)]
    heapq.heapify(heap)
    while left:
        deg, _, v = heapq.heappop(heap)
        if v not in left or deg != len(adj[v]):
            continue
        for a in adj[v]:
            adj[a] |= adj[v] - {a}
            adj[a].discard(v)
            heapq.heappush(heap, (len(adj[a]), degree0[a], a))
        left.discard(v)
        order.append(v)
    return order


def permute(S: dict[tuple[int, int], sp.Symbol], order: list[int]) -> dict[tuple[int, int], sp.Symbol]:
    """The lower-triangle entries of ``S`` at their positions in the elimination order."""
    where = {old: new for new, old in enumerate(order)}
    return {(max(where[i], where[j]), min(where[i], where[j])): v for (i, j), v in S.items()}


def _ldl(prefix: str, S0: dict[tuple[int, int], sp.Symbol], rhs0: list[sp.Symbol],
         perm: list[int], floor0: list[float] | None) -> SolveProgram | None:
    """LDL^T of P S P^T for the elimination order ``perm``; rhs and solution are permuted alike.
    ``U = L D`` (the entries before the division) is kept, so ``d_j = S_jj - sum L_jm U_jm``."""
    k = len(rhs0)
    S = permute(S0, perm)
    rhs = [rhs0[perm[i]] for i in range(k)]
    floor = None if floor0 is None else [_exact(floor0[perm[i]]) for i in range(k)]
    pivot = [sp.Symbol(f"{prefix}d{j}") for j in range(k)]
    inv = [sp.Symbol(f"{prefix}r{j}") for j in range(k)]  # 1/d_j: one division per pivot
    L: dict[tuple[int, int], sp.Symbol] = {}
    U: dict[tuple[int, int], sp.Expr] = {}
    # sparsity: row[i] = the m < i with L[i, m] (ascending), col[m] = the i > m with L[i, m]
    # (ascending), below[j] = the i > j with S[i, j] != 0: each entry is visited once per
    # structural candidate, not once per (i, j, m) (the scan was O(k^3))
    row: list[list[int]] = [[] for _ in range(k)]
    col: list[list[int]] = [[] for _ in range(k)]
    below: list[list[int]] = [[] for _ in range(k)]
    for (i, j) in S:
        if i > j:
            below[j].append(i)
    fact: list[tuple[sp.Symbol, sp.Expr]] = []
    temps: list[sp.Symbol] = list(pivot)
    tests: list[sp.Basic] = []
    for j in range(k):
        dj = _entry(S, j, j) - sp.Add(*[L[j, m] * U[j, m] for m in row[j]])
        fact.append((pivot[j], dj))
        fact.append((inv[j], 1 / pivot[j]))
        if dj != _entry(S, j, j):  # a reduced pivot, relative to its diagonal
            tests.append(sp.StrictGreaterThan(pivot[j], COND_TOL * _entry(S, j, j)))
        if floor is not None:  # and to the row's typical size (S2): a vanishing row
            tests.append(sp.StrictGreaterThan(pivot[j], COND_TOL * floor[j]))
        cand = set(below[j])
        for m in row[j]:
            cand.update(i for i in col[m] if i > j)
        rj = set(row[j])
        for i in sorted(cand):
            e = _entry(S, i, j) - sp.Add(*[L[i, m] * U[j, m] for m in row[i] if m in rj])
            if e != 0:
                if not isinstance(e, sp.Symbol):
                    u = sp.Symbol(f"{prefix}U{i}_{j}")
                    fact.append((u, e))
                    temps.append(u)
                    e = u
                s = sp.Symbol(f"{prefix}L{i}_{j}")
                fact.append((s, e * inv[j]))
                temps.append(s)
                L[i, j] = s
                U[i, j] = e
                row[i].append(j)
                col[j].append(i)
        if len(fact) > MAX_STATEMENTS:
            return None
    test = sp.And(*tests)
    solve: list[tuple[sp.Symbol, sp.Expr]] = []
    z = [sp.Symbol(f"{prefix}z{i}") for i in range(k)]
    for i in range(k):
        solve.append((z[i], rhs[i] - sp.Add(*[L[i, m] * z[m] for m in row[i]])))
    sol = [sp.Symbol(f"{prefix}y{i}") for i in range(k)]
    for i in reversed(range(k)):
        solve.append((sol[i], z[i] * inv[i] - sp.Add(*[L[m, i] * sol[m] for m in col[i]])))
    solve += [(rhs[i], sol[i]) for i in range(k)]
    return SolveProgram(fact, test, solve, temps + inv + z + sol)


@dataclass(frozen=True)
class SparsePattern:
    """The structure of ``L`` in ``P S P^T = L D L^T`` (the permuted pattern, fill included),
    fixed at build time for the looped routine, which loops over these index tables:

    * ``colptr``/``rowidx``: the strictly lower entries of ``L`` by column (CSC, rows ascending);
      the same positions hold the strictly lower entries of ``S`` (zero where ``L`` has fill);
    * ``rowptr``/``rowpos``/``rowcol``: the same entries by row: for row ``j``, the position in
      the CSC arrays of each ``L[j, m]`` and its column ``m`` (ascending), for the left-looking
      factorisation.
    """

    k: int
    colptr: tuple[int, ...]
    rowidx: tuple[int, ...]
    rowptr: tuple[int, ...]
    rowpos: tuple[int, ...]
    rowcol: tuple[int, ...]

    @property
    def nnz(self) -> int:
        return len(self.rowidx)

    def position(self) -> dict[tuple[int, int], int]:
        """``(i, j) -> p`` for every strictly lower entry of the pattern."""
        return {(self.rowidx[p], j): p for j in range(self.k) for p in range(self.colptr[j], self.colptr[j + 1])}


def sparse_pattern(S: "dict[tuple[int, int], object] | Iterable[tuple[int, int]]", k: int) -> SparsePattern:
    """Symbolic factorisation of the (already permuted) lower pattern ``S`` (keys ``(i, j)``, ``i >= j``)
    by the elimination tree: the pattern of column ``j`` of ``L`` is that of ``S`` below the diagonal
    joined with the columns of its children in the tree, less ``j`` (O(nnz(L)) set work)."""
    below: list[set[int]] = [set() for _ in range(k)]
    for i, j in S:
        if i > j:
            below[j].add(i)
    children: list[list[int]] = [[] for _ in range(k)]
    cols: list[list[int]] = []
    for j in range(k):
        pat = below[j]
        for c in children[j]:
            pat.update(i for i in cols[c] if i > j)
        col = sorted(pat)
        cols.append(col)
        below[j] = set()  # no longer needed
        if col:
            children[col[0]].append(j)
    colptr = [0]
    rowidx: list[int] = []
    byrow: list[list[tuple[int, int]]] = [[] for _ in range(k)]
    for j, col in enumerate(cols):
        for i in col:
            byrow[i].append((j, len(rowidx)))
            rowidx.append(i)
        colptr.append(len(rowidx))
    rowptr = [0]
    rowpos: list[int] = []
    rowcol: list[int] = []
    for j in range(k):
        for m, p in byrow[j]:  # m ascending: columns were visited in order
            rowcol.append(m)
            rowpos.append(p)
        rowptr.append(len(rowpos))
    return SparsePattern(k, tuple(colptr), tuple(rowidx), tuple(rowptr), tuple(rowpos), tuple(rowcol))
