"""Memoising SymPy work over expressions that differ only in their symbols' names.

A formation repeats the same constraint (and the same entries of ``A``, ``b``, ``c``) for every
pair of robots, with other coordinates in it. :func:`canonical` renames the free symbols of a
tuple of expressions to fixed names *in the same relative order* (so SymPy's canonical ordering
of the arguments of every sum and product is the same, and every order-dependent choice that a
rewrite makes is the same); a result computed once on the canonical form is then mapped back to
each instance by the inverse renaming. The renamed symbols keep their assumptions.
"""
from __future__ import annotations

from typing import Callable, Hashable, Iterable

import sympy as sp

_NAMES: list[sp.Symbol] = []


def _name(i: int) -> str:
    return f"_c{i:07d}"


def canonical(exprs: Iterable[sp.Basic], extra: Iterable[sp.Symbol] = ()) -> \
        tuple[tuple[sp.Basic, ...], dict[sp.Symbol, sp.Symbol], dict[sp.Symbol, sp.Symbol]] | None:
    """``(renamed expressions, forward map, inverse map)``, or None when a free symbol is neither a
    plain ``Symbol`` nor a ``Dummy`` (nothing is memoised then). Dummies are not renamed: they sort
    before every Symbol whatever the names. ``extra``: symbols to rename as
    well (those a computation will introduce, e.g. the velocity of a coordinate)."""
    exprs = tuple(exprs)
    syms: set[sp.Symbol] = set(extra)
    for e in exprs:
        syms |= e.free_symbols
    syms = {s for s in syms if not isinstance(s, sp.Dummy)}  # kept as they are (they sort apart)
    if any(type(s) is not sp.Symbol for s in syms):
        return None
    ordered = sorted(syms, key=lambda s: s.name)
    if len({s.name for s in ordered}) != len(ordered):  # same name, other assumptions: no memo
        return None
    fwd = {s: sp.Symbol(_name(i), **s.assumptions0) for i, s in enumerate(ordered)}
    inv = {v: s for s, v in fwd.items()}
    return tuple(rename(e, fwd) for e in exprs), fwd, inv


def rename(e: sp.Basic, mapping: dict[sp.Symbol, sp.Symbol]) -> sp.Basic:
    """``e`` with symbols renamed and *nothing re-evaluated*: every node keeps its arguments in
    their order and form (``xreplace`` would rebuild ``2*(x - y)``, which factor_terms makes on
    purpose, as ``2*x - 2*y``)."""
    done: dict[int, sp.Basic] = {}  # by id: equal-comparing nodes of other forms stay apart
    stack: list[tuple[sp.Basic, bool]] = [(e, False)]
    while stack:
        node, ready = stack.pop()
        if id(node) in done:
            continue
        if node.is_Atom or not node.args:
            done[id(node)] = mapping.get(node, node) if isinstance(node, sp.Symbol) else node  # type: ignore[call-overload]
            continue
        if not ready:
            stack.append((node, True))
            stack.extend((a, False) for a in node.args if id(a) not in done)
            continue
        args = tuple(done[id(a)] for a in node.args)
        if all(x is y for x, y in zip(args, node.args)):
            done[id(node)] = node
        elif isinstance(node, sp.core.operations.AssocOp):
            done[id(node)] = node._from_args(args)
        elif isinstance(node, (sp.Pow, sp.Function)):
            done[id(node)] = node.func(*args, evaluate=False)
        else:
            done[id(node)] = node.func(*args)
    return done[id(e)]


class _Identity(dict):
    def __missing__(self, key):
        return key


class Memo:
    """``memo(fn, exprs, extra, key)``: ``fn(canonical exprs, forward map)`` computed once per
    canonical form and mapped back to ``exprs``' symbols; fn returns a tuple of expressions.
    ``key(forward map)``: what else the result depends on (e.g. which renamed symbol is the
    velocity of which coordinate), in renamed symbols."""

    def __init__(self) -> None:
        self.cache: dict[Hashable, tuple[sp.Basic, ...]] = {}
        self.hits = 0

    def __call__(self, fn: Callable[[tuple[sp.Basic, ...], dict], tuple[sp.Basic, ...]], exprs: tuple[sp.Basic, ...],
                 extra: Iterable[sp.Symbol] = (), key: Callable[[dict], Hashable] | None = None) -> tuple[sp.Basic, ...]:
        c = canonical(exprs, extra)
        if c is None:
            return fn(exprs, _Identity())
        cexprs, fwd, inv = c
        k = (cexprs, tuple(sorted(fwd.values(), key=lambda s: s.name)), key(fwd) if key else None)
        out = self.cache.get(k)
        if out is None:
            out = fn(cexprs, fwd)
            self.cache[k] = out
        else:
            self.hits += 1
        return tuple(rename(e, inv) for e in out)
