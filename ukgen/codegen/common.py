"""Shared pieces of the emitters: templates, name tables, statement printing."""
from __future__ import annotations

import re
from importlib import resources
from pathlib import PurePath
from typing import Callable, Iterable

import jinja2
import sympy as sp

from ukgen.synthesis.controller import GAIN, Plan, parse_ref, ref
from ukgen.codegen.printers import balanced_sum
from ukgen.spec.reserved import reserved_c_names  # noqa: F401 - re-exported for the spec loader

#: Characters left as they are in comments and docstrings: no quote, backslash, '*', '/', '?'
#: (``*/``, ``/*``, trigraphs, escapes), no '{' (template syntax), no control character. '%' is
#: kept, so escaping twice changes nothing.
_COMMENT_SAFE = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789 _.,:;+=()[]@!$^~|'#&<>%`-")
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def comment_text(text: object) -> str:
    """``text`` made safe inside a C ``/* */`` or ``//`` comment, a Python ``#`` comment and a
    Python docstring: every character outside a conservative ASCII set (newlines, quotes,
    backslashes, ``*``, ``/``, ``?``, ``{``, non-ASCII) is written as ``%XX`` per UTF-8 byte, as in
    a URL, so the text stays readable and cannot end the comment or string it is in."""
    return "".join(ch if ch in _COMMENT_SAFE else "".join(f"%{b:02X}" for b in ch.encode("utf-8", "surrogatepass"))
                   for ch in str(text))


def py_string(text: object) -> str:
    """A double-quoted, pure-ASCII Python string literal whose value is ``text``."""
    out = []
    for ch in str(text):
        o = ord(ch)
        if ch in "\\\"":
            out.append("\\" + ch)
        elif 32 <= o < 127:
            out.append(ch)
        else:
            out.append(f"\\x{o:02x}" if o < 0x100 else f"\\u{o:04x}" if o < 0x10000 else f"\\U{o:08x}")
    return '"' + "".join(out) + '"'


