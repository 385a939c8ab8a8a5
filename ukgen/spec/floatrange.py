"""The float range of a ``--precision float`` build, checked on the spec where each number was written.

A float build prints every parameter, gain, ``alpha0`` entry and constant of an expression as a float
literal. A number outside float's range would silently change meaning: 1e40 becomes ``inf`` (gcc and
clang also refuse it under -Werror), 1e-50 becomes ``0.0F``. A number that becomes *subnormal* (below
FLT_MIN = 2^-126 ~ 1.1754944e-38, above FLT_TRUE_MIN ~ 1.4e-45) keeps only part of float's 24
significant bits (1e-40: 17 bits) and is 0 on targets that flush subnormals to zero (an FPU in
flush-to-zero mode, ``-ffast-math``), so it is refused too, as the double build refuses subnormals
(:func:`ukgen.spec.parser.tiny_literal`): in a float build every number must be 0 or within
FLT_MIN .. FLT_MAX (3.4028235e38) in magnitude. Each refusal names the spec file, the line and column
of the value and its key path; the double build accepts the same spec.

What is checked is what the float C prints from the spec: the parameters' nominal values, the gains
``kappa``, ``lambda``, ``k1``, ``k2``, ``alpha0``, and every constant in the expressions the controller
evaluates (``M``, ``C``, ``G``, ``f``, robot masses and damping, the constraints' fields: targets,
radii, gains, bounds; ``plant_constraints``, ``actuators``; ``phi_hat``), after the constant factors and
terms of each product and sum are multiplied and added out (``1e-20*x*1e-20`` is ``1e-40*x``, as SymPy
prints it). The initial state, ``simulation`` and ``uncertainty`` are not in the controller's C and are
not checked. A constant that only the derivation creates (a product of two literals from different
expressions) is refused by the C printer (:func:`ukgen.codegen.printers.c_literal`) without a line.
"""
from __future__ import annotations

import math
from fractions import Fraction
from typing import Any, Iterator

import numpy as np

from ukgen.core.errors import Location, SpecError
from ukgen.spec.expr import CONSTANTS, Backend, Expr, lower
from ukgen.spec.numeric import FloatBackend

FLT_MIN = float(np.finfo(np.float32).tiny)  # smallest normal float, 2^-126
FLT_MAX = float(np.finfo(np.float32).max)
FLT_TRUE_MIN = float(np.float32(2.0) ** -149)
RANGE = f"a float build needs 0 or a magnitude within {FLT_MIN:.8g} .. {FLT_MAX:.8g}"
ADVICE = "use --precision double, or rescale the spec's units"


def float_range_problem(value: float) -> str | None:
    """Why ``value`` cannot be a float literal (``'is below the range of float (it would be 0.0F)'``),
    or None: 0, a normal float, or not finite (non-finite numbers have their own errors)."""
    value = float(value)
    if value == 0 or not math.isfinite(value):
        return None
    with np.errstate(over="ignore", under="ignore"):
        single = float(np.float32(value))
    if math.isinf(single):
        return f"is beyond the range of float (it would be {'-' if value < 0 else ''}inf)"
    if single == 0:
        return "is below the range of float (it would be 0.0F)"
    if abs(single) < FLT_MIN:
        bits = int(math.floor(math.log2(abs(single) / FLT_TRUE_MIN))) + 1
        return (f"is below the normal range of float (it would be the subnormal {single:.8g}, with {bits} of "
                "float's 24 significant bits, and 0 where subnormals are flushed to zero)")
    return None


def range_message(subject: str, value: float, why: str, note: str = "") -> str:
    """The whole message: ``'<subject> <value><note> <why>: <the range>; <advice>'``."""
    shown = repr(float(value)) if len(repr(float(value))) <= 12 else f"{float(value):.8g}"
    return f"{subject} {shown}{note} {why}: {RANGE}; {ADVICE}"


def check_float_range(spec: Any) -> None:
    """Raise a located :class:`SpecError` for the first number of ``spec`` (a loaded
    :class:`ukgen.spec.loader.Spec`) that a float build cannot print (see the module docstring)."""
    locations = getattr(spec, "locations", {})
    for path, value in _plain_numbers(spec):
        why = float_range_problem(value)
        if why:
            raise SpecError(range_message("the value", value, why), locations.get(path, Location(spec.file)), path)
    seen: set[int] = set()
    for field in _fields(spec):
        if id(field.expr) in seen:  # a robot's mass is the M entry of each of its axes
            continue
        seen.add(id(field.expr))
        for value in printed_constants(field.expr):
            why = float_range_problem(value)
            if why:
                note = "" if _written(field.expr, value) else " (its constant factors or terms multiplied or added out)"
                raise field.error(range_message("the constant", value, why, note))


