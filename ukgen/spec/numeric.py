"""Plain-float evaluation of neutral expressions (constants, initial-state checks)."""
from __future__ import annotations

import math
from fractions import Fraction
from typing import Mapping

from ukgen.spec.expr import CONSTANTS, Backend, Expr, lower


def _sign(x: float) -> float:
    return float((x > 0) - (x < 0))


def _real(fn):
    """Wrap a function so that complex intermediates (e.g. a negative base to a fractional
    power) are a domain error instead of a silently real result."""
    def call(*args: float) -> float:
        if any(isinstance(a, complex) for a in args):
            raise ValueError("complex intermediate value")
        return fn(*args)

    return call


class FloatBackend(Backend):
    """Evaluates with Python floats and :mod:`math`."""

    functions = {
        "sin": math.sin, "cos": math.cos, "tan": math.tan, "asin": math.asin, "acos": math.acos,
        "atan": math.atan, "atan2": math.atan2, "sinh": math.sinh, "cosh": math.cosh,
        "tanh": math.tanh, "exp": math.exp, "log": math.log, "sqrt": math.sqrt, "abs": _real(abs),
        "sign": _real(_sign), "min": _real(min), "max": _real(max),
    }

    def __init__(self, env: Mapping[str, float]) -> None:
        self.env = env

    def number(self, value: Fraction) -> float:
        return float(value)

    def symbol(self, name: str) -> float:
        if name in CONSTANTS:
            return CONSTANTS[name]
        return float(self.env[name])


def evaluate(e: Expr, env: Mapping[str, float]) -> float:
    """Evaluate ``e`` with the symbol values in ``env``; raises ValueError on a domain error."""
    out = lower(e, FloatBackend(env))
    if isinstance(out, complex):
        raise ValueError("complex result")
    return float(out)  # type: ignore[arg-type]
