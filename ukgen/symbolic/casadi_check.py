"""The numeric agreement of the CasADi lowering (:mod:`ukgen.symbolic.casadi_lower`) with the SymPy derivation.

CasADi builds ``e = F(u)`` straight from the neutral expression tree, takes
``A = de/dq`` and ``c = -(de/dt + g (e - e*))`` by automatic differentiation and
``b = -(dA/dt) q' + dc/dt`` the same way, so nothing is shared with
:mod:`ukgen.symbolic.derivation` but the parse.
"""
from __future__ import annotations

import random
from dataclasses import dataclass

import numpy as np
import sympy as sp

from ukgen.symbolic.casadi_lower import casadi_model
from ukgen.symbolic.derivation import Derivation

def valid_states(d: Derivation, count: int, seed: int = 0) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Random states ``(t, q, qd)`` where every constraint row is defined (domains > 0).

    States are drawn around the spec's initial state at several spreads, so
    bands and other restricted domains are hit often enough.
    """
    rng = random.Random(seed)
    m = d.model
    sim = m.spec.simulation
    q0 = np.array(sim.q0 if sim.q0 is not None else [0.0] * m.n)
    pvals = {d.params[k]: v for k, v in m.parameters.items()}
    dom = sp.lambdify([d.t, d.q], [g.subs(pvals) for _, g in d.domains] or [sp.S.One], "math")
    out: list[tuple[float, np.ndarray, np.ndarray]] = []
    tries = 0
    while len(out) < count and tries < 200 * count:
        tries += 1
        spread = (2.0, 0.7, 0.2)[tries % 3]
        q = q0 + np.array([rng.gauss(0, spread) for _ in range(m.n)])
        qd = np.array([rng.uniform(-2, 2) for _ in range(m.n)])
        t = rng.uniform(0, 10)
        try:
            ok = all(float(v) > 1e-6 for v in dom(t, list(q)))
        except (ValueError, ZeroDivisionError, OverflowError):
            ok = False
        if ok:
            out.append((t, q, qd))
    return out


def sympy_abc_function(d: Derivation):
    """A NumPy-evaluating function ``(t, q, qd, p) -> (A, b, c)`` of the SymPy derivation."""
    pnames = list(d.model.parameters)
    f = sp.lambdify([d.t, d.q, d.qd, [d.params[k] for k in pnames]], [d.A, d.b, d.c], "numpy", cse=True)

    def call(t: float, q: np.ndarray, qd: np.ndarray, p: np.ndarray):
        A, b, c = f(t, list(q), list(qd), list(p))
        return np.array(A, dtype=float), np.array(b, dtype=float).ravel(), np.array(c, dtype=float).ravel()

    return call


def relative_error(x: np.ndarray, y: np.ndarray) -> float:
    """Norm-wise relative difference ``max|x - y| / max(max|x|, max|y|)`` (0 when both are 0)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    scale = max(float(np.max(np.abs(x), initial=0.0)), float(np.max(np.abs(y), initial=0.0)))
    diff = float(np.max(np.abs(x - y), initial=0.0))
    return 0.0 if diff == 0.0 else diff / scale


@dataclass
class CheckReport:
    states: int
    max_rel_A: float
    max_rel_b: float
    max_rel_c: float

    @property
    def worst(self) -> float:
        return max(self.max_rel_A, self.max_rel_b, self.max_rel_c)


def check_against_casadi(d: Derivation, count: int = 200, seed: int = 0) -> CheckReport:
    """Evaluate SymPy and CasADi A, b, c at ``count`` random valid states and report the worst errors."""
    cm = casadi_model(d.model).function()
    sy = sympy_abc_function(d)
    p = np.array(list(d.model.parameters.values()), dtype=float)
    errs = [0.0, 0.0, 0.0]
    states = valid_states(d, count, seed)
    for t, q, qd in states:
        A1, b1, c1 = sy(t, q, qd, p)
        A2, b2, c2 = (np.array(x, dtype=float) for x in cm(t, q, qd, p))
        for i, (x, y) in enumerate(((A1, A2), (b1, b2.ravel()), (c1, c2.ravel()))):
            errs[i] = max(errs[i], relative_error(x, y))
    return CheckReport(len(states), *errs)
