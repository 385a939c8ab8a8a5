"""Strict SymPy printers for the C and NumPy emitters.

Symbols are printed through an explicit name table (anything not in it is an
error), so no user-chosen name ever becomes an identifier in generated code.
Small integer powers become products.
"""
from __future__ import annotations

from typing import Callable, Mapping

import sympy as sp
from sympy.codegen.ast import float32, float64, real
from sympy.printing.c import C99CodePrinter
from sympy.printing.numpy import NumPyPrinter
from sympy.printing.precedence import precedence
from sympy.printing.pycode import PythonCodePrinter

from ukgen.core.errors import UkgenError
from ukgen.spec.floatrange import float_range_problem, range_message

MAX_UNROLLED_POWER = 4


class PrintError(UkgenError):
    """An expression the target language cannot express (e.g. a DiracDelta from abs())."""


class _NameTable:
    _names: Mapping[sp.Symbol, str]

    def _print_Symbol(self, expr: sp.Symbol) -> str:  # noqa: N802 - SymPy's naming
        try:
            return self._names[expr]
        except KeyError:
            raise PrintError(f"internal: no name for symbol {expr}") from None

    def _print_Dummy(self, expr: sp.Dummy) -> str:  # noqa: N802
        return self._print_Symbol(expr)


class _NumberLiterals:
    """Numbers that are not plain rationals (``log(2)``, ``2**(1/3)``, ``pi/3``, ``sqrt(2)``) are
    printed as one correctly rounded literal, identically by every printer: a compiler folds
    ``cbrt(2)`` correctly rounded while glibc at run time may not, and ``M_LN2`` is not C99. A
    complex or infinite constant (``sqrt(-4)``, ``log(0)``) is an error, not generated code."""

    def _literal(self, value: float) -> str:
        return repr(value)

    def _print(self, expr, **kwargs) -> str:
        if isinstance(expr, sp.Expr) and not expr.is_Rational and expr.is_number:
            re, im = sp.N(expr, 40).as_real_imag()
            if im != 0 or not re.is_finite:
                raise PrintError(f"the constant {expr} is not a finite real number")
            return self._literal(float(re))
        return super()._print(expr, **kwargs)


class _BalancedSums:
    """Sums printed as balanced trees, identically in C and NumPy (same rounding in both)."""

    def _print_Add(self, expr: sp.Add, order: str | None = None) -> str:  # noqa: N802
        """A sum as ``P - N`` with both parts summed as balanced trees: C compilers may not
        reassociate floating-point sums, so ``a + b + c + d`` would be a chain of dependent adds."""
        pos: list[str] = []
        neg: list[str] = []
        for term in self._as_ordered_terms(expr, order=order):
            t = self._print(term)
            negative = t.startswith("-") and not term.is_Add
            if negative:
                t = t[1:]
            if precedence(term) < precedence(expr) or term.is_Add:
                t = f"({t})"
            (neg if negative else pos).append(t)
        if not pos:
            return "-" + balanced_sum(neg, paren=len(neg) > 1)
        if not neg:
            return balanced_sum(pos)
        return f"{balanced_sum(pos)} - {balanced_sum(neg, paren=len(neg) > 1)}"


class CPrinter(_NumberLiterals, _NameTable, _BalancedSums, C99CodePrinter):
    """C99 printer; ``precision='float'`` prints ``sinf``, ``1.0F`` and so on."""

    def _print_BooleanTrue(self, expr) -> str:  # noqa: N802 - C99 without stdbool.h
        return "1"

    def _print_BooleanFalse(self, expr) -> str:  # noqa: N802
        return "0"

    def __init__(self, names: Mapping[sp.Symbol, str], precision: str = "double") -> None:
        alias = float32 if precision == "float" else float64
        super().__init__({"type_aliases": {real: alias}, "strict": True, "order": "none"})
        self._names = names
        self.precision = precision
        # M_PI, M_LN2, M_SQRT2 ... are POSIX, not C99: undefined under -std=c99 (and double in a
        # float build). Constants are printed as literals and log(2), sqrt(2) as calls instead.
        self.math_macros = {}

    def _one(self) -> str:
        return "1.0F" if self.precision == "float" else "1.0"

    def _literal(self, value: float) -> str:
        return c_literal(value, self.precision)

    def _print_Float(self, expr: sp.Float) -> str:  # noqa: N802
        return self._literal(float(expr))

    def _print_Integer(self, expr: sp.Integer) -> str:  # noqa: N802
        """Beyond 2^24 an integer is not exact in float and soon not a valid C integer constant."""
        return str(int(expr)) if abs(int(expr)) <= 2**24 else self._literal(float(int(expr)))

    def _print_Rational(self, expr: sp.Rational) -> str:  # noqa: N802
        """``p.0/q.0`` is the correctly rounded quotient only while p and q are exact."""
        if max(abs(expr.p), expr.q) <= (2**24 if self.precision == "float" else 2**53):
            return super()._print_Rational(expr)
        return self._literal(expr.p / expr.q)

    def _print_Pow(self, expr: sp.Pow) -> str:  # noqa: N802
        base, ex = expr.as_base_exp()
        if ex.is_Integer and 1 < abs(int(ex)) <= MAX_UNROLLED_POWER:
            b = self.parenthesize(base, 50)  # tighter than '*'
            prod = "*".join([b] * abs(int(ex)))
            # Parenthesised: the Mul printer puts a Pow after '/' without parentheses.
            return f"({prod})" if ex > 0 else f"({self._one()}/({prod}))"
        if ex == -1:
            return f"({self._one()}/{self.parenthesize(base, 50)})"
        return super()._print_Pow(expr)

    def emptyPrinter(self, expr):  # noqa: N802
        raise PrintError(f"cannot print {type(expr).__name__} in C: {expr}")

    def _print_not_supported(self, expr):
        raise PrintError(f"cannot express {expr} in C (is an expression not differentiable twice?)")


