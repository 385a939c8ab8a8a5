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
* :func:`pair_distances`: ``|p_i - p_j|`` of the reported robot pairs (:func:`reported_pairs`),
  :func:`pair_extremes` the min and max over every pair (chunked);
* :func:`cond_aat`: cond(A A^T) of the generated constraints() along the trajectory, on a decimated
  grid for large systems (the one quantity taken from the controller).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import sympy as sp

from ukgen.symbolic.derivation import Derivation
from ukgen.spec.numeric import evaluate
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


def cached(d: Derivation, key, make):
    """``make()`` once per derivation and key (the run without constraints reuses the main run's
    lambdified functions: a 64-robot formation has 128 rows, each lambdified in about 0.1 s)."""
    store = d.__dict__.setdefault("_ukgen_sim_cache", {})
    if key not in store:
        store[key] = make()
    return store[key]


def nominal(d: Derivation, e) -> sp.Expr:
    """A spec expression lowered to SymPy with the parameters at their nominal values (the same as
    lowering and substituting them, without a walk over the expression per substitution)."""
    from ukgen.spec.expr import lower
    from ukgen.symbolic.derivation import SympyBackend

    def table():
        values = {k: sp.Float(v) for k, v in d.model.parameters.items() if k in d.params}
        return SympyBackend({**d.symbols, **values})

    return lower(e, cached(d, "nominal_backend", table))


class ArrayBackend:
    """Evaluates a spec expression on whole columns of samples with NumPy (no SymPy, no lambdify):
    coordinates and ``t`` are arrays, parameters their nominal floats. The reported residuals of a
    64-robot formation (128 rows) took 15 s to lower to SymPy and lambdify; this takes milliseconds."""

    functions = {
        "sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos, "atan": np.arctan,
        "atan2": np.arctan2, "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "exp": np.exp, "log": np.log,
        "sqrt": np.sqrt, "abs": np.abs, "sign": np.sign, "min": np.minimum, "max": np.maximum,
    }

    def __init__(self, env: dict) -> None:
        self.env = env

    def number(self, value) -> float:
        return float(value)

    def symbol(self, name: str):
        from ukgen.spec.expr import CONSTANTS

        return CONSTANTS[name] if name in CONSTANTS else self.env[name]


