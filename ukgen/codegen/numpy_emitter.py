"""NumPy emitter: ``NAME_numpy.py``, batched on a trailing axis, same semantics as the C."""
from __future__ import annotations

import sympy as sp

from ukgen.synthesis.allocation import ACTUATOR_FLAGS, ALLOC_TOL, JACOBI_EPS, JACOBI_SWEEPS, REALISE_TOL
from ukgen.synthesis.conditioning import COND_TOL, DAMPING, RANK_TOL
from ukgen.synthesis.controller import STATUS_FLAGS, Plan, ref
from ukgen.codegen.common import (check_identifiers, environment, fast_paths, header_comment, mass_checks, name_table,
                                  packed_entries, print_statements, shared_patterns, tail_sums)
from ukgen.codegen.printers import make_printer


def emit_numpy(plan: Plan) -> dict[str, str]:
    """Return ``{'NAME_numpy.py': text}``."""
    check_identifiers([plan.name, *plan.param_names, *plan.gains])

    def scalar(kind: str, x: object) -> str:
        return {"t": "t", "q": f"q[{x}]", "qd": f"qd[{x}]", "param": f"p_{x}", "alpha": f"alpha_hat[{x}]",
                "const": str(x)}[kind]

    def array(kind: str, idx: tuple[int, ...]) -> str:
        if kind in ("mass", "minv") and plan.mass_mode == "diag":
            return f"{kind}[{idx[0]}]"
        return f"{kind}[{', '.join(map(str, idx))}]"

    def local(kind: str, idx: tuple[int, ...]) -> str:
        """In control() every intermediate is a local (B,) array or scalar; only Z stays an array."""
        return array(kind, idx) if kind == "Z" else "_".join([kind, *map(str, idx)])

    ck, kk = plan.control_kernel, plan.constraints_kernel
    n, k = plan.n, plan.k
    temps = [s for s, _ in ck.temps] + [s for s, _ in kk.temps]
    abc_names = name_table(plan, scalar, array, temps)
    abc_print = make_printer("numpy", abc_names)
    names = name_table(plan, scalar, local, temps)
    numpy_print = make_printer("numpy", names)

    def doprint(e: sp.Basic) -> str:
        """A constant is a NumPy float: the batched code never computes in plain Python floats,
        whose 1/0 and 0**-1 raise instead of giving inf (a constant row of A made control() raise)."""
        return numpy_print(e) if e.free_symbols or isinstance(e, sp.logic.boolalg.Boolean) else f"numpy.float64({numpy_print(e)})"
    fmt = "{lhs} = {rhs}"

    def nm(kind: str, *idx: int) -> str:
        return names[ref(kind, *idx)]
    mprint = make_printer("python", names)

    def floats(stmts: list[tuple[sp.Symbol, sp.Expr]]) -> list[str]:
        return print_statements(stmts, names, mprint, fmt)
    ctx = dict(
        plan=plan, name=plan.name, n=plan.n, k=plan.k, nalpha=plan.nalpha, comment=header_comment(plan.version, plan.spec_file, plan.spec_sha256),
        flags=STATUS_FLAGS, nguard=plan.nguard, mass_mode=plan.mass_mode,
        rank_tol=RANK_TOL["double"], cond_tol=COND_TOL["double"], damping=DAMPING["double"],
        row_scale=[repr(float(v)) for v in plan.row_scale],
        den={S: [(names[s2], repr(float(f))) for s2, f in plan.den_entries(S)] for S in ("S1", "S2")},
        params=plan.param_names, gains=plan.gains,
        defaults={kname: repr(float(v)) for kname, v in plan.defaults.items()},
        alpha0=[repr(float(v)) for v in plan.alpha0],
        coordinates=plan.coordinates, constraint_names=plan.constraints,
        ctrl_temps=print_statements(ck.temps, names, doprint, fmt),
        ctrl_out=print_statements(ck.outputs, names, doprint, fmt),
        abc_temps=print_statements(kk.temps, abc_names, abc_print, fmt),
        abc_out=print_statements(kk.outputs, abc_names, abc_print, fmt),
        guards=[nm("guard", g) for g in range(plan.nguard)],
        masses=[names[m] for m in mass_checks(plan)],
        mass_entries=[(i, j, nm("mass", i, j)) for i in range(n) for j in range(i + 1)
                      if ref("mass", i, j) in names] if plan.mass_mode == "runtime" else [],
        zcols=[[(j, nm("A", i, j)) for ii, j in plan.A_nz if ii == i] for i in range(k)]
        + [[(j, nm("w", j)) for j in range(n)]] if plan.mass_mode == "runtime" else [],
        **_sparse_context(plan, names),
        xs=[nm("x", i) for i in plan.order["S1"]], ys=[nm("y", i) for i in plan.order["S2"]],
        betas=[nm("beta", i) for i in range(k)], ph=[nm("ph", a) for a in range(plan.nalpha)],
        tail=print_statements(plan.tail, names, doprint, fmt),
        pre=print_statements(plan.pre, names, doprint, fmt),
        post=print_statements(plan.post, names, doprint, fmt),
        fast=fast_paths(plan, lambda stmts: print_statements(stmts, names, doprint, fmt), doprint),
        **tail_sums(plan, names),
        scalar=_floats_path_possible(plan),
        **_chunk(plan),
    )
    ctx.update(_actuator_context(plan, names, doprint))
    if ctx["scalar"]:
        ctx.update(s_ctrl=floats(ck.temps + ck.outputs), s_pre=floats(plan.pre), s_post=floats(plan.post),
                   s_tail=floats(plan.tail), s_fast=fast_paths(plan, floats, mprint))
    return {f"{plan.name}_numpy.py": environment().get_template("numpy/NAME_numpy.py.jinja").render(**ctx)}


