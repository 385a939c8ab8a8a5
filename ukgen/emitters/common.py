"""Shared pieces of the emitters: templates, name tables, statement printing."""
from __future__ import annotations

from importlib import resources
from pathlib import PurePath
from typing import Callable

import jinja2
import sympy as sp

from ..controller import Plan, parse_ref, ref
from .printers import balanced_sum

#: How each placeholder array is indexed: 'flat' arrays of given row length, or 1-D.
ArrayIndex = Callable[[str, tuple[int, ...]], str]


def environment() -> jinja2.Environment:
    """A strict Jinja environment over the templates shipped in ``ukgen.templates``."""
    root = resources.files("ukgen.templates")
    return jinja2.Environment(
        loader=jinja2.FunctionLoader(lambda name: (root / name).read_text(encoding="utf-8")),
        undefined=jinja2.StrictUndefined, keep_trailing_newline=True, trim_blocks=True,
        lstrip_blocks=True, autoescape=False,
    )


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
    names.update({sp.Symbol(c): scalar("const", c) for c in ("RANK_TOL", "ZERO_TOL")})
    fast = [st for prog in plan.fast.values() if prog is not None for st in prog.factor + prog.solve]
    for stmts in (plan.control_kernel.outputs, plan.constraints_kernel.outputs, plan.pre, plan.post, fast):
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


def force_terms(plan: Plan, names: dict[sp.Symbol, str]) -> dict[str, list]:
    """tau_j = p1_j - gain (Mb u)_j. A diagonal Mb is folded into the gain once per distinct mass,
    ``gm_g = gain * m_g``, so tau_j = p1_j - gm_g u_j (two products per coordinate become one).
    Returns ``{'scaled': [(gm, mass)], 'terms': [(p1_j, factor, vector_j)]}``."""
    if plan.mass_mode != "diag":
        return {"scaled": [], "terms": [(names[ref("p1", j)], "gain", names[ref("v", j)]) for j in range(plan.n)]}
    group: dict[int, str] = {}
    scaled, terms = [], []
    for j in range(plan.n):
        r = plan.mass_rep[j]
        if r not in group:
            group[r] = f"gm_{len(group)}"
            scaled.append((group[r], names[ref("mass", r, r)]))
        terms.append((names[ref("p1", j)], group[r], names[ref("u", j)]))
    return {"scaled": scaled, "terms": terms}


def header_comment(version: str, spec_file: str, spec_sha256: str) -> list[str]:
    """The first lines of every generated file: no timestamps, so output is reproducible."""
    return [
        f"Generated by ukgen {version} from {PurePath(spec_file).name}",
        f"spec sha256 {spec_sha256}",
        "Do not edit: regenerate with `ukgen build`.",
    ]