def evaluate_columns(d: Derivation, e, t: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """The spec expression ``e`` (nominal parameters) at every sample, as a float array like ``t``."""
    from ukgen.spec.expr import lower
    from ukgen.spec.loader import TIME

    env = {**d.model.parameters, **dict(zip(d.model.coordinates, Q.T)), TIME: t}
    with np.errstate(all="ignore"):
        return np.broadcast_to(np.asarray(lower(e, ArrayBackend(env)), dtype=float), t.shape).copy()


class ColumnFunction:
    """``f(t, *coordinates)`` of a spec expression at the nominal parameters, on arrays of any (common,
    broadcastable) shape, evaluated by :class:`ArrayBackend` (the replacement of a lambdified SymPy form)."""

    def __init__(self, d: Derivation, e) -> None:
        self.e, self.parameters, self.coordinates = e, dict(d.model.parameters), list(d.model.coordinates)
        self._program = _compile(e, self.parameters, self.coordinates)

    def __call__(self, t, *coords):
        """The value (called at every sample of a sweep: a flat program compiled once, no tree walk)."""
        inputs = (t, *coords)
        vals: list = []
        push = vals.append
        with np.errstate(all="ignore"):
            for op, a, b in self._program:
                if op == 0:
                    push(a)                        # a constant (number, parameter, pi / e)
                elif op == 1:
                    push(inputs[a])                # t or a coordinate
                elif op == 2:
                    push(vals[a] + vals[b])
                elif op == 3:
                    push(vals[a] * vals[b])
                elif op == 4:
                    push(vals[a] ** vals[b])
                elif op == 5:
                    push(-vals[a])
                else:
                    push(a(*[vals[i] for i in b]))  # a function of ArrayBackend.functions
        return vals[-1]


def _compile(e, parameters: dict[str, float], coordinates: list[str]) -> list[tuple]:
    """``e`` as a post-order program of (op, a, b) over value slots: what :func:`ukgen.spec.expr.lower`
    computes with :class:`ArrayBackend`, in the same order (so the same floats), each node once."""
    from ukgen.spec.expr import CONSTANTS
    from ukgen.spec.loader import TIME

    slot_of_input = {TIME: 0, **{c: i + 1 for i, c in enumerate(coordinates)}}
    program: list[tuple] = []
    slot: dict[int, int] = {}
    stack: list[tuple] = [(e, False)]
    ops = {"add": 2, "mul": 3, "pow": 4, "neg": 5}
    while stack:
        node, ready = stack.pop()
        if id(node) in slot:
            continue
        if not ready and node.args:
            stack.append((node, True))
            stack.extend((x, False) for x in node.args)
            continue
        args = [slot[id(x)] for x in node.args]
        if node.op == "num":
            program.append((0, float(node.value), None))
        elif node.op == "sym":
            name = str(node.value)
            if name in slot_of_input:
                program.append((1, slot_of_input[name], None))
            else:
                program.append((0, float(CONSTANTS[name] if name in CONSTANTS else parameters[name]), None))
        elif node.op in ops:
            program.append((ops[node.op], args[0], args[1] if len(args) > 1 else None))
        elif node.op == "call":
            program.append((6, ArrayBackend.functions[str(node.value)], tuple(args)))
        else:  # pragma: no cover - the parser never builds other nodes
            raise ValueError(node.op)
        slot[id(node)] = len(program) - 1
    return program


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
            def raw(row=row):
                beta = (d.A[row, :] * sp.Matrix(d.qd))[0, 0] - d.c[row]
                return sp.lambdify([d.t, *d.q, *d.qd], beta.xreplace(subs), "numpy")
            fn = cached(d, ("residual", row), raw)
            out[cm.name] = Residual(cm.name, cm.kind, cm.name in active, _QUANTITY["velocity"], None, None,
                                    _column(fn, t, *Q.T, *QD.T), None)
            continue
        gain, target = cached(d, ("residual", row), lambda cm=cm: (
            float(evaluate(cm.gain, d.model.parameters)), float(evaluate(cm.target, d.model.parameters))))
        e = evaluate_columns(d, cm.error_function(), t, Q)
        if gain == 0.0:
            rest = float(e[0]) if len(e) else 0.0
            quantity = _QUANTITY_GAIN0.format(e=_E_TEXT[cm.kind])
        else:
            rest = target
            quantity = _QUANTITY[cm.kind]
        with np.errstate(all="ignore"):
            values = e - rest
        out[cm.name] = Residual(cm.name, cm.kind, cm.name in active, quantity, rest, gain, values, e)
    return out


#: robots up to which every pair gets a distance column (beyond: band pairs only)
ALL_PAIRS_ROBOTS = 8
#: at most this many A entries (samples x k x n) are factorised for cond(A A^T) (beyond: a decimated grid)
COND_BUDGET = 4_000_000
_CHUNK_BYTES = 64 * 2 ** 20


def pair_distances(Q: np.ndarray, robots: list[str], dim: int,
                   pairs: list[tuple[int, int]] | None = None) -> tuple[list[str], np.ndarray]:
    """Names ``ri_rj`` and distances ``|p_i - p_j|`` (N, pairs) of ``pairs`` (default: every robot pair)."""
    if pairs is None:
        pairs = list(itertools.combinations(range(len(robots)), 2))
    names = [f"{robots[i]}_{robots[j]}" for i, j in pairs]
    P = Q[:, :len(robots) * dim].reshape(len(Q), len(robots), dim)
    if not pairs:
        return names, np.zeros((len(Q), 0))
    i, j = (np.array(x) for x in zip(*pairs))
    return names, np.linalg.norm(P[:, i, :] - P[:, j, :], axis=2)


def reported_pairs(robots: list[str], band_pairs: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """The pairs with a distance column: every pair of a small formation, else the band pairs
    (a 64-robot formation has 2016 pairs and 63 bands)."""
    if len(robots) <= ALL_PAIRS_ROBOTS:
        return list(itertools.combinations(range(len(robots)), 2))
    return sorted(set(band_pairs))


def pair_extremes(t: np.ndarray, Q: np.ndarray, robots: list[str], dim: int) -> dict | None:
    """min and max of ``|p_i - p_j|`` over every robot pair and sample, with the pair and time,
    computed in chunks of samples (vectorised, never all pairs x samples at once).

    Within a chunk the squared distances are formed one offset ``j - i`` at a time (contiguous slices, no
    gather of the i < j pairs), with the same operations as the pair-by-pair form (``dx*dx + dy*dy``, axes
    in order), so the extremes are the same values; the first sample reaching the chunk's extreme is then
    searched pair by pair in the i < j order, so ties resolve as before (first sample, then first pair).
    A chunk with a NaN distance is done pair by pair (``nanargmin`` / ``nanargmax``)."""
    r = len(robots)
    if r < 2 or len(t) == 0:
        return None
    iu, ju = np.triu_indices(r, 1)
    P = Q[:, :r * dim].reshape(len(Q), r, dim)
    step = max(1, _CHUNK_BYTES // (8 * len(iu) * (dim + 1)))
    best = {"min": (np.inf, 0, 0), "max": (-np.inf, 0, 0)}

    def pairwise(X: list[np.ndarray], rows) -> np.ndarray:  # every i < j pair of the samples ``rows``
        D2 = np.zeros((len(X[0][rows]), len(iu)))
        for k in range(dim):  # one axis at a time; the square root only at the extremes
            diff = X[k][rows][:, iu] - X[k][rows][:, ju]
            D2 += diff * diff
        return D2

    for a in range(0, len(t), step):
        X = [np.ascontiguousarray(P[a:a + step, :, k]) for k in range(dim)]
        m = len(X[0])
        lo_o, hi_o = np.empty((r - 1, m)), np.empty((r - 1, m))
        finite = True
        for o in range(1, r):  # the pairs (i, i + o)
            D = X[0][:, :r - o] - X[0][:, o:]
            D *= D  # 0 + dx*dx in the pairwise form: the same value
            for k in range(1, dim):
                diff = X[k][:, :r - o] - X[k][:, o:]
                diff *= diff
                D += diff
            if np.isnan(D).any():
                finite = False
                break
            lo_o[o - 1], hi_o[o - 1] = D.min(axis=1), D.max(axis=1)
        if finite:
            per_lo, per_hi = lo_o.min(axis=0), hi_o.max(axis=0)
            s_min, s_max = int(np.argmin(per_lo)), int(np.argmax(per_hi))
            k_min = (s_min, int(np.argmin(pairwise(X, slice(s_min, s_min + 1))[0])))
            k_max = (s_max, int(np.argmax(pairwise(X, slice(s_max, s_max + 1))[0])))
            v_min, v_max = per_lo[s_min], per_hi[s_max]
        else:
            D2 = pairwise(X, slice(None))
            lo, hi = (np.nanargmin, np.nanargmax) if np.isnan(D2).any() else (np.argmin, np.argmax)
            with np.errstate(invalid="ignore"):
                k_min, k_max = np.unravel_index(lo(D2), D2.shape), np.unravel_index(hi(D2), D2.shape)
            v_min, v_max = D2[k_min], D2[k_max]
        d_min, d_max = float(np.sqrt(v_min)), float(np.sqrt(v_max))
        if d_min < best["min"][0]:
            best["min"] = (d_min, a + int(k_min[0]), int(k_min[1]))
        if d_max > best["max"][0]:
            best["max"] = (d_max, a + int(k_max[0]), int(k_max[1]))
    out: dict = {"pairs": len(iu)}
    for key, (v, ti, pi) in best.items():
        out[key] = v
        out[f"{key}_pair"] = f"{robots[iu[pi]]}_{robots[ju[pi]]}"
        out[f"{key}_t"] = float(t[ti])
    return out


def cond_aat(ctrl, t: np.ndarray, Q: np.ndarray, QD: np.ndarray, budget: int = COND_BUDGET
             ) -> tuple[np.ndarray, int]:
    """cond(A A^T) = (s_max / s_min)^2 of the generated A, and the stride of the samples where it was
    computed: every sample while samples x k x n <= ``budget``, else a decimated grid of
    ``budget / (k n)`` samples (every stride-th sample and the last); NaN at the samples not
    evaluated. The SVDs run in chunks of samples, so memory stays bounded."""
    N = len(t)
    if ctrl.NC == 0 or N == 0:
        return np.zeros(N), 1
    size = ctrl.NC * ctrl.NQ
    stride = max(1, -(-N * size // budget))
    idx = np.unique(np.r_[np.arange(0, N, stride), N - 1])
    cond = np.full(N, np.nan)
    chunk = max(1, _CHUNK_BYTES // (8 * size))
    numpy_ctrl = getattr(ctrl, "kind", "") == "numpy"
    for a in range(0, len(idx), chunk):
        sel = idx[a:a + chunk]
        if numpy_ctrl:
            A, _, _, status = ctrl.constraints(t[sel], Q[sel].T, QD[sel].T)
            A = np.moveaxis(A, -1, 0)  # (samples, k, n)
        else:
            out = [ctrl.constraints(t[i], Q[i], QD[i]) for i in sel]
            A = np.array([o[0] for o in out]).reshape(len(sel), ctrl.NC, ctrl.NQ)
            status = np.array([o[3] for o in out])
        with np.errstate(all="ignore"):
            finite = np.all(np.isfinite(A), axis=(1, 2)) & (np.asarray(status) == 0)  # zeroed where status != 0
            s = np.zeros((len(sel), min(A.shape[1], A.shape[2])))
            if finite.any():
                s[finite] = np.linalg.svd(A[finite], compute_uv=False)
            c = np.where(s[:, -1] > 0, (s[:, 0] / np.where(s[:, -1] > 0, s[:, -1], 1.0)) ** 2, np.inf)
            c[~finite] = np.nan
        cond[sel] = c
    return cond, int(stride)
