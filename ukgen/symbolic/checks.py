"""Semantic checks of a derivation, at load time, each reported at the spec line it concerns.

* every number SymPy folded (``10**300 * 10**300``) stays printable as a double literal;
* no row of ``A`` is identically zero (random states, in NumPy floats so that an overflow is
  ``inf`` and not an exception);
* ``M`` is symmetric, finite and positive definite at the spec's own initial state;
* at the initial state every expression the controller evaluates (the constraint fields, the
  rows ``A, b, c``, ``phi_hat``, the plant terms) is finite and inside its domain: otherwise the
  generated code would return a zeroing status at ``t = 0``.
"""
from __future__ import annotations

import random
from fractions import Fraction
from typing import Iterable

import numpy as np
import sympy as sp

from ukgen.core.errors import SpecError
from ukgen.core.limits import MAX_NUMBER
from ukgen.spec.numeric import evaluate
from ukgen.spec.loader import TIME, Field

#: Bits of numerator plus denominator of one exact constant (about 1200 decimal digits).
MAX_CONSTANT_BITS = 4000
_BIG = Fraction(int(MAX_NUMBER))


def check_derivation(d) -> None:  # d: ukgen.symbolic.derivation.Derivation (not imported: no cycle)
    """All load-time checks of a derivation (see the module docstring)."""
    _check_numbers(d)
    _check_rows(d)
    _check_mass(d)
    _check_initial_values(d)


# ---------------------------------------------------------------------------
def _bad_number(e: sp.Basic) -> str | None:
    for r in e.atoms(sp.Rational):
        p, q = int(r.p), int(r.q)
        if p.bit_length() + q.bit_length() > MAX_CONSTANT_BITS:
            return "a constant with more than about 1200 digits"
        x = abs(Fraction(p, q))
        if x > _BIG or (x != 0 and x < 1 / _BIG):
            return f"a constant of magnitude about 1e{len(str(p)) - len(str(q)):+d}"
    return None


def _number_error(what: str, why: str, loc, path: str) -> SpecError:
    return SpecError(f"{what} has {why} once its constants are multiplied out (numbers must stay "
                     f"within 1e-300 .. {MAX_NUMBER:g} in magnitude, see 'Limits' in the README)", loc, path)


def _check_numbers(d) -> None:
    rows = d.A_rows()
    for i, cm in enumerate(d.model.constraints):
        for e in [*rows[i].values(), d.b[i], d.c[i]]:
            why = _bad_number(e)
            if why:
                raise _number_error(f"constraint {cm.name!r}", why, cm.source.loc, cm.source.path)
    for mat, fields in _plant_fields(d):
        for e, f in zip(mat, fields):
            if e is sp.S.Zero:  # most of an n x n plant matrix
                continue
            why = _bad_number(e)
            if why:
                raise _number_error("this expression", why, f.loc, f.path)


def _plant_fields(d) -> list[tuple[list[sp.Expr], list[Field]]]:
    """(SymPy entries, their spec fields) of M, C, G, f, the uncertainty and phi_hat."""
    spec = d.model.spec
    flat = lambda rows: [f for r in rows for f in r]  # noqa: E731
    out = [(list(d.M), flat(spec.M)), (list(d.C), flat(spec.C)), (list(d.G), spec.G), (list(d.f), spec.f),
           (list(d.phi_hat), spec.controller.phi_hat)]
    unc = spec.uncertainty
    for key, mat in (("dM", d.dM), ("dC", d.dC), ("dG", d.dG), ("df", d.df)):
        if key in unc:
            fields = flat(unc[key]) if key in ("dM", "dC") else unc[key]
            out.append((list(mat), fields))
    return out


# ---------------------------------------------------------------------------
_NUMPY = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos, "atan": np.arctan,
          "atan2": np.arctan2, "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "exp": np.exp, "log": np.log,
          "Abs": np.abs, "sign": np.sign}


