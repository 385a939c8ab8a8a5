"""An independent CasADi lowering of a model: A, b, c straight from the neutral expression tree.

Used both by ``ukgen derive --check`` (:mod:`ukgen.symbolic.casadi_check`) and by the CasADi
code-generator backend (:mod:`ukgen.codegen.casadi_backend`); nothing is shared with the SymPy
derivation but the parse.
"""
from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import casadi as ca

from ukgen.spec.expr import Backend, lower
from ukgen.spec.loader import TIME
from ukgen.symbolic.model import Model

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
