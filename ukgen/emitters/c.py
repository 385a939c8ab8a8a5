"""C99 emitter: ``NAME.h`` and ``NAME.c`` from a controller plan."""
from __future__ import annotations

from ..controller import DAMPING, RANK_TOL, STATUS_FLAGS, ZERO_TOL, Plan
from .common import environment, header_comment, name_table, print_statements
from .printers import make_printer

_MATH = ["sqrt", "fabs"]


def emit_c(plan: Plan, precision: str = "double") -> dict[str, str]:
    """Return ``{'NAME.h': text, 'NAME.c': text}``."""
    n, k = plan.n, plan.k

    def scalar(kind: str, x: object) -> str:
        return {"t": "t", "q": f"q[{x}]", "qd": f"qd[{x}]", "param": f"p->{x}", "alpha": f"alpha_hat[{x}]"}[kind]

    def array(kind: str, idx: tuple[int, ...]) -> str:
        rowlen = {"A": n, "S1": k, "S2": k, "Z": k + 1, "mass": n, "minv": n}
        if kind in ("mass", "minv") and plan.mass_mode == "diag":
            return f"{kind}[{idx[0]}]"
        if len(idx) == 2:
            return f"{kind}[{idx[0] * rowlen[kind] + idx[1]}]"
        return f"{kind}[{idx[0]}]"

    ck, kk = plan.control_kernel, plan.constraints_kernel
    temps = [s for s, _ in ck.temps] + [s for s, _ in kk.temps]
    names = name_table(plan, scalar, array, temps)
    doprint = make_printer("c", names, precision)
    real = f"{plan.name}_real"
    decl = "const " + real + " {lhs} = {rhs};"
    assign = "{lhs} = {rhs};"
    suffix = "f" if precision == "float" else ""
    ctx = dict(
        plan=plan, name=plan.name, NAME=plan.name.upper(), n=n, k=k, nalpha=plan.nalpha,
        real_type="float" if precision == "float" else "double", precision=precision,
        comment=header_comment(plan.version, plan.spec_file, plan.spec_sha256), flags=STATUS_FLAGS, nguard=plan.nguard, mass_mode=plan.mass_mode,
        rank_tol=RANK_TOL[precision] + ("F" if precision == "float" else ""),
        damping=DAMPING[precision] + ("F" if precision == "float" else ""),
        zero_tol=ZERO_TOL[precision] + ("F" if precision == "float" else ""),
        fn={f: f + suffix for f in _MATH},
        params=plan.param_names, gains=plan.gains,
        defaults={kname: _literal(v, precision) for kname, v in plan.defaults.items()},
        alpha0=[_literal(v, precision) for v in plan.alpha0],
        ctrl_temps=print_statements(ck.temps, names, doprint, decl),
        ctrl_out=print_statements(ck.outputs, names, doprint, assign),
        abc_temps=print_statements(kk.temps, names, doprint, decl),
        abc_out=print_statements(kk.outputs, names, doprint, assign),
        pre=print_statements(plan.pre, names, doprint, assign),
        post=print_statements(plan.post, names, doprint, assign),
        mass_nnz=[(i, j) for i in range(n) for j in range(n)],
        coordinates=plan.coordinates, constraint_names=plan.constraints,
        op_count=plan.op_count(),
    )
    env = environment()
    return {
        f"{plan.name}.h": env.get_template("c/NAME.h.jinja").render(**ctx),
        f"{plan.name}.c": env.get_template("c/NAME.c.jinja").render(**ctx),
    }


def _literal(v: float, precision: str) -> str:
    s = repr(float(v))
    if "e" not in s and "." not in s and "inf" not in s and "nan" not in s:
        s += ".0"
    return s + ("F" if precision == "float" else "")