class _Evaluator:
    """Evaluates SymPy expressions at one point in NumPy float64 (overflow is inf, a domain error
    nan, never an exception), iteratively and memoised over the subexpressions all rows share:
    linear in the size of the derivation, unlike printing it for ``lambdify``."""

    def __init__(self, point: dict) -> None:
        self.memo: dict[int, np.float64] = {}
        self.point = point
        self.keep: list[sp.Basic] = []  # keeps the ids in memo alive

    def __call__(self, e: sp.Basic) -> np.float64:
        memo = self.memo
        stack = [(e, False)]
        with np.errstate(all="ignore"):
            while stack:
                node, ready = stack.pop()
                if id(node) in memo:
                    continue
                if node.is_Atom:
                    memo[id(node)] = self._atom(node)
                    self.keep.append(node)
                    continue
                if not ready:
                    stack.append((node, True))
                    stack.extend((a, False) for a in node.args)
                    continue
                args = [memo[id(a)] for a in node.args]
                if node.is_Add:
                    v = np.float64(0.0)
                    for a in args:
                        v = v + a
                elif node.is_Mul:
                    v = np.float64(1.0)
                    for a in args:
                        v = v * a
                elif node.is_Pow:
                    v = np.power(args[0], args[1])
                else:
                    fn = _NUMPY.get(type(node).__name__) or _NUMPY.get(getattr(node.func, "__name__", ""))
                    if fn is None:
                        raise _Unsupported(type(node).__name__)
                    v = fn(*args)
                memo[id(node)] = np.float64(v)
                self.keep.append(node)
        return memo[id(e)]

    def _atom(self, node: sp.Basic) -> np.float64:
        if node.is_Symbol:
            return np.float64(self.point[node])
        if node.is_Number or node.is_NumberSymbol:
            try:
                return np.float64(float(node))
            except (OverflowError, TypeError, ValueError):
                return np.float64(np.nan)
        raise _Unsupported(type(node).__name__)


class _Unsupported(Exception):
    """A SymPy node the evaluator does not know: fall back to lambdify."""


def _values(exprs: list[sp.Expr], syms: list[sp.Symbol], point: dict) -> list:
    """``exprs`` at ``point`` (NumPy float64 semantics)."""
    ev = _Evaluator(point)
    try:
        return [ev(e) for e in exprs]
    except _Unsupported:
        with np.errstate(all="ignore"):
            return list(sp.lambdify(syms, exprs, "numpy")(*[np.float64(point[s]) for s in syms]))


# ---------------------------------------------------------------------------
def _check_rows(d) -> None:
    """Reject rows of A that are identically zero (or not finite symbolically)."""

    # one pass over A; the structural zeros can hold neither zoo/nan/oo nor I, so only the
    # non-zero entries are searched (A is k x n: every entry three times was O(N^2) per search)
    rows = [list(r.values()) for r in d.A_rows()]
    for i, cm in enumerate(d.model.constraints):
        if any(e.has(sp.zoo, sp.nan, sp.oo, -sp.oo) for e in [*rows[i], d.b[i], d.c[i]]):
            raise SpecError(f"constraint {cm.name!r} is not finite (a division by zero?)",
                            cm.source.loc, cm.source.path)
        if any(e.has(sp.I) for e in [*rows[i], d.b[i], d.c[i]]):
            raise SpecError(f"constraint {cm.name!r} has a complex constant (the square root or "
                            f"logarithm of a negative number?)", cm.source.loc, cm.source.path)
        if not rows[i]:
            raise SpecError(f"constraint {cm.name!r} has an identically zero row of A (it does not depend on q)",
                            cm.source.loc, cm.source.path)
    rng = random.Random(1234)
    syms = [d.t, *d.q, *d.qd, *d.params.values()]
    flat = [e for r in rows for e in r]
    values = []
    for pt in (sample_state(d, rng) for _ in range(3)):
        # NumPy float64, not Python floats: an overflow (x**1e6) is inf, not an OverflowError
        vals = iter(_values(flat, syms, pt))
        values.append([[next(vals) for _ in r] for r in rows])
    for i, cm in enumerate(d.model.constraints):
        numerically_nonzero = any(abs(complex(v)) > 1e-300 for vals in values for v in vals[i] if v == v)
        if not numerically_nonzero and all(sp.simplify(e) == 0 for e in rows[i]):
            raise SpecError(f"constraint {cm.name!r} has an identically zero row of A",
                            cm.source.loc, cm.source.path)


def _initial_env(d) -> dict[str, float]:
    spec = d.model.spec
    sim = spec.simulation
    env = dict(spec.parameters)
    env[TIME] = 0.0
    env.update(zip(d.model.coordinates, sim.q0 or [0.0] * d.model.n))
    env.update(zip(d.model.velocities, sim.qd0 or [0.0] * d.model.n))
    env.update({k: r.nominal for k, r in spec.random.items()})  # uncertainty.random at its nominal values
    return env


