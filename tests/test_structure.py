"""Structure the controller synthesis exploits: signed duplicate entries of A, shared products."""
from __future__ import annotations

import random

import pytest
import sympy as sp

import ukgen
from conftest import ROOT, SPECS, spec_ids
from ukgen.codegen.build import plan_for
from ukgen.synthesis.controller import parse_ref, signed_duplicates
from ukgen.synthesis.kernel import count_ops


def _nz(A: sp.Matrix) -> list[tuple[int, int]]:
    return [(i, j) for i in range(A.rows) for j in range(A.cols) if A[i, j] != 0]


def test_spacing_row_entries_are_signed_duplicates():
    """The paper's spacing row depends on q_1 - q_2: the robot-2 entries are minus the robot-1
    ones (hand derivation: d/dx2 f(x1 - x2) = -d/dx1 f(x1 - x2)); the arrival rows have none."""
    d = ukgen.derive_file(ROOT / "specs" / "zhu_yang_2022.yaml")
    assert signed_duplicates(d.A, _nz(d.A)) == {(0, 2): (0, -1), (0, 3): (1, -1)}


def test_numerical_agreement_alone_is_not_enough():
    """sin^2 + cos^2 + x equals x + 1 at every point, but the proof (expand) does not see it: the
    entries stay separate. 2x is not +-x. Equal entries (sign +1) are found."""
    x, y = sp.symbols("x y")
    A = sp.Matrix([[sp.sin(x) ** 2 + sp.cos(x) ** 2 + x, x + 1, 2 * (x + 1), x * y, y * x, -x * y]])
    assert signed_duplicates(A, _nz(A)) == {(0, 4): (3, 1), (0, 5): (3, -1)}


@pytest.mark.parametrize("spec", SPECS, ids=spec_ids())
def test_duplicates_hold_numerically(spec):
    """Every reported duplicate agrees at random points (an independent check of the proof)."""
    d = ukgen.derive_file(spec)
    rng = random.Random(5)
    dup = signed_duplicates(d.A, _nz(d.A))
    for _ in range(5):
        point = {s: rng.uniform(0.3, 3.0) for s in d.A.free_symbols}
        for (i, j), (j0, sign) in dup.items():
            a, b = complex(d.A[i, j].evalf(subs=point)), complex(d.A[i, j0].evalf(subs=point))
            assert abs(a - sign * b) <= 1e-12 * abs(b)


def test_paper_products_share_the_duplicates():
    """With A_02 = -A_00 and A_03 = -A_01, S2_00 = A_00^2 + ... + A_03^2 is twice one partial sum
    and the control kernel computes neither A_02 nor A_03."""
    plan = plan_for(ROOT / "specs" / "zhu_yang_2022.yaml")
    pre = {parse_ref(lhs): e for lhs, e in plan.pre}
    G = sp.Symbol("G__0__0__0")
    assert pre[("S2", (0, 0))] == 2 * G
    kernel = {parse_ref(lhs) for lhs, _ in plan.control_kernel.outputs}
    assert ("A", (0, 0)) in kernel and ("A", (0, 2)) not in kernel and ("A", (0, 3)) not in kernel


def test_count_ops_counts_as_printed():
    """A negative term of a sum is a subtraction, not a product by -1; an all-negative sum is one
    negation; powers up to 4 are products."""
    a, b, c, d = sp.symbols("a b c d")
    assert count_ops(a * b - c * d) == 3
    assert count_ops(-a * b - c * d) == 4
    assert count_ops(a ** 3 + b) == 3
    assert count_ops(-a) == 1


@pytest.mark.parametrize("spec", SPECS, ids=spec_ids())
def test_kernel_order_is_valid_and_calls_come_first(spec):
    """Kernel temporaries are defined before use, and every libm call (clobbering all FP
    registers) comes before any temporary that no call needs."""
    from ukgen.synthesis.kernel import is_call

    kernel = plan_for(spec).control_kernel
    defined: set[sp.Symbol] = set()
    temps = {s for s, _ in kernel.temps}
    for s, e in kernel.temps + kernel.outputs:
        assert (e.free_symbols & temps) <= defined, f"{s} uses a temporary defined later"
        defined.add(s)
    calls = [i for i, (_, e) in enumerate(kernel.temps) if is_call(e)]
    needed: set[sp.Symbol] = set()
    for s, e in reversed(kernel.temps):
        if is_call(e) or s in needed:
            needed |= (e.free_symbols & temps) | {s}
    first_other = min([i for i, (s, _) in enumerate(kernel.temps) if s not in needed], default=len(kernel.temps))
    assert not calls or max(calls) < first_other
    # no call is left inside a larger expression
    for _, e in kernel.temps + kernel.outputs:
        inner = [a for a in sp.preorder_traversal(e) if is_call(a) and a is not e]
        assert not inner, inner


def test_two_link_arm_calls_are_hoisted():
    """The two-link arm's sin/cos calls are all at the top of the kernel."""
    from ukgen.synthesis.kernel import is_call

    kernel = plan_for(ROOT / "specs" / "two_link_arm_circle.yaml").control_kernel
    kinds = [is_call(e) for _, e in kernel.temps]
    assert sum(kinds) >= 6
    last_call = max(i for i, c in enumerate(kinds) if c)
    assert last_call < sum(kinds) + 3  # only the few argument computations (q1 + q2, w t) between them


