"""The generated code's two ways of solving the k x k systems agree: the straight-line LDL^T (used
when the system is well conditioned) and the looped routine (equilibration, regularisation, the
status bits), which factors in the same elimination order. Also a build where the systems are too large for
straight-line code, so only the routine exists."""
from __future__ import annotations

import re

import numpy as np
import pytest

import ukgen
import ukgen.synthesis.linalg
from conftest import ROOT
from reference_controller import ReferenceController
from ukgen.codegen.build import build
from ukgen.symbolic.casadi_check import relative_error, valid_states
from ukgen.codegen.runtime import CController, load_numpy_module
from ukgen.spec.scaffold import scaffold_formation

PAPER = ROOT / "specs" / "zhu_yang_2022.yaml"


def _routine_only_copy(c_file, out_dir):
    """The same C with every straight-line rank test replaced by 0: the routine always runs."""
    name = c_file.stem
    up = name.upper()
    text = c_file.read_text()
    forced, count = re.subn(rf"if \({up}_LIKELY\(.*\)\) {{", f"if ({up}_LIKELY(0)) {{", text)
    assert count == 2  # one per system (S1, S2)
    out_dir.mkdir()
    (out_dir / f"{name}.c").write_text(forced)
    (out_dir / f"{name}.h").write_text((c_file.parent / f"{name}.h").read_text())
    return out_dir / f"{name}.c"


def _near_dependent_states(d, count: int, seed: int):
    """Robots 1 and 2 almost on the line through their arrival centres, the others near their
    targets: the spacing row of the pair is then nearly a combination of the two arrival rows
    (pivot ratios down to ~1e-16)."""
    p = d.model.parameters
    x, y = ("xt", "yt") if "xt1" in p else ("xb", "yb")
    centre = [np.array([float(p[f"{x}{r}"]), float(p[f"{y}{r}"])]) for r in range(1, len(d.q) // 2 + 1)]
    u = (centre[1] - centre[0]) / np.linalg.norm(centre[1] - centre[0])
    nrm = np.array([-u[1], u[0]])
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = np.concatenate([c + rng.normal(0, 0.3, 2) for c in centre])
        eps = 10.0 ** rng.uniform(-9, -1)
        q[0:2] = centre[0] - 0.7 * u + eps * rng.normal() * nrm
        q[2:4] = centre[0] + 1.8 * u + eps * rng.normal() * nrm
        yield float(rng.uniform(0, 5)), q, rng.uniform(-1, 1, len(q))


@pytest.mark.parametrize("which,precision", [("paper", "double"), ("ring4", "double"), ("ring4", "float")])
def test_straight_line_and_routine_decide_alike(which, precision, tmp_path):
    """Near rank loss, the status and tau of the shipped code equal those of a copy that always
    runs the routine. The straight-line code runs only where the routine would set no bit, and
    both compute the same pivots, so they can differ only by rounding at the COND_TOL threshold:
    in the ILL_CONDITIONED bit alone, rarely, with tau equal to rounding."""
    if which == "paper":
        spec = PAPER
    else:
        spec = ROOT / "tests" / "specs" / "ring4_rank_loss.yaml"  # not the scaffold: well-posed since issue 19
    d = ukgen.derive_file(spec)
    folder, _ = build(spec, tmp_path / "gen", targets=("c",), precision=precision)
    c_file = next(folder.glob("*.c"))
    normal = CController(c_file)
    routine = CController(_routine_only_copy(c_file, tmp_path / "routine"))
    count = 1500 if precision == "double" else 5000
    flagged = valid = differ = 0
    ill = 256  # ILL_CONDITIONED
    for t, q, qd in _near_dependent_states(d, count, 3):
        a = [3.0] * d.phi_hat.shape[0]
        tn, bn, _, sn = normal.control(t, q, qd, a)
        tr, br, _, sr = routine.control(t, q, qd, a)
        assert (sn ^ sr) & ~ill == 0, (sn, sr, t, list(q), list(qd))
        differ += sn != sr
        valid += not sn & 60
        flagged += bool(sn & (3 | ill))
        if not sn & 60:
            A = np.asarray(normal.constraints(t, q, qd)[0])
            bound = (1e-12 if precision == "double" else 1e-4) * max(1.0, 1e-3 * np.linalg.cond(A @ A.T))
            assert relative_error(tn, tr) <= bound
    assert differ <= count // 1000
    assert flagged >= count // 100 and valid >= 0.6 * count  # the rank-loss region was reached


@pytest.mark.parametrize("which", ["paper", "chain3"])
def test_routine_only_build(which, tmp_path, monkeypatch):
    """With no straight-line program (systems too large), the C compiles and agrees with the NumPy
    module and with the pinv reference."""
    if which == "paper":
        spec = PAPER
    else:
        spec = tmp_path / "chain3.yaml"
        spec.write_text(scaffold_formation(3, "chain", 2, "chain3"))
    monkeypatch.setattr(ukgen.synthesis.linalg, "MAX_STATEMENTS", 0)
    d = ukgen.derive_file(spec)
    folder, _ = build(spec, tmp_path / "gen")
    c_file = next(folder.glob("*.c"))
    text = c_file.read_text()
    assert "f1_" not in text and "f2_" not in text  # no straight-line solve was emitted
    cc = CController(c_file)
    npm = load_numpy_module(next(folder.glob("*_numpy.py")))
    ref = ReferenceController(d)
    rng = np.random.default_rng(1)
    for t, q, qd in valid_states(d, 100, 9):
        a = list(rng.uniform(0.5, 5, d.phi_hat.shape[0]))
        tn, _, _, sn = npm.control(t, q, qd, a)
        tc, _, _, sc = cc.control(t, q, qd, a)
        assert sn == sc
        assert relative_error(tn, tc) <= 1e-12
        if not sn:
            A = np.asarray(cc.constraints(t, q, qd)[0])
            assert relative_error(ref.control(t, q, qd, a)[0], tc) <= max(1e-12, 1e-15 * np.linalg.cond(A @ A.T))
