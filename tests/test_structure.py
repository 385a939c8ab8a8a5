"""Structure the controller synthesis exploits: signed duplicate entries of A, shared products."""
from __future__ import annotations

import random

import pytest
import sympy as sp

import ukgen
from conftest import ROOT, SPECS, spec_ids
from ukgen.build import plan_for
from ukgen.controller import count_ops, parse_ref, signed_duplicates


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
    from ukgen.controller import is_call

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
    from ukgen.controller import is_call

    kernel = plan_for(ROOT / "specs" / "two_link_arm_circle.yaml").control_kernel
    kinds = [is_call(e) for _, e in kernel.temps]
    assert sum(kinds) >= 6
    last_call = max(i for i, c in enumerate(kinds) if c)
    assert last_call < sum(kinds) + 3  # only the few argument computations (q1 + q2, w t) between them
