"""The whitelist parser: spec text -> :class:`ukgen.spec.expr.Expr`, nothing evaluated.

Spec expressions are untrusted. They are parsed with ``ast.parse`` (which only builds a
syntax tree, it runs nothing) and every node is checked against a whitelist before anything
else sees it.
"""
from __future__ import annotations

import ast
import math
import re
import unicodedata
from typing import Iterable

from ukgen.core.limits import MAX_CHAIN, MAX_DIGITS, MAX_EXPONENT, MAX_EXPRESSION_CHARS, MAX_NESTING
from ukgen.spec.expr import CONSTANTS, FUNCTIONS, Expr, ExprError
from ukgen.spec.numeric import evaluate

#: Kept under their old names; the values live in :mod:`ukgen.core.limits`.
MAX_SOURCE_LEN = MAX_EXPRESSION_CHARS
MAX_DEPTH = MAX_NESTING
_LONG_DIGITS = re.compile(r"[0-9]{%d,}" % (MAX_DIGITS + 1))


# ---------------------------------------------------------------------------
# Parsing
# ---------------------------------------------------------------------------
def parse(source: str, names: Iterable[str]) -> Expr:
    """Parse ``source`` into an :class:`Expr`, allowing only ``names`` as symbols.

    Raises :class:`ExprError` for anything outside the whitelist: attribute
    access, subscripts, lambdas, comprehensions, keyword arguments, strings,
    unknown functions or symbols, and so on. Nothing is evaluated.
    """
    if len(source) > MAX_SOURCE_LEN:
        raise ExprError(f"expression too long: {len(source)} characters (at most {MAX_SOURCE_LEN}, "
                        "see 'Limits' in the README)")
    _check_characters(source)
    text = source.strip()
    if not text:
        raise ExprError("empty expression")
    lead = len(source) - len(source.lstrip())
    if "\n" in text or "\r" in text:
        text = " ".join(text.split())
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ExprError(f"syntax error in expression {_short(source)}", lead + max((exc.offset or 1) - 1, 0)) from None
    except (RecursionError, MemoryError):
        raise ExprError(f"expression too long or too deeply nested for Python's parser {_short(source)} "
                        f"(at most {MAX_CHAIN} operators in one chain and {MAX_NESTING} levels of nesting, "
                        "see 'Limits' in the README)", lead) from None
    except ValueError as exc:
        raise ExprError(f"cannot parse expression {_short(source)}: {exc}", lead) from None
    allowed = names if isinstance(names, frozenset) else frozenset(names)  # callers may pass one set for many
    try:
        return _Converter(allowed, lead, text).visit(tree.body, 0)
    except RecursionError:
        raise ExprError(f"expression nested too deeply (at most {MAX_NESTING} levels)", lead) from None


def _check_characters(source: str) -> None:
    """Only ASCII, no comments, no absurdly long numbers: what ``ast`` would silently change.

    Python folds identifiers with NFKC (a full-width ``ｍ1`` *is* ``m1`` to ``ast``) and drops
    everything after ``#``; neither may happen to a spec's text.
    """
    for i, ch in enumerate(source):
        if not ch.isascii():
            name = unicodedata.name(ch, "")
            named = f" ({name})" if name else ""
            raise ExprError(f"non-ASCII character {ch!r} U+{ord(ch):04X}{named} in an expression: names and "
                            "operators are ASCII only (look-alike letters are not accepted)", i)
        if ch == "#":
            raise ExprError("'#' is not allowed in an expression (Python would drop the rest as a comment; "
                            "in YAML, ' #' starts a comment)", i)
        if ch != "\t" and ch != "\n" and ch != "\r" and (ord(ch) < 32 or ord(ch) == 127):
            raise ExprError(f"control character U+{ord(ch):04X} in an expression", i)
    long = _LONG_DIGITS.search(source)
    if long:
        raise ExprError(f"number with {long.end() - long.start()} digits (at most {MAX_DIGITS}; larger numbers "
                        "are beyond the double range)", long.start())


def _short(source: str, limit: int = 80) -> str:
    """The source for an error message, cut to ``limit`` characters."""
    text = repr(source)
    return text if len(text) <= limit else text[: limit - 5] + "...'"


def tiny_literal(text: str, value: float) -> str | None:
    """Why a non-zero number literal is refused for being below the double range (it would silently be 0
    or a subnormal): numbers must lie within 1e-300 .. 1e300 in magnitude, as for constants elsewhere."""
    if not math.isfinite(value) or (value != 0 and abs(value) >= 1e-300):
        return None  # non-finite numbers have their own error
    mantissa = re.split(r"[eE]", text.replace("_", ""), maxsplit=1)[0]
    if value == 0 and not re.search(r"[1-9]", mantissa):
        return None  # a written zero (0, 0.0, 0e5)
    return (f"the number {text.strip()} is below the double range (numbers must be 0 or within 1e-300 .. "
            "1e300 in magnitude, see 'Limits' in the README)")


