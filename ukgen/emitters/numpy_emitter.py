"""NumPy emitter: ``NAME_numpy.py``, batched on a trailing axis, same semantics as the C."""
from __future__ import annotations

from ..controller import DAMPING, RANK_TOL, STATUS_FLAGS, ZERO_TOL, Plan
from .common import environment, fast_paths, header_comment, name_table, print_statements
from .printers import make_printer


def emit_numpy(plan: Plan) -> dict[str, str]:
    """Return ``{'NAME_numpy.py': text}``."""

    def scalar(kind: str, x: object) -> str:
        return {"t": "t", "q": f"q[{x}]", "qd": f"qd[{x}]", "param": f"p_{x}", "alpha": f"alpha_hat[{x}]"}[kind]

    def array(kind: str, idx: tuple[int, ...]) -> str:
        if kind in ("mass", "minv") and plan.mass_mode == "diag":
            return f"{kind}[{idx[0]}]"
        return f"{kind}[{', '.join(map(str, idx))}]"

    ck, kk = plan.control_kernel, plan.constraints_kernel
    temps = [s for s, _ in ck.temps] + [s for s, _ in kk.temps]
    names = name_table(plan, scalar, array, temps)
    doprint = make_printer("numpy", names)
    fmt = "{lhs} = {rhs}"
    ctx = dict(
        plan=plan, name=plan.name, n=plan.n, k=plan.k, nalpha=plan.nalpha, comment=header_comment(plan.version, plan.spec_file, plan.spec_sha256),
        flags=STATUS_FLAGS, nguard=plan.nguard, mass_mode=plan.mass_mode,
        rank_tol=RANK_TOL["double"], damping=DAMPING["double"], zero_tol=ZERO_TOL["double"],
        params=plan.param_names, gains=plan.gains,
        defaults={kname: repr(float(v)) for kname, v in plan.defaults.items()},
        alpha0=[repr(float(v)) for v in plan.alpha0],
        coordinates=plan.coordinates, constraint_names=plan.constraints,
        ctrl_temps=print_statements(ck.temps, names, doprint, fmt),
        ctrl_out=print_statements(ck.outputs, names, doprint, fmt),
        abc_temps=print_statements(kk.temps, names, doprint, fmt),
        abc_out=print_statements(kk.outputs, names, doprint, fmt),
        pre=print_statements(plan.pre, names, doprint, fmt),
        post=print_statements(plan.post, names, doprint, fmt),
        fast=fast_paths(plan, lambda stmts: print_statements(stmts, names, doprint, fmt)),
    )
    return {f"{plan.name}_numpy.py": environment().get_template("numpy/NAME_numpy.py.jinja").render(**ctx)}
