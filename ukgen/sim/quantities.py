"""What the simulation report measures, computed from the spec (never from the generated controller).

* :func:`band_geometry`: what a band limits, by the spec's ``d``: the robot pair when ``d`` is
  exactly the squared distance between two robots, else the robots (or coordinates) it involves;
* :func:`constraint_residuals`: per constraint, the distance of its error from the value its
  row drives it to (the *rest value*) along the trajectory:

  - ``servo``: ``e = h``, rest 0;
  - ``arrival``: ``e = |p - target|^2 - radius^2``, rest 0;
  - ``band``: the barrier ``e = ln[(upper^2 - d)(d - lower^2)]``, rest ``target``;
  - a row with ``gain`` 0 (``beta = e'``) only holds ``e`` constant: its rest value is ``e`` at
    the first sample, whatever its kind;
  - ``velocity``: no error function; the residual is ``beta = A(q, t) q' - c(q, t)`` itself,
    evaluated from the state (so it is defined also where the controller is not);
* :func:`pair_distances`: ``|p_i - p_j|`` of every robot pair of a formation.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import sympy as sp

from ukgen.symbolic.derivation import Derivation
from ukgen.spec.unicycle import robot_positions

_QUANTITY = {
    "servo": "h(q, t) (rest value 0)",
    "arrival": "|p - target|^2 - radius^2 (rest value 0)",
    "band": "e - target, e = ln[(upper^2 - d)(d - lower^2)]",
    "velocity": "beta = A(q, t) q' - c(q, t) (rest value 0)",
}
_QUANTITY_GAIN0 = "e - e(t = 0): gain 0, the row only holds e = {e} constant"
_E_TEXT = {"servo": "h", "arrival": "|p - target|^2 - radius^2", "band": "ln[(upper^2 - d)(d - lower^2)]"}


@dataclass
class Residual:
    """One constraint's reported error along the trajectory."""

    name: str
    kind: str
    active: bool
    quantity: str  # what ``values`` is, in words
    rest: float | None  # the rest value subtracted from e (None for velocity rows)
    gain: float | None
    values: np.ndarray  # (N,) the residual
    e: np.ndarray | None  # (N,) the error function e itself (None for velocity rows)


def _subs(d: Derivation) -> dict[sp.Symbol, float]:
    return {d.params[k]: v for k, v in d.model.parameters.items()}


def _column(fn, t: np.ndarray, *cols: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"):
        return np.broadcast_to(np.asarray(fn(t, *cols), dtype=float), t.shape).copy()


def band_geometry(d: Derivation, expr: sp.Expr) -> tuple[list[str], bool]:
    """(robots that ``d`` involves, whether ``d`` is exactly their squared distance)."""
    spec = d.model.spec
    if spec.robots is None:
        return [], False
    dim = spec.dim or 2
    pos = robot_positions(spec, d.q)  # each robot's position symbols (unicycles: x_i, y_i of x, y, th)
    index = {s: i for i, ps in enumerate(pos) for s in ps}
    robots = sorted({index[s] for s in expr.free_symbols if s in index})
    names = [spec.robots[i].name for i in robots]
    if len(robots) != 2:
        return names, False
    i, j = robots
    sq = sum((pos[i][k] - pos[j][k]) ** 2 for k in range(dim))
    return names, sp.expand(expr - sq) == 0


def constraint_residuals(d: Derivation, t: np.ndarray, Q: np.ndarray, QD: np.ndarray,
                         active: set[str]) -> dict[str, Residual]:
    """The residual of every constraint of the spec (dropped ones too, marked inactive)."""
    subs = _subs(d)
    out: dict[str, Residual] = {}
    for row, cm in enumerate(d.model.constraints):
        if cm.is_raw:
            beta = (d.A[row, :] * sp.Matrix(d.qd))[0, 0] - d.c[row]
            fn = sp.lambdify([d.t, *d.q, *d.qd], beta.subs(subs), "numpy")
            out[cm.name] = Residual(cm.name, cm.kind, cm.name in active, _QUANTITY["velocity"], None, None,
                                    _column(fn, t, *Q.T, *QD.T), None)
            continue
        fn = sp.lambdify([d.t, *d.q], d.lower(cm.error_function()).subs(subs), "numpy")
        e = _column(fn, t, *Q.T)
        gain = float(d.lower(cm.gain).subs(subs))
        if gain == 0.0:
            rest = float(e[0]) if len(e) else 0.0
            quantity = _QUANTITY_GAIN0.format(e=_E_TEXT[cm.kind])
        else:
            rest = float(d.lower(cm.target).subs(subs))
            quantity = _QUANTITY[cm.kind]
        with np.errstate(all="ignore"):
            values = e - rest
        out[cm.name] = Residual(cm.name, cm.kind, cm.name in active, quantity, rest, gain, values, e)
    return out


def pair_distances(Q: np.ndarray, robots: list[str], dim: int) -> tuple[list[str], np.ndarray]:
    """Names ``ri_rj`` and distances ``|p_i - p_j|`` (N, pairs) of every robot pair."""
    pairs = list(itertools.combinations(range(len(robots)), 2))
    names = [f"{robots[i]}_{robots[j]}" for i, j in pairs]
    P = Q[:, :len(robots) * dim].reshape(len(Q), len(robots), dim)
    if not pairs:
        return names, np.zeros((len(Q), 0))
    i, j = (np.array(x) for x in zip(*pairs))
    return names, np.linalg.norm(P[:, i, :] - P[:, j, :], axis=2)
