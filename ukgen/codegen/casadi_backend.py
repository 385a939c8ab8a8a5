"""``--backend casadi``: the same controller built in CasADi SX and emitted by CasADi's code generator.

A cross-check and a benchmark baseline: A, b, c come from :mod:`ukgen.symbolic.casadi_check`
(automatic differentiation), the k x k systems are solved with ``casadi.solve``
(no rank-loss fallback: a singular system gives non-finite output, flagged as
``NONFINITE_OUTPUT``). The wrapper has the signature of ``NAME_control``.

Specs with ``actuators`` (issue 17): ``K z = tau``, ``K = [B, A_n^T]``, ``z = [u; lambda_n]`` is solved
with ``casadi.solve`` as the minimum-norm least-squares solution *of a full-rank K*: ``solve(K, tau)``
when K is square, ``K^T solve(K K^T, tau)`` when it is wide (redundant inputs), ``solve(K^T K, K^T
tau)`` when it is tall (underactuated) -- the same ``z = K^+ tau`` as the ukgen backend's Jacobi SVD
wherever K has full rank, and no rank cutoff where it has not (non-finite output, NONFINITE_OUTPUT).
Then the same saturation (one factor ``s``, then a clamp), the bits SATURATED and UNREALISABLE
(``||K z - tau|| > REALISE_TOL ||tau||``) and the anti-windup freeze; the wrapper then has the
signature ``NAME_casadi_control(..., u[], tau[], beta[], alpha_hat_dot[])`` and ``NAME_CASADI_NU``.
"""
from __future__ import annotations

import casadi as ca

from ukgen.core.errors import UkgenError
from ukgen.core.version import __version__
from ukgen.symbolic.casadi_lower import CasadiBackend, casadi_model
from ukgen.synthesis.allocation import ACTUATOR_FLAGS, REALISE_TOL
from ukgen.synthesis.controller import STATUS_FLAGS
from ukgen.spec.expr import lower
from ukgen.symbolic.model import Model
from ukgen.codegen.common import check_identifiers, environment, header_comment


def casadi_controller(model: Model, precision: str = "double") -> ca.Function:
    """``f(t, q, qd, alpha_hat, [params..., kappa, lambda, k1, k2]) -> (tau, beta, alpha_hat_dot)``;
    with ``actuators`` ``-> (u, tau, beta, alpha_hat_dot, [saturated, unrealisable])`` (flags 0/1)."""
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
    args = [cm.t, cm.q, qd, alpha, ca.vertcat(cm.p, gains)]
    if model.B is None:
        return ca.Function(f"{model.name}_casadi_impl", args, [tau, beta, ahd])
    m, nn, n = len(model.u_names), model.n_natural, model.n
    K = ca.horzcat(mat(model.B), A[:nn, :].T) if nn else mat(model.B)
    cols = m + nn
    if cols == n:
        z = ca.solve(K, tau)
    elif cols > n:  # redundant inputs: the minimum-norm solution
        z = ca.mtimes(K.T, ca.solve(ca.mtimes(K, K.T), tau))
    else:  # underactuated: the least-squares fit
        z = ca.solve(ca.mtimes(K.T, K), ca.mtimes(K.T, tau))
    u = z[:m]
    resid = ca.norm_2(ca.mtimes(K, z) - tau)
    unreal = resid > float(REALISE_TOL[precision]) * ca.norm_2(tau)
    sat = ca.SX(0)
    if model.limits is not None:
        lim = vec(model.limits)
        s = ca.SX(1)
        for j in range(m):
            s = ca.fmin(s, lim[j] / ca.fabs(u[j]))  # u_j = 0: inf, no effect
        sat = s < 1
        u = ca.fmin(ca.fmax(s * u, -lim), lim)
        if model.spec.controller.anti_windup != "none":
            ahd = ca.if_else(sat, -k2 * alpha, ahd)
    return ca.Function(f"{model.name}_casadi_impl", args, [u, tau, beta, ahd, ca.vertcat(sat, unreal)])


def emit_casadi(model: Model, precision: str = "double") -> dict[str, str]:
    """Return ``{'NAME_casadi.h': ..., 'NAME_casadi.c': ...}``."""
    check_identifiers([model.name, *model.parameters])
    if precision not in ("double", "float"):
        raise UkgenError(f"unknown precision {precision!r} (double or float)")
    fn = casadi_controller(model, precision)
    real = "float" if precision == "float" else "double"
    cg = ca.CodeGenerator(f"{model.name}_casadi_impl.c", {"with_header": False, "casadi_real": real,
                                                           "prefix": f"{model.name}_casadi_", "with_mem": False})
    cg.add(fn)
    spec = model.spec
    ctx = dict(
        name=model.name, NAME=model.name.upper(), real_type=real, n=model.n, k=model.k,
        nalpha=len(spec.controller.phi_hat), params=list(model.parameters), gains=["kappa", "lambda", "k1", "k2"],
        comment=header_comment(__version__, spec.file, spec.sha256) + [f"CasADi {ca.__version__} code generator, {fn.n_instructions()} instructions."],
        flags=STATUS_FLAGS, casadi_code=cg.dump(), nu=len(model.u_names) if model.B is not None else 0,
        u_names=list(model.u_names or []), actuator_flags=ACTUATOR_FLAGS,
        u_param=f"{model.name}_casadi_real u[], " if model.B is not None else "", sz_arg=fn.sz_arg(), sz_res=fn.sz_res(),
        sz_iw=max(fn.sz_iw(), 1), sz_w=max(fn.sz_w(), 1),
    )
    env = environment()
    return {
        f"{model.name}_casadi.h": env.get_template("casadi/NAME_casadi.h.jinja").render(**ctx),
        f"{model.name}_casadi.c": env.get_template("casadi/NAME_casadi.c.jinja").render(**ctx),
    }