NAMES_LIKE_TEMPORARIES = """\
version: 1
name: clash
parameters: {w0: 2.0, h0: 0.5, e0: 1.5, e1: 0.3, m1: 1.0, gain: 0.9, nb: 1.1, phi: 0.7, robust: 1.3}
system:
  coordinates: [w1, h1]
  M: {diag: [m1, m1*robust]}
  C: {diag: [0.1*gain, e1*nb]}
  G: [e0*w1, h0*phi]
constraints:
  - name: follow
    servo: {h: (w1 + h1 - w0)**2 + sin(e0*w1) - cos(t), gain: 1}
controller:
  kappa: 5
  lambda: 0.05
  k1: 1
  k2: 0.5
  alpha0: [1, 1, 1]
  phi_hat: [1, sqrt(w1_dot**2 + e1), (sin(w1) + h1_dot)**2]
simulation:
  t_final: 1
  dt: 0.001
  initial: {q: [0.2, 0.1], qd: [0, 0]}
"""


def test_spec_names_like_temporaries(tmp_path):
    """Parameters and coordinates named w0, h0, e0, ... (what CSE and hoisting call their
    temporaries) or gain, nb, phi, robust (locals of the emitted tail) keep their meaning: C and NumPy agree with the independent reference controller,
    and the call inside the power base (sin(w1) + h1_dot)**2 is hoisted too."""
    from reference_controller import ReferenceController
    from ukgen.codegen.build import build
    from ukgen.symbolic.casadi_check import relative_error, valid_states
    from ukgen.synthesis.kernel import is_call
    from ukgen.codegen.runtime import CController, load_numpy_module

    spec = tmp_path / "clash.yaml"
    spec.write_text(NAMES_LIKE_TEMPORARIES)
    d = ukgen.derive_file(spec)
    plan = plan_for(spec)
    spec_names = {s.name for s in (*d.q, *d.qd, *d.params.values())}
    for s, e in plan.control_kernel.temps + plan.constraints_kernel.temps:
        assert s.name not in spec_names
        assert not [a for a in sp.preorder_traversal(e) if is_call(a) and a is not e]
    folder, _ = build(spec, tmp_path)
    npm, cc = load_numpy_module(folder / "clash_numpy.py"), CController(folder / "clash.c")
    ref = ReferenceController(d)
    for t, q, qd in valid_states(d, 20, 4):
        a = [1.0, 0.7, 0.4]
        tn, bn, an, sn = npm.control(t, q, qd, a)
        tc, bc, ac, sc = cc.control(t, q, qd, a)
        tr, br, ar = ref.control(t, q, qd, a)
        assert sn == sc == 0
        assert relative_error(tr, tc) < 1e-9 and relative_error(tn, tc) < 1e-12
        assert relative_error(ar, ac) < 1e-9


def test_repeated_leading_minors_are_tested_once(tmp_path):
    """A symbolic Mb whose diagonal blocks have equal leading minors: each distinct minor is one
    local and one test (a repeated one used to leave an unused C local, an error under -Werror)."""
    import subprocess

    from ukgen.codegen.build import build

    text = """\
version: 1
name: repeated
parameters: {m: 2.0, k: 0.3, a: 0.5, l: 2.0}
system:
  coordinates: [x1, x2, x3]
  M: [[3*m, k, 0], [k, 3*m, 0], [0, 0, 3*m]]
  C: {diag: [0.1, 0.1, 0.1]}
  G: [0, 0, 0]
constraints:
  - name: spread
    servo: {h: (x1 - x2)**2 + x3 - a, gain: l}
controller: {kappa: 5, lambda: 0.05, k1: 1, k2: 0.5, alpha0: 1}
simulation:
  t_final: 1
  dt: 0.001
  initial: {q: [0.2, 0.1, 0.3], qd: [0, 0, 0]}
"""
    spec = tmp_path / "repeated.yaml"
    spec.write_text(text)
    plan = plan_for(spec)
    minors = [e for lhs, e in plan.control_kernel.outputs if parse_ref(lhs)[0] == "mpd"]
    assert plan.mass_mode == "symbolic" and len(minors) == plan.nmpd == 2 and len(set(minors)) == 2  # 3m, 9m^2 - k^2
    folder, _ = build(spec, tmp_path, targets=("c",))
    res = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-c", str(folder / "repeated.c"),
                          "-o", str(tmp_path / "x.o")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_angle_sums_use_the_parts():
    """sin/cos of q1 + q2 (and q1 + q2 + q3) come from sin/cos of the parts by the addition
    theorems when those are computed anyway: the same values (to rounding), fewer libm calls."""
    import math

    from ukgen.synthesis.kernel import _angle_sums

    q1, q2, q3, t = sp.symbols("q1 q2 q3 t")
    exprs = [sp.sin(q1) + sp.cos(q2) * sp.sin(q3), sp.cos(q1 + q2) * t, sp.sin(q1 + q2 + q3), sp.sin(t + q1 ** 2)]
    out = _angle_sums(exprs)
    calls = {f.args[0] for e in out for f in e.atoms(sp.sin, sp.cos)}
    assert calls == {q1, q2, q3, t + q1 ** 2}  # the last one has no computed parts: left alone
    point = {q1: 0.7, q2: -1.3, q3: 2.9, t: 0.4}
    for a, b in zip(exprs, out):
        assert math.isclose(float(a.subs(point)), float(b.subs(point)), rel_tol=1e-14, abs_tol=1e-15)


def test_two_link_arm_has_one_sincos_per_angle():
    """The arm's kernel calls sin/cos of q1, q2 and w t only; q1 + q2 uses the addition theorem."""
    plan = plan_for(ROOT / "specs" / "two_link_arm_circle.yaml")
    args = {f.args[0] for _, e in plan.control_kernel.temps + plan.control_kernel.outputs
            for f in e.atoms(sp.sin, sp.cos)}
    q1, q2 = plan.q
    assert q1 + q2 not in args and {q1, q2} <= args and len(args) == 3