class _Converter:
    _BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}

    def __init__(self, names: set[str], lead: int = 0, text: str = "") -> None:
        self.names = names
        self.lead = lead  # columns of leading blanks that ast did not see
        self.text = text  # what ast parsed (for the literal text of a number)

    def visit(self, node: ast.AST, depth: int) -> Expr:
        col = getattr(node, "col_offset", 0) + self.lead  # ASCII only: byte offsets are columns
        if depth > MAX_DEPTH:
            raise ExprError(f"expression nested too deeply (at most {MAX_NESTING} levels of calls, powers "
                            "and parenthesised operands, see 'Limits' in the README)", col)
        if isinstance(node, ast.Constant):
            value = node.value
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ExprError(f"only numbers are allowed as literals, not {value!r}", col)
            if isinstance(value, float) and not math.isfinite(value):
                raise ExprError("non-finite number", col)
            if isinstance(value, float) and (value == 0 or abs(value) < 1e-300):
                why = tiny_literal(ast.get_source_segment(self.text, node) or repr(value), value)
                if why:
                    raise ExprError(why, col)
            return Expr.num(value)
        if isinstance(node, ast.Name):
            return self._name(node.id, col)
        if isinstance(node, ast.UnaryOp):
            # a run of signs (- - -x) is one level: fold it iteratively
            negate = False
            cur_u: ast.AST = node
            while isinstance(cur_u, ast.UnaryOp):
                if isinstance(cur_u.op, ast.USub):
                    negate = not negate
                elif not isinstance(cur_u.op, ast.UAdd):
                    raise ExprError("only unary + and - are allowed", getattr(cur_u, "col_offset", 0) + self.lead)
                cur_u = cur_u.operand
            inner = self.visit(cur_u, depth + 1)
            return -inner if negate else inner
        if isinstance(node, ast.BinOp):
            # Walk the left spine iteratively: a long sum a + b + c + ... is a deep left-nested
            # tree, and only real nesting (parentheses, right operands) should count as depth.
            chain: list[ast.BinOp] = []
            cur: ast.AST = node
            while isinstance(cur, ast.BinOp):
                chain.append(cur)
                cur = cur.left
            if len(chain) > MAX_CHAIN:
                raise ExprError(f"expression too long: {len(chain)} operators in one chain (at most {MAX_CHAIN}, "
                                "see 'Limits' in the README)", col)
            acc = self.visit(cur, depth + 1)
            for link in reversed(chain):
                acc = self._binop(link, acc, self.visit(link.right, depth + 1))
            return acc
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name):
                raise ExprError("only plain function names may be called", col)
            name = node.func.id
            if name not in FUNCTIONS:
                raise ExprError(f"unknown function {name!r} (allowed: {', '.join(sorted(FUNCTIONS))})", col)
            if node.keywords:
                raise ExprError("keyword arguments are not allowed", col)
            if any(isinstance(a, ast.Starred) for a in node.args):
                raise ExprError("starred arguments are not allowed", col)
            if len(node.args) != FUNCTIONS[name]:
                raise ExprError(f"{name}() takes {FUNCTIONS[name]} argument(s), got {len(node.args)}", col)
            return Expr.call(name, *(self.visit(a, depth + 1) for a in node.args))
        raise ExprError(f"{type(node).__name__} is not allowed in an expression", col)

    def _binop(self, node: ast.BinOp, lhs: Expr, rhs: Expr) -> Expr:
        col = node.col_offset + self.lead
        kind = self._BINOPS.get(type(node.op))
        if kind is None:
            raise ExprError("only + - * / ** are allowed", col)
        if kind == "+":
            return lhs + rhs
        if kind == "-":
            return lhs - rhs
        if kind == "*":
            return lhs * rhs
        if kind == "/":
            return lhs / rhs
        if rhs.op == "num" and abs(rhs.value) > MAX_EXPONENT:  # type: ignore[arg-type]
            raise ExprError(f"exponent too large (at most {MAX_EXPONENT})", col)
        _check_constant_power(lhs, rhs, col)
        return lhs ** rhs

    def _name(self, name: str, col: int) -> Expr:
        if name.startswith("__"):
            raise ExprError(f"name {name!r} is not allowed", col)
        if name in CONSTANTS:
            return Expr.sym(name)
        if name in FUNCTIONS:
            raise ExprError(f"function {name!r} used without arguments", col)
        if name not in self.names:
            raise ExprError(f"unknown symbol {name!r}", col)
        return Expr.sym(name)


def _check_constant_power(base: Expr, exponent: Expr, col: int) -> None:
    """Reject powers whose exact value would be astronomically large (``9**9**9``).

    SymPy evaluates constant powers exactly, so a constant exponent must stay within
    [-1000, 1000] and a constant power must fit in a float.
    """
    if exponent.symbols() - set(CONSTANTS):
        return
    try:
        e = evaluate(exponent, {})
    except (ValueError, ZeroDivisionError, OverflowError, TypeError):
        raise ExprError("cannot evaluate the constant exponent", col) from None
    if not abs(e) <= MAX_EXPONENT:
        raise ExprError(f"exponent too large (at most {MAX_EXPONENT})", col)
    if base.symbols() - set(CONSTANTS):
        return
    try:
        abs(evaluate(base, {}) ** e)
    except OverflowError:
        raise ExprError("constant power too large", col) from None
    except (ValueError, ZeroDivisionError, TypeError):
        pass  # a domain problem, reported where the value is used
