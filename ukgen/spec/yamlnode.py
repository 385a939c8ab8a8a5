"""Reading YAML with positions: every value knows its file, line, column and key path."""
from __future__ import annotations

import datetime
import keyword
from collections.abc import Set as AbstractSet
import math
import re
from fractions import Fraction
from typing import Any, Iterable

from ruamel.yaml import YAML
from ruamel.yaml.comments import CommentedMap, CommentedSeq, TaggedScalar
from ruamel.yaml.constructor import ConstructorError, DuplicateKeyError, RoundTripConstructor
from ruamel.yaml.nodes import MappingNode, ScalarNode, SequenceNode
from ruamel.yaml.scalarstring import DoubleQuotedScalarString, SingleQuotedScalarString

from ukgen.core.errors import Location, SpecError
from ukgen.spec.expr import Expr, ExprError
from ukgen.spec.parser import parse, tiny_literal
from ukgen.core.limits import MAX_DIGITS, MAX_YAML_DEPTH
from ukgen.spec.yamlscan import prescan

#: What to say when YAML flow style has cut an expression at a comma.
FLOW_HINT = ("YAML flow style ({...} or [...]) ends a value at each comma, so an expression with a "
             "comma (atan2(y, x), min(a, b)) was split: quote the expression or use block style")
#: A YAML anchor ``&name`` (after a blank, a line start or a flow indicator; "R&D" or "a & b" are not).
_ANCHOR = re.compile(r"(?:^|[\s\[{,])&[^\s\[\]{},]", re.M)
#: Characters that start the rest of an expression, not a YAML comment's text.
_OPERATOR_START = tuple("+-*/)(,")

IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
C_KEYWORDS = set(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary".split()
)


class _LiteralError(ConstructorError):
    """A number literal ukgen refuses (too many digits, below the double range), at the scalar's mark."""


class _Constructor(RoundTripConstructor):
    """ruamel's round-trip constructor, refusing integers Python cannot convert (> 4300 digits)
    with the node's position instead of a bare ValueError."""

    def construct_yaml_int(self, node):  # type: ignore[no-untyped-def]
        digits = sum(ch.isdigit() for ch in str(node.value))
        if digits > MAX_DIGITS:
            raise _LiteralError(None, None, f"a number with {digits} digits (at most {MAX_DIGITS}: larger "
                                "numbers are beyond the double range)", node.start_mark)
        return super().construct_yaml_int(node)


    def construct_yaml_float(self, node):  # type: ignore[no-untyped-def]
        value = super().construct_yaml_float(node)
        why = tiny_literal(str(node.value), float(value))
        if why:
            raise _LiteralError(None, None, why, node.start_mark)
        return value


_Constructor.add_constructor("tag:yaml.org,2002:int", _Constructor.construct_yaml_int)
_Constructor.add_constructor("tag:yaml.org,2002:float", _Constructor.construct_yaml_float)


