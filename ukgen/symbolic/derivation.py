"""Stage 3: symbolic derivation of ``A``, ``b``, ``c`` with SymPy.

``b = -(dA/dt) q' + dc/dt`` where ``d/dt = sum_j q'_j d/dq_j + d/dt|explicit``.
Differentiation only runs over the coordinates an entry really contains, so a
sparse ``A`` stays cheap. No blanket ``simplify``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import sympy as sp

from ukgen.symbolic.canonical import Memo
from ukgen.symbolic.checks import check_derivation
from ukgen.symbolic.allocation_check import check_allocation
from ukgen.core.errors import Location, SpecError
from ukgen.spec.expr import Backend, Expr, lower
from ukgen.symbolic.model import ConstraintModel, Model, build_model
from ukgen.spec.loader import TIME, load_spec

class Abs(sp.Abs):
    """|x| for real x: spec symbols carry no assumptions, so SymPy's own Abs would differentiate
    through re() and im(). Here d|x|/dx = sign(x) (undefined only at 0)."""

    def _eval_derivative(self, x: sp.Symbol) -> sp.Expr:
        return sign(self.args[0]) * sp.diff(self.args[0], x)


class sign(sp.sign):  # noqa: N801 - printed as SymPy's sign
    """sign(x) for real x, derivative 0 almost everywhere (no DiracDelta in b)."""

    def _eval_derivative(self, x: sp.Symbol) -> sp.Expr:
        return sp.S.Zero


def _min(a: sp.Expr, b: sp.Expr) -> sp.Expr:
    return (a + b - Abs(a - b)) / 2


def _max(a: sp.Expr, b: sp.Expr) -> sp.Expr:
    return (a + b + Abs(a - b)) / 2


_SP_FUNCS = {
    "sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "asin": sp.asin, "acos": sp.acos, "atan": sp.atan,
    "atan2": sp.atan2, "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh, "exp": sp.exp, "log": sp.log,
    "sqrt": sp.sqrt, "abs": Abs, "sign": sign, "min": _min, "max": _max,
}


class SympyBackend(Backend):
    """Lowers neutral expressions to SymPy with a fixed symbol table."""

    functions = _SP_FUNCS

    def __init__(self, symbols: dict[str, sp.Basic]) -> None:
        self.symbols = symbols

    def number(self, value: Fraction) -> sp.Basic:
        return sp.Rational(value.numerator, value.denominator)

    def symbol(self, name: str) -> sp.Basic:
        if name == "pi":
            return sp.pi
        return self.symbols[name]


@dataclass
class Derivation:
    """SymPy forms of the model: A (k x n), b, c (k) and the nominal/true dynamics."""

    model: Model
    t: sp.Symbol
    q: list[sp.Symbol]
    qd: list[sp.Symbol]
    params: dict[str, sp.Symbol]
    A: sp.Matrix
    b: sp.Matrix
    c: sp.Matrix
    M: sp.Matrix
    C: sp.Matrix
    G: sp.Matrix
    f: sp.Matrix
    dM: sp.Matrix
    dC: sp.Matrix
    dG: sp.Matrix
    df: sp.Matrix
    phi_hat: sp.Matrix
    #: (row, expression that must stay > 0) for constraints with a restricted domain
    domains: list[tuple[int, sp.Expr]] = field(default_factory=list)
    #: ``uncertainty.random``'s variables (spec order): free Symbols of dM, dC, dG, df only
    random: dict[str, sp.Symbol] = field(default_factory=dict)
    #: ``actuators``: the input matrix B (n x m) and the limits (m constants), None without them;
    #: the first ``model.n_natural`` rows of A, b, c are the plant (natural) constraints
    B: sp.Matrix | None = None
    limits: list[sp.Expr] | None = None
    #: the non-zero entries of each row of A, ``{column: entry}`` in column order (see A_rows)
    _a_rows: list[dict[int, sp.Expr]] | None = field(default=None, repr=False, compare=False)

    def A_rows(self) -> list[dict[int, sp.Expr]]:  # noqa: N802 - A as in the paper
        """The non-zero entries of each row of ``A`` (``{column: entry}``, columns ascending): a
        formation's A is k x n with a few entries per row, and indexing a SymPy matrix entry by
        entry costs ~25 us, so every k x n scan was quadratic in the formation's size."""
        if self._a_rows is None:
            rows: list[dict[int, sp.Expr]] = [{} for _ in range(self.A.rows)]
            for (i, j), e in sorted(self.A.todok().items()):
                if e != 0:
                    rows[i][j] = e
            self._a_rows = rows
        return self._a_rows

    @property
    def symbols(self) -> dict[str, sp.Symbol]:
        out = {TIME: self.t}
        out.update(zip(self.model.coordinates, self.q))
        out.update(zip(self.model.velocities, self.qd))
        out.update(self.params)
        return out

    def lower(self, e: Expr) -> sp.Expr:
        return lower(e, SympyBackend(self.symbols))  # type: ignore[return-value]


