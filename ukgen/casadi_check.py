"""An independent CasADi lowering of a model, and its numeric agreement with the SymPy derivation.

CasADi builds ``e = F(u)`` straight from the neutral expression tree, takes
``A = de/dq`` and ``c = -(de/dt + g (e - e*))`` by automatic differentiation and
``b = -(dA/dt) q' + dc/dt`` the same way, so nothing is shared with
:mod:`ukgen.derivation` but the parse.
"""
from __future__ import annotations

import random
from dataclasses import dataclass
from fractions import Fraction

import casadi as ca
import numpy as np
import sympy as sp

from .derivation import Derivation
from .expr import Backend, lower
from .model import Model
from .spec import TIME

_CA_FUNCS = {
    "sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "asin": ca.asin, "acos": ca.acos, "atan": ca.atan,
    "atan2": ca.atan2, "sinh": ca.sinh, "cosh": ca.cosh, "tanh": ca.tanh, "exp": ca.exp, "log": ca.log,
    "sqrt": ca.sqrt, "abs": ca.fabs, "sign": ca.sign, "min": ca.fmin, "max": ca.fmax,
}


class CasadiBackend(Backend):
    functions = _CA_FUNCS

    def __init__(self, symbols: dict[str, ca.SX]) -> None:
        self.symbols = symbols

    def number(self, value: Fraction) -> float:
        return float(value)

    def symbol(self, name: str) -> ca.SX:
        if name == "pi":
            return ca.pi
        return self.symbols[name]


@dataclass
class CasadiModel:
    """SX symbols and the CasADi forms of A, b, c."""

    t: ca.SX
    q: ca.SX
    qd: ca.SX
    p: ca.SX
    symbols: dict[str, ca.SX]
    A: ca.SX
    b: ca.SX
    c: ca.SX

    def function(self) -> ca.Function:
        return ca.Function("abc", [self.t, self.q, self.qd, self.p], [self.A, self.b, self.c])


def casadi_model(model: Model) -> CasadiModel:
    """Lower the model to CasADi SX and differentiate it there."""
    n = model.n
    t = ca.SX.sym(TIME)
    q = ca.SX.sym("q", n)
    qd = ca.SX.sym("qd", n)
    pnames = list(model.parameters)
    p = ca.SX.sym("p", len(pnames))
    table: dict[str, ca.SX] = {TIME: t}
    table.update({name: q[i] for i, name in enumerate(model.coordinates)})
    table.update({name: qd[i] for i, name in enumerate(model.velocities)})
    table.update({name: p[i] for i, name in enumerate(pnames)})
    be = CasadiBackend(table)
    rows, cs = [], []
    for cm in model.constraints:
        if cm.is_raw:
            rows.append(ca.horzcat(*[ca.SX(lower(a, be)) for a in cm.A_row]))  # type: ignore[union-attr]
            cs.append(ca.SX(lower(cm.c, be)))  # type: ignore[arg-type]
            continue
        u = lower(cm.u, be)  # type: ignore[arg-type]
        e = ca.SX(lower(cm.F, CasadiBackend({**table, "__u": u})))  # type: ignore[arg-type]
        gain = ca.SX(lower(cm.gain, be))
        target = ca.SX(lower(cm.target, be))
        rows.append(ca.jacobian(e, q))
        cs.append(-(ca.jacobian(e, t) + gain * (e - target)))
    A = ca.vertcat(*rows)
    c = ca.vertcat(*cs)
    Aqd = ca.mtimes(A, qd)  # A does not depend on q', so q' acts as a constant here
    b = -(ca.mtimes(ca.jacobian(Aqd, q), qd) + ca.jacobian(Aqd, t)) + ca.mtimes(ca.jacobian(c, q), qd) + ca.jacobian(c, t)
    return CasadiModel(t, q, qd, p, table, A, b, c)


def valid_states(d: Derivation, count: int, seed: int = 0) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Random states ``(t, q, qd)`` where every constraint row is defined (domains > 0).

    States are drawn around the spec's initial state at several spreads, so
    bands and other restricted domains are hit often enough.
    """
    rng = random.Random(seed)
    m = d.model
    sim = m.spec.simulation
    q0 = np.array(sim.q0 if sim.q0 is not None else [0.0] * m.n)
    pvals = {d.params[k]: v for k, v in m.parameters.items()}
    dom = sp.lambdify([d.t, d.q], [g.subs(pvals) for _, g in d.domains] or [sp.S.One], "math")
    out: list[tuple[float, np.ndarray, np.ndarray]] = []
    tries = 0
    while len(out) < count and tries < 200 * count:
        tries += 1
        spread = (2.0, 0.7, 0.2)[tries % 3]
        q = q0 + np.array([rng.gauss(0, spread) for _ in range(m.n)])
        qd = np.array([rng.uniform(-2, 2) for _ in range(m.n)])
        t = rng.uniform(0, 10)
        try:
            ok = all(float(v) > 1e-6 for v in dom(t, list(q)))
        except (ValueError, ZeroDivisionError, OverflowError):
            ok = False
        if ok:
            out.append((t, q, qd))
    return out


def sympy_abc_function(d: Derivation):
    """A NumPy-evaluating function ``(t, q, qd, p) -> (A, b, c)`` of the SymPy derivation."""
    pnames = list(d.model.parameters)
    f = sp.lambdify([d.t, d.q, d.qd, [d.params[k] for k in pnames]], [d.A, d.b, d.c], "numpy", cse=True)

    def call(t: float, q: np.ndarray, qd: np.ndarray, p: np.ndarray):
        A, b, c = f(t, list(q), list(qd), list(p))
        return np.array(A, dtype=float), np.array(b, dtype=float).ravel(), np.array(c, dtype=float).ravel()

    return call


def relative_error(x: np.ndarray, y: np.ndarray) -> float:
    """Norm-wise relative difference ``max|x - y| / max(max|x|, max|y|)`` (0 when both are 0)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    scale = max(float(np.max(np.abs(x), initial=0.0)), float(np.max(np.abs(y), initial=0.0)))
    diff = float(np.max(np.abs(x - y), initial=0.0))
    return 0.0 if diff == 0.0 else diff / scale


@dataclass
class CheckReport:
    states: int
    max_rel_A: float
    max_rel_b: float
    max_rel_c: float

    @property
    def worst(self) -> float:
        return max(self.max_rel_A, self.max_rel_b, self.max_rel_c)


def check_against_casadi(d: Derivation, count: int = 200, seed: int = 0) -> CheckReport:
    """Evaluate SymPy and CasADi A, b, c at ``count`` random valid states and report the worst errors."""
    cm = casadi_model(d.model).function()
    sy = sympy_abc_function(d)
    p = np.array(list(d.model.parameters.values()), dtype=float)
    errs = [0.0, 0.0, 0.0]
    states = valid_states(d, count, seed)
    for t, q, qd in states:
        A1, b1, c1 = sy(t, q, qd, p)
        A2, b2, c2 = (np.array(x, dtype=float) for x in cm(t, q, qd, p))
        for i, (x, y) in enumerate(((A1, A2), (b1, b2.ravel()), (c1, c2.ravel()))):
            errs[i] = max(errs[i], relative_error(x, y))
    return CheckReport(len(states), *errs)
