"""``ukgen check``: will this constraint set work? Feasibility, rank and domain analysis before any code runs.

For a spec, in this order (:func:`check_system`):

1. **Initial state**: every band's ``d(q0)`` inside its domain, ``||beta(0)||``, ``cond(A A^T)`` at
   ``q0`` and rows that are zero there.
2. **Steady state**: a configuration ``q`` where every error-function row sits at its rest value
   (``e*``: a positive gain drives ``e`` to its target, 0 for servo/arrival; gain 0 only holds
   ``e(q0)``), inside every band, found by IPOPT (least squares of the scaled rest residuals) from
   ``q0`` and seeded random starts, at ``t_samples`` times over ``[0, t_final]`` when a row depends
   on ``t``. With raw velocity rows the velocity system ``A q' = c`` must also have a solution at that
   configuration (first tried with ``q' = 0``, then ``q'`` free: the rank test).
3. **Conflicts**: without a consistent configuration, a minimal conflicting subset (deletion filter:
   a member is dropped for good when the rest stays infeasible), and a reason read off the rows (the
   range of one member's quantity over the rest set of the others) or the residual per row.
4. **Rank along the way**: rows whose gradient vanishes inside their domain (IPOPT minimises
   ``||A_i||^2``), with the locus, and ``sigma_min`` of the row-normalised ``A`` at the consistent
   configurations found.
5. **Summary**: ``ok``, ``warnings: N`` or ``infeasible``.

A residual is "zero" when every scaled residual ``|r_i| / s_i`` (a first-order distance in the
units of ``q``) is at most ``FEAS_TOL`` times the length scale ``max(1, max|q0|)``.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from ukgen.analysis.check.findings import initial_findings, vanishing_findings, velocity_findings
from ukgen.analysis.check.problem import Problem, Row, build_problem
from ukgen.analysis.check.solve import Solution, Solvers
from ukgen.analysis.check.types import (FEAS_TOL, SIGMA_WARN, VANISH_TOL, CheckReport, Finding, _g,
                                        _names, digits_apart)
from ukgen.spec.loader import Spec, load_spec, parse_spec
from ukgen.symbolic.model import Model, build_model

__all__ = ["CheckReport", "Checker", "Finding", "check_file", "check_system"]


class Checker:
    """One spec's analysis; the solvers are built once and serve every subset and time."""

    def __init__(self, prob: Problem, starts: int = 20, t_samples: int = 21, seed: int = 0) -> None:
        self.prob = prob
        self.sol = Solvers(prob)
        self.seed = seed
        rng = np.random.default_rng(seed)
        spreads = (0.3, 1.0, 3.0)
        self.starts = [prob.q0.copy()] + [prob.q0 + spreads[j % 3] * prob.length * rng.standard_normal(prob.n)
                                          for j in range(starts)]
        self.tol = FEAS_TOL * prob.length
        dependent = any(r.time_dependent for r in prob.rows)
        self.times = ([float(x) for x in np.linspace(0.0, prob.t_final, t_samples)] if dependent and t_samples > 1
                      else [0.0])
        self.k = len(prob.rows)

    # -- steady state ---------------------------------------------------------
    def find(self, active: set[int], t: float, first: list[np.ndarray] = ()) -> tuple[bool, Solution]:
        """A consistent configuration of ``active`` at ``t`` (from ``first``, then the seeded starts),
        or the least residual found."""
        velocity = any(self.prob.rows[i].is_raw for i in active)
        best: Solution | None = None
        for start in list(first) + self.starts:
            s = self.sol.solve_rest(start, t, active, velocity)
            if s.worst <= self.tol:
                return True, s
            if best is None or s.norm < best.norm:
                best = s
        assert best is not None
        return False, best

    def _times_for(self, active: set[int]) -> list[float]:
        return self.times if any(self.prob.rows[i].time_dependent for i in active) else [self.times[0]]

    def infeasible(self, active: set[int], t_first: float | None = None) -> tuple[bool, float]:
        """Whether ``active`` has no consistent configuration at some time (tried first at ``t_first``)."""
        times = self._times_for(active)
        if t_first is not None and len(times) > 1:
            times = [t_first] + [t for t in times if t != t_first]
        elif t_first is not None:
            times = [t_first]
        prev: list[np.ndarray] = []
        for t in times:
            ok, s = self.find(active, t, prev)
            if not ok:
                return True, t
            prev = [s.q]
        return False, times[0]

    def deletion_filter(self, t_worst: float) -> list[int]:
        """A minimal infeasible subset: each member is dropped for good when the rest stays infeasible."""
        conflict = list(range(self.k))
        for i in range(self.k):
            trial = [j for j in conflict if j != i]
            if not trial:
                continue
            bad, t = self.infeasible(set(trial), t_worst)
            if bad:
                conflict = trial
                t_worst = t
        return conflict

    # -- reasons ----------------------------------------------------------------
    def _rest_display(self, row: Row) -> tuple[str, list[float]]:
        """The row's natural quantity and its value(s) on the rest set."""
        if row.kind == "band":
            lo2, hi2 = row.lower2, row.upper2
            mid = (lo2 + hi2) / 2  # type: ignore[operator]
            disc = mid * mid - lo2 * hi2 - math.exp(row.rest)  # type: ignore[operator]
            roots = sorted({mid - math.sqrt(max(disc, 0.0)), mid + math.sqrt(max(disc, 0.0))})
            return "d", roots
        if row.kind == "arrival":
            return "|p - target|", [math.sqrt(max(row.rest + row.radius ** 2, 0.0))]  # type: ignore[operator]
        return "h", [row.rest]

    def _display(self, row: Row, u: float) -> float:
        if row.kind == "arrival":
            return math.sqrt(max(u + row.radius ** 2, 0.0))  # type: ignore[operator]
        return u

    def reason(self, conflict: list[int], t: float) -> tuple[str | None, list[Finding]]:
        """Why the conflict has no consistent configuration, read off the rows when possible."""
        rows = self.prob.rows
        findings: list[Finding] = []
        raw = [i for i in conflict if rows[i].is_raw]
        when = f" at t = {_g(t)}" if len(self._times_for(set(conflict))) > 1 else ""
        if raw:
            others = [i for i in conflict if not rows[i].is_raw]
            q = self.find(set(others), t)[1].q if others else self.prob.q0
            A, c = self.prob.abc()(q, t)
            A = np.array(A, dtype=float).reshape(self.k, self.prob.n)[conflict]
            c = np.array(c, dtype=float).ravel()[conflict]
            tol = 1e-9 * max(1.0, float(np.abs(A).max()))
            r1 = int(np.linalg.matrix_rank(A, tol=tol))
            r2 = int(np.linalg.matrix_rank(np.column_stack([A, c]), tol=tol))
            names = [rows[i].name for i in raw]
            base = (f"the rest configuration of {_names([rows[i].name for i in others])}" if others
                    else "any configuration")
            msg = (f"{_names(names)}: A q' = c has no solution q' at {base}{when} (rank A = {r1} < "
                   f"rank [A | c] = {r2} at q = [{', '.join(_g(x) for x in q)}])")
            return msg, findings
        order = sorted(conflict, key=lambda i: (rows[i].kind != "band", rows[i].gain > 0, i))
        for x in order:
            others = set(conflict) - {x}
            row = rows[x]
            qname, rest = self._rest_display(row)
            starts: list[np.ndarray] = []
            if others:
                ok, s = self.find(others, t)
                if not ok:
                    continue
                starts.append(s.q)
                for st in self.starts[1:4]:
                    s2 = self.sol.solve_rest(st, t, others, False)
                    if s2.worst <= self.tol:
                        starts.append(s2.q)
            else:
                starts = self.starts[:4]
            lo, hi = math.inf, -math.inf
            lo_open = hi_open = False
            for st in starts:
                for sign in (1.0, -1.0):
                    val, q, ok = self.sol.solve_range(st, t, x, others, sign)
                    if not ok:
                        continue
                    v = self._display(row, val)
                    if sign > 0 and v < lo:
                        lo, lo_open = v, self.sol.on_box(q)
                    if sign < 0 and v > hi:
                        hi, hi_open = v, self.sol.on_box(q)
            if not (lo <= hi):
                continue
            span = max(1.0, abs(lo), abs(hi))
            if any(lo - 1e-6 * span <= v <= hi + 1e-6 * span for v in rest):
                continue  # this member's rest value is reachable: the conflict is not in its quantity alone
            p = digits_apart(rest, [lo, hi])
            gain = "gain 0" if row.gain <= 0 else f"gain {_g(row.gain)}" + (
                f", target {_g(row.target)}" if row.kind == "band" else "")
            held = f"{qname} = {_g(rest[0], p)} ({gain})"
            if len(rest) > 1:  # a band: the barrier takes each value on both sides of its centre
                mid = (row.lower2 + row.upper2) / 2  # type: ignore[operator]
                u0 = float(self.prob.quantity(x)(self.prob.q0, 0.0))
                same = min(rest, key=lambda v: abs(v - u0))
                mirror = rest[1] if same == rest[0] else rest[0]
                held = f"{qname} = {_g(same, p)} ({gain}; also {qname} = {_g(mirror, p)}, its mirror across the " \
                       f"band's centre {_g(mid)})"
            lo_t = "-inf" if lo_open else _g(lo, p)
            hi_t = "inf" if hi_open else _g(hi, p)
            own = qname if row.kind == "band" else f"{qname} of {row.name}"
            allowed = f"{own} = {lo_t}" if lo_t == hi_t else f"{own} in [{lo_t}, {hi_t}]"
            if not others:
                return f"{row.name} holds {held} but {qname} only takes values in [{lo_t}, {hi_t}]{when}", findings
            onames = [rows[i].name for i in sorted(others)]
            verb = "allows" if len(onames) == 1 else "allow"
            return f"{row.name} holds {held} but {_names(onames)} {verb} only {allowed}{when}", \
                findings
        return None, findings

    # -- rank -------------------------------------------------------------------
    def sigma_min(self, q: np.ndarray, t: float) -> float:
        A, _ = self.prob.abc()(q, t)
        A = np.array(A, dtype=float).reshape(self.k, self.prob.n)
        norms = np.linalg.norm(A, axis=1)
        if np.any(norms == 0) or not np.all(np.isfinite(A)):
            return 0.0
        return float(np.linalg.svd(A / norms[:, None], compute_uv=False)[-1])

    def best_sigma(self, t: float, first: Solution, extra: int = 3) -> float:
        """The largest sigma_min over ``first`` and the consistent configurations from ``extra`` more starts."""
        everything = set(range(self.k))
        velocity = any(r.is_raw for r in self.prob.rows)
        best = self.sigma_min(first.q, t)
        for st in self.starts[1:1 + extra]:
            s = self.sol.solve_rest(st, t, everything, velocity)
            if s.worst <= self.tol:
                best = max(best, self.sigma_min(s.q, t))
        return best

    def vanishing(self, extra: list[np.ndarray]) -> list[tuple[int, float, np.ndarray]]:
        """Rows whose gradient vanishes inside their domain: (row, u there, q there), nearest q0 first."""
        out = []
        t = self.times[0]
        starts = [self.prob.q0] + list(extra) + self.starts[1:6]
        for i, row in enumerate(self.prob.rows):
            if row.is_raw:
                continue
            for st in starts:  # the first hit: from q0 first, so usually the nearest one
                val, q = self.sol.solve_vanish(st, t, i)
                if val <= VANISH_TOL ** 2 and not self.sol.on_box(q):
                    out.append((i, float(self.prob.quantity(i)(q, t)), q))
                    break
        return out


