"""The force-growth event of a simulation: the warning a closed loop near an infeasible or rank-deficient
constraint set gives before its state goes non-finite (issue 15).

Three triggers, each reported once (first time, last time, number of samples) with the constraint
rows involved:

* ``tau_limit`` (``simulation.tau_limit`` or ``simulate(tau_limit=...)``): the largest component
  ``|tau_j|`` above the limit (an actuator's bound);
* **sustained growth**: the Euclidean ``||tau||`` above ``GROWTH`` (100) times its running median
  since the end of the transient, on ``SUSTAIN`` (10) consecutive samples or more. The transient ends
  at the first sample where ``||beta||`` has fallen to 5 % of ``||beta(0)||`` (the constraint
  following has caught up), else at 25 % of the horizon;
* ``cond(A A^T)`` passing ``COND_GROWTH`` (1e6), far below the simulator's ``cond_limit`` (1e8): the
  rows are becoming dependent, the force needed to hold them grows like its square root.

The rows named for a force trigger are those whose multipliers carry the force at the first sample
(``tau = A^T lambda`` in the least-squares sense, rows with ``|lambda_i| ||A_i||`` at least 10 % of
the largest); for the ``cond`` trigger, the rows of the near dependency (the left singular vector of
the row-normalised ``A`` for its smallest singular value, entries at least 10 % of the largest).
"""
from __future__ import annotations

import heapq
from typing import Any, Sequence

import numpy as np

GROWTH = 100.0
SUSTAIN = 10
COND_GROWTH = 1e6
SETTLED = 0.05
TRANSIENT_FRACTION = 0.25


def _running_median(x: np.ndarray) -> np.ndarray:
    """Median of ``x[:i + 1]`` for every ``i`` (two heaps)."""
    low: list[float] = []  # max-heap (negated)
    high: list[float] = []
    out = np.empty(len(x))
    for i, v in enumerate(x):
        if not low or v <= -low[0]:
            heapq.heappush(low, -v)
        else:
            heapq.heappush(high, v)
        if len(low) > len(high) + 1:
            heapq.heappush(high, -heapq.heappop(low))
        elif len(high) > len(low):
            heapq.heappush(low, -heapq.heappop(high))
        out[i] = -low[0] if len(low) > len(high) else (-low[0] + high[0]) / 2
    return out


def transient_end(t: np.ndarray, beta_norm: np.ndarray, t_final: float) -> int:
    """Index of the first sample after the transient (see the module docstring)."""
    if len(t) == 0:
        return 0
    b0 = beta_norm[0] if np.isfinite(beta_norm[0]) else 0.0
    ok = np.flatnonzero(np.isfinite(beta_norm) & (beta_norm <= SETTLED * b0)) if b0 > 0 else np.array([0])
    if ok.size:
        return int(ok[0])
    return int(np.searchsorted(t, TRANSIENT_FRACTION * t_final))


def _first_run(mask: np.ndarray, length: int) -> int | None:
    """Start of the first run of ``length`` consecutive True values, or None."""
    run = 0
    for i, m in enumerate(mask):
        run = run + 1 if m else 0
        if run >= length:
            return i - length + 1
    return None


def _rows_carrying(A: np.ndarray, tau: np.ndarray, names: Sequence[str]) -> list[str]:
    if A.shape != (len(names), len(tau)):  # actuated plants record u, not tau: no multipliers to read
        return list(names)
    lam, *_ = np.linalg.lstsq(A.T, tau, rcond=None)
    w = np.abs(lam) * np.linalg.norm(A, axis=1)
    if not np.all(np.isfinite(w)) or w.max(initial=0.0) <= 0:
        return list(names)
    return [n for n, x in zip(names, w) if x >= 0.1 * w.max()]


