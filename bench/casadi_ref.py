"""CasADi controllers for the benchmark.

The controller is ukgen's CasADi backend formulation (``ukgen.codegen.casadi_backend``);
this module adds the variant with CasADi's own common-subexpression elimination
(``Function`` option ``cse=True``), a stronger baseline than the backend's default. The C
entry point has the signature of ``NAME_control`` with its own parameter struct.
"""
from __future__ import annotations

from typing import Any

import casadi as ca

from bench.common import GAINS
from ukgen.codegen.casadi_backend import casadi_controller


def controller_function(model: Any, name: str) -> ca.Function:
    """``f(t, q, qd, alpha_hat, [params..., kappa, lambda, k1, k2]) -> (tau, beta, alpha_hat_dot)`` in SX:
    exactly the formulation ukgen's CasADi backend ships, renamed."""
    fn = casadi_controller(model)
    ins = fn.sx_in()
    return ca.Function(name, ins, fn.call(ins))


def with_cse(fn: ca.Function, name: str) -> ca.Function:
    """The same function rebuilt with CasADi's common-subexpression elimination."""
    ins = fn.sx_in()
    return ca.Function(name, ins, fn.call(ins), {"cse": True})


def arithmetic_ops(fn: ca.Function) -> int:
    """Instructions of an SX function that compute something (not inputs, outputs or constants)."""
    skip = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST}
    return sum(1 for i in range(fn.n_instructions()) if fn.instruction_id(i) not in skip)


def c_files(model: Any, fn: ca.Function, prefix: str) -> dict[str, str]:
    """``{prefix}.h`` / ``{prefix}.c``: CasADi's generated code for ``fn`` plus a wrapper
    ``int {prefix}_control(...)`` with ukgen's signature and a struct ``{prefix}_params``."""
    impl = f"{prefix}_impl"
    if fn.name() != impl:
        raise ValueError(f"build the function with the name {impl!r} (got {fn.name()!r})")
    cg = ca.CodeGenerator(f"{impl}.c", {"with_header": False, "casadi_real": "double", "prefix": f"{prefix}_",
                                        "with_mem": False})
    cg.add(fn)
    params = list(model.parameters) + list(GAINS)
    h = [f"#ifndef {prefix.upper()}_H", f"#define {prefix.upper()}_H",
         "typedef struct {", *[f"    double {p};" for p in params], f"}} {prefix}_params;",
         f"int {prefix}_control(double t, const double q[], const double qd[], const double alpha_hat[],",
         f"    const {prefix}_params *p, double tau[], double beta[], double alpha_hat_dot[]);", "#endif", ""]
    body = [cg.dump(), "", f'#include "{prefix}.h"', "",
            f"int {prefix}_control(double t, const double q[], const double qd[], const double alpha_hat[],",
            f"    const {prefix}_params *p, double tau[], double beta[], double alpha_hat_dot[])", "{",
            "    const casadi_real *arg[5];", "    casadi_real *res[3];",
            f"    casadi_int iw[{max(fn.sz_iw(), 1)}];", f"    casadi_real w[{max(fn.sz_w(), 1)}];",
            f"    casadi_real pv[{len(params)}];", "    casadi_real tt = t;"]
    body += [f"    pv[{i}] = p->{nm};" for i, nm in enumerate(params)]
    body += ["    arg[0] = &tt;", "    arg[1] = q;", "    arg[2] = qd;", "    arg[3] = alpha_hat;", "    arg[4] = pv;",
             "    res[0] = tau;", "    res[1] = beta;", "    res[2] = alpha_hat_dot;",
             f"    return {impl}(arg, res, iw, w, 0);", "}", ""]
    return {f"{prefix}.h": "\n".join(h), f"{prefix}.c": "\n".join(body)}