def load_yaml(text: str, filename: str) -> "Node":
    """Parse YAML text into a :class:`Node`; YAML syntax errors become :class:`SpecError`."""
    problem = prescan(text)  # control characters, huge numbers, deep nesting: with their position
    if problem is not None:
        message, line, col = problem
        raise SpecError(f"invalid YAML: {message}", Location(filename, line, col))
    yaml = YAML(typ="rt")
    yaml.Constructor = _Constructor
    yaml.allow_duplicate_keys = False
    yaml.preserve_quotes = True  # so that columns inside quoted expressions can be corrected
    try:
        data = yaml.load(text)
    except RecursionError:
        raise SpecError(f"invalid YAML: nested too deeply (at most {MAX_YAML_DEPTH} levels)",
                        Location(filename, 1, 1)) from None
    except DuplicateKeyError as exc:
        raise _duplicate_key(exc, text, filename) from None
    except _LiteralError as exc:  # a spec error in a well-formed document: with the value's key path
        mark = exc.problem_mark
        line, col = (mark.line + 1, mark.column + 1) if mark is not None else (1, 1)
        try:
            path = _path_at(YAML(typ="rt").compose(text), (line - 1, col - 1))
        except Exception:  # noqa: BLE001 - cannot happen for a document that composed once; keep the message
            path = None
        if path is None:
            raise SpecError(f"invalid YAML: {exc.problem}", Location(filename, line, col)) from None
        raise SpecError(str(exc.problem), Location(filename, line, col), path) from None
    except Exception as exc:  # ruamel raises many types; all are the user's input problem
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        line = mark.line + 1 if mark is not None else None
        col = mark.column + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or f"{type(exc).__name__}: {exc}"[:200]
        if problem == "but found another document":  # ruamel's words after 'expected a single document'
            problem = "a spec is a single YAML document, but a second one starts here ('---' or '...')"
        if line is None:
            line, col = _position_of(exc, text)
        raise SpecError(f"invalid YAML: {problem}", Location(filename, line, col)) from None
    if _ANCHOR.search(text):  # an anchor (and so perhaps an alias inside it): one more pass, only then
        _check_recursive_alias(text, filename)
    return Node(data, filename, "", 1, 1)


def _check_recursive_alias(text: str, filename: str) -> None:
    """An alias inside the node it refers to (``p: &a {m: *a}``): ruamel loads it as ``m: null`` (which a section
    such as ``simulation`` would read as absent) or as a recursive mapping ('unknown key' deep inside it).
    Refused at the anchored node, with the key path of the alias."""
    root = YAML(typ="rt").compose(text)
    stack: list[tuple[Any, str, bool]] = [(root, "", False)]
    open_nodes: set[int] = set()
    done: set[int] = set()
    while stack:
        node, path, leaving = stack.pop()
        if leaving:
            open_nodes.discard(id(node))
            done.add(id(node))
            continue
        if id(node) in open_nodes:
            mark = node.start_mark
            raise SpecError(f"a recursive YAML alias: the value is the node anchored at line {mark.line + 1}, column "
                            f"{mark.column + 1}, which contains it (a spec is a tree: write the value out)",
                            Location(filename, mark.line + 1, mark.column + 1), path)
        if id(node) in done or isinstance(node, ScalarNode):
            continue
        open_nodes.add(id(node))
        stack.append((node, path, True))
        if isinstance(node, MappingNode):
            for knode, vnode in reversed(node.value):
                key = str(knode.value) if isinstance(knode, ScalarNode) else "?"
                stack.append((vnode, f"{path}.{key}" if path else key, False))
        elif isinstance(node, SequenceNode):
            stack.extend((item, f"{path}[{i}]", False) for i, item in reversed(list(enumerate(node.value))))


def _duplicate_key(exc: DuplicateKeyError, text: str, filename: str) -> SpecError:
    """A key written twice in one mapping, at the second one, with its key path (``robots[1].mass``)
    and the line of the first (ruamel says only 'found duplicate key')."""
    mark = exc.problem_mark
    line, col = (mark.line + 1, mark.column + 1) if mark is not None else (1, 1)
    found = None
    try:
        yaml = YAML(typ="rt")
        found = _find_key(yaml.compose(text), (line - 1, col - 1))
    except Exception:  # noqa: BLE001 - the text already failed to load: fall back to ruamel's words
        found = None
    if found is None:
        problem = getattr(exc, "problem", None) or str(exc)
        return SpecError(f"invalid YAML: {problem}", Location(filename, line, col))
    path, key, first = found
    where = f"line {first[0] + 1}" if first[0] + 1 != line else f"column {first[1] + 1}"
    shown = repr(key) if not key.startswith("<") else key
    return SpecError(f"duplicate key {shown} (first written at {where}): a key may appear only once in a "
                     "mapping", Location(filename, line, col), path)


