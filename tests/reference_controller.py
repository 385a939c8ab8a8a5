"""An independent NumPy implementation of the paper's eqs. 16-23 with numpy.linalg.pinv.

It uses only the SymPy derivation's A, b, c, M, C, G, f (lambdified) and textbook
formulas, with a matrix square root as printed in eq. 16, none of ukgen's emitted code.

The pseudo-inverses are those of the *row-equilibrated* system (every row of A, b, c and beta
divided by the row's Euclidean norm; a zero row stays zero), the definition ukgen documents for
rank-deficient states. Where A has full row rank this changes nothing (the solutions are
invariant under row scaling); where it has not, it fixes the weighting of an inconsistent
right-hand side.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg
import sympy as sp


class ReferenceController:
    def __init__(self, d) -> None:
        self.d = d
        args = [d.t, d.q, d.qd, [d.params[k] for k in d.model.parameters]]
        self.f = sp.lambdify(args, [d.A, d.b, d.c, d.M, d.C, d.G, d.f, d.phi_hat], "numpy")
        ctrl = d.model.spec.controller
        self.kappa, self.lam, self.k1, self.k2 = ctrl.kappa, ctrl.lam, ctrl.k1, ctrl.k2
        self.p = [d.model.parameters[k] for k in d.model.parameters]

    def control(self, t, q, qd, alpha_hat):
        A, b, c, M, C, G, f, ph = (np.array(x, dtype=float) for x in self.f(t, list(q), list(qd), self.p))
        b, c, G, f, ph = b.ravel(), c.ravel(), G.ravel(), f.ravel(), ph.ravel()
        qd = np.asarray(qd, dtype=float)
        beta = A @ qd - c                                          # eq. 6
        norms = np.linalg.norm(A, axis=1)
        D = np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 0.0)
        nb = float(np.linalg.norm(beta))                           # of the spec's rows, as written
        beta_spec = beta
        A, b, beta = A * D[:, None], b * D, beta * D               # row-equilibrated system
        Mh = np.real(scipy.linalg.sqrtm(M))                        # M^(1/2)
        Mih = np.linalg.inv(Mh)                                    # M^(-1/2)
        Minv = np.linalg.inv(M)
        p1 = Mh @ np.linalg.pinv(A @ Mih) @ (b + A @ Minv @ (C @ qd + G + f))    # eq. 16 with Mbar^-1
        P = M @ A.T @ np.linalg.pinv(A @ A.T)                      # (A A^T)^-1, pinv where singular
        p2 = -self.kappa * P @ beta                                # eq. 17
        phi = float(np.dot(alpha_hat, ph))                         # eq. 19
        gamma = 1.0 / (nb * phi) if nb * phi > self.lam else 1.0 / self.lam   # eq. 22 with ||beta||
        p3 = -gamma * P @ beta * phi**2                            # eq. 21
        ahd = self.k1 * ph * nb - self.k2 * np.asarray(alpha_hat)  # eq. 20
        return p1 + p2 + p3, beta_spec, ahd
