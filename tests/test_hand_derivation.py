"""ukgen's derivation of the paper's example against an independent hand derivation,
and the paper's typos, each checked so the list cannot rot (see docs/typos.md)."""
from __future__ import annotations

import random
import sys
from pathlib import Path

import pytest
import sympy as sp

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hand import zhu_yang_corrected as K  # noqa: E402
from hand import zhu_yang_printed as P  # noqa: E402

import ukgen  # noqa: E402

SPEC = Path(__file__).resolve().parents[1] / "specs" / "zhu_yang_2022.yaml"


@pytest.fixture(scope="module")
def derivation():
    return ukgen.derive_file(str(SPEC))


_U, _W, _UD, _WD = sp.symbols("_u _w _ud _wd")
#: relative coordinates: the band row depends on p1 - p2 only, which keeps ``cancel`` fast
_SHIFT = {K.x1: K.x2 + _U, K.y1: K.y2 + _W, K.x1_dot: K.x2_dot + _UD, K.y1_dot: K.y2_dot + _WD}


def _zero(expr) -> bool:
    """Exact zero test: ``cancel`` (after an invertible change of variables) decides rational
    functions; ``simplify`` is the fallback for anything else."""
    expr = sp.sympify(expr)
    return sp.cancel(expr.subs(_SHIFT)) == 0 or sp.simplify(expr) == 0


def _states(count=25, seed=7):
    """Random states (q, q', q'') with the paper's parameter values, inside the band 1 < |p1-p2| < 4."""
    rng = random.Random(seed)
    out = []
    while len(out) < count:
        pt = {s: rng.uniform(-3, 6) for s in list(K.q) + list(K.qd) + list(K.qdd)}
        pt[K.t] = rng.uniform(0, 10)
        d = float(K.d.subs(pt))
        if 1.2 < d < 15:
            pt.update(K.VALUES)
            pt[P.r_2] = rng.uniform(0.1, 3)  # the undefined radius of eq. (29): any value but s2
            out.append(pt)
    return out


STATES = _states()


def _value(e, pt) -> float:
    return float(sp.sympify(e).subs(pt).evalf())


def differs(e1, e2) -> bool:
    """True if e1 and e2 differ clearly at some random valid state."""
    e1, e2 = sp.Matrix([e1]) if not isinstance(e1, sp.MatrixBase) else e1, \
        sp.Matrix([e2]) if not isinstance(e2, sp.MatrixBase) else e2
    assert e1.shape == e2.shape
    for pt in STATES:
        for a, b in zip(e1, e2):
            va, vb = _value(a, pt), _value(b, pt)
            if abs(va - vb) > 1e-6 * (1 + abs(va) + abs(vb)):
                return True
    return False


def agrees(e1, e2) -> bool:
    e1 = e1 if isinstance(e1, sp.MatrixBase) else sp.Matrix([e1])
    e2 = e2 if isinstance(e2, sp.MatrixBase) else sp.Matrix([e2])
    return e1.shape == e2.shape and all(_zero(a - b) for a, b in zip(e1, e2))


# ---------------------------------------------------------------------------
# (0) the hand derivation is self-consistent
# ---------------------------------------------------------------------------
def test_hand_rows_are_gradients_of_the_errors():
    for i, e in enumerate(K.errors):
        assert agrees(K.A.row(i), sp.Matrix([[sp.diff(e, qi) for qi in K.q]]))
        # beta = e' + g e = A q' - c  =>  c = -(de/dt + g e); no explicit t here
        assert _zero(K.c[i] + sp.diff(e, K.t) + K.gains[i] * e)


def test_hand_b_is_minus_dA_dt_qdot_plus_dc_dt():
    """eq. (4); it is the same identity as d/dt (A q' - c) = A q'' - b."""
    for i in range(3):
        dA = sp.Matrix([[K.ddt(a) for a in K.A.row(i)]])
        b_def = -(dA * K.qd)[0] + K.ddt(K.c[i])
        assert _zero(K.b[i] - b_def)


# ---------------------------------------------------------------------------
# (1) ukgen equals the hand derivation exactly
# ---------------------------------------------------------------------------
def test_ukgen_symbols_are_named_like_the_spec(derivation):
    assert [str(s) for s in derivation.q] == ["x1", "y1", "x2", "y2"]
    assert [str(s) for s in derivation.qd] == ["x1_dot", "y1_dot", "x2_dot", "y2_dot"]
    for name, sym in K.PARAMS.items():
        assert derivation.params[name] == sym


@pytest.mark.parametrize("what", ["A", "b", "c"])
def test_ukgen_equals_hand(derivation, what):
    mine = getattr(K, what)
    theirs = getattr(derivation, what)
    assert theirs.shape == mine.shape
    for i in range(mine.shape[0]):
        for j in range(mine.shape[1]):
            assert sp.simplify(theirs[i, j] - mine[i, j]) == 0, (what, i, j)


