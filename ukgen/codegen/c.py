"""C99 emitter: ``NAME.h`` and ``NAME.c`` from a controller plan.

In ``NAME_control`` every intermediate (entries of A, b, c, Mb^-1, the k x k
products, LDL^T factors) is a ``const`` local, so the compiler keeps them in
registers; arrays exist only for the outputs, the right-hand sides the looped
fallback overwrites, and (for a configuration-dependent ``Mb``) the run-time
factorisation.
"""
from __future__ import annotations

from typing import Callable

import sympy as sp

from ukgen.synthesis.allocation import ACTUATOR_FLAGS, ALLOC_TOL, JACOBI_EPS, JACOBI_SWEEPS, REALISE_TOL
from ukgen.synthesis.conditioning import COND_TOL, DAMPING, RANK_TOL
from ukgen.synthesis.controller import STATUS_FLAGS, Plan, parse_ref, ref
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
    doprint = make_printer("c", names, precision)
    abc_print = make_printer("c", abc_names, precision)
    real = f"{plan.name}_real"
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

    # mass tests that cannot fail (positive numbers at build time) are not emitted, nor their
    # locals where nothing else reads them (cppcheck: knownConditionTrueFalse, unreadVariable)
    constant_masses = {m for m in mass_checks(plan) if _positive_constant(plan, m)}
    read = set().union(*[e.free_symbols for _, e in plan.pre + plan.post + plan.tail])
    unread = {m for m in constant_masses if m not in read}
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
        den={S: [(names[s2], _literal(f, precision)) for s2, f in plan.den_entries(S)] for S in ("S1", "S2")},
        fn={f: f + suffix for f in _MATH},
        params=plan.param_names, gains=plan.gains,
        defaults={kname: _literal(v, precision, f"the nominal value of {kname!r}") for kname, v in plan.defaults.items()},
        alpha0=[_literal(v, precision, "alpha0") for v in plan.alpha0],
        ctrl_temps=print_statements(ck.temps, names, doprint, decl),
        ctrl_out=mixed([st for st in ck.outputs if st[0] not in unread]),
        abc_temps=print_statements(kk.temps, abc_names, abc_print, decl),
        abc_out=print_statements(kk.outputs, abc_names, abc_print, assign),
        stages=_stages(plan, mixed),
        fast=fast_paths(plan, mixed, doprint),
        guards=_distinct(plan, [ref("guard", g) for g in range(plan.nguard)], names),
        masses=_distinct(plan, [m for m in mass_checks(plan) if m not in constant_masses], names),
        ph=[names[ref("ph", a)] for a in range(plan.nalpha)],
        rhs_names={S: [names[ref(x, i)] for i in plan.order[S]] for S, x in (("S1", "x"), ("S2", "y"))},
        tail=mixed(plan.tail),
        stores=_interleaved_stores(n, betas, plan.nalpha),
        zcols=[[(j, names[ref("A", i, j)]) for ii, j in plan.A_nz if ii == i] for i in range(k)]
        + [[(j, names[ref("w", j)]) for j in range(n)]] if runtime_mass else [],
        coordinates=plan.coordinates, constraint_names=plan.constraints,
        op_count=plan.op_count(),
        # plain sums: non-finite if any term is (or on overflow, which the emitted code re-tests)
        input_sum=balanced_sum(["t", *[f"q[{j}]" for j in range(n)], *[f"qd[{j}]" for j in range(n)],
                                *[f"alpha_hat[{a}]" for a in range(plan.nalpha)]]),
        output_sum=balanced_sum([f"tau_{j}" for j in range(n)] + [f"alpha_hat_dot_{a}" for a in range(plan.nalpha)]),
        **tail_sums(plan, names),
    )
    ctx.update(_actuator_context(plan, names, doprint, precision, lit, real, ctx))
    ctx.update(_sparse_context(plan, names, precision, ctx["op_count"]))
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


def _interleaved_stores(n: int, betas: list[str], nalpha: int) -> list[str]:
    """``tau[0] = ...; beta[0] = ...; alpha_hat_dot[0] = ...; tau[1] = ...`` in turn."""
    columns = [[f"tau[{j}] = tau_{j};" for j in range(n)], [f"beta[{i}] = {b};" for i, b in enumerate(betas)],
               [f"alpha_hat_dot[{a}] = alpha_hat_dot_{a};" for a in range(nalpha)]]
    return [col[r] for r in range(max(map(len, columns))) for col in columns if r < len(col)]


def _stages(plan: Plan, mixed: Callable[[list[tuple[sp.Symbol, sp.Expr]]], list[str]]) -> dict[str, dict]:
    """The sparse products around the two solves, in the order that keeps the fewest values live:
    everything but S1, solve S2, u and v; then S1, solve S1, p1 (S1 reuses S2's products). With a
    diagonal Mb there is no u, v or p1: tau comes from x and y directly (``Plan.tail``)."""
    def kind(lhs: sp.Symbol) -> str:
        r = parse_ref(lhs)
        return r[0] if r is not None else ""

    return {
        "S2": {"before_comment": "beta = A qd - c, S2 = A A^T, x = b + A Mb^-1 w, y = beta (sparse)",
               "before": mixed([st for st in plan.pre if kind(st[0]) != "S1"]),
               "after_comment": "u = A^T y, v = Mb u (sparse)",
               "after": mixed([st for st in plan.post if kind(st[0]) != "p1"])},
        "S1": {"before_comment": "S1 = A Mb^-1 A^T (sparse)",
               "before": mixed([st for st in plan.pre if kind(st[0]) == "S1"]),
               "after_comment": "p1 = A^T x (sparse)",
               "after": mixed([st for st in plan.post if kind(st[0]) == "p1"])},
    }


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


def work_layout(plan: Plan) -> dict[str, int]:
    """Offsets (in reals) of the parts of the workspace and its size ``size``: the looped routine's
    part (S, den, x, L, D and scratch: ``2 nnz + 8 k``, the larger of the two systems), after it a
    run-time Mb's factorisation and ``Z``, and (from offset 0 again, used after both solves) the
    allocation's ``K``, right-hand side, solution, copy of ``K`` and ``V``."""
    n, k = plan.n, plan.k
    ks = max(2 * plan.pattern[S].nnz + 8 * k for S in ("S1", "S2"))
    out = {"ksolve": ks, "size": ks}
    if plan.mass_mode == "runtime":
        out.update(mass=ks, Lm=ks + n * n, Z=ks + 2 * n * n, col=ks + 2 * n * n + n * (k + 1))
        out["size"] = out["col"] + n
    if plan.alloc is not None:
        m = plan.alloc.p
        out["size"] = max(out["size"], 2 * n * m + n + m + m * m)
    return out


def _sparse_context(plan: Plan, names: dict, precision: str, op_count: int) -> dict:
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
    layout = work_layout(plan)
    size = layout["size"]
    real_bytes = 4 if precision == "float" else 8
    detail = ", ".join(f"{S}: {plan.pattern[S].nnz} entries of L" for S in ("S2", "S1"))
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
