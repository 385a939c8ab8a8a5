"""The balanced-sum printing of the C and NumPy printers: same value, logarithmic depth."""
from __future__ import annotations

import ast
import math
import operator
import random

import pytest
import sympy as sp

from ukgen.codegen.printers import balanced_sum, make_printer

SYMS = sp.symbols("a0:12", real=True)
NAMES = {s: s.name for s in SYMS}


def _depth(text: str) -> int:
    """Largest parenthesis nesting in a printed expression."""
    depth = best = 0
    for ch in text:
        depth += ch == "("
        depth -= ch == ")"
        best = max(best, depth)
    return best


_OPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
        ast.Pow: operator.pow}


def _evaluate(text: str, values: dict[str, float]) -> float:
    """Evaluate printed arithmetic (+, -, *, /, **, parentheses, names, numbers) without eval."""
    def ev(node: ast.AST) -> float:
        if isinstance(node, ast.BinOp):
            return _OPS[type(node.op)](ev(node.left), ev(node.right))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return -ev(node.operand)
        if isinstance(node, ast.Name):
            return values[node.id]
        if isinstance(node, ast.Constant):
            return float(node.value)
        raise AssertionError(f"unexpected syntax in {text!r}: {ast.dump(node)}")
    return ev(ast.parse(text, mode="eval").body)


def _random_sum(rng: random.Random, n: int) -> sp.Expr:
    terms = []
    for s in rng.sample(SYMS, n):
        coeff = rng.choice([1, -1, 2, -3, sp.Rational(1, 2)])
        other = rng.choice([1, rng.choice(SYMS)])
        terms.append(coeff * s * other)
    return sp.Add(*terms)


@pytest.mark.parametrize("kind", ["c", "numpy"])
@pytest.mark.parametrize("seed", range(40))
def test_printed_sum_has_the_value_of_the_expression(kind: str, seed: int) -> None:
    rng = random.Random(seed)
    expr = _random_sum(rng, rng.randint(1, 12))
    text = make_printer(kind, NAMES)(expr)
    values = {s.name: rng.uniform(-3, 3) for s in SYMS}
    got = _evaluate(text, values)
    want = float(expr.subs({s: values[s.name] for s in SYMS}))
    assert math.isclose(got, want, rel_tol=1e-12, abs_tol=1e-12), (text, got, want)


def test_long_sums_are_balanced_trees() -> None:
    expr = sp.Add(*SYMS[:8]) - sp.Add(*SYMS[8:])
    text = make_printer("c", NAMES)(expr)
    # 8 positive terms in 3 levels of pairs, then the 4 negative ones subtracted as one balanced
    # sum: "((. + .) + (. + .)) + ((. + .) + (. + .)) - ((. + .) + (. + .))" in SymPy's term order.
    assert text.count(" - ") == 1 and text.count(" + ") == 10
    assert _depth(text) == 2
    pos, neg = text.split(" - ")
    assert _depth(pos) == 2 and neg.startswith("((") and neg.endswith("))")


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 13, 64])
def test_balanced_sum_depth_is_logarithmic(n: int) -> None:
    terms = [f"t{i}" for i in range(n)]
    text = balanced_sum(terms)
    assert [t for t in text.replace("(", " ").replace(")", " ").replace("+", " ").split()] == terms
    assert _depth(text) <= max(0, math.ceil(math.log2(n)) - 1)


def test_all_negative_sum_is_negated_once() -> None:
    a, b, c = SYMS[:3]
    assert make_printer("c", NAMES)(-a - b - c) == "-(a0 + (a1 + a2))"
