"""Static operation counts of generated C: operators and calls per function body (loops not
unrolled), and the count the generator wrote into the file."""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Iterable


_C_KEYWORDS = {"if", "else", "for", "while", "do", "switch", "case", "default", "return", "break", "continue",
               "goto", "sizeof", "static", "const", "volatile", "extern", "register", "inline", "restrict",
               "struct", "union", "enum", "typedef", "void", "char", "short", "int", "long", "float", "double",
               "signed", "unsigned", "_Bool"}
_TYPE_WORDS = {"void", "char", "short", "int", "long", "float", "double", "signed", "unsigned", "_Bool", "const",
               "volatile", "restrict", "size_t", "struct"}
_TOKEN = re.compile(r"""
    (?P<num>(?:0[xX][0-9a-fA-F]+|(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)[uUlLfF]*)
  | (?P<id>[A-Za-z_]\w*)
  | (?P<op>->|\+\+|--|<<=|>>=|\+=|-=|\*=|/=|%=|&=|\|=|\^=|==|!=|<=|>=|&&|\|\||<<|>>|[-+*/%=<>!&|^~?:;,.(){}\[\]])
  | (?P<ws>\s+)
""", re.X)
MATH_FUNCTIONS = {f + s for f in ("sqrt", "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh",
                                  "tanh", "exp", "log", "pow", "fabs", "fmin", "fmax", "copysign", "hypot", "floor",
                                  "ceil", "fma", "cbrt", "log10", "log2", "exp2", "expm1", "log1p", "isfinite",
                                  "isnan", "isinf") for s in ("", "f")}


@dataclass
class OpCount:
    function: str
    add: int = 0
    sub: int = 0
    mul: int = 0
    div: int = 0
    math_calls: int = 0
    other_calls: int = 0

    @property
    def arith(self) -> int:
        return self.add + self.sub + self.mul + self.div

    @property
    def total(self) -> int:
        return self.arith + self.math_calls + self.other_calls


def _strip_c(src: str) -> str:
    src = re.sub(r"/\*.*?\*/", " ", src, flags=re.S)
    src = re.sub(r"//[^\n]*", " ", src)
    src = re.sub(r'"(\\.|[^"\\])*"', '""', src)
    src = re.sub(r"'(\\.|[^'\\])*'", "0", src)
    return "\n".join("" if ln.lstrip().startswith("#") else ln for ln in src.splitlines())


def _tokens(src: str) -> list[tuple[str, str]]:
    out, pos = [], 0
    while pos < len(src):
        m = _TOKEN.match(src, pos)
        if m is None:
            out.append(("op", src[pos]))
            pos += 1
            continue
        pos = m.end()
        if m.lastgroup != "ws":
            out.append((m.lastgroup, m.group()))
    return out


def count_ops(c_source: str, type_names: Iterable[str] = ()) -> list[OpCount]:
    """Static operator and call counts of every function body in a C source file."""
    toks = _tokens(_strip_c(c_source))
    types = _TYPE_WORDS | set(type_names) | {v for k, v in toks if k == "id" and v.endswith(("_real", "_params", "_t"))}
    counts: list[OpCount] = []
    i, depth = 0, 0
    while i < len(toks):
        kind, v = toks[i]
        if v == "{" and depth == 0 and i > 0 and toks[i - 1][1] == ")":
            # function definition: find the name before the matching "("
            j, par = i - 1, 0
            while j >= 0:
                if toks[j][1] == ")":
                    par += 1
                elif toks[j][1] == "(":
                    par -= 1
                    if par == 0:
                        break
                j -= 1
            fname = toks[j - 1][1] if j > 0 else "?"
            k, d = i + 1, 1
            while k < len(toks) and d:
                d += {"{": 1, "}": -1}.get(toks[k][1], 0)
                k += 1
            counts.append(_count_body(fname, toks[i + 1:k - 1], types))
            i = k
            continue
        if v == "{":
            depth += 1
        elif v == "}":
            depth -= 1
        i += 1
    return counts


def _count_body(fname: str, toks: list[tuple[str, str]], types: set[str]) -> OpCount:
    oc = OpCount(fname)
    for n, (kind, v) in enumerate(toks):
        prev = toks[n - 1] if n else ("op", "{")
        operand_before = (prev[0] == "num" or (prev[0] == "id" and prev[1] not in _C_KEYWORDS
                                               and prev[1] not in types) or prev[1] in (")", "]"))
        if v in ("+", "+="):
            oc.add += 1 if (v == "+=" or operand_before) else 0
        elif v in ("-", "-="):
            oc.sub += 1
        elif v in ("*", "*="):
            oc.mul += 1 if (v == "*=" or operand_before) else 0
        elif v in ("/", "/="):
            oc.div += 1
        elif kind == "id" and n + 1 < len(toks) and toks[n + 1][1] == "(" and v not in _C_KEYWORDS \
                and v not in types:
            if v in MATH_FUNCTIONS:
                oc.math_calls += 1
            else:
                oc.other_calls += 1
    return oc


def generator_op_count(c_source: str) -> int | None:
    """The op count the generator wrote into the file, if it did (e.g. ``op count: 1234``)."""
    m = re.search(r"(?i)\bop(?:eration)?s?[ _-]*count\b\D{0,40}?(\d+)", c_source) or \
        re.search(r"(?i)(\d+)\s+(?:arithmetic\s+)?operations\b", c_source)
    return int(m.group(1)) if m else None


