"""C99 emitter: ``NAME.h`` and ``NAME.c`` from a controller plan.

In ``NAME_control`` every intermediate (entries of A, b, c, Mb^-1, the k x k
products, LDL^T factors) is a ``const`` local, so the compiler keeps them in
registers; arrays exist only for the outputs, the right-hand sides the looped
fallback overwrites, and (for a configuration-dependent ``Mb``) the run-time
factorisation.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import sympy as sp

from ukgen.synthesis.allocation import ACTUATOR_FLAGS, ALLOC_TOL, JACOBI_EPS, JACOBI_SWEEPS, REALISE_TOL
from ukgen.synthesis.conditioning import COND_TOL, DAMPING, RANK_TOL
from ukgen.synthesis.controller import GAIN, STATUS_FLAGS, Plan, parse_ref, ref
from ukgen.codegen.common import (check_identifiers, environment, fast_paths, header_comment, mass_checks, name_table,
                                  packed_entries, print_statements, shared_patterns, tail_sums)
from ukgen.codegen.printers import balanced_sum, c_literal, make_printer

_MATH = ["sqrt", "fabs"]
#: arrays kept as arrays inside NAME_control (all other placeholders become locals)
_CONTROL_ARRAYS = {"Z"}


def emit_c(plan: Plan, precision: str = "double") -> dict[str, str]:
    """Return ``{'NAME.h': text, 'NAME.c': text}``."""
    check_identifiers([plan.name, *plan.param_names, *plan.gains])
    n, k = plan.n, plan.k
    runtime_mass = plan.mass_mode == "runtime"

    def scalar(kind: str, x: object) -> str:
        return {"t": "t", "q": f"q[{x}]", "qd": f"qd[{x}]", "param": f"p->{x}", "alpha": f"alpha_hat[{x}]",
                "const": f"{plan.name.upper()}_{x}"}[kind]

    def flat(kind: str, idx: tuple[int, ...]) -> str:
        rowlen = {"A": n, "W": n, "S1": k, "S2": k, "Z": k + 1, "mass": n, "minv": n, "z": n,
                  "K": plan.alloc.p if plan.alloc else 0}
        if kind in ("mass", "minv") and plan.mass_mode == "diag":
            return f"{kind}[{idx[0]}]"
        if len(idx) == 2:
            return f"{kind}[{idx[0] * rowlen[kind] + idx[1]}]"
        return f"{kind}[{idx[0]}]"

    def local(kind: str, idx: tuple[int, ...]) -> str:
        if kind in _CONTROL_ARRAYS or (runtime_mass and kind == "mass"):
            return flat(kind, idx)
        return "_".join([kind, *map(str, idx)])

    ck, kk = plan.control_kernel, plan.constraints_kernel
    temps = [s for s, _ in ck.temps] + [s for s, _ in kk.temps]
    abc_names = name_table(plan, scalar, flat, temps)
    names = name_table(plan, scalar, local, temps)
    # mass tests that cannot fail (positive numbers at build time) are not emitted, nor their
    # locals where nothing else reads them (cppcheck: knownConditionTrueFalse, unreadVariable)
    constant_masses = {m for m in mass_checks(plan) if _positive_constant(plan, m)}
    read = set().union(*[e.free_symbols for _, e in plan.pre + plan.post + plan.tail])
    unread = {m for m in constant_masses if m not in read}
    split = split_body(plan, unread)
    real = f"{plan.name}_real"
    if split is not None:
        names.update({s: f"v[{i}]" for s, i in split.slots.items()})
        number = make_printer("c", {}, precision)
        names.update({s: f"(({real})({number(e)}))" for s, e in split.constants.items()})
    doprint = make_printer("c", names, precision)
    decl = "const " + real + " {lhs} = {rhs};"
    assign = "{lhs} = {rhs};"

    # Locals assigned more than once (the right-hand sides x, y that the solves overwrite, in the
    # straight-line code or by the looped routine's copy-back) are declared mutable; every other
    # local is const. First occurrence declares, later ones assign.
    stmts_all = ck.outputs + plan.pre + [st for prog in plan.fast.values() if prog for st in prog.factor + prog.solve]
    seen: dict[sp.Symbol, int] = {}
    for lhs, _ in stmts_all + plan.post + plan.tail:
        seen[lhs] = seen.get(lhs, 0) + 1
    for i in range(k):  # the looped routine always writes its solution back into x and y
        for rhs in ("x", "y"):
            seen[ref(rhs, i)] = seen.get(ref(rhs, i), 0) + 1
    declared: set[sp.Symbol] = set()

    def mixed(stmts: list[tuple[sp.Symbol, sp.Expr]]) -> list[str]:
        """Declare locals, assign array elements and re-assigned locals."""
        out = []
        for lhs, rhs in stmts:
            r = parse_ref(lhs)
            is_array = r is not None and (r[0] in _CONTROL_ARRAYS or (runtime_mass and r[0] == "mass"))
            if is_array or lhs in declared:
                fmt = assign
            else:
                fmt = (real + " {lhs} = {rhs};") if seen.get(lhs, 0) > 1 else decl
                declared.add(lhs)
            out.append(fmt.format(lhs=names[lhs], rhs=doprint(rhs)))
        return out

    betas = [names[ref("beta", i)] for i in range(k)]
    lit = "F" if precision == "float" else ""
    suffix = "f" if precision == "float" else ""
    ctx = dict(
        name=plan.name, NAME=plan.name.upper(), n=n, k=k, nalpha=plan.nalpha,
        real_type="float" if precision == "float" else "double", precision=precision,
        comment=header_comment(plan.version, plan.spec_file, plan.spec_sha256), flags=STATUS_FLAGS,
        nguard=plan.nguard, mass_mode=plan.mass_mode,
        rank_tol=RANK_TOL[precision] + lit, cond_tol=COND_TOL[precision] + lit,
        damping=DAMPING[precision] + lit, row_scale=[_literal(v, precision) for v in plan.row_scale],
        den={S: [(i, names[s2], _literal(f, precision)) for i, (s2, f) in enumerate(plan.den_entries(S))]
             for S in ("S1", "S2")},
        fn={f: f + suffix for f in _MATH},
        params=plan.param_names, gains=plan.gains,
        defaults={kname: _literal(v, precision, f"the nominal value of {kname!r}") for kname, v in plan.defaults.items()},
        alpha0=[_literal(v, precision, "alpha0") for v in plan.alpha0],
        ctrl_temps=[] if split else print_statements(ck.temps, names, doprint, decl),
        ctrl_out=[] if split else mixed([st for st in ck.outputs if st[0] not in unread]),
        stages={} if split else _stages(plan, mixed),
        fast={} if split else fast_paths(plan, mixed, doprint),
        guards=_distinct(plan, [ref("guard", g) for g in range(plan.nguard)], names),
        masses=_distinct(plan, [m for m in mass_checks(plan) if m not in constant_masses], names),
        ph=[names[ref("ph", a)] for a in range(plan.nalpha)],
        rhs_names={S: list(enumerate(names[ref(x, i)] for i in plan.order[S])) for S, x in (("S1", "x"), ("S2", "y"))},
        tail=[] if split else mixed(plan.tail),
        stores=_interleaved_stores([names[ref("tau", j)] for j in range(n)], betas, plan.nalpha),
        zcols=[[(j, names[ref("A", i, j)]) for ii, j in plan.A_nz if ii == i] for i in range(k)]
        + [[(j, names[ref("w", j)]) for j in range(n)]] if runtime_mass else [],
        coordinates=plan.coordinates, constraint_names=plan.constraints,
        op_count=plan.op_count(),
        # plain sums: non-finite if any term is (or on overflow, which the emitted code re-tests)
        input_sum=balanced_sum(["t", *[f"q[{j}]" for j in range(n)], *[f"qd[{j}]" for j in range(n)],
                                *[f"alpha_hat[{a}]" for a in range(plan.nalpha)]]),
        output_sum=balanced_sum([names[ref("tau", j)] for j in range(n)]
                                + [f"alpha_hat_dot_{a}" for a in range(plan.nalpha)]),
        **tail_sums(plan, names),
        parts=[], nv=0,
    )
    if split is not None:
        ctx.update(_split_context(plan, split, names, doprint, real))
    ctx.update(_constraints_context(plan, abc_names, precision, real))
    ctx.update(_actuator_context(plan, names, doprint, precision, lit, real, ctx))
    ctx.update(_sparse_context(plan, names, precision, ctx["op_count"], split.nv if split else 0))
    ctx["gather"] = _gathers(plan, ctx) if split is not None else {}
    env = environment()
    return {
        f"{plan.name}.h": env.get_template("c/NAME.h.jinja").render(**ctx),
        f"{plan.name}.c": env.get_template("c/NAME.c.jinja").render(**ctx),
    }


def _actuator_context(plan: Plan, names: dict, doprint: Callable[[sp.Expr], str], precision: str, lit: str,
                      real: str, ctx: dict) -> dict:
    """Template values of the allocation and saturation; for a spec without ``actuators`` they
    print nothing (the code is today's, byte for byte)."""
    al = plan.alloc
    if al is None:
        return dict(act=None, uarg="", uparam="", grow="nb")
    flags = sorted(STATUS_FLAGS + ACTUATOR_FLAGS, key=lambda f: f[1])
    stores = [f"u[{j}] = u_{j};" for j in range(al.m)] + ctx["stores"]
    umax = [f"(({real})({doprint(e)}))" if e.free_symbols else _literal(float(e), precision, "a limit")
            for e in al.limits] if al.limits is not None else []
    output_sum = balanced_sum([f"u_{j}" for j in range(al.m)] + [f"tau_{j}" for j in range(plan.n)]
                              + [f"alpha_hat_dot_{a}" for a in range(plan.nalpha)])
    return dict(act=al, uarg="u, ", uparam=f"{real} u[], ", grow="grow" if al.anti_windup and umax else "nb",
                flags=flags, stores=stores, umax=umax, output_sum=output_sum,
                kfill=[(j * al.p + c, names[ref("K", j, c)]) for j, c in al.K_nz],
                alloc_tol=ALLOC_TOL[precision] + lit, realise_tol=REALISE_TOL[precision] + lit,
                jacobi_eps=JACOBI_EPS[precision] + lit, jacobi_sweeps=JACOBI_SWEEPS)


def _interleaved_stores(taus: list[str], betas: list[str], nalpha: int) -> list[str]:
    """``tau[0] = ...; beta[0] = ...; alpha_hat_dot[0] = ...; tau[1] = ...`` in turn."""
    columns = [[f"tau[{j}] = {t};" for j, t in enumerate(taus)], [f"beta[{i}] = {b};" for i, b in enumerate(betas)],
               [f"alpha_hat_dot[{a}] = alpha_hat_dot_{a};" for a in range(nalpha)]]
    return [col[r] for r in range(max(map(len, columns))) for col in columns if r < len(col)]


_STAGE_COMMENTS = {
    "S2": ("beta = A qd - c, S2 = A A^T, x = b + A Mb^-1 w, y = beta (sparse)", "u = A^T y, v = Mb u (sparse)"),
    "S1": ("S1 = A Mb^-1 A^T (sparse)", "p1 = A^T x (sparse)"),
}


def _stage_lists(plan: Plan) -> dict[str, tuple[list[tuple[sp.Symbol, sp.Expr]], list[tuple[sp.Symbol, sp.Expr]]]]:
    """The sparse products around the two solves, in the order that keeps the fewest values live:
    everything but S1, solve S2, u and v; then S1, solve S1, p1 (S1 reuses S2's products). With a
    diagonal Mb there is no u, v or p1: tau comes from x and y directly (``Plan.tail``)."""
    def kind(lhs: sp.Symbol) -> str:
        r = parse_ref(lhs)
        return r[0] if r is not None else ""

    return {"S2": ([st for st in plan.pre if kind(st[0]) != "S1"], [st for st in plan.post if kind(st[0]) != "p1"]),
            "S1": ([st for st in plan.pre if kind(st[0]) == "S1"], [st for st in plan.post if kind(st[0]) == "p1"])}


def _stages(plan: Plan, mixed: Callable[[list[tuple[sp.Symbol, sp.Expr]]], list[str]]) -> dict[str, dict]:
    """The stages' comments and printed statements (``mixed``: statements -> lines)."""
    return {S: {"before_comment": _STAGE_COMMENTS[S][0], "before": mixed(before),
                "after_comment": _STAGE_COMMENTS[S][1], "after": mixed(after)}
            for S, (before, after) in _stage_lists(plan).items()}


#: NAME_control's straight-line code beyond this many statements is split into static functions of
#: at most PART_STATEMENTS statements ("parts", NAME_part0, NAME_part1, ...): the time and memory of
#: gcc -O2 grow faster than the size of a function (register allocation over one basic block of
#: tens of thousands of values), so a 256-robot chain in one function took minutes to compile.
#: Values used by more than one part (or by the code around the solves) live in the workspace
#: (``v``, NAME_WORK_SIZE includes them); a part's own temporaries stay locals.
SPLIT_ABOVE = 6000
PART_STATEMENTS = 300


@dataclass
class SplitBody:
    """NAME_control's statements in parts: ``segments[key]`` the parts (statement lists) of one
    place in the body (``kernel``, ``S2.before``, ``S2.factor``, ``S2.solve``, ``S2.after``, the
    same for S1, ``tail``); ``slots[s]`` the workspace index of each value kept there; ``nv`` their
    number."""

    segments: dict[str, list[list[tuple[sp.Symbol, sp.Expr]]]]
    slots: dict[sp.Symbol, int]
    nv: int
    #: values that are numbers (a pin's row of A, numeric masses): printed as that number, cast
    #: to the real type, wherever they are read (as the compiler folds a const local), never stored
    constants: dict[sp.Symbol, sp.Expr]
    #: the straight-line test's comparisons by the factor part that computes their pivot:
    #: ``tests[(system, part within the segment)]``; that part returns whether they all hold
    tests: dict[tuple[str, int], list[sp.Basic]]


def _locality_order(temps: list[tuple[sp.Symbol, sp.Expr]],
                    outputs: list[tuple[sp.Symbol, sp.Expr]]) -> list[tuple[sp.Symbol, sp.Expr]]:
    """The kernel's statements with each temporary placed just before the first output that needs
    it (depth first, dependencies in their original order) instead of every temporary first: the
    same statements, computed in an order that keeps most temporaries inside one part. Temporaries
    no output reads are dropped."""
    index = {lhs: i for i, (lhs, _) in enumerate(temps)}
    rhs_of = dict(temps)
    done: set[sp.Symbol] = set()
    out: list[tuple[sp.Symbol, sp.Expr]] = []

    def deps(e: sp.Expr) -> list[sp.Symbol]:
        return sorted((s for s in e.free_symbols if s in index), key=index.__getitem__)

    for lhs, rhs in outputs:
        stack: list[tuple[sp.Symbol, bool]] = [(s, False) for s in reversed(deps(rhs))]
        while stack:
            s, expanded = stack.pop()
            if s in done:
                continue
            if expanded:
                done.add(s)
                out.append((s, rhs_of[s]))
                continue
            stack.append((s, True))
            stack.extend((d, False) for d in reversed(deps(rhs_of[s])) if d not in done)
        out.append((lhs, rhs))
    return out


def split_body(plan: Plan, unread: set[sp.Symbol] | None = None) -> SplitBody | None:
    """NAME_control's body in parts (None when it has at most ``SPLIT_ABOVE`` statements, or for a
    run-time Mb or actuators, whose code around the solves works on arrays of the body)."""
    ck = plan.control_kernel
    fast = {S: prog for S, prog in plan.fast.items() if prog is not None}
    total = len(ck.temps) + len(ck.outputs) + len(plan.pre) + len(plan.post) + len(plan.tail) + sum(
        len(prog.factor) + len(prog.solve) for prog in fast.values())
    if total <= SPLIT_ABOVE or plan.mass_mode == "runtime" or plan.alloc is not None:
        return None
    if unread is None:
        constant = {m for m in mass_checks(plan) if _positive_constant(plan, m)}
        read = set().union(*[e.free_symbols for _, e in plan.pre + plan.post + plan.tail])
        unread = {m for m in constant if m not in read}
    lists: dict[str, list[tuple[sp.Symbol, sp.Expr]]] = {
        "kernel": _locality_order(ck.temps, [st for st in ck.outputs if st[0] not in unread])}
    for S, (before, after) in _stage_lists(plan).items():
        lists[f"{S}.before"] = before
        if S in fast:
            lists[f"{S}.factor"] = fast[S].factor
            lists[f"{S}.solve"] = fast[S].solve
        lists[f"{S}.after"] = after
    lists["tail"] = list(plan.tail)
    order = ["kernel", "S2.before", "S2.factor", "S2.solve", "S2.after", "S1.before", "S1.factor", "S1.solve",
             "S1.after", "tail"]
    count: dict[sp.Symbol, int] = {}
    for stmts in lists.values():
        for lhs, _ in stmts:
            count[lhs] = count.get(lhs, 0) + 1
    constants = {lhs: rhs for stmts in lists.values() for lhs, rhs in stmts if count[lhs] == 1 and rhs.is_number}
    lists = {key: [st for st in stmts if st[0] not in constants] for key, stmts in lists.items()}
    segments = {key: [lists[key][i:i + PART_STATEMENTS] for i in range(0, len(lists[key]), PART_STATEMENTS)]
                for key in order if key in lists}
    # what the code around the parts reads: the tests, the guards and masses, ph, the looped
    # routine's inputs and right-hand sides, beta, tau and the gain
    outside = {GAIN, *mass_checks(plan), *(ref("guard", g) for g in range(plan.nguard)),
               *(ref("ph", a) for a in range(plan.nalpha)), *(ref("beta", i) for i in range(plan.k)),
               *(ref(x, i) for x in ("x", "y") for i in range(plan.k)), *(ref("tau", j) for j in range(plan.n))}
    for S in ("S1", "S2"):
        outside.update(sym for _, sym in plan.permuted_entries(S))
        outside.update(sym for sym, _ in plan.den_entries(S))
    # each comparison of the test runs in the part that computes its pivot (while it is in a
    # register), the part returns whether its comparisons hold
    tests: dict[tuple[str, int], list[sp.Basic]] = {}
    for S, prog in fast.items():
        where = {lhs: i for i, chunk in enumerate(segments[f"{S}.factor"]) for lhs, _ in chunk}
        args = prog.test.args if isinstance(prog.test, sp.And) else [prog.test]
        for arg in args:
            part = max((where[sym] for sym in arg.free_symbols if sym in where), default=None)
            if part is None:  # a comparison of no factor value: tested around the parts
                outside.update(arg.free_symbols)
                part = -1
            tests.setdefault((S, part), []).append(arg)
    slots = _slots([chunk for key in order for chunk in segments.get(key, [])], _inputs(plan) | set(constants),
                   outside)
    return SplitBody(segments, slots, len(slots), constants, tests)


def _inputs(plan: Plan) -> set[sp.Symbol]:
    return {plan.t, *plan.q, *plan.qd, *plan.params.values(), *plan.alpha, sp.Symbol("COND_TOL")}


def _slots(chunks: list[list[tuple[sp.Symbol, sp.Expr]]], fixed: set[sp.Symbol],
           outside: set[sp.Symbol]) -> dict[sp.Symbol, int]:
    """Which values of the parts ``chunks`` are kept in ``v`` (index by first appearance): every
    value not in ``fixed`` (inputs, arrays) that is assigned more than once, assigned in no part,
    read in a part other than its own, or read by the code around the parts (``outside``)."""
    defined: dict[sp.Symbol, list[int]] = {}
    used: dict[sp.Symbol, set[int]] = {}
    first: list[sp.Symbol] = []
    for part, stmts in enumerate(chunks):
        for lhs, rhs in stmts:
            for sym in sorted(rhs.free_symbols, key=str):
                used.setdefault(sym, set()).add(part)
                if sym not in defined:
                    first.append(sym)
            if lhs not in defined:
                first.append(lhs)
            defined.setdefault(lhs, []).append(part)

    def kept(sym: sp.Symbol) -> bool:
        if sym in fixed:
            return False
        where = defined.get(sym)
        if where is None or len(where) > 1 or sym in outside:
            return True
        return bool(used.get(sym, set()) - {where[0]})

    slots: dict[sp.Symbol, int] = {}
    for sym in first:
        if sym not in slots and kept(sym):
            slots[sym] = len(slots)
    return slots


def split_constraints(plan: Plan) -> tuple[list[list[tuple[sp.Symbol, sp.Expr]]], dict[sp.Symbol, int]] | None:
    """NAME_constraints' statements in parts and the temporaries they share (in a local array of
    NAME_constraints), or None when it has at most ``SPLIT_ABOVE`` statements."""
    kk = plan.constraints_kernel
    if len(kk.temps) + len(kk.outputs) <= SPLIT_ABOVE:
        return None
    stmts = _locality_order(kk.temps, kk.outputs)
    chunks = [stmts[i:i + PART_STATEMENTS] for i in range(0, len(stmts), PART_STATEMENTS)]
    arrays = {lhs for lhs, _ in kk.outputs}
    return chunks, _slots(chunks, _inputs(plan) | arrays, set())


def _split_context(plan: Plan, split: SplitBody, names: dict, doprint: Callable[[sp.Expr], str], real: str) -> dict:
    """Template values of a split body: the parts' text and the calls that replace the statements."""
    parts: list[dict] = []
    calls: dict[str, list[str]] = {}
    for key, chunks in split.segments.items():
        calls[key] = []
        system = key.split(".")[0]
        for i, stmts in enumerate(chunks):
            lines = []
            for lhs, rhs in stmts:
                if lhs in split.slots:
                    lines.append(f"{names[lhs]} = {doprint(rhs)};")
                else:
                    lines.append(f"const {real} {names[lhs]} = {doprint(rhs)};")
            call = f"{plan.name}_part{len(parts)}(t, q, qd, alpha_hat, p, v)"
            test = split.tests.get((system, i)) if key.endswith(".factor") else None
            if test:
                lines.append(f"return {doprint(sp.And(*test))};")
                calls[key].append(f"ok = {call} && ok;")
            else:
                calls[key].append(call + ";")
            parts.append(dict(type="int" if test else "void", lines=lines))
    fast = {}
    for S, prog in plan.fast.items():
        if prog is None:
            fast[S] = None
            continue
        around = split.tests.get((S, -1))
        fast[S] = {"factor": ["int ok = 1;"] + calls.get(f"{S}.factor", []), "solve": calls.get(f"{S}.solve", []),
                   "test": "ok" if not around else f"ok && {doprint(sp.And(*around))}"}
    stages = {S: {"before_comment": _STAGE_COMMENTS[S][0], "before": calls.get(f"{S}.before", []),
                  "after_comment": _STAGE_COMMENTS[S][1], "after": calls.get(f"{S}.after", [])} for S in ("S2", "S1")}
    tail = ([f"{names[GAIN]} = gain;"] if GAIN in split.slots else []) + calls["tail"]
    return dict(parts=parts, nv=split.nv, ctrl_temps=calls["kernel"], ctrl_out=[], stages=stages, fast=fast,
                tail=tail)


def _gathers(plan: Plan, ctx: dict) -> dict:
    """A split body's looped-routine inputs and outputs that live in ``v``, as index tables (one
    loop each instead of a statement per entry, which made the body's own function long): the
    entries of ``spack``/``dpack``/``rhs_names``/``den`` read from ``v`` are taken out of those
    lists (the rest, numbers, stay statements)."""
    import re

    slot = re.compile(r"v\[(\d+)\]\Z")
    out = {}
    for S in ("S2", "S1"):
        nnz = ctx["nnz"][S]
        rhs_at = nnz + 2 * plan.k
        pack, rest = [], {"spack": [], "dpack": [], "rhs": [], "den": []}
        for key, base in (("spack", 0), ("dpack", nnz)):
            for idx, nm in ctx[key][S]:
                m = slot.match(nm)
                (pack.append((base + idx, int(m.group(1)))) if m else rest[key].append((idx, nm)))
        back = []
        for i, nm in ctx["rhs_names"][S]:
            m = slot.match(nm)
            if m:
                pack.append((rhs_at + i, int(m.group(1))))
                back.append((rhs_at + i, int(m.group(1))))
            else:
                rest["rhs"].append((i, nm))
        den = []
        for i, s2, f in ctx["den"][S]:
            m = slot.match(s2)
            (den.append((i, int(m.group(1)), f)) if m else rest["den"].append((i, s2, f)))
        ctx["spack"][S], ctx["dpack"][S], ctx["den"][S] = rest["spack"], rest["dpack"], rest["den"]
        out[S] = dict(pack_dst=_table_lines([d for d, _ in pack]), pack_src=_table_lines([v for _, v in pack]),
                      npack=len(pack), back_dst=_table_lines([d for d, _ in back]),
                      back_src=_table_lines([v for _, v in back]), nback=len(back),
                      den_dst=_table_lines([i for i, _, _ in den]), den_src=_table_lines([v for _, v, _ in den]),
                      den_floor=[", ".join(f for _, _, f in den[i:i + 8]) + ("," if i + 8 < len(den) else "")
                                 for i in range(0, len(den), 8)] or ["0"], nden=len(den),
                      rhs_rest=rest["rhs"])
    return out


def _constraints_context(plan: Plan, abc_names: dict, precision: str, real: str) -> dict:
    """Template values of NAME_constraints: its statements, or (for a large kernel) its parts, the
    calls and the size of the array of shared temporaries."""
    kk = plan.constraints_kernel
    split = split_constraints(plan)
    if split is None:
        abc_print = make_printer("c", abc_names, precision)
        return dict(abc_temps=print_statements(kk.temps, abc_names, abc_print, "const " + real + " {lhs} = {rhs};"),
                    abc_out=print_statements(kk.outputs, abc_names, abc_print, "{lhs} = {rhs};"), abc_parts=[], abc_nv=0)
    chunks, slots = split
    names = dict(abc_names)
    names.update({sym: f"v[{i}]" for sym, i in slots.items()})
    doprint = make_printer("c", names, precision)
    parts = [[(f"{names[lhs]} = {doprint(rhs)};" if lhs in slots or parse_ref(lhs) is not None
               else f"const {real} {names[lhs]} = {doprint(rhs)};") for lhs, rhs in stmts] for stmts in chunks]
    args = "t, q, qd, p, A, b, c" + (", guard" if plan.nguard else "") + (", v" if slots else "")
    return dict(abc_temps=[f"{plan.name}_abc{i}({args});" for i in range(len(parts))], abc_out=[], abc_parts=parts,
                abc_nv=len(slots))


def _positive_constant(plan: Plan, target: sp.Symbol) -> bool:
    """A mass test whose value is a positive number at build time (numeric nominal masses, e.g. the
    formation shorthand): it can never fail, so it is not emitted (cppcheck: knownConditionTrueFalse)."""
    v = dict(plan.control_kernel.outputs)[target]
    return bool(v.is_number and v.is_positive)


def _distinct(plan: Plan, targets: list[sp.Symbol], names: dict) -> list[str]:
    """Locals of ``targets`` for range checks, one per distinct kernel value (no repeated tests)."""
    rhs = dict(plan.control_kernel.outputs)
    first: dict[sp.Expr, str] = {}
    for t in targets:
        first.setdefault(rhs[t], names[t])
    return list(first.values())


#: a controller with at most this many operations has its body inlined into both NAME_control and
#: NAME_control_ws (the hot path keeps a single call; the body is small, so the copy is cheap)
INLINE_BODY_OPS = 3000
#: index tables: this many numbers per line
_TABLE_LINE = 16


def work_layout(plan: Plan, nv: int | None = None) -> dict[str, int]:
    """Offsets (in reals) of the parts of the workspace and its size ``size``: the looped routine's
    part (S, den, x, L, D and scratch: ``2 nnz + 8 k``, the larger of the two systems), after it a
    run-time Mb's factorisation and ``Z``, and (from offset 0 again, used after both solves) the
    allocation's ``K``, right-hand side, solution, copy of ``K`` and ``V``; last, for a split body
    (:func:`split_body`; ``nv``: its number of kept values, computed when None), the values ``v``
    the parts share."""
    n, k = plan.n, plan.k
    ks = max(2 * plan.pattern[S].nnz + 8 * k for S in ("S1", "S2"))
    out = {"ksolve": ks, "size": ks}
    if plan.mass_mode == "runtime":
        out.update(mass=ks, Lm=ks + n * n, Z=ks + 2 * n * n, col=ks + 2 * n * n + n * (k + 1))
        out["size"] = out["col"] + n
    if plan.alloc is not None:
        m = plan.alloc.p
        out["size"] = max(out["size"], 2 * n * m + n + m + m * m)
    if nv is None:
        split = split_body(plan)
        nv = split.nv if split is not None else 0
    if nv:
        out["v"] = out["size"]
        out["size"] += nv
    return out


def _sparse_context(plan: Plan, names: dict, precision: str, op_count: int, nv: int) -> dict:
    """Template values of the looped routine: the index tables (one set when S1 and S2 share a
    pattern), what fills the workspace, the workspace layout and size."""
    shared, which = shared_patterns(plan)
    tables = []
    for tid, pat, users in shared:
        arrays = {"colptr": pat.colptr, "rowidx": pat.rowidx, "rowptr": pat.rowptr, "rowpos": pat.rowpos,
                  "rowcol": pat.rowcol}
        tables.append(dict(
            id=tid, pattern=pat, nnz=pat.nnz,
            comment=f"L of {' and '.join(users)}: k = {plan.k}, {pat.nnz} strictly lower entries "
                    f"({pat.nnz - _entries_below(plan, users[0])} of them fill-in)",
            lengths={a: max(1, len(v)) for a, v in arrays.items()},
            arrays=[(a, _table_lines(v)) for a, v in arrays.items()]))
    packed = {S: packed_entries(plan, S, names) for S in ("S1", "S2")}
    big = max([plan.k + 1] + [v for _, pat, _ in shared for v in pat.rowidx + pat.colptr])
    layout = work_layout(plan, nv)
    size = layout["size"]
    real_bytes = 4 if precision == "float" else 8
    detail = ", ".join(f"{S}: {plan.pattern[S].nnz} entries of L" for S in ("S2", "S1"))
    if nv:
        detail += f"; then {nv} values shared by the parts of the body"
    return dict(patterns=tables, pat=which, spack={S: v[0] for S, v in packed.items()},
                dpack={S: v[1] for S, v in packed.items()},
                nnz={S: plan.pattern[S].nnz for S in ("S1", "S2")},
                index_type="int" if big <= 32767 else "long", layout=layout, work_size=size,
                work_bytes=size * real_bytes, work_detail=f"k = {plan.k}; {detail}",
                inline_body=op_count <= INLINE_BODY_OPS)


def _entries_below(plan: Plan, S: str) -> int:
    return sum(1 for (i, l), _ in plan.permuted_entries(S) if i != l)


def _table_lines(values: tuple[int, ...]) -> list[str]:
    vals = list(values) or [0]  # C has no empty arrays
    return [", ".join(map(str, vals[i:i + _TABLE_LINE])) + ("," if i + _TABLE_LINE < len(vals) else "")
            for i in range(0, len(vals), _TABLE_LINE)]


def _literal(v: float, precision: str, what: str = "the constant") -> str:
    """A nominal value, alpha0 or tolerance as a C literal (``repr`` of a float always has '.' or 'e')."""
    return c_literal(v, precision, what)
