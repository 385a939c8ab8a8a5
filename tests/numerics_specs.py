"""Specs for tests/test_numerics.py (issue 13) and a one-derivation build of them.

The specs are written here as YAML text: a 3-D system with two exactly dependent rows, a 3-D
system with a scalable row that vanishes at x = y = 0, the two-row system of issue 13 with a
scalable row, a 3-link planar arm (point masses at the link ends, its mass matrix written out as
sum_i m_i J_i^T J_i) whose end-effector rows become parallel when the arm is stretched, and a
cart-pole whose cart moves in a band. ``decision`` and ``tau_bound`` recompute the documented
rank decision and a bound of the force with NumPy, from the SymPy derivation.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np
import sympy as sp

from reference_controller import ReferenceController
from ukgen.synthesis import conditioning
from ukgen.synthesis.controller import synthesize
from ukgen.symbolic.derivation import derive
from ukgen.codegen.c import emit_c
from ukgen.codegen.numpy_emitter import emit_numpy
from ukgen.symbolic.model import build_model
from ukgen.codegen.runtime import CController, load_numpy_module
from ukgen.spec.loader import load_spec


def _controller(kappa: float = 5, lam: float = 0.1) -> str:
    return f"""
controller:
  kappa: {kappa}
  lambda: {lam}
  k1: 1
  k2: 0.3
  alpha0: 1
  phi_hat: [1]
"""


def _simulation(q0: list[float]) -> str:
    return f"""
simulation:
  t_final: 1
  dt: 0.001
  initial: {{q: {q0}, qd: {[0] * len(q0)}}}
"""


def crash_spec() -> str:
    """Issue 13 case 1: diagonal q-dependent M, rows x - 1 and 2 (x - 1) (exactly dependent,
    constant), plus y + z - 2."""
    return """version: 1
name: dep3
parameters:
  m: 2.0
system:
  coordinates: [x, y, z]
  M: {diag: [m*(2 + sin(x)), m*(1 + y**2), m*(3 + cos(z))]}
  G: [0, m*y, 0]
constraints:
  - name: a
    servo: {h: x - 1, gain: 1}
  - name: b
    servo: {h: 2*(x - 1), gain: 1}
  - name: c
    servo: {h: y + z - 2, gain: 1.5}
""" + _controller() + _simulation([0.5, 0.2, 0.1])


def two_rows_spec(s: float, name: str) -> str:
    """Issue 13 case 2: x, y, M = I, rows s*(x - 1) and y - 1 (kappa 10, lambda 1: at q = (1, 0),
    qd = 0 and alpha_hat = 1 the force is kappa + 1 on y)."""
    return f"""version: 1
name: {name}
system:
  coordinates: [x, y]
  M: {{diag: [1, 1]}}
constraints:
  - name: sx
    servo: {{h: {s!r}*(x - 1), gain: 1}}
  - name: sy
    servo: {{h: y - 1, gain: 1}}
""" + _controller(10, 1) + _simulation([0.3, 0.2])


def inv3_spec(s: float, name: str) -> str:
    """3-D system, diagonal q-dependent M, rows s*(x*y - 1) (vanishes at x = y = 0), y + z^2 - 2 and
    x - z (dependent where y = 2 x z)."""
    return f"""version: 1
name: {name}
parameters:
  m: 1.5
system:
  coordinates: [x, y, z]
  M: {{diag: [m*(2 + sin(x)), m*(1 + y**2), m*(3 + cos(z))]}}
  G: [0, m*y, 0.5*z]
constraints:
  - name: a
    servo: {{h: {s!r}*(x*y - 1), gain: 1}}
  - name: b
    servo: {{h: y + z**2 - 2, gain: 1}}
  - name: c
    servo: {{h: x - z, gain: 2}}
