"""The three IPOPT problems of ``ukgen check``, each built once per spec (CasADi ``nlpsol``).

* **rest**: least squares of the scaled rest residuals of a chosen subset of rows (weights are
  parameters, so one solver serves every subset of the deletion filter and every time sample), with
  the velocity system ``A q' = c`` of the subset when it holds a raw velocity row, inside the domains
  of the subset's bands;
* **range**: the smallest / largest value of one row's quantity ``u`` over the rest set of other rows
  (the reason given for a conflict);
* **vanish**: the smallest ``||A_i||^2`` of one row inside its domain (rank along the way).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ukgen.analysis.check.problem import Problem

#: IPOPT silenced (no banner, no timing lines), tight tolerance (a rest residual is decided at 1e-6)
IPOPT_OPTIONS = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-14,
                 "ipopt.acceptable_tol": 1e-10, "ipopt.max_iter": 200}
#: the search box around q0, in units of the problem's length scale (an optimum on it is "unbounded")
BOX = 1e3
INF = float("inf")


@dataclass
class Solution:
    """One IPOPT run: the point, the scaled residual per row (NaN for rows not asked), the status."""

    q: np.ndarray
    qd: np.ndarray
    residuals: np.ndarray
    status: str

    @property
    def worst(self) -> float:
        """The largest scaled residual of the rows asked (NaN marks the others; inf: not evaluable)."""
        r = self.residuals[~np.isnan(self.residuals)]
        return float(np.max(np.abs(r))) if r.size else 0.0

    @property
    def norm(self) -> float:
        r = self.residuals[~np.isnan(self.residuals)]
        return float(np.linalg.norm(r)) if r.size else 0.0


class Solvers:
    """The solvers of one problem, and the residual evaluator."""

    def __init__(self, prob: Problem) -> None:
        self.prob = prob
        n, k = prob.n, len(prob.rows)
        q, qd, t = prob.q, prob.qd, prob.t
        self.bands = [i for i, r in enumerate(prob.rows) if r.kind == "band"]
        self.has_raw = any(r.is_raw for r in prob.rows)
        zero = ca.SX(0)
        rres = [(r.residual / r.scale) if r.residual is not None else zero for r in prob.rows]
        vres = [(ca.mtimes(r.A, qd) - r.c) / r.scale for r in prob.rows]
        self._resf = ca.Function("res", [q, qd, t], [ca.vertcat(*rres), ca.vertcat(*vres)])
        ubands = ca.vertcat(*[prob.rows[i].u for i in self.bands]) if self.bands else ca.SX(0, 1)
        w = ca.SX.sym("w", k)
        wv = ca.SX.sym("wv", k)
        obj = 0
        for i in range(k):
            obj += 0.5 * w[i] * rres[i] ** 2
            if self.has_raw:
                obj += 0.5 * wv[i] * vres[i] ** 2
        x = ca.vertcat(q, qd) if self.has_raw else q
        self.rest = ca.nlpsol("rest", "ipopt", {"x": x, "p": ca.vertcat(t, w, wv), "f": obj, "g": ubands},
                              IPOPT_OPTIONS)
        cobj = ca.SX.sym("cobj", k)
        uall = [r.u if r.u is not None else zero for r in prob.rows]
        self.range = ca.nlpsol("range", "ipopt", {
            "x": q, "p": ca.vertcat(t, cobj),
            "f": sum(cobj[i] * uall[i] for i in range(k)),
            "g": ca.vertcat(ca.vertcat(*rres), ubands)}, IPOPT_OPTIONS)
        self._vanish: dict[int, tuple[ca.Function, list[int], list[int]]] = {}
        self.n, self.k = n, k
        lo = prob.q0 - BOX * prob.length
        hi = prob.q0 + BOX * prob.length
        self.qbox = (lo, hi)

    # -- helpers --------------------------------------------------------------
    def _band_bounds(self, active: set[int]) -> tuple[list[float], list[float]]:
        lbg, ubg = [], []
        for i in self.bands:
            r = self.prob.rows[i]
            if i in active:
                lbg.append(r.lower2)  # type: ignore[arg-type]
                ubg.append(r.upper2)  # type: ignore[arg-type]
            else:
                lbg.append(-INF)
                ubg.append(INF)
        return lbg, ubg

    def residuals(self, q: np.ndarray, qd: np.ndarray, t: float, active: set[int],
                  velocity: bool) -> np.ndarray:
        """Scaled residuals of the active rows (rest residual of error rows; ``A q' - c`` of raw rows,
        and of every active row when ``velocity``); NaN elsewhere."""
        rr, vr = (np.array(x, dtype=float).ravel() for x in self._resf(q, qd, t))
        out = np.full(self.k, np.nan)
        for i in active:
            row = self.prob.rows[i]
            parts = [] if row.is_raw else [rr[i]]
            if velocity or row.is_raw:
                parts.append(vr[i])
            v = float(max(parts, key=abs)) if parts else 0.0
            out[i] = v if math.isfinite(v) else INF  # a row IPOPT could not evaluate is not satisfied
        return out

    # -- the problems ---------------------------------------------------------
    def solve_rest(self, start: np.ndarray, t: float, active: set[int], velocity: bool,
                   qd_zero: bool = False) -> Solution:
        """Least squares of the rest residuals of ``active``; with ``velocity`` also ``A q' = c`` of all
        active rows (``q'`` free, or fixed to 0 with ``qd_zero``: then only the raw rows' ``c = 0``)."""
        k, n = self.k, self.n
        w = [1.0 if (i in active and not self.prob.rows[i].is_raw) else 0.0 for i in range(k)]
        if qd_zero:
            wv = [1.0 if (i in active and self.prob.rows[i].is_raw) else 0.0 for i in range(k)]
        else:
            wv = [1.0 if (i in active and velocity) else 0.0 for i in range(k)]
        lbx, ubx = list(self.qbox[0]), list(self.qbox[1])
        x0 = list(start)
        if self.has_raw:
            free = velocity and not qd_zero
            lbx += [-INF if free else 0.0] * n
            ubx += [INF if free else 0.0] * n
            x0 += [0.0] * n
        lbg, ubg = self._band_bounds(active)
        sol = self.rest(x0=x0, p=[t, *w, *wv], lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        x = np.array(sol["x"], dtype=float).ravel()
        q = x[:n]
        qd = x[n:] if self.has_raw else np.zeros(n)
        res = self.residuals(q, qd, t, active, velocity and not qd_zero)
        if not self._inside(q, t, active):  # outside a band: no rest configuration, whatever the residuals
            res = np.where(np.isnan(res), np.nan, INF)
        return Solution(q, qd, res, self.rest.stats()["return_status"])

    def _inside(self, q: np.ndarray, t: float, active: set[int]) -> bool:
        for i in self.bands:
            if i in active:
                r = self.prob.rows[i]
                d = float(self.prob.quantity(i)(q, t))
                if not r.lower2 < d < r.upper2:  # type: ignore[operator]
                    return False
        return True

    def solve_range(self, start: np.ndarray, t: float, target: int, others: set[int],
                    sign: float) -> tuple[float, np.ndarray, bool]:
        """``sign * min(sign * u_target)`` over the rest set of ``others``; returns the value, the point
        and whether the rest constraints hold there (scaled residual <= 1e-6 of the length scale)."""
        k = self.k
        cobj = [sign if i == target else 0.0 for i in range(k)]
        lbg = [0.0 if (i in others and not self.prob.rows[i].is_raw) else -INF for i in range(k)]
        ubg = [0.0 if (i in others and not self.prob.rows[i].is_raw) else INF for i in range(k)]
        bl, bu = self._band_bounds(others)
        sol = self.range(x0=list(start), p=[t, *cobj], lbx=list(self.qbox[0]), ubx=list(self.qbox[1]),
                         lbg=lbg + bl, ubg=ubg + bu)
        q = np.array(sol["x"], dtype=float).ravel()
        res = self.residuals(q, np.zeros(self.n), t, others, False)
        worst = Solution(q, q, res, "").worst
        ok = worst <= 1e-6 * self.prob.length and self._inside(q, t, others)
        return float(self.prob.quantity(target)(q, t)), q, ok

    def _vanish_solver(self, i: int) -> tuple[ca.Function, list[int], list[int]]:
        """A small NLP in the coordinates row ``i`` involves (the others are parameters)."""
        if i not in self._vanish:
            prob = self.prob
            row = prob.rows[i]
            expr = ca.vertcat(row.A.T, row.u if row.u is not None else ca.SX(0))
            used = [j for j in range(self.n) if ca.depends_on(expr, prob.q[j])]
            rest = [j for j in range(self.n) if j not in used]
            x = ca.vertcat(*[prob.q[j] for j in used])
            p = ca.vertcat(prob.t, *[prob.q[j] for j in rest])
            g = row.u if row.kind == "band" else ca.SX(0, 1)
            solver = ca.nlpsol(f"vanish{i}", "ipopt", {"x": x, "p": p, "f": ca.sumsqr(row.A) / row.scale ** 2,
                                                         "g": g}, IPOPT_OPTIONS)
            self._vanish[i] = (solver, used, rest)
        return self._vanish[i]

    def solve_vanish(self, start: np.ndarray, t: float, target: int) -> tuple[float, np.ndarray]:
        """The smallest ``||A_target||^2 / s^2`` inside the row's own domain, and where (the coordinates
        the row does not involve stay at ``start``)."""
        solver, used, rest = self._vanish_solver(target)
        row = self.prob.rows[target]
        q = np.array(start, dtype=float).copy()
        if not used:  # a constant row: its norm is what it is
            A = np.array(self.prob.abc()(q, t)[0], dtype=float)[target]
            return float(np.sum(A ** 2)) / row.scale ** 2, q
        lbg: list[float] = []
        ubg: list[float] = []
        if row.kind == "band":  # strictly inside: the barrier is undefined on the edge
            pad = 1e-9 * (row.upper2 - row.lower2)  # type: ignore[operator]
            lbg, ubg = [row.lower2 + pad], [row.upper2 - pad]  # type: ignore[operator]
        lo, hi = self.qbox
        sol = solver(x0=q[used], p=[t, *q[rest]], lbx=lo[used], ubx=hi[used], lbg=lbg, ubg=ubg)
        q[used] = np.array(sol["x"], dtype=float).ravel()
        val = float(sol["f"])
        return (val if math.isfinite(val) else INF), q

    def on_box(self, q: np.ndarray) -> bool:
        """Whether ``q`` sits on the search box (the optimum is then really unbounded)."""
        lo, hi = self.qbox
        tol = 1e-6 * BOX * self.prob.length
        return bool(np.any(q <= lo + tol) or np.any(q >= hi - tol))
