"""``--backend casadi``: the same controller built in CasADi SX and emitted by CasADi's code generator.

A cross-check and a benchmark baseline: A, b, c come from :mod:`ukgen.symbolic.casadi_check`
(automatic differentiation), the k x k systems are solved with ``casadi.solve``
(no rank-loss fallback: a singular system gives non-finite output, flagged as
``NONFINITE_OUTPUT``). The wrapper has the signature of ``NAME_control``.
"""
from __future__ import annotations

import casadi as ca

from ukgen.core.errors import UkgenError
from ukgen.core.version import __version__
from ukgen.symbolic.casadi_lower import CasadiBackend, casadi_model
from ukgen.synthesis.controller import STATUS_FLAGS
from ukgen.spec.expr import lower
from ukgen.symbolic.model import Model
from ukgen.codegen.common import check_identifiers, environment, header_comment


def casadi_controller(model: Model) -> ca.Function:
    """``f(t, q, qd, alpha_hat, [params..., kappa, lambda, k1, k2]) -> (tau, beta, alpha_hat_dot)``."""
    cm = casadi_model(model)
    be = CasadiBackend(cm.symbols)

    def mat(rows):
        return ca.vertcat(*[ca.horzcat(*[ca.SX(lower(e, be)) for e in r]) for r in rows])

    def vec(items):
        return ca.vertcat(*[ca.SX(lower(e, be)) for e in items])

    M, C, G, f = mat(model.M), mat(model.C), vec(model.G), vec(model.f)
    ph = vec([fl.expr for fl in model.spec.controller.phi_hat])
    alpha = ca.SX.sym("alpha_hat", ph.shape[0])
    gains = ca.SX.sym("gains", 4)
    kappa, lam, k1, k2 = gains[0], gains[1], gains[2], gains[3]
    A, b, c, qd = cm.A, cm.b, cm.c, cm.qd
    beta = ca.mtimes(A, qd) - c
    w = ca.mtimes(C, qd) + G + f
    S1 = ca.mtimes(A, ca.solve(M, A.T))
    x = ca.solve(S1, b + ca.mtimes(A, ca.solve(M, w)))
    p1 = ca.mtimes(A.T, x)
    y = ca.solve(ca.mtimes(A, A.T), beta)
    v = ca.mtimes(M, ca.mtimes(A.T, y))
    nb = ca.norm_2(beta)
    phi = ca.dot(alpha, ph)
    robust = ca.if_else(nb * phi > lam, phi / nb, phi * phi / lam)
    tau = p1 - (kappa + robust) * v
    ahd = k1 * ph * nb - k2 * alpha
    return ca.Function(f"{model.name}_casadi_impl", [cm.t, cm.q, qd, alpha, ca.vertcat(cm.p, gains)],
                       [tau, beta, ahd])


def emit_casadi(model: Model, precision: str = "double") -> dict[str, str]:
    """Return ``{'NAME_casadi.h': ..., 'NAME_casadi.c': ...}``."""
    check_identifiers([model.name, *model.parameters])
    if model.B is not None:  # issue 17: no allocation/saturation in this backend
        raise UkgenError(f"{model.name}: the CasADi backend has no actuator form (allocation to u, saturation); "
                         "build specs with 'actuators' with the ukgen backend")
    fn = casadi_controller(model)
    real = "float" if precision == "float" else "double"
    cg = ca.CodeGenerator(f"{model.name}_casadi_impl.c", {"with_header": False, "casadi_real": real,
                                                           "prefix": f"{model.name}_casadi_", "with_mem": False})
    cg.add(fn)
    spec = model.spec
    ctx = dict(
        name=model.name, NAME=model.name.upper(), real_type=real, n=model.n, k=model.k,
        nalpha=len(spec.controller.phi_hat), params=list(model.parameters), gains=["kappa", "lambda", "k1", "k2"],
        comment=header_comment(__version__, spec.file, spec.sha256) + [f"CasADi {ca.__version__} code generator, {fn.n_instructions()} instructions."],
        flags=STATUS_FLAGS, casadi_code=cg.dump(), sz_arg=fn.sz_arg(), sz_res=fn.sz_res(),
        sz_iw=max(fn.sz_iw(), 1), sz_w=max(fn.sz_w(), 1),
    )
    env = environment()
    return {
        f"{model.name}_casadi.h": env.get_template("casadi/NAME_casadi.h.jinja").render(**ctx),
        f"{model.name}_casadi.c": env.get_template("casadi/NAME_casadi.c.jinja").render(**ctx),
    }