def derive(model: Model) -> Derivation:
    """Build the SymPy derivation of a model and check that no constraint row is identically zero."""
    t = sp.Symbol(TIME)
    q = [sp.Symbol(c) for c in model.coordinates]
    qd = [sp.Symbol(v) for v in model.velocities]
    params = {p: sp.Symbol(p) for p in model.parameters}
    random = {r: sp.Symbol(r) for r in model.spec.random}
    table: dict[str, sp.Basic] = {TIME: t, **dict(zip(model.coordinates, q)), **dict(zip(model.velocities, qd)), **params,
                                  **random}
    be = SympyBackend(table)

    lowered: dict[int, sp.Basic] = {}  # by id: an n x n plant matrix is mostly the one ZERO object

    def low(e: Expr) -> sp.Basic:
        got = lowered.get(id(e))
        if got is None:
            got = lowered[id(e)] = lower(e, be)  # type: ignore[assignment]
        return got

    def mat(rows: list[list[Expr]]) -> sp.Matrix:
        return sp.Matrix([[low(e) for e in r] for r in rows])

    def vec(items: list[Expr]) -> sp.Matrix:
        return sp.Matrix([lower(e, be) for e in items])

    memo = Memo()
    rows_A: list[list[sp.Expr]] = []
    rows_c: list[sp.Expr] = []
    rows_b: list[sp.Expr] = []
    domains: list[tuple[int, sp.Expr]] = []
    for i, cm in enumerate(model.constraints):
        try:
            a_row, c_i, b_i = _row(cm, be, q, qd, t, memo)
            if b_i is None:  # raw row: b = -(dA/dt) q' + dc/dt
                b_i = -sp.Add(*[_ddt(a, q, qd, t) * v for a, v in zip(a_row, qd) if a != 0]) + _ddt(c_i, q, qd, t)
        except RecursionError:
            raise SpecError(f"constraint {cm.name!r} is nested too deeply for SymPy's derivation (see 'Limits' "
                            "in the README)", cm.source.loc, cm.source.path) from None
        rows_A.append(a_row)
        rows_c.append(c_i)
        rows_b.append(b_i)
        if cm.domain is not None:
            domains.append((i, lower(cm.domain, be)))  # type: ignore[arg-type]
    A = sp.Matrix(rows_A)
    c = sp.Matrix(rows_c)
    b = sp.Matrix(rows_b)
    d = Derivation(
        model=model, t=t, q=q, qd=qd, params=params, A=A, b=b, c=c,
        M=mat(model.M), C=mat(model.C), G=vec(model.G), f=vec(model.f),
        dM=mat(model.dM), dC=mat(model.dC), dG=vec(model.dG), df=vec(model.df),
        phi_hat=vec([f.expr for f in model.spec.controller.phi_hat]), domains=domains, random=random,
    )
    d._a_rows = [{j: e for j, e in enumerate(r) if e != 0} for r in rows_A]
    if model.B is not None:
        d.B = mat(model.B)
        d.limits = [lower(e, be) for e in model.limits] if model.limits is not None else None  # type: ignore[misc]
    try:
        check_derivation(d)
        check_allocation(d)
    except RecursionError:
        raise SpecError("an expression is nested too deeply for SymPy (see 'Limits' in the README)",
                        Location(model.spec.file, 1, 1)) from None
    return d


def _row(cm: ConstraintModel, be: SympyBackend, q: list[sp.Symbol], qd: list[sp.Symbol],
         t: sp.Symbol, memo: Memo | None = None) -> tuple[list[sp.Expr], sp.Expr, sp.Expr | None]:
    """One row of A, its c and (for error-function rows) its b in compact chain-rule form.

    With ``e = F(u)``, ``beta = F'(u) u' + g (F(u) - e*)``, differentiating ``A q' = c``
    once more gives ``b = -F''(u) u'^2 - F'(u) (u''|_{q''=0} + g u')``.
    """
    if cm.is_raw:
        return [lower(a, be) for a in cm.A_row], lower(cm.c, be), None  # type: ignore[union-attr,arg-type,misc]
    u = lower(cm.u, be)  # type: ignore[arg-type]
    inner = SympyBackend({**be.symbols, "__u": _U})
    dF_U = lower(cm.dF, inner)  # type: ignore[arg-type]
    F_U = lower(cm.F, inner)  # type: ignore[arg-type]
    gain = lower(cm.gain, be)
    target = lower(cm.target, be)
    inputs = (u, dF_U, F_U, gain, target)
    fs = u.free_symbols  # type: ignore[union-attr]
    used = [j for j, qj in enumerate(q) if qj in fs]
    if memo is None:
        out = _row_of(inputs, [q[j] for j in used], [qd[j] for j in used], t)
    else:  # once per form: a formation repeats each constraint with other coordinates in it
        def key(fwd: dict) -> tuple:
            return tuple((fwd[q[j]], fwd[qd[j]]) for j in used), fwd[t]

        out = memo(lambda xs, fwd: _row_of(xs, [fwd[q[j]] for j in used], [fwd[qd[j]] for j in used], fwd[t]),
                   inputs, [t, *(q[j] for j in used), *(qd[j] for j in used)], key)
    row = [sp.S.Zero] * len(q)
    for j, e in zip(used, out):
        row[j] = e
    return row, out[-2], out[-1]


