"""The naive SymPy path: the whole controller as one symbolic expression, printed by SymPy's own C printer.

This is what a user without ukgen would write: take A, b, c, M, C, G, f from the
derivation, form the paper's eqs. 16-23 with symbolic matrix inverses, and hand
``tau``, ``beta`` and ``alpha_hat_dot`` to ``sympy.printing.c`` (optionally after
``sympy.cse``) or to ``sympy.lambdify``. None of ukgen's structure is used (no
sparse products, no Cholesky, no guards).

Symbolic inverses: SymPy's ``Matrix.inv()`` on the real ``A M^-1 A^T`` (entries are
rational functions of q) did not finish in minutes with any method (the default
converts to a rational-function DomainMatrix and runs polynomial gcds; ``LU`` / ``ADJ``
verify invertibility with ``simplify``). So, as a user would end up doing, the
inverse is the closed form ``adj(X) / det(X)`` of a generic k x k matrix of symbols
(Berkowitz, no simplification), with X's entries substituted by ``xreplace``.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import sympy as sp
from sympy.printing.c import C99CodePrinter

from bench.common import GAINS


def generic_inverse(X: sp.Matrix) -> sp.Matrix:
    """``adj(X)/det(X)`` via a matrix of fresh symbols (closed form, no simplification)."""
    n = X.shape[0]
    G = sp.Matrix(n, n, lambda i, j: sp.Dummy(f"g{i}{j}"))
    inv = G.adjugate(method="berkowitz") / G.det(method="berkowitz")
    return inv.xreplace({G[i, j]: X[i, j] for i in range(n) for j in range(n)})


@dataclass
class NaiveController:
    """Symbolic outputs and the symbols they depend on (in the C / lambdify argument order)."""

    t: sp.Symbol
    q: list[sp.Symbol]
    qd: list[sp.Symbol]
    alpha: list[sp.Symbol]
    params: list[sp.Symbol]  # spec parameters in order, then kappa, lambda, k1, k2
    param_names: list[str]
    tau: list[sp.Expr]
    beta: list[sp.Expr]
    ahd: list[sp.Expr]

    @property
    def outputs(self) -> list[sp.Expr]:
        return self.tau + self.beta + self.ahd


def naive_controller(d: Any) -> NaiveController:
    """Eqs. 16-23 from a :class:`ukgen.symbolic.derivation.Derivation`, fully symbolic."""
    A, b, c, M, C, G, f = d.A, d.b, d.c, d.M, d.C, d.G, d.f
    qd = sp.Matrix(d.qd)
    gains = [sp.Symbol(f"gain_{g}") for g in GAINS]
    kappa, lam, k1, k2 = gains
    alpha = [sp.Symbol(f"alpha_hat_{a}") for a in range(len(d.phi_hat))]
    Minv = generic_inverse(M)
    w = C * qd + G + f
    p1 = A.T * generic_inverse(A * Minv * A.T) * (b + A * Minv * w)          # eq. 16 (X^+ = X^T (X X^T)^-1)
    P = M * A.T * generic_inverse(A * A.T)
    beta = A * qd - c                                                      # eq. 6
    phi = sum((a * ph for a, ph in zip(alpha, d.phi_hat)), sp.S.Zero)       # eq. 19
    nb = sp.sqrt(sum((x**2 for x in beta), sp.S.Zero))
    robust = sp.Piecewise((phi / nb, nb * phi > lam), (phi**2 / lam, True))  # gamma phi^2, eq. 22
    tau = p1 - (kappa + robust) * P * beta                                 # eqs. 17, 21
    ahd = [k1 * ph * nb - k2 * a for a, ph in zip(alpha, d.phi_hat)]        # eq. 20
    pnames = list(d.model.parameters)
    return NaiveController(d.t, list(d.q), list(d.qd), alpha, [d.params[p] for p in pnames] + gains,
                           pnames + list(GAINS), list(tau), list(beta), ahd)


def c_source(nc: NaiveController, func: str, header: str, params_type: str, use_cse: bool) -> tuple[str, int]:
    """A C99 file defining ``int func(t, q, qd, alpha_hat, p, tau, beta, alpha_hat_dot)`` (ukgen's signature,
    ``p`` of ukgen's ``params_type`` from ``header``), printed with SymPy's C99CodePrinter; and its op count."""
    names: dict[sp.Symbol, sp.Symbol] = {nc.t: sp.Symbol("t")}
    names.update({s: sp.Symbol(f"q[{j}]") for j, s in enumerate(nc.q)})
    names.update({s: sp.Symbol(f"qd[{j}]") for j, s in enumerate(nc.qd)})
    names.update({s: sp.Symbol(f"alpha_hat[{a}]") for a, s in enumerate(nc.alpha)})
    names.update({s: sp.Symbol(f"p->{nm}") for s, nm in zip(nc.params, nc.param_names)})
    outs = [e.xreplace(names) for e in nc.outputs]
    if use_cse:
        temps, outs = sp.cse(outs)  # SymPy's defaults
    else:
        temps = []
    printer = C99CodePrinter()
    lines = [f'#include "{header}"', "#include <math.h>", "",
             f"int {func}(double t, const double q[], const double qd[], const double alpha_hat[],",
             f"    const {params_type} *p, double tau[], double beta[], double alpha_hat_dot[])", "{"]
    lines += [f"    const double {s} = {printer.doprint(e)};" for s, e in temps]
    targets = ([f"tau[{j}]" for j in range(len(nc.tau))] + [f"beta[{i}]" for i in range(len(nc.beta))]
               + [f"alpha_hat_dot[{a}]" for a in range(len(nc.ahd))])
    lines += [f"    {lhs} = {printer.doprint(e)};" for lhs, e in zip(targets, outs)]
    lines += ["    (void)t;", "    return 0;", "}", ""]
    return "\n".join(lines), op_count([e for _, e in temps] + list(outs))


def op_count(exprs: Iterable[sp.Expr]) -> int:
    """Operations as ukgen counts them (``ukgen.synthesis.kernel.count_ops``)."""
    from ukgen.synthesis.kernel import count_ops

    return int(sum(count_ops(e) for e in exprs))


def lambdified(nc: NaiveController, use_cse: bool = True) -> Callable[..., Any]:
    """``f(t, q, qd, alpha_hat, p) -> [tau..., beta..., ahd...]`` via sympy.lambdify (NumPy module)."""
    f = sp.lambdify([nc.t, nc.q, nc.qd, nc.alpha, nc.params], nc.outputs, "numpy", cse=use_cse)
    return f
