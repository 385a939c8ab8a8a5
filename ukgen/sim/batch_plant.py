"""The true plant vectorised over a trailing batch axis, and the batched zero-order-hold RK4 loop.

Each batch column ``b`` is one plant with its own values of ``uncertainty.random`` (``values[:, b]``, spec
order), its own initial state and its own adaptive parameter. The dynamics are those of
:class:`ukgen.sim.plant.Plant` (``(Mb + dM) q'' + (Cb + dC) q' + Gb + dG + fb + df = tau``) and the loop is
:func:`ukgen.sim.integrators.run_rk4`'s, column by column: the controller once per step at ``t_k``,
``tau_k`` and ``alpha_hat_dot_k`` held over one classical RK4 step. A column that goes non-finite stops
(its state is frozen at the last good sample and it is no longer recorded); the others go on.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
import sympy as sp

from ukgen.symbolic.derivation import Derivation

#: stop codes of :func:`run_rk4_batch` (the ``Stop`` kinds of :func:`ukgen.sim.integrators.run_rk4`)
STOP_NONE, STOP_NONFINITE_STATE, STOP_PLANT_SINGULAR, STOP_NONFINITE_CONTROL = 0, 1, 2, 3
STOP_KINDS = {STOP_NONE: "", STOP_NONFINITE_STATE: "nonfinite_state", STOP_PLANT_SINGULAR: "plant_singular",
              STOP_NONFINITE_CONTROL: "nonfinite_control"}


def _entries(args: list[sp.Symbol], exprs: list[sp.Expr]) -> Callable[..., list]:
    return sp.lambdify(args, exprs, "numpy", cse=True)


class BatchPlant:
    """The true plant of a derivation at nominal parameters, with the random variables as inputs."""

    def __init__(self, d: Derivation) -> None:
        self.n = n = d.model.n
        subs = {d.params[k]: v for k, v in d.model.parameters.items()}
        self.random = list(d.random.values())
        Mt = (d.M + d.dM).subs(subs)
        Ft = ((d.C + d.dC) * sp.Matrix(d.qd) + d.G + d.dG + d.f + d.df).subs(subs)
        state = {d.t, *d.q, *d.qd}
        args = [d.t, *d.q, *d.qd, *self.random]
        self._M = _entries(args, list(Mt))
        self._F = _entries(args, list(Ft))
        #: the true mass matrix does not change with t, q, qd: factored once per batch in :meth:`prepare`
        self.constant_mass = not (Mt.free_symbols & state)
        self._Minv: np.ndarray | None = None
        self._rows: list[list[int]] = []
        self._diag: tuple[list[int] | None, np.ndarray] | None = None
        self._values = np.zeros((len(self.random), 1))
        self.n_entries = n * n

    def prepare(self, values: np.ndarray) -> None:
        """Set the random values (R, B) of the batch; inverts a state-independent mass matrix per plant."""
        self._values = np.asarray(values, dtype=float).reshape(len(self.random), -1)
        B = self._values.shape[1]
        self._Minv = None
        self._diag = None
        if self.constant_mass:
            M = self.mass(0.0, np.zeros((self.n, B)), np.zeros((self.n, B)))
            Minv = np.full_like(M, np.nan)
            with np.errstate(all="ignore"):  # as Plant: the inverse when finite and of full rank, else NaN
                ok = np.flatnonzero(np.all(np.isfinite(M), axis=(1, 2)))
                if ok.size:
                    ok = ok[np.linalg.matrix_rank(M[ok]) == self.n]
                if ok.size:
                    Minv[ok] = np.linalg.inv(M[ok])
            self._Minv = np.ascontiguousarray(np.moveaxis(Minv, 0, -1))  # (n, n, B)
            # the entries that are not zero in every plant (a diagonal M: n of n^2). Dropping a term 0 * r_j
            # changes nothing while r_j is finite; when it is not, row j's own entry makes the state non-finite
            # in the same step, so the plant stops at the same sample either way.
            nz = np.any(self._Minv != 0, axis=2) | ~np.all(np.isfinite(self._Minv), axis=2)
            self._rows = [[j for j in range(self.n) if nz[i, j]] for i in range(self.n)]
            # one entry per row (a diagonal or permuted-diagonal M): all rows in one product, the same
            # multiplications as row by row
            if all(len(c) == 1 for c in self._rows):
                perm = [c[0] for c in self._rows]
                D = np.ascontiguousarray(self._Minv[np.arange(self.n), perm])
                self._diag = (None if perm == list(range(self.n)) else perm, D)  # None: no row permutation

    def _stack(self, fn, t: float, Q: np.ndarray, QD: np.ndarray, shape: tuple[int, ...],
               values: np.ndarray | None = None) -> np.ndarray:
        B = Q.shape[1]
        vals = fn(t, *Q, *QD, *(self._values if values is None else values))
        out = np.empty((len(vals), B))
        for i, v in enumerate(vals):
            out[i] = v  # broadcasts constants and (B,) arrays alike
        return out.reshape(*shape, B)

    def mass(self, t: float, Q: np.ndarray, QD: np.ndarray, values: np.ndarray | None = None) -> np.ndarray:
        """The true mass matrices, shape (B, n, n) (``values``: other random values than the batch's)."""
        return np.moveaxis(self._stack(self._M, t, Q, QD, (self.n, self.n), values), -1, 0)

    def accel(self, t: float, Q: np.ndarray, QD: np.ndarray, TAU: np.ndarray) -> np.ndarray:
        """True accelerations (n, B); NaN columns where the true mass matrix is singular."""
        with np.errstate(all="ignore"):
            R = TAU - self._stack(self._F, t, Q, QD, (self.n,))
            if self._diag is not None:
                perm, D = self._diag
                return D * (R if perm is None else R[perm])
            if self._Minv is not None:  # entry by entry in a fixed order: a column's result is the same for any B
                Minv = self._Minv
                out = np.empty_like(R)
                for i, cols in enumerate(self._rows):
                    if not cols:
                        out[i] = 0.0
                        continue
                    acc = Minv[i, cols[0]] * R[cols[0]]
                    for j in cols[1:]:
                        acc = acc + Minv[i, j] * R[j]
                    out[i] = acc
                return out
            M = self.mass(t, Q, QD)
            try:
                return np.linalg.solve(M, R.T[:, :, None])[:, :, 0].T
            except np.linalg.LinAlgError:
                out = np.full_like(R, np.nan)
                for b in range(R.shape[1]):
                    try:
                        out[:, b] = np.linalg.solve(M[b], R[:, b])
                    except np.linalg.LinAlgError:
                        pass
                return out


def _as_shape(x, dtype, shape: tuple[int, ...]) -> np.ndarray:
    """``x`` as an array of ``dtype`` broadcast to ``shape`` (no broadcast view when it has that shape)."""
    a = np.asarray(x, dtype=dtype)
    return a if a.shape == shape else np.broadcast_to(a, shape)


#: observer(k, t, y, tau, beta, status, recorded): called at every sample for the columns ``recorded``
Observer = Callable[[int, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray], None]


def run_rk4_batch(plant: BatchPlant, ctrl, y0: np.ndarray, values: np.ndarray, dt: float, steps: int,
                  observe: Observer) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrate a batch (``y0`` of shape (2n + nalpha, B)). Returns (stop code (B,), last recorded
    sample index (B,), state there (2n + nalpha, B))."""
    n = plant.n
    y = np.array(y0, dtype=float)
    B = y.shape[1]
    plant.prepare(values)
    alive = np.ones(B, dtype=bool)
    stop = np.zeros(B, dtype=np.int8)
    k_end = np.zeros(B, dtype=np.int64)

    def f(tt: float, yy: np.ndarray, tau: np.ndarray, ahd: np.ndarray) -> np.ndarray:
        out = np.empty_like(yy)
        out[:n] = yy[n:2 * n]
        out[n:2 * n] = plant.accel(tt, yy[:n], yy[n:2 * n], tau)
        out[2 * n:] = ahd
        return out

    with np.errstate(all="ignore"):
        for k in range(steps + 1):
            t = k * dt
            tau, beta, ahd, st = ctrl.control(t, y[:n], y[n:2 * n], y[2 * n:])
            tau = _as_shape(tau, float, (n, B))
            ahd = _as_shape(ahd, float, (y.shape[0] - 2 * n, B))
            beta = np.asarray(beta, dtype=float).reshape(-1, B)
            st = _as_shape(st, np.int64, (B,))
            observe(k, t, y, tau, beta, st, alive)
            k_end[alive] = k
            if k == steps:
                break
            bad_ctrl = alive & ~(np.isfinite(tau).all(axis=0) & np.isfinite(ahd).all(axis=0))
            stop[bad_ctrl] = STOP_NONFINITE_CONTROL
            alive &= ~bad_ctrl
            if not alive.any():
                break
            k1 = f(t, y, tau, ahd)
            k2 = f(t + dt / 2, y + dt / 2 * k1, tau, ahd)
            k3 = f(t + dt / 2, y + dt / 2 * k2, tau, ahd)
            k4 = f(t + dt, y + dt * k3, tau, ahd)
            y_new = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            bad = alive & ~np.isfinite(y_new).all(axis=0)
            if bad.any():
                k1_bad = ~np.all(np.isfinite(k1), axis=0)
                for b in np.flatnonzero(bad):
                    singular = False
                    if k1_bad[b]:
                        try:
                            Mb = plant.mass(t, y[:n, b:b + 1], y[n:2 * n, b:b + 1], plant._values[:, b:b + 1])
                            np.linalg.solve(Mb[0], np.ones(n))
                        except np.linalg.LinAlgError:
                            singular = True
                    stop[b] = STOP_PLANT_SINGULAR if singular else STOP_NONFINITE_STATE
                alive &= ~bad
            y = np.where(alive, y_new, y)
            if not alive.any():
                break
    return stop, k_end, y