""" + _controller() + _simulation([0.5, 0.8, 0.3])


ARM_LENGTHS = (1.0, 0.8, 0.6)
ARM_MASSES = (1.0, 1.0, 0.5)


def _arm_terms() -> tuple[list[list[str]], list[str], str, str]:
    """M (3 x 3), G (3) and the end-effector position of the planar 3-link arm, as spec text:
    p_i = sum_{a <= i} l_a (cos th_a, sin th_a), th_a = q1 + ... + qa; M = sum_i m_i J_i^T J_i,
    i.e. M_jk = sum_{i >= max(j, k)} m_i sum_{a = j..i} sum_{b = k..i} l_a l_b cos(th_a - th_b);
    G = grad of V = g sum_i m_i y_i."""
    def th(a: int) -> str:
        return " + ".join(f"q{c + 1}" for c in range(a + 1))

    def rel(a: int, b: int) -> str:  # th_a - th_b
        lo, hi = sorted((a, b))
        return " + ".join(f"q{c + 1}" for c in range(lo + 1, hi + 1))

    def term(a: int, b: int) -> str:
        return f"l{a + 1}**2" if a == b else f"l{a + 1}*l{b + 1}*cos({rel(a, b)})"

    M = [[" + ".join(f"m{i + 1}*({' + '.join(term(a, b) for a in range(j, i + 1) for b in range(k, i + 1))})"
                     for i in range(max(j, k), 3)) for k in range(3)] for j in range(3)]
    G = [" + ".join(f"m{i + 1}*g*({' + '.join(f'l{a + 1}*cos({th(a)})' for a in range(j, i + 1))})"
                    for i in range(j, 3)) for j in range(3)]
    px = " + ".join(f"l{a + 1}*cos({th(a)})" for a in range(3))
    py = " + ".join(f"l{a + 1}*sin({th(a)})" for a in range(3))
    return M, G, px, py


def arm3_spec(s: float, name: str) -> str:
    """3-link planar arm; rows: end effector x (times s) and y to a fixed point. The two rows are
    parallel exactly when the arm is stretched (q2 = q3 = 0 mod pi): then every column of the
    end-effector Jacobian is a multiple of (-sin q1, cos q1)."""
    M, G, px, py = _arm_terms()
    rows = "\n".join(f"    - [{', '.join(r)}]" for r in M)
    params = "\n".join([f"  l{i + 1}: {v}" for i, v in enumerate(ARM_LENGTHS)]
                       + [f"  m{i + 1}: {v}" for i, v in enumerate(ARM_MASSES)])
    return f"""version: 1
name: {name}
parameters:
{params}
  g: 9.81
  xc: 1.2
  yc: 1.1
system:
  coordinates: [q1, q2, q3]
  M:
{rows}
  G: [{', '.join(G)}]
constraints:
  - name: ee_x
    servo: {{h: {s!r}*({px} - xc), gain: 2}}
  - name: ee_y
    servo: {{h: {py} - yc, gain: 2}}
""" + _controller() + _simulation([0.3, 0.8, 0.5])


def cartpole_spec(name: str = "cartpole") -> str:
    """Cart-pole (coupled q-dependent M); the cart in the band 1 < x + 2.5 < 4 (its row vanishes
    at x = 0, where d = 2.5 = (1^2 + 2^2) / 2) and the pole servoed upright."""
    return f"""version: 1
name: {name}
parameters:
  mc: 1.5
  mp: 0.4
  l: 0.7
  g: 9.81
system:
  coordinates: [x, th]
  M: [[mc + mp, mp*l*cos(th)], [mp*l*cos(th), mp*l**2]]
  C: [[0, -mp*l*sin(th)*th_dot], [0, 0]]
  G: [0, -mp*g*l*sin(th)]
constraints:
  - name: rail
    band: {{d: x + 2.5, lower: 1, upper: 2, gain: 1, target: 0.5}}
  - name: upright
    servo: {{h: th, gain: 3}}