def c_string(text: object) -> str:
    """A C string literal whose bytes are ``text`` in UTF-8: quotes, backslashes, ``?`` (trigraphs)
    and every byte outside printable ASCII as three-digit octal escapes."""
    out = []
    for b in str(text).encode("utf-8", "surrogatepass"):
        out.append(chr(b) if 32 <= b < 127 and chr(b) not in "\\\"?" else f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def identifier(name: object) -> str:
    """``name`` if it is a plain C and Python identifier, else ValueError: every name printed as
    code (not in a comment or string) passes through here, whatever the spec loader checked."""
    if not isinstance(name, str) or not _IDENT.match(name) or len(name) > 63:
        raise ValueError(f"internal: {name!r} is not an identifier; refusing to print it as code")
    return name


def check_identifiers(names: Iterable[object]) -> None:
    """Every spec name the emitters print as code (spec name, parameters) is an identifier."""
    for nm in names:
        identifier(nm)

#: How each placeholder array is indexed: 'flat' arrays of given row length, or 1-D.
ArrayIndex = Callable[[str, tuple[int, ...]], str]


def environment() -> jinja2.Environment:
    """A strict Jinja environment over the templates shipped in ``ukgen.templates``."""
    root = resources.files("ukgen.templates")
    env = jinja2.Environment(
        loader=jinja2.FunctionLoader(lambda name: (root / name).read_text(encoding="utf-8")),
        undefined=jinja2.StrictUndefined, keep_trailing_newline=True, trim_blocks=True,
        lstrip_blocks=True, autoescape=False,
    )
    env.filters.update(comment=comment_text, pystr=py_string, cstr=c_string, ident=identifier)
    return env


def name_table(plan: Plan, scalar: Callable[[str, object], str], array: ArrayIndex,
               temps: list[sp.Symbol]) -> dict[sp.Symbol, str]:
    """Map every symbol a plan can print to its spelling in the target language.

    ``scalar(kind, x)`` spells inputs: kind is 't', 'q', 'qd', 'param' or 'alpha'.
    """
    names: dict[sp.Symbol, str] = {plan.t: scalar("t", None)}
    names.update({s: scalar("q", j) for j, s in enumerate(plan.q)})
    names.update({s: scalar("qd", j) for j, s in enumerate(plan.qd)})
    names.update({s: scalar("param", nm) for nm, s in plan.params.items()})
    names.update({s: scalar("alpha", a) for a, s in enumerate(plan.alpha)})
    temps = list(temps) + [s for prog in plan.fast.values() if prog is not None for s in prog.temps]
    names.update({s: s.name for s in temps})
    names.update({sp.Symbol(c): scalar("const", c) for c in ("COND_TOL",)})
    fast = [st for prog in plan.fast.values() if prog is not None for st in prog.factor + prog.solve]
    names[GAIN] = "gain"
    for stmts in (plan.control_kernel.outputs, plan.constraints_kernel.outputs, plan.pre, plan.post, plan.tail, fast):
        for lhs, rhs in stmts:
            for s in {lhs} | rhs.free_symbols:
                r = parse_ref(s)  # type: ignore[arg-type]
                if r is not None and s not in names:
                    names[s] = array(*r)  # type: ignore[index]
    return names


def print_statements(stmts: list[tuple[sp.Symbol, sp.Expr]], names: dict[sp.Symbol, str],
                     doprint: Callable[[sp.Expr], str], fmt: str) -> list[str]:
    """Print ``lhs = rhs`` lines with a format such as ``'{lhs} = {rhs};'``."""
    return [fmt.format(lhs=names[lhs], rhs=doprint(rhs)) for lhs, rhs in stmts]


def fast_paths(plan: Plan, printer: Callable[[list[tuple[sp.Symbol, sp.Expr]]], list[str]],
               doprint: Callable[[sp.Basic], str]) -> dict[str, dict[str, list[str]] | None]:
    """Printed straight-line solves: ``{'S1': {'factor': [...], 'test': '...', 'solve': [...]}, ...}``."""
    out: dict[str, dict[str, list[str]] | None] = {}
    for name, prog in plan.fast.items():
        out[name] = None if prog is None else {"factor": printer(prog.factor), "solve": printer(prog.solve),
                                               "test": doprint(prog.test)}
    return out


def tail_sums(plan: Plan, names: dict[sp.Symbol, str]) -> dict[str, str]:
    """``||beta||^2`` and ``phi = alpha_hat . phi_hat`` as balanced sums, spelled alike in C and
    NumPy so both round the same way."""
    return {
        "beta_norm2": balanced_sum([f"{names[ref('beta', i)]} * {names[ref('beta', i)]}" for i in range(plan.k)]),
        "phi": balanced_sum([f"alpha_hat[{a}] * {names[ref('ph', a)]}" for a in range(plan.nalpha)]),
    }


def mass_checks(plan: Plan) -> list[sp.Symbol]:
    """What is tested for positive definiteness: each distinct diagonal mass, or the leading
    principal minors of a symbolic Mb (a run-time Mb is tested by its factorisation)."""
    if plan.mass_mode == "diag":
        return [ref("mass", j, j) for j in sorted(set(plan.mass_rep))]
    return [ref("mpd", g) for g in range(plan.nmpd)]


def header_comment(version: str, spec_file: str, spec_sha256: str) -> list[str]:
    """The first lines of every generated file: no timestamps, so output is reproducible. The
    file name is the user's: escaped by :func:`comment_text` (and the templates escape again)."""
    return [comment_text(line) for line in (
        f"Generated by ukgen {version} from {PurePath(spec_file).name}",
        f"spec sha256 {spec_sha256}",
        "Do not edit: regenerate with `ukgen build`.",
    )]


def shared_patterns(plan: Plan) -> tuple[list[tuple[str, "object", list[str]]], dict[str, str]]:
    """The looped routine's index tables: ``[(id, SparsePattern, [systems using it])]`` (one when S1
    and S2 have the same pattern, as with a diagonal Mb) and ``{system: id}``."""
    tables: list[tuple[str, object, list[str]]] = []
    which: dict[str, str] = {}
    for S in ("S2", "S1"):
        pat = plan.pattern[S]
        for tid, other, users in tables:
            if other == pat:
                users.append(S)
                which[S] = tid
                break
        else:
            tid = f"pattern{len(tables)}"
            tables.append((tid, pat, [S]))
            which[S] = tid
    return tables, which


def packed_entries(plan: Plan, S: str, names: dict[sp.Symbol, str]) -> tuple[list[tuple[int, str]], list[tuple[int, str]]]:
    """What fills the looped routine's input: ``(position, local)`` of each strictly lower entry of
    ``S`` in its elimination order (positions of the pattern) and ``(row, local)`` of the diagonal."""
    where = plan.pattern[S].position()
    entries = plan.permuted_entries(S)
    return (sorted((where[(i, l)], names[s]) for (i, l), s in entries if i != l),
            sorted((i, names[s]) for (i, l), s in entries if i == l))
