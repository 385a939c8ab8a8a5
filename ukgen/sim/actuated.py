"""The true plant of a spec with ``plant_constraints`` and ``actuators``, and its bookkeeping.

Natural (ideal) constraints are enforced by the Udwadia-Kalaba equation of the *true* plant:

    a   = M^-1 (B u - F)                      (M = Mb + dM, F = (Cb + dC) q' + Gb + dG + fb + df)
    q'' = a + L^-T (A_n L^-T)^+ (b_n* - A_n a),   M = L L^T (Cholesky; any square root of M does)

with ``b_n* = b_n - DRIFT_GAIN (A_n q' - c_n)``: the natural rows' own ``A_n q'' = b_n`` plus a
Baumgarte term on their velocity residual, so the rounding and truncation drift of the integrator
decays with rate ``DRIFT_GAIN`` instead of accumulating (documented drift correction; it only
acts on the residual, 0 on the exact manifold). Without ``actuators`` the input is ``tau`` itself
(``B = I``). ``B`` and the natural rows are known exactly (no uncertainty on them).

The controller of such a spec returns ``(u, tau, beta, alpha_hat_dot, status)`` with the natural
rows first in ``beta``; :class:`ActuatedController` presents it to the integrators as
``(u, beta of the control rows, alpha_hat_dot, status)``, so ``u`` is held over each step
(zero-order hold of the wheel torques) and ``B(q) u`` is evaluated by the plant at every stage.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import sympy as sp

from ukgen.sim.plant import Plant
from ukgen.symbolic.derivation import Derivation

#: rate (1/s) at which the natural rows' velocity residual is driven back to 0 in the true plant
DRIFT_GAIN = 1.0


def is_actuated(d: Derivation) -> bool:
    """True for a spec with ``plant_constraints`` or ``actuators``."""
    return d.model.n_natural > 0 or d.B is not None


class NaturalPlant(Plant):
    """:class:`Plant` with the natural constraints enforced and the input ``u`` through ``B(q)``."""

    def __init__(self, d: Derivation, **kwargs: Any) -> None:
        super().__init__(d, **kwargs)
        subs = {d.params[k]: v for k, v in d.model.parameters.items()}
        for k, r in getattr(d.model.spec, "random", {}).items():
            subs[d.random[k]] = r.nominal
        args = [d.t, *d.q, *d.qd]
        nn = d.model.n_natural
        self.n_natural = nn
        self.m = d.B.shape[1] if d.B is not None else self.n
        self._B = sp.lambdify(args, d.B.xreplace(subs), "numpy", cse=True) if d.B is not None else None
        self._An = sp.lambdify(args, d.A[:nn, :].xreplace(subs), "numpy", cse=True) if nn else None
        self._bn = sp.lambdify(args, d.b[:nn, :].xreplace(subs), "numpy", cse=True) if nn else None
        self._cn = sp.lambdify(args, d.c[:nn, :].xreplace(subs), "numpy", cse=True) if nn else None
        # formation robots: indices of x_i, y_i (and th_i of a unicycle), and the controlled point
        # (a unicycle's reference point) for distances and plots
        spec = d.model.spec
        self.robot_index: list[tuple[int, int, int | None]] = []
        self._points = None
        if spec.robots is not None:
            from ukgen.spec.unicycle import robot_coordinates

            names = list(d.model.coordinates)
            for xs, ys in robot_coordinates(spec):
                th = f"th{xs[1:]}"
                self.robot_index.append((names.index(xs), names.index(ys), names.index(th) if th in names else None))
            pts = spec.actuators.points if spec.actuators is not None else {}
            exprs = [d.lower(pts[c]) if c in pts else d.q[names.index(c)]
                     for xs, ys in robot_coordinates(spec) for c in (xs, ys)]
            self._points = sp.lambdify(d.q, sp.Matrix(exprs).xreplace(subs), "numpy")
        self._LinvT = None  # L^-T of a constant true M, factored once
        if self._Minv is not None:
            self._LinvT = np.linalg.inv(np.linalg.cholesky(self.mass(0.0, np.zeros(self.n), np.zeros(self.n)))).T

    def input_matrix(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        if self._B is None:
            return np.eye(self.n)
        return np.asarray(self._B(t, *q, *qd), dtype=float).reshape(self.n, self.m)

    def natural_residual(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``A_n q' - c_n`` (zero length without natural rows)."""
        if self._An is None:
            return np.zeros(0)
        An = np.asarray(self._An(t, *q, *qd), dtype=float).reshape(self.n_natural, self.n)
        cn = np.asarray(self._cn(t, *q, *qd), dtype=float).reshape(self.n_natural)
        return An @ qd - cn

    def accel(self, t: float, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The true acceleration for the input ``tau`` (``u`` when the spec has actuators)."""
        with np.errstate(all="ignore"):
            force = self.input_matrix(t, q, qd) @ np.asarray(tau, dtype=float) if self._B is not None else tau
            a = super().accel(t, q, qd, force)
            if self._An is None or not np.all(np.isfinite(a)):
                return a
            An = np.asarray(self._An(t, *q, *qd), dtype=float).reshape(self.n_natural, self.n)
            bn = np.asarray(self._bn(t, *q, *qd), dtype=float).reshape(self.n_natural)
            cn = np.asarray(self._cn(t, *q, *qd), dtype=float).reshape(self.n_natural)
            b_star = bn - DRIFT_GAIN * (An @ qd - cn)
            if not np.all(np.isfinite(An)) or not np.all(np.isfinite(b_star)):
                return np.full(self.n, np.nan)
            LinvT = self._LinvT
            if LinvT is None:
                try:
                    LinvT = np.linalg.inv(np.linalg.cholesky(self.mass(t, q, qd))).T  # L^-T, M = L L^T
                except np.linalg.LinAlgError:
                    return np.full(self.n, np.nan)
            X = An @ LinvT
            r = b_star - An @ a
            try:  # (A_n L^-T)^+ r = X^T (X X^T)^-1 r where X has full row rank, else the pseudo-inverse
                y = X.T @ np.linalg.solve(X @ X.T, r)
            except np.linalg.LinAlgError:
                y = np.linalg.pinv(X) @ r
            return a + LinvT @ y


class ActuatedController:
    """A generated controller of a spec with natural rows / actuators, as the integrators see it:
    ``control()`` returns ``(u, beta of the control rows, alpha_hat_dot, status)``; the last
    ``u``, ``tau`` of each call are kept for the records."""

    def __init__(self, ctrl: Any, n_natural: int, m: int) -> None:
        self._c = ctrl
        self.nn, self.m = n_natural, m
        self.kind = getattr(ctrl, "kind", "numpy")
        self.NQ, self.NALPHA = ctrl.NQ, ctrl.NALPHA
        self.NC = ctrl.NC - n_natural if ctrl.NC else 0
        self.actuated = getattr(ctrl, "NU", 0) > 0 or hasattr(ctrl, "INPUTS")
        self.tau_log: dict[float, np.ndarray] = {}

    def default_alpha(self) -> np.ndarray:
        return self._c.default_alpha()

    def control(self, t, q, qd, alpha_hat, params=None):
        out = self._c.control(t, q, qd, alpha_hat, params)
        if len(out) == 5:
            u, tau, beta, ahd, st = out
        else:  # no actuators (B = I), or the zero controller of a run without constraints
            tau, beta, ahd, st = out
            u = tau if not self.actuated and self.m == self.NQ else np.zeros(self.m)
        if np.ndim(q) == 1:
            self.tau_log[float(t)] = np.asarray(tau, dtype=float)
        beta = np.asarray(beta, dtype=float)
        return u, beta[self.nn:] if beta.shape[0] >= self.nn else beta, ahd, st

    def constraints(self, t, q, qd, params=None):
        A, b, c, st = self._c.constraints(t, q, qd, params)
        nn = self.nn if np.shape(A)[0] >= self.nn else 0
        return A[nn:], b[nn:], c[nn:], st


def limit_values(d: Derivation) -> list[float] | None:
    """The input limits at the nominal parameters (None without limits)."""
    if d.limits is None:
        return None
    subs = {d.params[k]: v for k, v in d.model.parameters.items()}
    return [float(sp.sympify(e).xreplace(subs)) for e in d.limits]


def finish(res: Any, plant: NaturalPlant, ctrl: ActuatedController, u_names: list[str],
           limits: list[float] | None) -> dict[str, Any]:
    """Move the recorded inputs into ``res.u`` (``res.tau`` becomes the applied ``B u``), compute the
    natural rows' residual ``max |A_n q' - c_n|`` and the saturated steps; returns summary fields."""
    U = np.asarray(res.tau, dtype=float).reshape(len(res.t), -1)
    res.u = U
    res.u_names = list(u_names)
    res.u_limits = limits
    tau = np.zeros((len(res.t), plant.n))
    resid = np.zeros(len(res.t))
    for i, (t, q, qd) in enumerate(zip(res.t, res.q, res.qd)):
        tau[i] = plant.input_matrix(t, q, qd) @ U[i] if plant._B is not None else U[i]
        r = plant.natural_residual(t, q, qd)
        resid[i] = float(np.max(np.abs(r))) if r.size else 0.0
    res.tau = tau
    res.plant_residual = resid
    res.robot_index = plant.robot_index
    if plant._points is not None and len(res.t):
        import itertools

        P = np.array([np.asarray(plant._points(*q), dtype=float).ravel() for q in res.q]).reshape(len(res.t), -1, 2)
        res.points = P  # each robot's controlled point (a unicycle's reference point)
        pairs = list(itertools.combinations(range(P.shape[1]), 2))
        if pairs:
            i, j = (np.array(x) for x in zip(*pairs))
            res.distances = np.linalg.norm(P[:, i, :] - P[:, j, :], axis=2)  # between the controlled points
    saturated = int(np.count_nonzero((np.asarray(res.status) & 64) != 0))
    out: dict[str, Any] = {
        "plant_constraint_residual_max": float(np.max(resid)) if len(resid) else 0.0,
        "saturated_steps": saturated,
        "inputs": list(u_names),
        "u_abs_max": {nm: float(np.max(np.abs(U[:, j]))) for j, nm in enumerate(u_names)} if len(U) else {},
        "plant_drift_gain": DRIFT_GAIN,
    }
    if limits is not None:
        out["u_limits"] = dict(zip(u_names, limits))
    if saturated:
        sat_t = res.t[(np.asarray(res.status) & 64) != 0]
        out["saturated_last_t"] = float(sat_t[-1])
    return out