def test_ukgen_plant_is_eq24(derivation):
    m1, m2, c_d = sp.symbols("m1 m2 c_d")
    assert derivation.M == sp.diag(m1, m1, m2, m2)
    assert derivation.C == sp.diag(c_d, c_d, c_d, c_d)
    assert derivation.df == sp.Matrix([sp.Rational(1, 5) * sp.sin(5 * K.t)] * 4)
    assert derivation.f == sp.zeros(4, 1) and derivation.G == sp.zeros(4, 1)
    assert derivation.model.parameters["m1"] == 20 and derivation.model.parameters["c_d"] == 1.1


def test_ukgen_band_domain(derivation):
    (row, dom), = derivation.domains
    assert row == 0 and _zero(dom - K.D)


# ---------------------------------------------------------------------------
# (2) the paper's typos: each entry is checked to really differ
# ---------------------------------------------------------------------------
def _eq27_has_no_acceleration():
    return all(sp.diff(P.e1ddot_eq27, a) == 0 for a in K.qdd) and \
        any(sp.diff(K.ddt(K.A.row(0) * K.qd)[0], a) != 0 for a in K.qdd)


def _damping_eq24_is_not_a_product():
    try:
        sp.Matrix(sp.symbols("C1x C1y")) * sp.Matrix([K.x1_dot, K.y1_dot])
    except sp.ShapeError:
        return True
    return False


TYPOS = [
    {"equation": "26", "printed": "velocity vector [x1', y1', x1', y2']",
     "correct": "[x1', y1', x2', y2']",
     "check": lambda: differs(P.e1dot_eq26, (K.A1 * K.qd)[0])},
    {"equation": "27", "printed": "row [x1-x2, y1-y2] (2 entries) against a 4-vector",
     "correct": "[x1-x2, y1-y2, x2-x1, y2-y1] (same row as eq. 26)",
     "check": lambda: differs(P.A1_eq27, K.A1)},
    {"equation": "27", "printed": "first term multiplies q' = [x1', y1', x2', y2']",
     "correct": "q'' (the term is A1 q'')",
     "check": lambda: _eq27_has_no_acceleration() and differs((P.A1_eq26 * P.vec_eq27)[0], (K.A1 * K.qdd)[0])},
    {"equation": "27", "printed": "third-term denominator (R^2-d)(d-r^2)^2",
     "correct": "[(R^2-d)(d-r^2)]^2",
     "check": lambda: differs(P.b1_eq27, K.b1)},
    {"equation": "28", "printed": "left side e2'", "correct": "beta2 = e2' + l1 e2",
     "check": lambda: differs((P.A2_eq28 * K.qd)[0] - P.c2_eq28, K.ddt(K.e2))},
    {"equation": "29", "printed": "row [0, 0, 2(x2-xb1), 2(y2-yb1)]",
     "correct": "[0, 0, 2(x2-xb2), 2(y2-yb2)]",
     "check": lambda: differs(P.A3_eq29, K.A3)},
    {"equation": "29", "printed": "radius r_2 in l2 r_2^2", "correct": "s2",
     "check": lambda: differs(P.c3_eq29, K.c3) and _zero(P.c3_eq29 - K.c3 - K.l2 * (P.r_2**2 - K.s2**2))},
    {"equation": "30", "printed": "left side e3''", "correct": "beta2' = e2'' + l1 e2' (robot 1's row 2)",
     "check": lambda: P.A2_eq30.free_symbols.isdisjoint({K.x2, K.y2})
        and differs((P.A2_eq30 * K.qdd)[0] - P.b2_eq30, K.ddt(K.ddt(K.e2)))
        and differs((P.A2_eq30 * K.qdd)[0] - P.b2_eq30, K.ddt(K.ddt(K.e3)))},
    {"equation": "30", "printed": "first term multiplies q'", "correct": "q''",
     "check": lambda: differs((P.A2_eq30 * P.vec_eq30)[0], (K.A2 * K.qdd)[0])},
    {"equation": "31", "printed": "row [0, 0, 2(x2-xb1), 2(y2-yb1)]",
     "correct": "[0, 0, 2(x2-xb2), 2(y2-yb2)]",
     "check": lambda: differs(P.A3_eq31, K.A3)},
    {"equation": "31", "printed": "left side e3''", "correct": "beta3' = e3'' + l2 e3'",
     "check": lambda: differs((K.A3 * K.qdd)[0] - P.b3_eq31, K.ddt(K.ddt(K.e3)))},
    {"equation": "31", "printed": "first term multiplies q'", "correct": "q''",
     "check": lambda: differs((K.A3 * P.vec_eq31)[0], (K.A3 * K.qdd)[0])},
    {"equation": "12", "printed": "e2 = ||q - q0|| - s (distance)",
     "correct": "section 4 uses (x-xb)^2 + (y-yb)^2 - s^2 (squared); ukgen uses the squared form",
     "check": lambda: differs(sp.Matrix([[sp.diff(P.e2_eq12, v) for v in K.q]]), P.A2_eq28)},
    {"equation": "24", "printed": "damping as a column [C1x; C1y] times [x1'; y1']",
     "correct": "diag(C1x, C1y) [x1'; y1']",
     "check": _damping_eq24_is_not_a_product},
]