def _rows_dependent(A: np.ndarray, names: Sequence[str]) -> list[str]:
    if A.ndim != 2 or A.shape[0] != len(names):
        return list(names)
    norms = np.linalg.norm(A, axis=1)
    An = A / np.where(norms > 0, norms, 1.0)[:, None]
    U, _, _ = np.linalg.svd(An)
    u = np.abs(U[:, -1])
    return [n for n, x in zip(names, u) if x >= 0.1 * u.max()]


def force_growth_events(t: np.ndarray, tau: np.ndarray, beta: np.ndarray, valid: np.ndarray,
                        cond: np.ndarray, constraints_at, names: Sequence[str], t_final: float,
                        tau_limit: float | None = None) -> list[dict[str, Any]]:
    """The force-growth events of a run: dicts with ``t``, ``kind`` (``force_growth``), ``detail``,
    ``count``, ``t_last``. ``valid``: samples whose controller outputs are usable (no error bit);
    ``constraints_at(i)`` returns the generated ``A`` at sample ``i`` (k x n)."""
    out: list[dict[str, Any]] = []
    if len(t) == 0 or len(names) == 0:
        return out
    norm = np.linalg.norm(tau, axis=1)
    absmax = np.max(np.abs(tau), axis=1)
    usable = valid & np.isfinite(norm)

    def event(mask: np.ndarray, first: int, text: str, rows: list[str]) -> None:
        idx = np.flatnonzero(mask)
        out.append({"t": float(t[first]), "kind": "force_growth", "detail": f"{text} (rows {', '.join(rows)})",
                    "count": int(idx.size), "t_last": float(t[idx[-1]]) if idx.size else float(t[first]),
                    "constraints": rows})

    def carrying(i: int) -> list[str]:
        A = np.asarray(constraints_at(i), dtype=float)
        return _rows_carrying(A, tau[i], names) if np.all(np.isfinite(A)) else list(names)

    if tau_limit is not None:
        over = usable & (absmax > tau_limit)
        if over.any():
            i = int(np.flatnonzero(over)[0])
            event(over, i, f"largest |tau_j| = {absmax[i]:.3g} above simulation.tau_limit = {tau_limit:g} "
                           f"at t = {t[i]:.4g}", carrying(i))
    beta_norm = np.sqrt(np.sum(beta ** 2, axis=1)) if beta.shape[1] else np.zeros(len(t))
    i0 = transient_end(t, beta_norm, t_final)
    if i0 < len(t):
        post = np.where(usable[i0:], norm[i0:], np.nan)
        keep = np.flatnonzero(np.isfinite(post))
        med = np.full(len(post), np.nan)
        if keep.size:
            med[keep] = _running_median(post[keep])
            last = np.maximum.accumulate(np.where(np.isfinite(med), np.arange(len(med)), 0))
            med = np.where(np.arange(len(med)) >= keep[0], med[last], np.nan)  # invalid samples: the last median
        with np.errstate(invalid="ignore"):
            grown = np.isfinite(post) & (med > 0) & (post > GROWTH * med)
        start = _first_run(grown, SUSTAIN)
        if start is not None:
            i = i0 + start
            mask = np.zeros(len(t), dtype=bool)
            mask[i0:] = grown
            event(mask, i, f"||tau|| = {norm[i]:.3g} at t = {t[i]:.4g} is {norm[i] / med[start]:.3g} x its median "
                           f"{med[start]:.3g} since the transient (t >= {t[i0]:.3g}), sustained over "
                           f"{SUSTAIN} samples", carrying(i))
    with np.errstate(invalid="ignore"):
        ill = valid & (cond > COND_GROWTH)
    if ill.any():
        i = int(np.flatnonzero(ill)[0])
        A = np.asarray(constraints_at(i), dtype=float)
        rows = _rows_dependent(A, names) if np.all(np.isfinite(A)) else list(names)
        event(ill, i, f"cond(A A^T) = {cond[i]:.3g} above {COND_GROWTH:g} at t = {t[i]:.4g}: the rows are "
                      f"becoming dependent", rows)
    return out