def _at_start(env: dict[str, float]) -> str:
    shown = [f"{k} = {v:g}" for k, v in env.items() if k != TIME][:6]
    return "at the initial state (t = 0, " + ", ".join(shown) + (", ..." if len(env) > 7 else "") + ")"


def _value(f: Field, env: dict[str, float], what: str) -> float:
    try:
        x = evaluate(f.expr, env)
    except ZeroDivisionError:
        raise f.error(f"{what} divides by zero {_at_start(env)}") from None
    except OverflowError:
        raise f.error(f"{what} overflows {_at_start(env)}") from None
    except (ValueError, TypeError) as exc:  # math domain error, complex intermediate
        raise f.error(f"{what} is outside its domain {_at_start(env)} ({exc})") from None
    if not np.isfinite(x):
        raise f.error(f"{what} is not finite {_at_start(env)}")
    return x


def _check_mass(d) -> None:
    n = d.model.n
    src = d.model.spec
    for i in range(n):
        for j in range(i + 1, n):
            diff = d.M[i, j] - d.M[j, i]
            if diff != 0 and sp.simplify(diff) != 0:
                raise SpecError(f"M is not symmetric: M[{i}][{j}] != M[{j}][{i}]", src.M[i][j].loc, src.M[i][j].path)
    if src.simulation.q0 is None:
        return
    env = _initial_env(d)
    Mv = np.array([[_value(src.M[i][j], env, f"M[{i}][{j}]") if d.M[i, j] != 0 else 0.0 for j in range(n)]
                   for i in range(n)])
    ok = bool(np.all(np.isfinite(Mv)))
    if ok:
        try:
            np.linalg.cholesky(Mv)
        except np.linalg.LinAlgError:
            ok = False
    if not ok:
        f0 = src.M[0][0]
        raise SpecError("M is not positive definite at the initial state", f0.loc, f0.path)


def _fields_of(value: object) -> Iterable[Field]:
    if isinstance(value, Field):
        yield value
    elif isinstance(value, list):
        for v in value:
            yield from _fields_of(v)


def _check_initial_values(d) -> None:
    """Every expression, and every row of A, b, c, is finite at the initial state."""
    spec = d.model.spec
    if spec.simulation.q0 is None:
        return
    env = _initial_env(d)
    for cs in spec.constraints:
        for key, value in cs.fields.items():
            for f in _fields_of(value):
                _value(f, env, f"{cs.kind} '{key}' of constraint {cs.name!r}")
    for _mat, fields in _plant_fields(d):
        for f in fields:
            _value(f, env, "this expression")
    syms = [d.t, *d.q, *d.qd, *d.params.values()]
    point = {s: env[str(s)] for s in syms}
    # the non-zero entries of A (a structural zero is finite), then b and c, per row
    rows = d.A_rows()
    cols = [[*r.keys(), d.model.n, d.model.n + 1] for r in rows]
    flat = _values([e for i, r in enumerate(rows) for e in [*r.values(), d.b[i], d.c[i]]], syms, point)
    table, at = [], 0
    for c in cols:
        table.append(list(zip(c, flat[at:at + len(c)])))
        at += len(c)
    for i, (cm, vals) in enumerate(zip(d.model.constraints, table)):
        for j, v in vals:
            if not np.isfinite(complex(v)) or (isinstance(v, complex) and v.imag != 0):
                part = (f"A[{i}][{d.model.coordinates[j]}]" if j < d.model.n else ("b" if j == d.model.n else "c")
                        ) + f" = {v}"
                raise SpecError(f"constraint {cm.name!r} is not finite {_at_start(env)}: {part} (a derivative "
                                "that is infinite there, e.g. of sqrt or log at 0?); the generated code would "
                                "return NONFINITE_OUTPUT at t = 0", cm.source.loc, cm.source.path)


def sample_state(d, rng: random.Random, scale: float = 3.0) -> dict[sp.Symbol, float]:
    """A random point (t, q, q', nominal parameters) for numeric checks."""
    point: dict[sp.Symbol, float] = {d.t: rng.uniform(0, 5)}
    for s in d.q + d.qd:
        point[s] = rng.uniform(-scale, scale)
    for name, s in d.params.items():
        point[s] = d.model.parameters[name]
    return point
