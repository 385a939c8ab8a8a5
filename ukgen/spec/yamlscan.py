"""A fast scan of a spec's raw text before YAML parsing, for problems the YAML library reports
without a position (or only after a long time): control characters such as NUL and nesting deep enough to exhaust the
parser's recursion. Every finding carries its 1-based line and column (in characters).
"""
from __future__ import annotations

import re

from ukgen.core.limits import MAX_YAML_DEPTH

_CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x84\x86-\x9f\ud800-\udfff\ufffe\uffff]")


def _line_col(text: str, pos: int) -> tuple[int, int]:
    return text.count("\n", 0, pos) + 1, pos - (text.rfind("\n", 0, pos) + 1) + 1


def prescan(text: str) -> tuple[str, int, int] | None:
    """``(message, line, col)`` of the first problem, or None."""
    m = _CONTROL.search(text)
    if m:
        return (f"control character U+{ord(m.group()):04X} is not allowed in a spec", *_line_col(text, m.start()))
    return _nesting(text)


def _nesting(text: str) -> tuple[str, int, int] | None:
    """Where block indentation plus flow brackets first nest deeper than MAX_YAML_DEPTH."""
    indents: list[int] = []
    flow = 0
    quote = ""
    for lineno, line in enumerate(text.split("\n"), start=1):
        i = 0
        if not quote and flow == 0:
            stripped = line.lstrip(" ")
            if stripped and not stripped.startswith("#"):
                col = len(line) - len(stripped)
                while indents and indents[-1] >= col:
                    indents.pop()
                indents.append(col)
                while stripped.startswith("- ") or stripped == "-":  # compact nested sequences: - - - x
                    col += 2
                    indents.append(col)
                    stripped = stripped[2:].lstrip(" ")
                if len(indents) > MAX_YAML_DEPTH:
                    return _deep(lineno, col + 1)
        prev = " "
        while i < len(line):
            ch = line[i]
            if quote == "'":
                if ch == "'":
                    if line[i + 1:i + 2] == "'":
                        i += 1
                    else:
                        quote = ""
            elif quote == '"':
                if ch == "\\":
                    i += 1
                elif ch == '"':
                    quote = ""
            elif ch == "#" and prev in " \t":
                break
            elif ch in "'\"" and (prev in " \t[{,:" or i == 0):
                quote = ch
            elif ch in "[{":
                flow += 1
                if len(indents) + flow > MAX_YAML_DEPTH:
                    return _deep(lineno, i + 1)
            elif ch in "]}":
                flow = max(flow - 1, 0)
            prev = ch
            i += 1
    return None


def _deep(line: int, col: int) -> tuple[str, int, int]:
    return (f"nested too deeply (at most {MAX_YAML_DEPTH} levels of mappings and lists)", line, col)