def c_literal(value: float, precision: str, what: str = "the constant") -> str:
    """A C floating literal of ``value`` (``F`` suffix in float). In float, a non-zero value that is not a
    normal float is an error: beyond FLT_MAX it would be inf (gcc/clang reject it under -Werror), below
    FLT_MIN it would be 0.0F or a subnormal with fewer significant bits, 0 where subnormals are flushed
    (see :mod:`ukgen.spec.floatrange`, which reports the spec's own numbers at their line first)."""
    value = float(value)
    if precision != "float":
        return repr(value)
    why = float_range_problem(value)
    if why:
        raise PrintError(range_message(what, value, why))
    return repr(value) + "F"


def balanced_sum(terms: list[str], paren: bool = False) -> str:
    """``t0 + t1 + ...`` parenthesised as a balanced binary tree (depth log2 of the count), so the
    adds can run in parallel: C compilers do not reassociate floating-point sums."""
    if len(terms) == 1:
        return terms[0]
    h = len(terms) // 2
    s = f"{balanced_sum(terms[:h], paren=h > 1)} + {balanced_sum(terms[h:], paren=len(terms) - h > 1)}"
    return f"({s})" if paren else s


class NumpyPrinter(_NumberLiterals, _NameTable, _BalancedSums, NumPyPrinter):
    """NumPy printer writing ``numpy.sin(...)``; works elementwise on batches."""

    def __init__(self, names: Mapping[sp.Symbol, str]) -> None:
        super().__init__({"fully_qualified_modules": True, "strict": True, "order": "none"})
        self._names = names

    def _print_And(self, expr) -> str:  # noqa: N802
        """Nested numpy.logical_and: operands may mix scalars and (B,) arrays (a constant row of A),
        which numpy.logical_and.reduce of a tuple cannot stack."""
        args = [self._print(a) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = f"numpy.logical_and({out}, {a})"
        return out

    def _print_Pow(self, expr: sp.Pow, rational: bool = False) -> str:  # noqa: N802
        if expr.exp == sp.Rational(1, 3):  # the C's cbrt: the real cube root, also of a negative base
            return f"numpy.cbrt({self._print(expr.base)})"
        return super()._print_Pow(expr, rational=rational)

    def _print_not_supported(self, expr):
        raise PrintError(f"cannot express {expr} in NumPy (is an expression not differentiable twice?)")


class MathPrinter(_NumberLiterals, _NameTable, _BalancedSums, PythonCodePrinter):
    """Plain-Python-float printer (``math.sin(...)``) for the NumPy module's one-state fast path.
    Powers are printed as the C printer prints them (unrolled small integers, ``sqrt``, ``cbrt``,
    otherwise ``pow`` with the exponent ``p/q`` rounded once), so results are bit-identical to the
    C. ``math.pow`` raises on a negative base where ``**`` would make a complex number; every other
    invalid operation raises too (the caller then falls back to the batched code)."""

    def __init__(self, names: Mapping[sp.Symbol, str]) -> None:
        super().__init__({"fully_qualified_modules": True, "strict": True, "order": "none"})
        self._names = names

    def _print_Pow(self, expr: sp.Pow, rational: bool = False) -> str:  # noqa: N802
        base, ex = expr.as_base_exp()
        b = self.parenthesize(base, 50)
        if ex.is_Integer and 1 <= abs(int(ex)) <= MAX_UNROLLED_POWER:  # as in the C
            prod = "*".join([b] * abs(int(ex)))
            return f"({prod})" if ex > 0 else f"(1/({prod}))"
        if ex.is_Integer:
            return f"{b}**({int(ex)})"
        if ex == sp.S.Half:
            return f"math.sqrt({self._print(base)})"
        if ex == sp.Rational(1, 3):
            return f"math.cbrt({self._print(base)})"
        return f"math.pow({self._print(base)}, {self._print(ex)})"

    def _print_not_supported(self, expr):
        raise PrintError(f"cannot express {expr} in Python (is an expression not differentiable twice?)")


def make_printer(kind: str, names: Mapping[sp.Symbol, str], precision: str = "double") -> Callable[[sp.Expr], str]:
    """``kind``: 'c', 'numpy' or 'python' (plain floats and ``math``)."""
    p = CPrinter(names, precision) if kind == "c" else MathPrinter(names) if kind == "python" else NumpyPrinter(names)

    def doprint(e: sp.Expr) -> str:
        try:
            return p.doprint(e)
        except PrintError:
            raise
        except Exception as exc:  # SymPy printers raise various types on unsupported input
            raise PrintError(f"cannot print {e}: {exc}") from None

    return doprint