def check_system(system: Any, t_samples: int = 21, starts: int = 20, seed: int = 0,
                 fast: bool = False, validate: bool = True) -> CheckReport:
    """Check one spec (a :class:`ukgen.System`, a loaded :class:`Spec` or a built :class:`Model`);
    ``fast``: initial state and steady state only (the conflict set and its reason included, no rank
    analysis). ``validate``: first the derivation's load-time checks (SymPy; SpecError where
    ``ukgen derive`` would refuse the spec); the analysis itself needs no SymPy."""
    if isinstance(system, Model):
        model = system
    elif isinstance(system, Spec):
        model = build_model(system)
    else:
        model = system.model()
    if validate:  # the load-time checks of every other command (M positive definite at q0, rows finite
        # there, constants in range): a spec they refuse is a spec error here too (exit 2), not a finding
        from ukgen.symbolic.derivation import derive

        if isinstance(system, (Model, Spec)):
            derive(model)
        else:
            system.derive()
    prob = build_problem(model, seed)
    ck = Checker(prob, starts, t_samples, seed)
    rows = prob.rows
    names = prob.names
    findings: list[Finding] = []
    initial = initial_findings(ck, findings)
    rest_values: dict[str, float | None] = {r.name: (None if r.is_raw else r.rest) for r in rows}

    everything = set(range(len(rows)))
    per_time: list[tuple[float, bool, Solution]] = []
    prev: list[np.ndarray] = []
    for t in ck.times:
        ok, s = ck.find(everything, t, prev)
        per_time.append((t, ok, s))
        if ok:
            prev = [s.q]
    bad = [(t, s) for t, ok, s in per_time if not ok]
    feasible = not bad
    solution = None
    conflicts: list[str] = []
    reason = None
    least = None
    sigma = None
    good = [(t, s) for t, ok, s in per_time if ok]
    if feasible:
        t0, s0 = good[0]
        solution = {"t": t0, "q": [float(x) for x in s0.q], "residual": s0.norm}
        findings.append(Finding("info", None, f"consistent configuration at t = {_g(t0)}: q = "
                                f"[{', '.join(_g(x) for x in s0.q)}], residual {s0.norm:.2g}"
                                + (f" (and at all {len(ck.times)} time samples)" if len(ck.times) > 1 else "")))
        velocity_findings(ck, good, findings)
    else:
        t_w, s_w = max(bad, key=lambda ts: ts[1].norm)
        least = {"t": t_w, "q": [float(x) for x in s_w.q], "residual": s_w.norm,
                 "per_row": {names[i]: float(s_w.residuals[i]) for i in range(len(rows))}}
        idx = ck.deletion_filter(t_w)
        conflicts = [names[i] for i in idx]
        reason, more = ck.reason(idx, t_w)
        findings += more
        if reason is None:
            _, sc = ck.find(set(idx), t_w)
            reason = "least residual " + ", ".join(f"{names[i]} {_g(sc.residuals[i])}" for i in idx)
        times = (f" at {len(bad)} of {len(ck.times)} time samples (t = {_runs(ck.times, [t for t, _ in bad])})"
                 if len(ck.times) > 1 else "")
        findings.append(Finding("error", ", ".join(conflicts),
                                f"infeasible{times}: {{{', '.join(conflicts)}}} \u2014 {reason}; least residual "
                                f"{_g(s_w.norm)} from {len(ck.starts)} starts (scaled, units of q: "
                                + ", ".join(f"{names[i]} {_g(s_w.residuals[i])}" for i in range(len(rows)))
                                + ")"))
    vanishing: list[dict[str, Any]] = []
    sigma_best = None
    if good:
        sig = [(t, ck.sigma_min(s.q, t)) for t, s in good]
        t_s, sigma = min(sig, key=lambda x: x[1])
        sigma_best = ck.best_sigma(t_s, good[[t for t, _ in good].index(t_s)][1])
        level = "warning" if sigma < SIGMA_WARN else "info"
        other = (f"; other consistent configurations at that time reach {_g(sigma_best)}"
                 if sigma_best > 2 * sigma else "; no better-conditioned one found from 3 more starts")
        findings.append(Finding(level, None, f"sigma_min of the row-normalised A at the consistent "
                                f"configuration{'s' if len(good) > 1 else ''} reached from q0: {_g(sigma)}"
                                + (f" (smallest at t = {_g(t_s)})" if len(good) > 1 else "")
                                + (" (below 1e-3: the controller flags ILL_CONDITIONED at rest" + other + ")"
                                   if level == "warning" else "")))
    if not fast:
        vanishing = vanishing_findings(ck, [s.q for _, s in good[:1]], findings)
    order = {"error": 0, "warning": 1, "info": 2}
    findings.sort(key=lambda f: order[f.level])
    return CheckReport(spec=str(model.spec.file), name=model.name, feasible=feasible, initial=initial,
                       rest_values=rest_values, solution=solution, conflicts=conflicts, reason=reason,
                       vanishing_rows=vanishing, sigma_min=sigma, sigma_min_best=sigma_best,
                       findings=findings, times=ck.times,
                       infeasible_times=[t for t, _ in bad], least_residual=least, starts=starts, seed=seed,
                       fast=fast)


