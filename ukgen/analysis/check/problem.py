"""The constraint rows of a model as CasADi functions, for ``ukgen check`` (:mod:`ukgen.analysis.check.run`).

Everything is lowered from the neutral expression tree (:mod:`ukgen.spec.expr`), never from strings,
at the nominal parameter values. For every row ``i`` it provides

* ``u_i(q, t)``: the row's inner quantity (a band's ``d``, a servo's ``h``, an arrival's
  ``|p - target|^2 - radius^2``), and ``e_i = F(u_i)`` (the error function, identity or barrier);
* the rest value ``e*_i``: the band's ``target`` (0 for servo/arrival) when the gain is positive,
  ``e_i(q0, 0)`` when it is 0 (the row then only holds ``e`` constant);
* a smooth rest residual ``r_i(q, t)`` that is zero exactly on the rest set: ``e_i - e*_i``, and for a
  band ``W(d) / exp(e*) - 1`` with ``W = (upper^2 - d)(d - lower^2)`` (equal to ``e - e*`` to first
  order, but defined everywhere, so IPOPT never meets a log of a negative number);
* the row ``A_i(q, t)`` and ``c_i(q, t)`` of ``A q' = c``;
* a scale ``s_i``: the median of ``||A_i||`` over seeded states around ``q0`` (the row's typical
  gradient), so that ``r_i / s_i`` is a first-order distance in the units of ``q``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ukgen.spec.expr import lower
from ukgen.spec.loader import TIME
from ukgen.symbolic.casadi_lower import CasadiBackend
from ukgen.symbolic.model import Model


@dataclass
class Row:
    """One constraint row, lowered to CasADi SX in ``q`` (n) and ``t``."""

    name: str
    kind: str
    A: ca.SX  # 1 x n
    c: ca.SX  # scalar
    u: ca.SX | None = None  # inner quantity (None for raw velocity rows)
    e: ca.SX | None = None
    residual: ca.SX | None = None
    gain: float = 0.0
    target: float = 0.0
    rest: float = 0.0  # e*
    lower2: float | None = None  # band: lower^2, upper^2 (the domain of d)
    upper2: float | None = None
    radius: float | None = None  # arrival
    time_dependent: bool = False
    scale: float = 1.0

    @property
    def is_raw(self) -> bool:
        return self.e is None


@dataclass
class Problem:
    """All rows of a model, their symbols and the initial state."""

    model: Model
    q: ca.SX
    qd: ca.SX
    t: ca.SX
    rows: list[Row]
    q0: np.ndarray
    qd0: np.ndarray
    t_final: float
    length: float  # the configuration's length scale max(1, max|q0|)
    funcs: dict[str, ca.Function] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.q.numel())

    @property
    def names(self) -> list[str]:
        return [r.name for r in self.rows]

    def A(self) -> ca.SX:
        return ca.vertcat(*[r.A for r in self.rows])

    def c(self) -> ca.SX:
        return ca.vertcat(*[r.c for r in self.rows])

    def abc(self) -> ca.Function:
        """``(q, t) -> (A, c)`` of all rows."""
        if "abc" not in self.funcs:
            self.funcs["abc"] = ca.Function("abc", [self.q, self.t], [self.A(), self.c()])
        return self.funcs["abc"]

    def quantity(self, i: int) -> ca.Function:
        """``(q, t) -> u_i``."""
        key = f"u{i}"
        if key not in self.funcs:
            self.funcs[key] = ca.Function(key, [self.q, self.t], [self.rows[i].u])
        return self.funcs[key]


def _value(expr, table: dict) -> float:
    out = lower(expr, CasadiBackend(table))
    return float(ca.evalf(ca.SX(out)))


def build_problem(model: Model, seed: int = 0) -> Problem:
    """Lower every constraint row of ``model`` (parameters at their nominal values)."""
    spec = model.spec
    n = model.n
    q = ca.SX.sym("q", n)
    qd = ca.SX.sym("qd", n)
    t = ca.SX.sym(TIME)
    table: dict[str, object] = {TIME: t}
    table.update({name: q[i] for i, name in enumerate(model.coordinates)})
    table.update({name: float(v) for name, v in model.parameters.items()})
    consts = {name: float(v) for name, v in model.parameters.items()}
    be = CasadiBackend(table)  # type: ignore[arg-type]
    sim = spec.simulation
    q0 = np.array(sim.q0 if sim.q0 is not None else [0.0] * n, dtype=float)
    qd0 = np.array(sim.qd0 if sim.qd0 is not None else [0.0] * n, dtype=float)
    rows: list[Row] = []
    for cm in model.constraints:
        if cm.is_raw:
            A = ca.horzcat(*[ca.SX(lower(a, be)) for a in cm.A_row])  # type: ignore[union-attr]
            c = ca.SX(lower(cm.c, be))  # type: ignore[arg-type]
            row = Row(cm.name, cm.kind, A, c)
        else:
            u = ca.SX(lower(cm.u, be))  # type: ignore[arg-type]
            e = ca.SX(lower(cm.F, CasadiBackend({**table, "__u": u})))  # type: ignore[arg-type, dict-item]
            gain = _value(cm.gain, consts)  # type: ignore[arg-type]
            target = _value(cm.target, consts)  # type: ignore[arg-type]
            A = ca.jacobian(e, q)
            c = -(ca.jacobian(e, t) + gain * (e - target))
            row = Row(cm.name, cm.kind, A, c, u=u, e=e, gain=gain, target=target)
            fields = cm.source.fields
            if cm.kind == "band":
                lo = _value(fields["lower"].expr, consts)  # type: ignore[union-attr]
                hi = _value(fields["upper"].expr, consts)  # type: ignore[union-attr]
                row.lower2, row.upper2 = lo * lo, hi * hi
            if cm.kind == "arrival":
                row.radius = _value(fields["radius"].expr, consts)  # type: ignore[union-attr]
            e0 = float(ca.Function("e0", [q, t], [e])(q0, 0.0))
            row.rest = target if gain > 0 else e0
            if cm.kind == "band":
                W = (row.upper2 - u) * (u - row.lower2)  # type: ignore[operator]
                row.residual = W / math.exp(row.rest) - 1
            else:
                row.residual = e - row.rest
        row.time_dependent = bool(ca.depends_on(ca.vertcat(row.A.T, row.c), t)) or (
            row.residual is not None and bool(ca.depends_on(row.residual, t)))
        rows.append(row)
    length = max(1.0, float(np.max(np.abs(q0)))) if n else 1.0
    prob = Problem(model, q, qd, t, rows, q0, qd0, float(sim.t_final), length)
    _set_scales(prob, seed)
    return prob


def _set_scales(prob: Problem, seed: int) -> None:
    """``s_i`` = median of ``||A_i||`` at ``q0`` and 63 seeded states around it inside the bands."""
    rng = np.random.default_rng(seed)
    f = prob.abc()
    bands = [(i, r) for i, r in enumerate(prob.rows) if r.kind == "band"]
    ufun = {i: prob.quantity(i) for i, _ in bands}
    norms: list[np.ndarray] = []
    tries = 0
    while len(norms) < 64 and tries < 2000:
        spread = (0.0, 0.1, 0.3, 1.0)[min(tries, 3) if tries < 4 else tries % 4] * prob.length
        q = prob.q0 + (spread * rng.standard_normal(prob.n) if tries else 0.0)
        tt = float(rng.uniform(0.0, prob.t_final)) if tries else 0.0
        tries += 1
        ok = all(r.lower2 < float(ufun[i](q, tt)) < r.upper2 for i, r in bands)  # type: ignore[operator]
        if not ok:
            continue
        A = np.array(f(q, tt)[0], dtype=float).reshape(len(prob.rows), prob.n)
        if np.all(np.isfinite(A)):
            norms.append(np.linalg.norm(A, axis=1))
    med = np.median(np.array(norms), axis=0) if norms else np.ones(len(prob.rows))
    for r, s in zip(prob.rows, med):
        r.scale = float(s) if s > 0 and math.isfinite(s) else 1.0
