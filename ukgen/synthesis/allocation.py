"""Actuator allocation and saturation (specs with ``actuators``), after the stacked controller.

The controller computes ``tau = Q = p1 + p2 + p3`` on the stacked ``A = [A_n; A_s]`` (natural
rows first) exactly as without actuators. Nature supplies any force in the range of ``A_n^T``;
the actuators must supply the rest:

    K z = Q,   K = [B, A_n^T] (n x (m + n_natural)),   z = [u; lambda_n]

solved in least squares, minimum norm (the Moore-Penrose solution ``z = K^+ Q``), by a one-sided
Jacobi SVD (Hestenes) with the singular-value cutoff ``ALLOC_TOL`` times the largest one. If
``||K z - Q|| > REALISE_TOL ||Q||`` the force is not realisable: status ``UNREALISABLE`` (u is the
least-squares fit, usable but approximate). With ``limits``, ``u`` is scaled by one factor
``s = min(1, min_j u_max_j / |u_j|)`` (a diff-drive robot keeps its turning curvature), then
clamped to ``[-u_max_j, u_max_j]`` (rounding of ``u_j s`` may exceed the limit by one ulp);
``s < 1`` sets ``SATURATED``. Anti-windup (``controller.anti_windup: freeze``, the default): while
saturated the adaptive law's growth term is frozen, ``alpha_hat' = -k2 alpha_hat``.
The emitted code is in the templates (``NAME_allocate``, ``_allocate``); this module holds the
plan's part: the entries of ``K`` for the kernel and the tolerances.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ukgen.symbolic.allocation_check import allocation_matrix

#: status bits of specs with actuators (warnings: the outputs stay valid)
ACTUATOR_FLAGS = [
    ("SATURATED", 64, "an input reached its limit: u was scaled by one factor s < 1 (adaptive growth frozen unless anti_windup is none)"),
    ("UNREALISABLE", 128, "the constraint force is not in the range of [B, A_n^T]: u is a least-squares fit (usable, approximate)"),
]
#: singular values of K below ALLOC_TOL times the largest are treated as zero (pseudo-inverse cutoff)
ALLOC_TOL = {"double": "1e-10", "float": "1e-5"}
#: UNREALISABLE when ||K z - Q|| > REALISE_TOL ||Q||
REALISE_TOL = {"double": "1e-8", "float": "1e-3"}
#: Jacobi rotation threshold |g| > JACOBI_EPS sqrt(a b) (above rounding of the column products)
JACOBI_EPS = {"double": "1e-15", "float": "1e-7"}
#: sweeps of the Jacobi SVD (quadratic convergence: small systems need 5 to 8)
JACOBI_SWEEPS = 30


@dataclass
class Allocation:
    """The allocation part of a plan (None in a plan without ``actuators``)."""

    m: int  # inputs
    n_natural: int
    names: list[str]
    #: (row j, column c) of the structural non-zeros of K, placeholders ``K__j__c`` in the kernel
    K_nz: list[tuple[int, int]]
    limits: list[sp.Expr] | None
    anti_windup: bool

    @property
    def p(self) -> int:
        """Columns of K: inputs and natural multipliers."""
        return self.m + self.n_natural


def plan_allocation(d, ref) -> tuple[Allocation | None, list[tuple[sp.Symbol, sp.Expr]]]:
    """The allocation of a derivation and the kernel statements ``K__j__c = K[j, c]``."""
    if d.B is None:
        return None, []
    K = allocation_matrix(d)
    nz = [(j, c) for j in range(K.shape[0]) for c in range(K.shape[1]) if K[j, c] != 0]
    spec = d.model.spec
    alloc = Allocation(m=d.B.shape[1], n_natural=d.model.n_natural, names=list(d.model.u_names), K_nz=nz,
                       limits=d.limits, anti_windup=spec.controller.anti_windup != "none")
    return alloc, [(ref("K", j, c), K[j, c]) for j, c in nz]