def _runs(times: list[float], bad: list[float]) -> str:
    """``0 .. 1.257, 6.283``: the bad samples as runs of consecutive samples."""
    idx = [times.index(t) for t in bad]
    runs: list[list[int]] = []
    for i in idx:
        if runs and i == runs[-1][-1] + 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    return ", ".join(_g(times[r[0]]) if len(r) == 1 else f"{_g(times[r[0]])} .. {_g(times[r[-1]])}" for r in runs)


def check_file(path: str, **options: Any) -> CheckReport:
    """:func:`check_system` of a spec file (a :class:`ukgen.SpecError` names file, line and key)."""
    return check_system(load_spec(path), **options)


def precheck_line(system: Any, drop: Sequence[str] = ()) -> str | None:
    """The fast-path summary line ``ukgen simulate`` prints before its run: the constraints it really
    simulates (without ``drop``); None when none is left. An infeasible set still simulates (people study
    failures), and the line says why it will fail."""
    target = system
    if drop:
        from ukgen.sim.simulation import drop_constraints

        reduced = drop_constraints(system.spec.text, list(drop), system.spec.file)
        if reduced is None:
            return None
        target = parse_spec(reduced, f"{system.spec.file} (without {', '.join(drop)})")
    rep = check_system(target, fast=True, validate=False)  # simulate derives (and validates) itself
    line = f"check: {rep.summary_line()}"
    if not rep.feasible:
        line += " (simulating anyway: no state holds every row at rest, so beta cannot stay at 0)"
    return line
