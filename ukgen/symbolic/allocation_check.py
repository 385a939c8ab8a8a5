"""Checks of ``actuators`` against the natural constraints, at build time.

The controller's force ``Q`` is split as ``[B, A_n^T] [u; lambda_n] = Q``. If the columns of
``K = [B, A_n^T]`` are dependent at every state (an actuator pushing only along a natural
constraint, two identical actuators), the split is never unique and usually means a wrong spec:
an error (rank below ``min(n, m + n_natural)``; redundant inputs, more columns than ``n``, are
fine: the minimum-norm split is used). If ``K`` has rank below ``n`` everywhere (fewer independent forces than coordinates),
most forces are not realisable: a warning (status ``UNREALISABLE`` at run time).
"""
from __future__ import annotations

import random

import numpy as np
import sympy as sp

from ukgen.core.errors import SpecError, warn

#: states tried: the initial one and this many random ones around it
SAMPLES = 6


def allocation_matrix(d) -> sp.Matrix:
    """``K = [B, A_n^T]`` (n x (m + n_natural)) of a derivation with actuators."""
    nn = d.model.n_natural
    An = d.A[:nn, :]
    return d.B.row_join(An.T) if nn else d.B


def _states(d, rng: random.Random) -> list[dict[sp.Symbol, float]]:
    sim = d.model.spec.simulation
    base_q = list(sim.q0) if sim.q0 is not None else [0.0] * d.model.n
    out = []
    for s in range(SAMPLES + 1):
        point: dict[sp.Symbol, float] = {d.t: 0.0 if s == 0 else rng.uniform(0, 5)}
        for qj, q0 in zip(d.q, base_q):
            point[qj] = q0 if s == 0 else q0 + rng.uniform(-1.0, 1.0)
        for vj in d.qd:
            point[vj] = 0.0
        for name, sym in d.params.items():
            point[sym] = d.model.parameters[name]
        for sym in getattr(d, "random", {}).values():
            point.setdefault(sym, 0.0)
        out.append(point)
    return out


def check_allocation(d) -> None:
    """Spec errors for a rank-deficient ``[B, A_n^T]`` (everywhere sampled); a warning when
    ``rank < n`` everywhere."""
    if d.B is None:
        return
    spec = d.model.spec
    act = spec.actuators
    K = allocation_matrix(d)
    syms = sorted(K.free_symbols, key=lambda s: s.name)
    fn = sp.lambdify(syms, K, "numpy")
    cols = K.shape[1]
    n = d.model.n
    ranks = []
    for point in _states(d, random.Random(17)):
        with np.errstate(all="ignore"):
            Kv = np.array(fn(*[point.get(s, 0.0) for s in syms]), dtype=float).reshape(K.shape)
        if not np.all(np.isfinite(Kv)):
            continue
        ranks.append(int(np.linalg.matrix_rank(Kv, tol=1e-9 * max(1.0, float(np.abs(Kv).max())))))
    if not ranks:
        raise SpecError("actuators: B or the natural rows are not finite at the initial state", act.loc, act.path)
    if max(ranks) < min(cols, n):
        raise SpecError(f"[B, A_n^T] ({n} x {cols}: {d.B.shape[1]} inputs and {d.model.n_natural} natural rows) "
                        f"has rank {max(ranks)} < {min(cols, n)} at every state tried: an input acts only along a natural "
                        "constraint or duplicates another, so the inputs cannot be allocated (check B and "
                        "plant_constraints)", act.loc, act.path)
    if max(ranks) < n:
        warn(SpecError(f"[B, A_n^T] has rank {max(ranks)} < n = {n}: the robot is underactuated and most "
                       "constraint forces are not realisable (status UNREALISABLE, u is a least-squares fit)",
                       act.loc, act.path))