@pytest.mark.parametrize("typo", TYPOS, ids=[f"eq{t['equation']}-{i}" for i, t in enumerate(TYPOS)])
def test_typo_really_differs(typo):
    assert set(typo) == {"equation", "printed", "correct", "check"}
    assert typo["check"](), f"eq. ({typo['equation']}): printed {typo['printed']!r} is not wrong after all"


def test_typo_list_matches_docs():
    """Every equation with a checked typo is listed in docs/typos.md."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "typos.md").read_text()
    for typo in TYPOS:
        assert f"({typo['equation']})" in doc, typo


# ---------------------------------------------------------------------------
# (3) printed entries that are right
# ---------------------------------------------------------------------------
RIGHT = [
    ("26: A1 with the 2{...} factor and d = squared distance", lambda: agrees(P.A1_eq26, K.A1)),
    ("26: A1 q' with q' = [x1', y1', x2', y2'] is e1'", lambda: agrees((P.A1_eq26 * K.qd)[0], K.ddt(K.e1))),
    ("11/26: c1 = 0", lambda: agrees(P.c1_eq26, K.c1)),
    ("27: b1 with the denominator [(R^2-d)(d-r^2)]^2", lambda: agrees(P.b1_eq27_with_denominator(P.D**2), K.b1)),
    ("27: the middle term 2{..}((x1'-x2')^2 + (y1'-y2')^2)/(..)",
     lambda: agrees(P.second_eq27, 2 * K.N * ((K.x1_dot - K.x2_dot) ** 2 + (K.y1_dot - K.y2_dot) ** 2) / K.D)),
    ("28: A2", lambda: agrees(P.A2_eq28, K.A2)),
    ("28: c2", lambda: agrees(P.c2_eq28, K.c2)),
    ("28: A2 q' - c2 = e2' + l1 e2", lambda: agrees((P.A2_eq28 * K.qd)[0] - P.c2_eq28, K.ddt(K.e2) + K.l1 * K.e2)),
    ("29: c3 with r_2 = s2", lambda: agrees(P.c3_eq29.subs(P.r_2, K.s2), K.c3)),
    ("29: A3 with xb1, yb1 -> xb2, yb2", lambda: agrees(P.A3_eq29.subs({K.xb1: K.xb2, K.yb1: K.yb2}), K.A3)),
    ("30: A2", lambda: agrees(P.A2_eq30, K.A2)),
    ("30: b2", lambda: agrees(P.b2_eq30, K.b2)),
    ("31: b3", lambda: agrees(P.b3_eq31, K.b3)),
    ("30: '=: A2 q'' - b2' is beta2'", lambda: agrees((K.A2 * K.qdd)[0] - P.b2_eq30,
                                                     K.ddt((K.A2 * K.qd)[0] - K.c2))),
    ("31: '=: A3 q'' - b3' is beta3'", lambda: agrees((K.A3 * K.qdd)[0] - P.b3_eq31,
                                                     K.ddt((K.A3 * K.qd)[0] - K.c3))),
    ("27: '= A1 q'' - b1' is beta1' (with eq. 27's other typos fixed)",
     lambda: agrees((K.A1 * K.qdd)[0] - P.b1_eq27_with_denominator(P.D**2), K.ddt((P.A1_eq26 * K.qd)[0]))),
]


@pytest.mark.parametrize("entry", RIGHT, ids=[r[0] for r in RIGHT])
def test_printed_entry_is_right(entry):
    assert entry[1]()


def test_printed_assembly_differs_only_where_listed():
    """With the listed typos fixed, the printed A, c, b of eqs. (26)-(31) are the correct ones."""
    fixed_A = sp.Matrix.vstack(P.A1_eq26, P.A2_eq28, P.A3_eq29.subs({K.xb1: K.xb2, K.yb1: K.yb2}))
    fixed_c = P.c.subs(P.r_2, K.s2)
    fixed_b = sp.Matrix([P.b1_eq27_with_denominator(P.D**2), P.b2_eq30, P.b3_eq31])
    assert agrees(fixed_A, K.A) and agrees(fixed_c, K.c) and agrees(fixed_b, K.b)
    assert differs(P.A, K.A) and differs(P.c, K.c) and differs(P.b, K.b)
