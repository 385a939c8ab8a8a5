"""Eqs. (26)-(31) of Zhu & Yang (2022) transcribed literally, errors included.

Each name is one printed object. Where a literal reading is impossible the
closest reading is taken and said so. Nothing here imports ukgen.

Notation: ``d`` is the squared distance ``(x1-x2)^2 + (y1-y2)^2`` (eq. 25, "let
d_q = ..."); the numerator's ``d(x, y)`` in eq. (26) is taken to be the same ``d``.
"""
from __future__ import annotations

import sympy as sp

from .zhu_yang_corrected import (R_max, l1, l2, r_min, s1, t, x1, x1_dot, x2, x2_dot, xb1, xb2, y1,  # noqa: F401
                                 y1_dot, y2, y2_dot, yb1, yb2)

#: eq. (29) uses a radius r_2 that the paper never defines
r_2 = sp.Symbol("r_2")

d = (x1 - x2) ** 2 + (y1 - y2) ** 2
N = R_max**2 + r_min**2 - 2 * d
D = (R_max**2 - d) * (d - r_min**2)

# --- eq. (26): e1' = 2{R^2+r^2-2d}/((R^2-d)(d-r^2)) [x1-x2, y1-y2, x2-x1, y2-y1]^T [x1', y1', x1', y2'] = A1 q' - c1
A1_eq26 = (2 * N / D) * sp.Matrix([[x1 - x2, y1 - y2, x2 - x1, y2 - y1]])
#: the printed velocity vector: third entry x1' (should be x2')
qd_eq26 = sp.Matrix([x1_dot, y1_dot, x1_dot, y2_dot])
e1dot_eq26 = (A1_eq26 * qd_eq26)[0]
#: eq. (11) sets beta1 := e1' and eq. (26) writes e1' = A1 q' - c1, so c1 = 0
c1_eq26 = sp.S.Zero

# --- eq. (27): e1'' = 2{..}/(..) [x1-x2, y1-y2]^T [x1', y1', x2', y2']
#                     + 2{..}((x1'-x2')^2 + (y1'-y2')^2)/((R^2-d)(d-r^2))
#                     - (8(R^2-d)(d-r^2) + 4(R^2+r^2-2d)^2)/((R^2-d)(d-r^2)^2) [(x1-x2)(x1'-x2') + (y1-y2)(y1'-y2')]^2
#                     = A1 q'' - b1
#: the printed 2-vector [x1-x2, y1-y2] against a 4-vector; the only dimensionally
#: possible reading pads it with zeros
A1_eq27 = (2 * N / D) * sp.Matrix([[x1 - x2, y1 - y2, 0, 0]])
#: the vector the row multiplies in the first term: printed with single dots (velocities)
vec_eq27 = sp.Matrix([x1_dot, y1_dot, x2_dot, y2_dot])
S = (x1 - x2) * (x1_dot - x2_dot) + (y1 - y2) * (y1_dot - y2_dot)
second_eq27 = 2 * N * ((x1_dot - x2_dot) ** 2 + (y1_dot - y2_dot) ** 2) / D
#: the printed denominator of the third term: (R^2-d)(d-r^2)^2
den3_eq27 = (R_max**2 - d) * (d - r_min**2) ** 2
third_eq27 = -(8 * D + 4 * N**2) / den3_eq27 * S**2
e1ddot_eq27 = (A1_eq27 * vec_eq27)[0] + second_eq27 + third_eq27
#: "= A1 q'' - b1": everything but the A1-term is -b1
b1_eq27 = -(second_eq27 + third_eq27)


def b1_eq27_with_denominator(den: sp.Expr) -> sp.Expr:
    """``b1`` of eq. (27) with the third term's denominator replaced by ``den``."""
    return -(second_eq27 - (8 * D + 4 * N**2) / den * S**2)


# --- eq. (28): e2' = [2(x1-xb1), 2(y1-yb1), 0, 0]^T q' + l1(x1-xb1)^2 + l1(y1-yb1)^2 - l1 s1^2 =: A2 q' - c2
A2_eq28 = sp.Matrix([[2 * (x1 - xb1), 2 * (y1 - yb1), 0, 0]])
c2_eq28 = -(l1 * (x1 - xb1) ** 2 + l1 * (y1 - yb1) ** 2 - l1 * s1**2)
#: the printed left-hand side, "e2'" (the expression is e2' + l1 e2, i.e. beta2)
lhs_eq28 = "e2_dot"

# --- eq. (29): e3' = [0, 0, 2(x2-xb1), 2(y2-yb1)]^T q' + l2(x2-xb2)^2 + l2(y2-yb2)^2 - l2 r_2^2 =: A3 q' - c3
A3_eq29 = sp.Matrix([[0, 0, 2 * (x2 - xb1), 2 * (y2 - yb1)]])
c3_eq29 = -(l2 * (x2 - xb2) ** 2 + l2 * (y2 - yb2) ** 2 - l2 * r_2**2)

# --- eq. (30), labelled e3'': [2(x1-xb1), 2(y1-yb1), 0, 0]^T [x1', y1', x2', y2']
#                              + 2x1'^2 + 2y1'^2 + 2l1(x1-xb1)x1' + 2l1(y1-yb1)y1' =: A2 q'' - b2
lhs_eq30 = "e3_ddot"
A2_eq30 = sp.Matrix([[2 * (x1 - xb1), 2 * (y1 - yb1), 0, 0]])
vec_eq30 = sp.Matrix([x1_dot, y1_dot, x2_dot, y2_dot])
b2_eq30 = -(2 * x1_dot**2 + 2 * y1_dot**2 + 2 * l1 * (x1 - xb1) * x1_dot + 2 * l1 * (y1 - yb1) * y1_dot)

# --- eq. (31), labelled e3'': [0, 0, 2(x2-xb1), 2(y2-yb1)]^T [x1', y1', x2', y2']
#                              + 2x2'^2 + 2y2'^2 + 2l2(x2-xb2)x2' + 2l2(y2-yb2)y2' =: A3 q'' - b3
lhs_eq31 = "e3_ddot"
A3_eq31 = sp.Matrix([[0, 0, 2 * (x2 - xb1), 2 * (y2 - yb1)]])
vec_eq31 = sp.Matrix([x1_dot, y1_dot, x2_dot, y2_dot])
b3_eq31 = -(2 * x2_dot**2 + 2 * y2_dot**2 + 2 * l2 * (x2 - xb2) * x2_dot + 2 * l2 * (y2 - yb2) * y2_dot)

# --- "According to Eqs. (26)-(31), A = [A1 A2 A3]^T, c = [c1 c2 c3]^T, b = [b1 b2 b3]^T"
A = sp.Matrix.vstack(A1_eq26, A2_eq28, A3_eq29)
c = sp.Matrix([c1_eq26, c2_eq28, c3_eq29])
b = sp.Matrix([b1_eq27, b2_eq30, b3_eq31])

# --- section 3 / 2 forms that section 4 departs from
#: eq. (12): e2 = ||q - q0|| - s (non-squared distance) for robot 1
e2_eq12 = sp.sqrt((x1 - xb1) ** 2 + (y1 - yb1) ** 2) - s1
