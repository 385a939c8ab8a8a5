"""The correct A (3x4), c, b of Zhu & Yang (2022), section 4, derived by hand.

Written from the paper and first principles only; nothing here imports ukgen.

Coordinates ``q = [x1, y1, x2, y2]``, velocities ``q' = [x1_dot, y1_dot, x2_dot, y2_dot]``.
Interpretation (see docs/typos.md):

* band (row 1): ``d = (x1-x2)^2 + (y1-y2)^2`` (squared distance, eqs. 7 and 25),
  ``e1 = ln[(R^2-d)(d-r^2)]`` (eq. 9) and ``beta1 = e1'`` (eq. 11), so ``c1 = 0``;
* arrival (rows 2, 3): ``e = (x-xb)^2 + (y-yb)^2 - s^2`` (the squared form used in
  eqs. 28-31) and ``beta = e' + l e`` (eq. 14), so ``c = -l e``;
* ``A q' = c`` (eq. 3), ``b = -(dA/dt) q' + dc/dt`` (eq. 4), so ``A q'' = b`` (eq. 5).

Writing ``N = R^2 + r^2 - 2d``, ``D = (R^2-d)(d-r^2)``: ``D' = N d'`` and
``N' = -2 d'``, hence for ``F(d) = ln D``: ``F' = N/D`` and
``F'' = (-2 D - N^2)/D^2``. With ``e1' = F'(d) d'`` and
``d' = 2 (dx dx' + dy dy')``, ``d'' = 2 (dx'^2 + dy'^2) + 2 (dx dx'' + dy dy'')``::

    e1'' = F'' d'^2 + F' d''
         = A1 q'' + [2 N (dx'^2 + dy'^2)/D - (8 D + 4 N^2)/D^2 (dx dx' + dy dy')^2]

so ``b1 = -2 N (dx'^2+dy'^2)/D + (8 D + 4 N^2)/D^2 (dx dx' + dy dy')^2``.

For an arrival row ``beta = 2 (x-xb) x' + 2 (y-yb) y' + l e``;
``beta' = A q'' + 2 x'^2 + 2 y'^2 + 2 l ((x-xb) x' + (y-yb) y')``, so
``b = -2 x'^2 - 2 y'^2 - 2 l ((x-xb) x' + (y-yb) y')``.
"""
from __future__ import annotations

import sympy as sp

x1, y1, x2, y2 = sp.symbols("x1 y1 x2 y2")
x1_dot, y1_dot, x2_dot, y2_dot = sp.symbols("x1_dot y1_dot x2_dot y2_dot")
x1_ddot, y1_ddot, x2_ddot, y2_ddot = sp.symbols("x1_ddot y1_ddot x2_ddot y2_ddot")
t = sp.Symbol("t")
r_min, R_max, xb1, yb1, xb2, yb2, s1, s2, l1, l2 = sp.symbols("r_min R_max xb1 yb1 xb2 yb2 s1 s2 l1 l2")

q = sp.Matrix([x1, y1, x2, y2])
qd = sp.Matrix([x1_dot, y1_dot, x2_dot, y2_dot])
qdd = sp.Matrix([x1_ddot, y1_ddot, x2_ddot, y2_ddot])

# --- band (eqs. 9-11, 25) ---------------------------------------------------
dx, dy = x1 - x2, y1 - y2
dxd, dyd = x1_dot - x2_dot, y1_dot - y2_dot
d = dx**2 + dy**2
N = R_max**2 + r_min**2 - 2 * d
D = (R_max**2 - d) * (d - r_min**2)
e1 = sp.log((R_max**2 - d) * (d - r_min**2))
S = dx * dxd + dy * dyd  # d'/2

A1 = (N / D * 2) * sp.Matrix([[dx, dy, -dx, -dy]])
c1 = sp.S.Zero
b1 = -2 * N * (dxd**2 + dyd**2) / D + (8 * D + 4 * N**2) / D**2 * S**2

# --- arrival (eqs. 12-14, 28-31, squared form) ---------------------------------
e2 = (x1 - xb1) ** 2 + (y1 - yb1) ** 2 - s1**2
e3 = (x2 - xb2) ** 2 + (y2 - yb2) ** 2 - s2**2

A2 = sp.Matrix([[2 * (x1 - xb1), 2 * (y1 - yb1), 0, 0]])
c2 = -l1 * e2
b2 = -2 * x1_dot**2 - 2 * y1_dot**2 - 2 * l1 * ((x1 - xb1) * x1_dot + (y1 - yb1) * y1_dot)

A3 = sp.Matrix([[0, 0, 2 * (x2 - xb2), 2 * (y2 - yb2)]])
c3 = -l2 * e3
b3 = -2 * x2_dot**2 - 2 * y2_dot**2 - 2 * l2 * ((x2 - xb2) * x2_dot + (y2 - yb2) * y2_dot)

A = sp.Matrix.vstack(A1, A2, A3)
c = sp.Matrix([c1, c2, c3])
b = sp.Matrix([b1, b2, b3])

#: error functions and the first-order forms beta = e' (band) and e' + l e (arrival)
errors = [e1, e2, e3]
gains = [sp.S.Zero, l1, l2]

PARAMS = {"r_min": r_min, "R_max": R_max, "xb1": xb1, "yb1": yb1, "xb2": xb2, "yb2": yb2,
          "s1": s1, "s2": s2, "l1": l1, "l2": l2}
#: the paper's values (section 4)
VALUES = {r_min: 1, R_max: 4, xb1: 4, yb1: 2, xb2: 4, yb2: 3, s1: sp.Rational(1, 2),
          s2: sp.Rational(1, 2), l1: sp.Rational(1, 2), l2: sp.Rational(1, 2)}


def ddt(expr: sp.Expr) -> sp.Expr:
    """Total time derivative along q' (q'' enters only where the expression has q')."""
    out = sp.diff(expr, t)
    for qi, vi, ai in zip(q, qd, qdd):
        out += sp.diff(expr, qi) * vi + sp.diff(expr, vi) * ai
    return out
