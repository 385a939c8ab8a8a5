"""Safe expressions: the neutral tree the whitelist parser (:mod:`ukgen.spec.parser`) builds.

Spec expressions are untrusted. They are parsed with ``ast.parse`` (which only
builds a syntax tree, it runs nothing) and every node is checked against a
whitelist before anything else sees it. The result is a small neutral tree,
:class:`Expr`, that is lowered separately to SymPy and to CasADi, so the two
derivations share nothing but the parse.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Callable, Mapping


#: Functions a spec may call, with their number of arguments.
FUNCTIONS: dict[str, int] = {
    "sin": 1, "cos": 1, "tan": 1, "asin": 1, "acos": 1, "atan": 1, "atan2": 2,
    "sinh": 1, "cosh": 1, "tanh": 1, "exp": 1, "log": 1, "sqrt": 1, "abs": 1,
    "sign": 1, "min": 2, "max": 2,
}
#: Named constants a spec may use.
CONSTANTS: dict[str, float] = {"pi": math.pi}


class ExprError(ValueError):
    """An expression that is not allowed; ``col`` is 0-based in the source text."""

    def __init__(self, message: str, col: int = 0) -> None:
        super().__init__(message)
        self.col = col


@dataclass(frozen=True)
class Expr:
    """A node of the neutral expression tree.

    ``op`` is one of ``num`` (``value`` is a :class:`fractions.Fraction`),
    ``sym`` (``value`` is the name), ``add``, ``mul``, ``pow``, ``neg`` or
    ``call`` (``value`` is the function name).
    """

    op: str
    args: tuple["Expr", ...] = ()
    value: object = None

    # -- construction helpers -------------------------------------------
    @staticmethod
    def num(x: int | float | Fraction | str) -> "Expr":
        return Expr("num", (), Fraction(x) if not isinstance(x, float) else Fraction(repr(x)))

    @staticmethod
    def sym(name: str) -> "Expr":
        return Expr("sym", (), name)

    @staticmethod
    def call(name: str, *args: "Expr") -> "Expr":
        return Expr("call", tuple(args), name)

    def __add__(self, other: "Expr | int | float") -> "Expr":
        return Expr("add", (self, _wrap(other)))

    def __radd__(self, other: "Expr | int | float") -> "Expr":
        return Expr("add", (_wrap(other), self))

    def __sub__(self, other: "Expr | int | float") -> "Expr":
        return Expr("add", (self, -_wrap(other)))

    def __rsub__(self, other: "Expr | int | float") -> "Expr":
        return Expr("add", (_wrap(other), -self))

    def __mul__(self, other: "Expr | int | float") -> "Expr":
        return Expr("mul", (self, _wrap(other)))

    def __rmul__(self, other: "Expr | int | float") -> "Expr":
        return Expr("mul", (_wrap(other), self))

    def __truediv__(self, other: "Expr | int | float") -> "Expr":
        return Expr("mul", (self, Expr("pow", (_wrap(other), Expr.num(-1)))))

    def __pow__(self, other: "Expr | int | float") -> "Expr":
        return Expr("pow", (self, _wrap(other)))

    def __neg__(self) -> "Expr":
        return Expr("neg", (self,))

    # -- queries ----------------------------------------------------------
    def symbols(self) -> set[str]:
        """Names of all symbols in the tree."""
        out: set[str] = set()
        stack = [self]
        while stack:
            node = stack.pop()
            if node.op == "sym":
                out.add(str(node.value))
            stack.extend(node.args)
        return out


def _wrap(x: "Expr | int | float") -> Expr:
    return x if isinstance(x, Expr) else Expr.num(x)


ZERO = Expr.num(0)
ONE = Expr.num(1)


# ---------------------------------------------------------------------------
# Lowering
# ---------------------------------------------------------------------------
class Backend:
    """What a lowering target provides. Subclasses fill in the callables."""

    def number(self, value: Fraction) -> object:
        raise NotImplementedError

    def symbol(self, name: str) -> object:
        raise NotImplementedError

    functions: Mapping[str, Callable[..., object]] = {}


def lower(expr: Expr, backend: Backend, cache: dict[int, object] | None = None) -> object:
    """Evaluate the tree with the backend's arithmetic (iteratively, no recursion limit issues).
    ``cache``: a dict to fill with the value of every subtree, by ``id`` of its node."""
    if cache is None:
        cache = {}
    stack: list[tuple[Expr, bool]] = [(expr, False)]
    while stack:
        node, ready = stack.pop()
        if id(node) in cache:
            continue
        if not ready and node.args:
            stack.append((node, True))
            stack.extend((a, False) for a in node.args)
            continue
        vals = [cache[id(a)] for a in node.args]
        if node.op == "num":
            out = backend.number(node.value)  # type: ignore[arg-type]
        elif node.op == "sym":
            out = backend.symbol(str(node.value))
        elif node.op == "add":
            out = vals[0] + vals[1]
        elif node.op == "mul":
            out = vals[0] * vals[1]
        elif node.op == "pow":
            out = vals[0] ** vals[1]
        elif node.op == "neg":
            out = -vals[0]
        elif node.op == "call":
            out = backend.functions[str(node.value)](*vals)
        else:  # pragma: no cover - the parser never builds other nodes
            raise ValueError(node.op)
        cache[id(node)] = out
    return cache[id(expr)]