def _plain_numbers(spec: Any) -> Iterator[tuple[str, float]]:
    for name, value in spec.parameters.items():
        yield f"parameters.{name}", value
    ctrl = spec.controller
    for key, value in (("kappa", ctrl.kappa), ("lambda", ctrl.lam), ("k1", ctrl.k1), ("k2", ctrl.k2)):
        yield f"controller.{key}", value
    scalar = "controller.alpha0" in getattr(spec, "locations", {})
    for i, value in enumerate(ctrl.alpha0):
        yield ("controller.alpha0" if scalar else f"controller.alpha0[{i}]"), value


def _fields(spec: Any) -> Iterator[Any]:
    """The spec's fields that the controller's C prints, those written by the user first (a formation's
    derived entries, such as a unicycle's ``B``, sit at the formation's line)."""
    for robot in spec.robots or []:
        yield robot.mass
        yield robot.damping
    act = spec.actuators
    if act is not None:
        for field, _why in act.positive:
            yield field
        yield from act.limits or []
    yield from _flat([spec.M, spec.C, spec.G, spec.f])
    for c in [*spec.constraints, *spec.plant_constraints]:
        yield from _flat(list(c.fields.values()))
    if act is not None:
        yield from _flat(act.B)
    yield from spec.controller.phi_hat


def _flat(items: Any) -> Iterator[Any]:
    stack = [items]
    out = []
    while stack:
        x = stack.pop()
        if isinstance(x, (list, tuple)):
            stack.extend(reversed(x))
        elif hasattr(x, "expr") and hasattr(x, "loc"):
            out.append(x)
    yield from out


def _written(expr: Expr, value: float) -> bool:
    """Whether ``value`` is a number literal of ``expr`` as written (or the whole expression)."""
    stack = [expr]
    while stack:
        node = stack.pop()
        if node.op == "num" and float(node.value) == abs(value):  # type: ignore[arg-type]
            return True
        stack.extend(node.args)
    return False


def printed_constants(expr: Expr) -> list[float]:
    """The numbers a printer writes for ``expr``: each maximal constant subexpression, and in a sum or
    product the constant terms or factors added or multiplied together (SymPy's automatic folding).
    Constants that cannot be evaluated in floats (a domain error) are skipped: other checks report them."""
    value = _constant_values(expr)
    out: list[float] = []
    stack = [expr]
    done: set[int] = set()
    while stack:
        node = stack.pop()
        if id(node) in done:
            continue
        done.add(id(node))
        v = value.get(id(node))
        if v is not None:
            out.append(v)
            continue
        if node.op in ("add", "mul"):
            operands, sign = _chain(node, value)
            consts = [value[id(a)] for a in operands if value.get(id(a)) is not None]
            if consts:
                folded = math.fsum(consts) if node.op == "add" else sign * math.prod(consts)
                out.append(folded)
            stack.extend(a for a in operands if value.get(id(a)) is None)
        else:
            stack.extend(node.args)
    return out


def _chain(node: Expr, value: dict[int, float]) -> tuple[list[Expr], float]:
    """The operands of a chain of ``add`` (or of ``mul``, looking through the ``neg`` of a non-constant)
    and the chain's sign."""
    operands: list[Expr] = []
    sign = 1.0
    stack = [node]
    while stack:
        x = stack.pop()
        if x.op == node.op and id(x) not in value:
            stack.extend(reversed(x.args))
        elif node.op == "mul" and x.op == "neg" and id(x) not in value:
            sign = -sign
            stack.append(x.args[0])
        else:
            operands.append(x)
    return operands, sign


class _Symbolic:
    """The value of a subtree with a symbol (or one that cannot be evaluated): absorbs every operation."""

    def _absorb(self, *_args: object) -> "_Symbolic":
        return self

    __add__ = __radd__ = __mul__ = __rmul__ = __pow__ = __rpow__ = __neg__ = _absorb


_SYMBOLIC = _Symbolic()


def _absorbing(fn):
    def call(*args):
        if any(a is _SYMBOLIC for a in args):
            return _SYMBOLIC
        try:
            return fn(*args)
        except (ValueError, ZeroDivisionError, OverflowError, TypeError):  # a domain error: other checks say so
            return _SYMBOLIC

    return call


class _ConstantBackend(Backend):
    """Floats for numbers and ``pi``, :data:`_SYMBOLIC` for every other symbol (the float evaluator's functions)."""

    functions = {name: _absorbing(fn) for name, fn in FloatBackend.functions.items()}

    def number(self, value: Fraction) -> float:
        return float(value)

    def symbol(self, name: str) -> object:
        return CONSTANTS[name] if name in CONSTANTS else _SYMBOLIC


def _constant_values(expr: Expr) -> dict[int, float]:
    """``id(node) -> float`` for every subexpression without symbols (``pi`` is a number) whose float
    value is finite and real, by :func:`ukgen.spec.expr.lower` (one evaluator for the whole package)."""
    cache: dict[int, object] = {}
    try:
        lower(expr, _ConstantBackend(), cache)
    except (ZeroDivisionError, OverflowError, ValueError, TypeError):  # 1/0, 10.0**400: refused at load anyway
        return {}
    return {key: v for key, v in cache.items() if isinstance(v, float) and math.isfinite(v)}
