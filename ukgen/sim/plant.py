"""The true plant of a spec: nominal dynamics plus the spec's uncertainty, at nominal parameter values
(and ``uncertainty.random`` at its nominal values; ``ukgen sweep`` samples them, see ukgen.sim.batch_plant)."""
from __future__ import annotations

import numpy as np
import sympy as sp

from ukgen.sim.vector_eval import vectorize_lambdified
from ukgen.symbolic.derivation import Derivation


class Plant:
    """``q'' = (Mb + dM)^-1 (tau - (Cb + dC) q' - Gb - dG - fb - df)`` at nominal parameter values."""

    def __init__(self, d: Derivation, random_values: dict[str, float] | None = None,
                 vectorized: bool = False) -> None:
        self.n = d.model.n
        subs = {d.params[k]: v for k, v in d.model.parameters.items()}
        # uncertainty.random at its nominal values, or at one sweep sample's values
        values = {k: r.nominal for k, r in d.model.spec.random.items()}
        values.update(random_values or {})
        subs.update({d.random[k]: v for k, v in values.items()})
        Mt = (d.M + d.dM).xreplace(subs)
        Ft = ((d.C + d.dC) * sp.Matrix(d.qd) + d.G + d.dG + d.f + d.df).xreplace(subs)
        args = [d.t, *d.q, *d.qd]
        self._Mt, self._args, self._Mfn = Mt, args, None  # M lambdified on first use (0.5 s at N = 64)
        self._F = sp.lambdify(args, Ft, "numpy", cse=True)
        #: ``vectorized``: F by NumPy array operations across its entries, bit-identical to the lambdified
        #: function (ukgen.sim.vector_eval; None when its source form is not supported)
        self._Fv = vectorize_lambdified(self._F, 2 * self.n) if vectorized else None
        self._Minv = None
        if not Mt.free_symbols:  # constant true mass matrix: factor once
            M0 = np.array(Mt.tolist(), dtype=float)
            if np.all(np.isfinite(M0)) and np.linalg.matrix_rank(M0) == self.n:
                self._Minv = np.linalg.inv(M0)

    @property
    def _M(self):
        """The lambdified true mass matrix, made on first use: with a constant M only the stop checks of
        a run that goes non-finite (and the actuated plant) read it."""
        if self._Mfn is None:
            self._Mfn = sp.lambdify(self._args, self._Mt, "numpy", cse=True)
        return self._Mfn

    def vectorized(self) -> "Plant":
        """This plant with F evaluated by array operations across its entries (bit-identical; a shallow copy
        that shares the lambdified functions)."""
        import copy

        other = copy.copy(self)
        other._Fv = vectorize_lambdified(self._F, 2 * self.n)
        return other

    def mass(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.asarray(self._M(t, *q, *qd), dtype=float).reshape(self.n, self.n)

    def accel(self, t: float, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The true acceleration; NaN when the true mass matrix is singular or a value is not finite."""
        with np.errstate(all="ignore"):
            if self._Fv is not None and type(t) is float and q.dtype == qd.dtype == np.float64:
                F = self._Fv(t, q, qd)
            else:
                F = np.asarray(self._F(t, *q, *qd), dtype=float).reshape(self.n)
            if self._Minv is not None:
                return self._Minv @ (tau - F)
            M = self.mass(t, q, qd)
            try:
                return np.linalg.solve(M, tau - F)
            except np.linalg.LinAlgError:
                return np.full(self.n, np.nan)