def _find_key(root: Any, at: tuple[int, int]) -> tuple[str, str, tuple[int, int]] | None:
    """(key path, key, (line, column) of its first occurrence) of the mapping key written at ``at``
    (0-based) in a composed YAML tree, or None."""
    stack: list[tuple[Any, str]] = [(root, "")]
    seen: set[int] = set()
    while stack:
        node, path = stack.pop()
        if id(node) in seen:  # an alias: the same node again
            continue
        seen.add(id(node))
        if isinstance(node, MappingNode):
            firsts: dict[str, tuple[int, int]] = {}
            for knode, vnode in node.value:
                scalar = isinstance(knode, ScalarNode)
                key = str(knode.value) if scalar else f"<a {type(knode).__name__[:-4].lower()} as a key>"
                kpos = (knode.start_mark.line, knode.start_mark.column)
                child = (f"{path}.{key}" if path else key) if scalar else path
                if kpos == at and key in firsts:
                    return child, key, firsts[key]
                firsts.setdefault(key, kpos)
                stack.append((vnode, child))
        elif isinstance(node, SequenceNode):
            stack.extend((item, f"{path}[{i}]") for i, item in enumerate(node.value))
    return None


def _path_at(root: Any, at: tuple[int, int]) -> str | None:
    """The key path of the scalar value written at ``at`` (0-based line, column) in a composed tree."""
    stack: list[tuple[Any, str]] = [(root, "")]
    seen: set[int] = set()
    while stack:
        node, path = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, ScalarNode):
            if (node.start_mark.line, node.start_mark.column) == at:
                return path
        elif isinstance(node, MappingNode):
            for knode, vnode in node.value:
                key = str(knode.value) if isinstance(knode, ScalarNode) else "?"
                stack.append((vnode, f"{path}.{key}" if path else key))
        elif isinstance(node, SequenceNode):
            stack.extend((item, f"{path}[{i}]") for i, item in enumerate(node.value))
    return None


def _position_of(exc: Exception, text: str) -> tuple[int, int]:
    """A ruamel ReaderError knows its character offset; anything else is placed at the start."""
    pos = getattr(exc, "position", None)
    if isinstance(pos, int) and 0 <= pos <= len(text):
        return text.count("\n", 0, pos) + 1, pos - (text.rfind("\n", 0, pos) + 1) + 1
    return 1, 1