def _actuator_context(plan: Plan, names: dict, doprint) -> dict:
    """Template values of the allocation (nothing printed for a spec without ``actuators``)."""
    al = plan.alloc
    if al is None:
        return dict(act=None, grow="nb")
    limits = al.limits or []
    values = [float(e.subs({plan.params[k]: v for k, v in plan.defaults.items() if k in plan.params})) for e in limits]
    return dict(act=al, grow="grow" if al.anti_windup and limits else "nb",
                flags=sorted(STATUS_FLAGS + ACTUATOR_FLAGS, key=lambda f: f[1]),
                umax=[doprint(e) if e.free_symbols else repr(float(e)) for e in limits],
                limit_values=[repr(v) for v in values],
                kfill=[(j, c, names[ref("K", j, c)]) for j, c in al.K_nz],
                alloc_tol=ALLOC_TOL["double"], realise_tol=REALISE_TOL["double"], jacobi_eps=JACOBI_EPS["double"],
                jacobi_sweeps=JACOBI_SWEEPS)


def _sparse_context(plan: Plan, names: dict) -> dict:
    """The looped routine's index tables (module constants) and the values that fill its input."""
    shared, which = shared_patterns(plan)
    tables = []
    for tid, pat, _ in shared:
        lines = {}
        for arr in ("colptr", "rowidx", "rowptr", "rowpos", "rowcol"):
            vals = getattr(pat, arr)
            lines[arr] = [", ".join(map(str, vals[i:i + 16])) + ("," if i + 16 < len(vals) or len(vals) == 1 else "")
                          + ("\n    " if i + 16 < len(vals) else "") for i in range(0, len(vals), 16)]
        tables.append(dict(id=tid, lines=lines))
    sv: dict[str, list[str]] = {}
    sd: dict[str, list[str]] = {}
    for S in ("S1", "S2"):
        low, diag = packed_entries(plan, S, names)
        col = ["0.0"] * plan.pattern[S].nnz
        for p, nm in low:
            col[p] = nm
        sv[S] = col
        sd[S] = [nm for _, nm in diag]
    return dict(patterns=tables, pat=which, sv=sv, sd=sd)


#: intermediates of one chunk of a batch, in bytes (each statement of control() keeps a (B,) array)
CHUNK_BYTES = 64 * 2 ** 20


def _chunk(plan: Plan) -> dict:
    """The batch chunk of control(): a power of two in [256, 16384] with about CHUNK_BYTES of
    intermediates (one float64 per statement and column)."""
    stmts = (len(plan.control_kernel.temps) + len(plan.control_kernel.outputs) + len(plan.pre) + len(plan.post)
             + len(plan.tail) + sum(len(p.factor) + len(p.solve) for p in plan.fast.values() if p is not None))
    chunk = 256
    while chunk < 16384 and 2 * chunk * 8 * max(stmts, 1) <= CHUNK_BYTES:
        chunk *= 2
    return dict(chunk=chunk, chunk_mib=max(1, round(chunk * 8 * max(stmts, 1) / 2 ** 20)))


def _floats_path_possible(plan: Plan) -> bool:
    """The one-state plain-float path needs straight-line solves, no run-time Mb factorisation,
    and no min, max or sign, whose Python versions treat NaN differently from NumPy's."""
    if plan.alloc is not None or plan.mass_mode == "runtime" or any(prog is None for prog in plan.fast.values()):
        return False
    stmts = plan.control_kernel.temps + plan.control_kernel.outputs + plan.pre + plan.post + plan.tail
    return not any(e.has(sp.Min, sp.Max, sp.sign) for _, e in stmts)