#: the inner variable of a constraint's F(u), the same in every row (so equal forms memoise)
_U = sp.Dummy("u")


def _row_of(inputs: tuple[sp.Expr, ...], q: list[sp.Symbol], qd: list[sp.Symbol], t: sp.Symbol) -> tuple[sp.Expr, ...]:
    """The entries of the row on the coordinates ``q`` (those u depends on), c and b (see _row)."""
    u, dF_U, F_U, gain, target = inputs
    ddF_U = sp.diff(dF_U, _U)
    F = F_U.xreplace({_U: u})
    dF = dF_U.xreplace({_U: u})
    ddF = ddF_U.xreplace({_U: u})
    fs = u.free_symbols
    grad = [sp.diff(u, qj) if qj in fs else sp.S.Zero for qj in q]
    u_t = sp.diff(u, t) if t in fs else sp.S.Zero
    row = [dF * g if g != 0 else sp.S.Zero for g in grad]
    c = -(dF * u_t + gain * (F - target))
    udot = sp.Add(*[g * v for g, v in zip(grad, qd) if g != 0], u_t)
    # d/dt(udot) with q'' = 0
    u2 = sp.Add(*[_ddt(g, q, qd, t) * v for g, v in zip(grad, qd) if g != 0], _ddt(u_t, q, qd, t))
    b = -ddF * udot**2 - dF * (u2 + gain * udot)
    return (*row, c, b)


def _ddt(e: sp.Expr, q: list[sp.Symbol], qd: list[sp.Symbol], t: sp.Symbol) -> sp.Expr:
    """Total time derivative of an expression in (q, t) along q'."""
    fs = e.free_symbols
    terms = [sp.diff(e, qj) * vj for qj, vj in zip(q, qd) if qj in fs]
    return sp.Add(*terms, sp.diff(e, t) if t in fs else sp.S.Zero)


def derive_file(path: "str | Path") -> Derivation:
    """Load, model and derive a spec file in one call."""
    return derive(build_model(load_spec(path)))


# ---------------------------------------------------------------------------
# Output formats of `ukgen derive`
# ---------------------------------------------------------------------------
def to_json_dict(d: Derivation) -> dict:
    """The stable JSON interface: every expression is a ``sympy.parse_expr``-readable string."""
    m = d.model
    return {
        "name": m.name,
        "coordinates": list(m.coordinates),
        "velocities": list(m.velocities),
        "time": TIME,
        "parameters": dict(m.parameters),
        "constraints": [c.name for c in m.constraints],
        "A": [[sp.sstr(d.A[i, j]) for j in range(m.n)] for i in range(m.k)],
        "b": [sp.sstr(d.b[i]) for i in range(m.k)],
        "c": [sp.sstr(d.c[i]) for i in range(m.k)],
    }


def to_json(d: Derivation) -> str:
    return json.dumps(to_json_dict(d), indent=2) + "\n"


def to_text(d: Derivation) -> str:
    m = d.model
    lines = [f"# {m.name}: {m.k} constraint(s) on {m.n} coordinate(s)",
             f"q = [{', '.join(m.coordinates)}]", ""]
    for i, cm in enumerate(m.constraints):
        lines.append(f"[{i}] {cm.name} ({cm.kind})")
        for j in range(m.n):
            if d.A[i, j] != 0:
                lines.append(f"  A[{i},{m.coordinates[j]}] = {sp.sstr(d.A[i, j])}")
        lines.append(f"  c[{i}] = {sp.sstr(d.c[i])}")
        lines.append(f"  b[{i}] = {sp.sstr(d.b[i])}")
    return "\n".join(lines) + "\n"


def to_latex(d: Derivation) -> str:
    m = d.model
    out = [f"% {m.name}", r"\begin{align}"]
    for i, cm in enumerate(m.constraints):
        out.append(rf"  A_{{{i}}} &= {sp.latex(d.A.row(i))} \\  % {cm.name}")
        out.append(rf"  c_{{{i}}} &= {sp.latex(d.c[i])} \\")
        out.append(rf"  b_{{{i}}} &= {sp.latex(d.b[i])} \\")
    out.append(r"\end{align}")
    return "\n".join(out) + "\n"