class Node:
    """A YAML value with the place it came from."""

    def __init__(self, value: Any, file: str, path: str, line: int | None, col: int | None,
                 comment: str | None = None, flow: bool = False) -> None:
        self.file = file
        self.path = path
        self.line = line
        self.col = col
        self.comment = comment  # a YAML comment written after the value on its line
        self.flow = flow  # the value sits inside a flow collection ({...} or [...])
        if isinstance(value, TaggedScalar):  # `!!str 2` is the string '2'; other tags are not ours
            if str(value.tag.value) != "tag:yaml.org,2002:str":
                raise self.error(f"YAML tag {value.tag.value!r} is not supported (write the plain value)")
            value = str(value.value)
        self.value = value

    # -- errors ---------------------------------------------------------
    @property
    def loc(self) -> Location:
        return Location(self.file, self.line, self.col)

    def error(self, message: str, col_offset: int = 0) -> SpecError:
        col = None if self.col is None else self.col + col_offset
        return SpecError(message, Location(self.file, self.line, col), self.path)

    # -- structure --------------------------------------------------------
    def is_map(self) -> bool:
        return isinstance(self.value, dict)

    def is_seq(self) -> bool:
        return isinstance(self.value, list)

    def mapping(self, required: Iterable[str] = (), optional: Iterable[str] = ()) -> dict[str, "Node"]:
        """The children of a mapping; unknown or missing keys are errors."""
        if not isinstance(self.value, dict):
            if not self.path:  # the document itself: say what it should hold
                keys = ", ".join(list(required) + list(optional))
                raise self.error(f"the document root: expected a mapping of the spec's sections ({keys}), "
                                 f"got {_kind(self.value)}")
            raise self.error(f"expected a mapping, got {_kind(self.value)}")
        req, opt = list(required), list(optional)
        known = set(req) | set(opt)
        out: dict[str, Node] = {}
        for key in self.value:
            if not isinstance(key, str):
                raise self.error(f"keys must be strings, got {key!r}")
            kline, kcol = _pos(self.value, key, "key")
            flow = self.flow or _is_flow(self.value)
            if key not in known:
                hint = f" (expected one of: {', '.join(sorted(known))})" if known else ""
                if flow and not IDENT.match(key) and self.value[key] is None:
                    hint += f"; {FLOW_HINT}"
                raise SpecError(f"unknown key {key!r}{hint}", Location(self.file, kline, kcol), self._child(key))
            vline, vcol = _pos(self.value, key, "value")
            if self.value[key] is None:  # an empty value has no position of its own: use the key's
                vline, vcol = kline, kcol
            out[key] = Node(self.value[key], self.file, self._child(key), vline or kline, vcol or kcol,
                            _comment(self.value, key, vline or kline), flow)
        missing = [k for k in req if k not in out]
        if missing:
            raise self.error(f"missing required key {missing[0]!r}")
        return out

    def seq(self, min_len: int = 0, length: int | None = None) -> list["Node"]:
        if not isinstance(self.value, list):
            raise self.error(f"expected a list, got {_kind(self.value)}")
        if length is not None and len(self.value) != length:
            unbalanced = any(isinstance(v, str) and v.count("(") != v.count(")") for v in self.value)
            hint = f"; {FLOW_HINT}" if unbalanced and (self.flow or _is_flow(self.value)) else ""
            raise self.error(f"expected a list of {length} item(s), got {len(self.value)}{hint}")
        if len(self.value) < min_len:
            raise self.error(f"expected at least {min_len} item(s), got {len(self.value)}")
        items = []
        for i, v in enumerate(self.value):
            line, col = self.line, self.col
            if isinstance(self.value, CommentedSeq):
                try:
                    li, ci = self.value.lc.item(i)
                    line, col = li + 1, ci + 1
                except (KeyError, TypeError, AttributeError):
                    pass
            items.append(Node(v, self.file, f"{self.path}[{i}]", line, col, _comment(self.value, i, line),
                              self.flow or _is_flow(self.value)))
        return items

    def _child(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    # -- scalars ----------------------------------------------------------
    def string(self) -> str:
        if not isinstance(self.value, str):
            raise self.error(f"expected a string, got {_kind(self.value)}")
        return str(self.value)

    def identifier(self, what: str = "name") -> str:
        s = self.string()
        if not s.isascii():
            bad = next(ch for ch in s if not ch.isascii())
            raise self.error(f"{what} {s!r} is not a valid identifier: non-ASCII character {bad!r} "
                             f"U+{ord(bad):04X} (names are ASCII letters, digits and '_')")
        if not IDENT.match(s) or s in C_KEYWORDS or keyword.iskeyword(s) or len(s) > 63:
            raise self.error(f"{what} {s!r} is not a valid identifier (letters, digits, '_'; not a C or Python keyword)")
        return s

    def integer(self, lo: int | None = None, hi: int | None = None) -> int:
        if isinstance(self.value, bool) or not isinstance(self.value, int):
            raise self.error(f"expected an integer, got {_kind(self.value)}")
        v = int(self.value)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.error(f"expected an integer in [{lo}, {hi}], got {v}")
        return v

    def number(self, positive: bool = False, nonnegative: bool = False) -> float:
        """A plain number (a constant expression such as ``1/3`` or ``2*pi`` is accepted)."""
        v = self.value
        if isinstance(v, bool):
            raise self.error("expected a number, got a boolean")
        if isinstance(v, (int, float)):
            x = float(v)
        elif isinstance(v, str):
            x = evaluate_constant(self.expr(()), self)
        else:
            raise self.error(f"expected a number, got {_kind(v)}")
        if not math.isfinite(x):
            raise self.error("expected a finite number")
        if positive and not x > 0:
            raise self.error(f"expected a positive number, got {x:g}")
        if nonnegative and x < 0:
            raise self.error(f"expected a non-negative number, got {x:g}")
        return x

    def expr(self, names: Iterable[str]) -> Expr:
        """Parse the value as an expression over ``names`` (numbers are expressions too)."""
        v = self.value
        if isinstance(v, bool):
            raise self.error("expected an expression, got a boolean")
        if isinstance(v, int):
            return Expr.num(int(v))
        if isinstance(v, float):
            if not math.isfinite(v):
                raise self.error("expected a finite number")
            return Expr.num(Fraction(repr(float(v))))
        if not isinstance(v, str):
            raise self.error(f"expected an expression, got {_kind(v)}")
        self._check_comment()
        try:
            return parse(str(v), names)
        except ExprError as exc:
            offset = 0
            if "\n" not in str(v):
                offset = exc.col + (1 if isinstance(v, (DoubleQuotedScalarString, SingleQuotedScalarString)) else 0)
            message = str(exc)
            if self.flow and str(v).count("(") != str(v).count(")"):
                message += f"; {FLOW_HINT}"
            raise self.error(message, offset) from None

    def _check_comment(self) -> None:
        """A YAML comment that reads like the rest of the expression (``h: x1 # + x2``) is an error:
        YAML drops everything after `` #``."""
        if self.comment is None:
            return
        text = self.comment.lstrip("#").strip()
        if text.startswith(_OPERATOR_START):
            raise self.error(f"the text after ' #' ({self.comment.strip()!r}) is a YAML comment and is not part of "
                             "the expression; '#' cannot appear in an expression (remove it, or put the "
                             "comment in words)")


def evaluate_constant(e: Expr, node: Node) -> float:
    """Evaluate an expression without symbols (other than ``pi``) to a float."""
    from ukgen.spec.numeric import evaluate

    try:
        return float(evaluate(e, {}))
    except (ValueError, ZeroDivisionError, OverflowError, TypeError) as exc:
        raise node.error(f"cannot evaluate constant: {exc}") from None


def _is_flow(v: Any) -> bool:
    fa = getattr(v, "fa", None)
    try:
        return bool(fa is not None and fa.flow_style())
    except (TypeError, AttributeError):
        return False


def _comment(container: Any, key: Any, line: int | None) -> str | None:
    """The text of a comment that follows the value at ``key`` on the value's own line."""
    ca = getattr(container, "ca", None)
    entry = ca.items.get(key) if ca is not None else None
    if not entry or line is None:
        return None
    stack = list(entry)
    while stack:
        tok = stack.pop(0)
        if isinstance(tok, list):
            stack.extend(tok)
        elif tok is not None and hasattr(tok, "value") and getattr(getattr(tok, "start_mark", None), "line", -1) == line - 1:
            return str(tok.value).split("\n")[0]
    return None


def _pos(m: Any, key: str, which: str) -> tuple[int | None, int | None]:
    if isinstance(m, CommentedMap):
        try:
            li, ci = (m.lc.key(key) if which == "key" else m.lc.value(key))
            return li + 1, ci + 1
        except (KeyError, TypeError, AttributeError):
            return None, None
    return None, None


def _kind(v: Any) -> str:
    if v is None:
        return "nothing (null)"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, dict):
        return "a mapping"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, str):
        return f"the string {str(v)!r}"[:80]
    if isinstance(v, (int, float)):
        return f"the number {v}"
    if isinstance(v, AbstractSet):
        return "a set (!!set)"
    if isinstance(v, (bytes, bytearray)):
        return "bytes (!!binary data)"
    if isinstance(v, (datetime.date, datetime.datetime)):
        return f"date {v} (YAML reads an unquoted yyyy-mm-dd as a date)"
    return type(v).__name__
