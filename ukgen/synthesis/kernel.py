"""CSE'd straight-line kernels: the expression work shared by every emitter.

``cse`` turns the controller's outputs (entries of A, b, c, the mass matrix, ...) into
temporaries and outputs, after exact rewrites that save operations: common factors out of sums,
sin/cos of a sum from sin/cos of its parts, library calls in temporaries of their own and
scheduled first. ``count_ops`` counts operations as the printers emit them.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ukgen.symbolic.canonical import Memo


def count_ops(e: sp.Basic) -> int:
    """Arithmetic operations and function calls in an expression tree, as emitted: a sum or
    product of m terms is m - 1 operations, a power x**k with 1 < |k| <= 4 is |k| - 1 products
    (plus a division when k < 0), any other power or function call is one operation. A term
    ``-x*y`` of a sum costs what ``x*y`` does (the sum is printed as ``P - N``), and a sum of
    negative terms only is one negation more."""
    total = 0
    stack: list[tuple[sp.Basic, bool]] = [(e, False)]
    while stack:
        node, in_sum = stack.pop()
        if node.is_Atom:
            continue
        args = node.args
        if node.is_Add:
            total += len(args) - 1 + all(a.could_extract_minus_sign() for a in args)
        elif node.is_Mul:
            total += len(args) - 1 - (in_sum and args[0] == -1)
        elif node.is_Pow:
            ex = node.exp
            if ex.is_Integer and 1 < abs(int(ex)) <= 4:
                total += abs(int(ex)) - 1 + (int(ex) < 0)
            else:
                total += 1
            args = (node.base,)
        else:
            total += 1
        stack.extend((a, bool(node.is_Add)) for a in args)
    return total


@dataclass
class Kernel:
    """CSE'd straight-line code: temporaries then outputs (placeholder symbol, expression)."""

    temps: list[tuple[sp.Symbol, sp.Expr]]
    outputs: list[tuple[sp.Symbol, sp.Expr]]

    def op_count(self) -> int:
        return sum(count_ops(e) for _, e in self.temps + self.outputs)


def cse(outputs: list[tuple[sp.Symbol, sp.Expr]], taken: set[sp.Symbol]) -> Kernel:
    """SymPy CSE after pulling common factors out of sums (``2*x - 2*y`` -> ``2*(x - y)``, an exact
    rewrite): fewer products, and CSE then sees the shared differences. Temporaries are named
    ``w0, h0, e0, ...`` skipping every name in ``taken`` (the spec's own symbols)."""
    # factor_terms once per form: a formation's rows repeat a few forms with other symbols in them
    memo = Memo()
    exprs = _angle_sums([memo(_factor_terms, (e,))[0] for _, e in outputs])
    taken = set(taken).union(*[e.free_symbols for e in exprs])
    temps, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("w", exclude=taken), order="none")
    hoisted: list[tuple[sp.Symbol, sp.Expr]] = []
    power_names = sp.numbered_symbols("h", exclude=taken)
    call_names = sp.numbered_symbols("e", exclude=taken)

    def is_power(x: sp.Basic) -> bool:
        return bool(x.is_Pow and x.exp.is_Integer and 1 < abs(int(x.exp)) <= 4 and not x.base.is_Atom)

    def hoist(e: sp.Expr) -> sp.Expr:
        """Give non-atomic bases of small integer powers a temporary (they are printed as products),
        and every library call one of its own (so that it can be scheduled early, see below)."""
        def power(x: sp.Pow) -> sp.Expr:
            s = next(power_names)
            hoisted.append((s, x.base))
            return sp.Pow(s, x.exp, evaluate=False)

        def call(x: sp.Expr) -> sp.Expr:
            s = next(call_names)
            hoisted.append((s, x))
            return s

        return e.replace(is_call, call).replace(is_power, power)

    new_temps: list[tuple[sp.Symbol, sp.Expr]] = []
    for s, e in temps:
        # a temporary that is a call already (w = sin(...)) keeps it; its arguments are hoisted
        e2 = e.func(*[hoist(a) for a in e.args], evaluate=False) if is_call(e) else hoist(e)
        new_temps.extend(hoisted)
        hoisted.clear()
        new_temps.append((s, e2))
    new_out = []
    for (s, _), e in zip(outputs, reduced):
        e2 = hoist(e)
        new_temps.extend(hoisted)
        hoisted.clear()
        new_out.append((s, e2))
    return Kernel(_calls_first(new_temps), new_out)


def _factor_terms(exprs: tuple[sp.Expr, ...], _fwd: dict) -> tuple[sp.Expr, ...]:
    return (sp.factor_terms(exprs[0]),)


def _angle_sums(exprs: list[sp.Expr]) -> list[sp.Expr]:
    """sin(a + b) and cos(a + b) by the addition theorems when sin or cos of a and of b are
    computed anyway (a robot arm's q1 + q2): a few products instead of a libm sincos call, which
    costs about as much as the rest of a small controller. Arguments are taken smallest first,
    so a + b + c can use the rewritten a + b."""
    trig = (sp.sin, sp.cos)
    have = {f.args[0] for e in exprs for f in e.atoms(*trig)}
    rule: dict[sp.Expr, tuple[sp.Expr, sp.Expr]] = {}  # u -> (sin u, cos u) in terms of parts
    for u in sorted((u for u in have if u.is_Add), key=lambda u: (len(u.args), sp.default_sort_key(u))):
        for b in u.args:
            a = u - b
            if a in have and b in have:
                sa, ca = rule.get(a, (sp.sin(a), sp.cos(a)))
                sb, cb = rule.get(b, (sp.sin(b), sp.cos(b)))
                rule[u] = (sa * cb + ca * sb, ca * cb - sa * sb)
                break
    if not rule:
        return exprs

    def rewrite(f: sp.Expr) -> sp.Expr:
        sin_u, cos_u = rule[f.args[0]]
        return sin_u if isinstance(f, sp.sin) else cos_u

    return [e.replace(lambda x: isinstance(x, trig) and x.args[0] in rule, rewrite) for e in exprs]


def is_call(x: sp.Basic) -> bool:
    """Nodes printed as a call into libm (fabs and sign are inline)."""
    if x.is_Pow:
        return not x.exp.is_Integer
    if isinstance(x, (sp.Min, sp.Max)):
        return True
    return isinstance(x, sp.Function) and not isinstance(x, (sp.Abs, sp.sign))


def _calls_first(temps: list[tuple[sp.Symbol, sp.Expr]]) -> list[tuple[sp.Symbol, sp.Expr]]:
    """Library calls, with what their arguments need, before all other temporaries: every
    floating-point register is clobbered by a call, so values computed before it must be spilled."""
    need: set[sp.Symbol] = set()
    deps = {s: e.free_symbols for s, e in temps}
    for s, e in reversed(temps):
        if is_call(e) or s in need:
            need |= {d for d in deps[s] if d in deps}
            need.add(s)
    return [st for st in temps if st[0] in need] + [st for st in temps if st[0] not in need]
