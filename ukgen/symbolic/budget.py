"""The derivation budget: a cheap estimate of how large SymPy's derivatives of an expression get.

SymPy's cost is set by the size of the first and second derivatives of each constraint's error
function (``A`` and ``b``), which can grow like the cube of the text: a product of 200 factors has
a second derivative of millions of terms. :func:`derivative_size` estimates those sizes from the
parsed tree alone (no SymPy, linear time) with the rules of differentiation, so that an
expression beyond :data:`ukgen.core.limits.MAX_DERIVATIVE_SIZE` is rejected at its line in
milliseconds instead of running for minutes.
"""
from __future__ import annotations

from typing import Iterable

from ukgen.spec.expr import Expr
from ukgen.core import limits


def derivative_size(e: Expr, variables: Iterable[str]) -> int:
    """Estimated size of ``e``'s first plus second derivatives along all ``variables`` it
    contains (``nv * D1 + nv**2 * D2``, ``nv`` the number of those variables).

    Sizes count references as SymPy stores them (shared subexpressions once per use): the
    derivative of ``sin(a)`` is ``cos(a) a'`` (a few references more than ``a'``), but the derivative
    of a flat product of ``F`` factors is a sum of ``F`` products of ``F`` factors each.
    """
    var = set(variables)
    memo: dict[int, _Sizes] = {}
    stack: list[tuple[Expr, bool]] = [(e, False)]
    while stack:
        node, ready = stack.pop()
        if id(node) in memo:
            continue
        if node.args and not ready:
            stack.append((node, True))
            stack.extend((a, False) for a in node.args)
            continue
        memo[id(node)] = _rule(node, [memo[id(a)] for a in node.args], var)
    top = memo[id(e)]
    if not top.dep:
        return 0
    nv = len(e.symbols() & var)
    return nv * top.d1 + nv * nv * top.d2


class _Sizes:
    """Derivative sizes of one node; for products also the flattened factor counts."""

    __slots__ = ("d1", "d2", "dep", "factors", "dep_factors", "sum_d1", "sum_d2")

    def __init__(self, d1: int = 0, d2: int = 0, dep: bool = False) -> None:
        self.d1, self.d2, self.dep = d1, d2, dep
        self.factors, self.dep_factors = 1, int(dep)
        self.sum_d1, self.sum_d2 = d1, d2


def _rule(node: Expr, kids: list[_Sizes], var: set[str]) -> _Sizes:
    """Sizes of a node's derivatives from its children's (product and chain rules)."""
    if node.op == "num":
        return _Sizes()
    if node.op == "sym":
        return _Sizes(1, 0, True) if node.value in var else _Sizes()
    if not any(k.dep for k in kids):
        out = _Sizes()
        if node.op == "mul":
            out.factors = kids[0].factors + kids[1].factors
        return out
    if node.op == "mul":  # SymPy flattens products: (f1 ... fF)' has F terms of F factors
        a, b = kids
        out = _Sizes(dep=True)
        out.factors = a.factors + b.factors
        out.dep_factors = a.dep_factors + b.dep_factors
        out.sum_d1, out.sum_d2 = a.sum_d1 + b.sum_d1, a.sum_d2 + b.sum_d2
        fd, f = out.dep_factors, out.factors
        out.d1 = fd * f + out.sum_d1
        out.d2 = fd * fd * f + fd * f + out.sum_d2
        return out
    if node.op in ("add", "neg"):
        return _Sizes(1 + sum(k.d1 for k in kids), 1 + sum(k.d2 for k in kids), True)
    if node.op == "pow" and not kids[1].dep:  # n a^(n-1) a'
        a = kids[0]
        return _Sizes(4 + a.d1, 8 + 2 * a.d1 + a.d2, True)
    # f(a, ...) or a^b: f'(a) a' with f'(a) a few references to a
    return _Sizes(sum(4 + k.d1 for k in kids if k.dep), sum(8 + 2 * k.d1 + k.d2 for k in kids if k.dep), True)


def over_budget(e: Expr, variables: Iterable[str]) -> str | None:
    """A message if ``e`` is too large to differentiate (see :data:`ukgen.core.limits.MAX_DERIVATIVE_SIZE`)."""
    n = derivative_size(e, variables)
    if n <= limits.MAX_DERIVATIVE_SIZE:
        return None
    return (f"expression too large to differentiate: its first and second derivatives would have about "
            f"{n:.2g} terms (limit {limits.MAX_DERIVATIVE_SIZE:.0e}, see 'Limits' in the README); simplify it, "
            "e.g. write a long product as a power or move constant factors into a parameter")
