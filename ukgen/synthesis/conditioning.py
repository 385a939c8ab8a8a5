"""Numerical policy of the k x k solves: row equilibration, tolerances, typical row sizes.

Both solves, ``S2 = A A^T`` (for p2, p3) and ``S1 = A Mb^-1 A^T`` (for p1), work on the
*row-equilibrated* system: row ``i`` of ``A`` (and of ``b``, ``c``, ``beta``) is divided by
``sqrt(den_i)``, ``den_i = max(||A_i||^2, ROW_SCALE_i^2)``. ``ROW_SCALE_i`` is VANISH = 1e-3 times the row's
typical norm (6 significant digits, fixed at build time, :func:`row_scales`), so every row but a
vanishing one has unit length whatever the scale of its error function, and a row that *vanishes* (a band row
at the band's centre, an arrival row at the target's centre) keeps its true, shrinking length.
Every decision is then taken on the equilibrated ``S2`` alone, once per call, and shared by
both solves:

* ``rho``, the smallest pivot of the equilibrated ``S2`` in the elimination order
  (1 for orthogonal healthy rows, 0 for dependent or vanished rows);
* ``rho <= RANK_TOL``: both systems are regularised, ``S^ + mu I`` with
  ``mu = DAMPING * (1 - rho / RANK_TOL)`` (times the largest diagonal of the equilibrated S1
  for p1), refined twice (iterated Tikhonov): continuous in the state (mu is 0 at the
  threshold), bounded (``mu = DAMPING`` at an exactly singular state: multipliers at most
  ``3 ||r^|| / mu``) and, at an exactly singular state, the Moore-Penrose solution of the
  equilibrated system up to ``(mu / lambda_min+)^3``. Status
  bits RANK_LOSS_AAT and RANK_LOSS_AMA;
* ``rho <= COND_TOL`` (or an S1 pivot at or below ``COND_TOL`` times its diagonal): status bit
  ILL_CONDITIONED, the accuracy promised for status 0 cannot be guaranteed.

Multiplying a constraint's error function by ``s`` multiplies its row, ``ROW_SCALE_i`` and
``den_i`` by ``s`` and ``s^2``: no decision changes, and ``p1``, ``p2`` are unchanged.
"""
from __future__ import annotations

import math
import random
import statistics

import sympy as sp

#: per precision, as C literals (without the float suffix)
RANK_TOL = {"double": "5e-7", "float": "2.5e-4"}
#: Tikhonov damping at an exactly singular state, 4 x RANK_TOL: mu = DAMPING (1 - rho / RANK_TOL)
#: then changes the force at most ~4 times as fast as rho changes (no jump at the threshold).
#: The regularised solve is refined twice (iterated Tikhonov), so its bias against the
#: pseudo-inverse is (mu / lambda)^3 while a direction that is singular only to rounding
#: (sigma^2 ~ 1e-15) keeps at most ~3 sigma^2 / mu of its weight
DAMPING = {"double": "2e-6", "float": "1e-3"}
COND_TOL = {"double": "1e-6", "float": "1e-2"}

#: a row is equilibrated to unit length unless it is shorter than VANISH times its typical norm:
#: only such vanishing rows keep a (shrinking) weight
VANISH = 1e-3
#: ROW_SCALE is clamped to [2^-50, 2^50], so ROW_SCALE^2 is a normal float
MAX_SCALE_EXPONENT = 50
#: states sampled to estimate a row's typical norm
SAMPLES = 64


def row_scales(derivation: "object") -> list[float]:
    """The floor of each row's equilibration scale: VANISH times its typical norm (the median of
    ``||A_i||`` over seeded states around the spec's initial state, inside every band, at the
    nominal parameters), to 6 significant digits (so the constant does not depend on the last
    bits of a libm). A row that is zero at every sampled state gets 1."""
    d = derivation
    m = d.model  # type: ignore[attr-defined]
    n, k = m.n, m.k
    pvals = {d.params[name]: v for name, v in m.parameters.items()}  # type: ignore[attr-defined]
    # xreplace, not subs: the same numbers put in (then evaluated the same way), 30x faster at 24 robots
    rows = [[e.xreplace(pvals) for e in r.values()] for r in d.A_rows()]  # type: ignore[attr-defined]
    guards = [g.xreplace(pvals) for _, g in d.domains]  # type: ignore[attr-defined]
    args = [d.t, *d.q]  # type: ignore[attr-defined]
    norms2 = sp.lambdify(args, [sp.Add(*[e ** 2 for e in r]) for r in rows], "math")
    inside = sp.lambdify(args, guards or [sp.S.One], "math")
    sim = m.spec.simulation
    q0 = list(sim.q0) if sim.q0 is not None else [0.0] * n
    rng = random.Random(20261215)
    values: list[list[float]] = [[] for _ in range(k)]
    for trial in range(20 * SAMPLES):
        if min(map(len, values)) >= SAMPLES:
            break
        spread = (2.0, 0.7, 0.2)[trial % 3]
        q = [x + rng.gauss(0.0, spread) for x in q0]
        t = rng.uniform(0.0, 10.0)
        try:
            if not all(float(g) > 0 for g in inside(t, *q)):
                continue
            got = [float(v) for v in norms2(t, *q)]
        except (ArithmeticError, ValueError, TypeError):
            continue
        for i, v in enumerate(got):
            if math.isfinite(v) and v > 0 and len(values[i]) < SAMPLES:
                values[i].append(math.sqrt(v))
    out = []
    for vals in values:
        if not vals:
            out.append(1.0)
            continue
        # 6 significant digits: the printed constant does not depend on a libm's last bits, and a
        # constraint scaled by s (a decimal factor) gets exactly s times the floor
        v = float(f"{VANISH * statistics.median(vals):.6g}")
        out.append(min(max(v, 2.0 ** -MAX_SCALE_EXPONENT), 2.0 ** MAX_SCALE_EXPONENT))
    return out