""" + _controller() + _simulation([0.5, 0.1])


@dataclass
class Built:
    """One spec: its derivation, the reference, the NumPy module and the C in both precisions."""

    d: object
    plan: object
    ref: ReferenceController
    npm: ModuleType
    cd: CController
    cf: CController | None

    def A(self, t: float, q, qd) -> np.ndarray:
        """A from the SymPy derivation (not from the generated code)."""
        return np.array(self._abc(t, list(q), list(qd), self._p)[0], dtype=float)

    def __post_init__(self) -> None:
        d = self.d
        names = list(d.model.parameters)
        self._p = [d.model.parameters[k] for k in names]
        self._abc = sp.lambdify([d.t, d.q, d.qd, [d.params[k] for k in names]], [d.A, d.M], "numpy")

    def Mb(self, t: float, q) -> np.ndarray:
        """The nominal mass matrix from the SymPy derivation."""
        return np.array(self._abc(t, list(q), [0.0] * len(q), self._p)[1], dtype=float)


def build_spec(spec: str | Path, out: Path, float_too: bool = True) -> Built:
    """Derive once, emit the C (double and float) and the NumPy module (what ``ukgen build`` does
    with the same pipeline, without deriving twice), compile the C with the default flags."""
    spec = Path(spec)
    d = derive(build_model(load_spec(spec)))
    plan = synthesize(d)
    folders = {}
    for precision in ("double", "float") if float_too else ("double",):
        folder = out / precision / plan.name
        folder.mkdir(parents=True, exist_ok=True)
        files = emit_c(plan, precision)
        if precision == "double":
            files.update(emit_numpy(plan))
        for fname, text in files.items():
            (folder / fname).write_text(text, encoding="utf-8")
        folders[precision] = folder
    npm = load_numpy_module(folders["double"] / f"{plan.name}_numpy.py")
    cd = CController(folders["double"] / f"{plan.name}.c")
    cf = CController(folders["float"] / f"{plan.name}.c") if float_too else None
    return Built(d, plan, ReferenceController(d), npm, cd, cf)


def write_spec(text: str, folder: Path, name: str) -> Path:
    path = folder / f"{name}.yaml"
    path.write_text(text, encoding="utf-8")
    return path


#: the documented tolerances of the k x k solves (ukgen/synthesis/conditioning.py): RANK_TOL, COND_TOL, DAMPING
TOLS = {p: (float(conditioning.RANK_TOL[p]), float(conditioning.COND_TOL[p]), float(conditioning.DAMPING[p]))
        for p in ("double", "float")}


def _pivots(S: np.ndarray, mu: float, rel: bool) -> np.ndarray:
    """Pivots of the LDL^T factorisation of S + mu I (relative to the diagonal when rel)."""
    n = S.shape[0]
    S = S + mu * np.eye(n)
    piv = np.empty(n)
    W = S.copy()
    for j in range(n):
        d = W[j, j]
        piv[j] = d / S[j, j] if rel else d
        if d <= 0:
            d = mu if mu > 0 else 1.0  # as documented: a non-positive pivot is replaced
            W[j, j] = d
        W[j + 1:, j + 1:] -= np.outer(W[j + 1:, j], W[j, j + 1:]) / d
    return piv


def decision(b: Built, t: float, q, qd, precision: str = "double") -> dict:
    """The documented decision, recomputed with NumPy from the SymPy A and Mb: rows scaled by
    1/sqrt(max(||A_i||^2, ROW_SCALE_i^2)); rho = smallest pivot of the scaled A A^T in the
    build-time elimination order; mu, the S1 pivots and the status bits 1, 2, 256; kappa, the larger
    condition number of the two equilibrated systems (inf where singular)."""
    rank_tol, cond_tol, damping = TOLS[precision]
    A = b.A(t, q, qd)
    den = np.maximum(np.sum(A * A, axis=1), np.asarray(b.plan.row_scale) ** 2)
    Ah = A / np.sqrt(den)[:, None]
    o2, o1 = b.plan.order["S2"], b.plan.order["S1"]
    S2 = (Ah @ Ah.T)[np.ix_(o2, o2)]
    rho2 = max(0.0, float(np.min(_pivots(S2, 0.0, False))))
    mu = damping * (1 - rho2 / rank_tol) if rho2 < rank_tol else 0.0
    S1 = (Ah @ np.linalg.solve(b.Mb(t, q), Ah.T))[np.ix_(o1, o1)]
    scale = float(np.max(np.diag(S1)))
    scale = scale if scale > 0 else 1.0
    m = mu * scale
    rho1 = max(0.0, float(np.min(_pivots(S1, m, True))))
    if rho1 <= rank_tol:
        m = max(m, damping * scale)
    bits = (2 if mu > 0 else 0) | (1 if m > 0 else 0) | (256 if min(rho1, rho2) <= cond_tol else 0)
    kappa = max(np.linalg.cond(S1), np.linalg.cond(S2)) if min(rho1, rho2) > 0 else np.inf
    return {"rho2": rho2, "rho1": rho1, "mu": mu, "m": m, "scale1": scale, "bits": bits, "den": den, "Ah": Ah,
            "kappa": kappa}


def tau_bound(b: Built, t: float, q, qd, alpha, precision: str = "double", dec: dict | None = None) -> float | None:
    """An upper bound of ||tau|| where the documented regularisation is on (None elsewhere).

    With Ah = D A (D = 1/sqrt(den)) and the regularised solve refined twice (3 solves of
    (S^ + mu I)), each singular value sigma of the equilibrated system enters the force with the
    factor f(sigma)/sigma, f = 1 - (mu / (sigma^2 + mu))^3 <= min(1, 3 sigma^2 / mu), hence at most
    sqrt(3 / mu): ||p2 + p3|| <= gain ||Mb|| sqrt(3/mu) ||D beta|| and, with B = Ah Mb^-1/2,
    ||p1|| <= ||Mb^1/2|| sqrt(3/m) ||D r||, r = b + A Mb^-1 (C qd + G + f), m = mu * scale."""
    rank_tol, _, damping = TOLS[precision]
    dec = dec or decision(b, t, q, qd, precision)
    if dec["rho2"] > rank_tol / 2:
        return None
    R = b.ref
    A, bb, c, M, C, G, f, ph = (np.array(x, dtype=float) for x in R.f(t, list(q), list(qd), R.p))
    qd = np.asarray(qd, dtype=float)
    beta = A @ qd - c.ravel()
    r = bb.ravel() + A @ np.linalg.solve(M, C @ qd + G.ravel() + f.ravel())
    D = 1 / np.sqrt(dec["den"])
    phi = float(np.dot(alpha, ph.ravel()))
    nb = float(np.linalg.norm(beta))
    gain = R.kappa + (phi / nb if nb * phi > R.lam else phi * phi / R.lam)
    mu = 0.9 * dec["mu"]  # rho from NumPy, not the C's rounding: a margin
    m = mu * dec["scale1"]
    w = np.linalg.eigvalsh(M)
    return (np.sqrt(w.max()) * np.sqrt(3 / m) * np.linalg.norm(D * r)
            + gain * w.max() * np.sqrt(3 / mu) * np.linalg.norm(D * beta))
