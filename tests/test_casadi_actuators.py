"""The CasADi backend (``--backend casadi``) for specs with ``actuators`` (issue 17): the allocation
``[B, A_n^T] z = tau`` by ``casadi.solve`` (full-rank K), saturation, the SATURATED / UNREALISABLE
bits and the anti-windup freeze, against the ukgen backend's NumPy module (Jacobi SVD) and an
independent ``numpy.linalg.lstsq`` on a K built here from the spec's B and the NumPy module's A."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

import ukgen
from ukgen.codegen.runtime import CController, load_numpy_module
from ukgen.symbolic.casadi_check import valid_states

ROOT = Path(__file__).resolve().parent.parent
SATURATED, UNREALISABLE = 64, 128
#: bits only the ukgen backend has (rank loss, ill-conditioning): where set, the results differ by design
UKGEN_ONLY = 1 | 2 | 256

#: two coordinates, one input along (1, 0.5), no natural rows: K is 2 x 1 (tall), most forces are
#: not realisable; the least-squares fit u = (B^T tau) / (B^T B)
UNDERACTUATED = """\
version: 1
name: under1
parameters: {a: 0.5, w: 1.0}
system:
  coordinates: [x, y]
  M: {diag: [2.0, 1.0]}
actuators:
  B: [[1], [0.5]]
constraints:
  - name: follow
    servo: {h: x - a*sin(w*t), gain: 2.0}
controller: {kappa: 2, lambda: 0.1, k1: 1, k2: 0.5, alpha0: 1}
simulation: {t_final: 5, dt: 0.001, initial: {q: [0.1, 0], qd: [0, 0]}}
"""
#: one coordinate, two inputs pushing it (redundant: K is 1 x 2, wide): the minimum-norm split
#: u = tau (b1, b2) / (b1^2 + b2^2); a limit so that saturation and the freeze are exercised
REDUNDANT = """\
version: 1
name: redundant1
parameters: {a: 0.5, w: 1.0}
system:
  coordinates: [x]
  M: [[2.0]]
actuators:
  B: [[1, 2]]
  limits: [3.0, 5.0]
constraints:
  - name: follow
    servo: {h: x - a*sin(w*t), gain: 2.0}
controller: {kappa: 2, lambda: 0.1, k1: 1, k2: 0.5, alpha0: 1}
simulation: {t_final: 5, dt: 0.001, initial: {q: [0.1], qd: [0]}}
"""


def need_cc() -> None:
    if not any(shutil.which(c) for c in ("cc", "gcc", "clang")):
        pytest.skip("no C compiler found: install the Debian package gcc")


def controllers(spec: Path, tmp: Path, precision: str):
    """(CasADi C controller, ukgen NumPy module, System) for a spec."""
    system = ukgen.load(spec)
    files = system.generate(target="c", precision=precision, backend="casadi")
    for fn, text in {**files, **system.generate(target="numpy")}.items():
        (tmp / fn).write_text(text, encoding="utf-8")
    npm = load_numpy_module(tmp / f"{system.name}_numpy.py")
    ca_c = CController(tmp / f"{system.name}_casadi.c", defaults=npm.default_params())
    return ca_c, npm, system


def rel(x, ref) -> float:
    return float(np.linalg.norm(np.asarray(x) - ref) / max(np.linalg.norm(ref), 1e-300))


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("name", ["unicycle_circle", "diffdrive_mixed"])
def test_casadi_actuators_agree_with_ukgen(name, precision, tmp_path):
    """u, tau, beta, alpha_hat_dot and the SATURATED / UNREALISABLE bits of the CasADi C equal the
    ukgen NumPy module's (double: 1e-9 relative; float: 1e-2 of the double result), and while
    SATURATED the adaptive growth is frozen (alpha_hat_dot = -k2 alpha_hat)."""
    need_cc()
    ca_c, npm, system = controllers(ROOT / "specs" / "wheeled" / f"{name}.yaml", tmp_path, precision)
    assert ca_c.NU == npm.NU
    # float: no equilibration and no ILL_CONDITIONED bit in this backend, hence no float accuracy
    # promise (measured up to 1.8e-3 on diffdrive_mixed); 1e-2 is a sanity bound
    tol = 1e-9 if precision == "double" else 1e-2
    k2 = npm.default_params()["k2"]
    seen, compared = set(), 0
    for t, q, qd in valid_states(system.derive(), 10):
        if precision == "float":
            t, q, qd = float(np.float32(t)), q.astype(np.float32).astype(float), qd.astype(np.float32).astype(float)
        a = npm.default_alpha()
        u, tau, beta, ahd, st = ca_c.control(t, q, qd, a)
        un, taun, betan, ahdn, stn = npm.control(t, q, qd, a)
        assert st & ~(SATURATED | UNREALISABLE) == 0, st
        if stn & UKGEN_ONLY:
            continue
        if precision == "double":
            assert st == stn, (st, stn)
        elif st != stn:
            continue  # float at the saturation boundary
        compared += 1
        seen.add(st)
        for x, ref in ((u, un), (tau, taun), (beta, betan), (ahd, ahdn)):
            assert rel(x, ref) <= tol, (rel(x, ref), st)
        if st & SATURATED:
            np.testing.assert_allclose(ahd, -k2 * a, rtol=1e-6)
    assert compared >= 5 and SATURATED in seen


@pytest.mark.parametrize("spec_text,expect_bit", [(UNDERACTUATED, UNREALISABLE), (REDUNDANT, None)],
                         ids=["underactuated", "redundant"])
def test_casadi_allocation_tall_and_wide(spec_text, expect_bit, tmp_path):
    """Tall K (underactuated) and wide K (redundant inputs): the CasADi u is numpy.linalg.lstsq's
    (least squares, minimum norm) on B written here, before saturation; with the limits the one
    factor s scales it; statuses equal the ukgen backend's."""
    need_cc()
    spec = tmp_path / "spec.yaml"
    spec.write_text(spec_text, encoding="utf-8")
    ca_c, npm, system = controllers(spec, tmp_path, "double")
    B = np.array([[1.0], [0.5]]) if expect_bit else np.array([[1.0, 2.0]])
    limits = np.array(getattr(npm, "LIMITS", None) or [np.inf] * B.shape[1])
    bits = set()
    for t, q, qd in valid_states(system.derive(), 8):
        a = npm.default_alpha()
        u, tau, _, _, st = ca_c.control(t, q, qd, a)
        un, _, _, _, stn = npm.control(t, q, qd, a)
        assert st == stn & ~UKGEN_ONLY
        z = np.linalg.lstsq(B, tau, rcond=None)[0]
        s = min(1.0, float(np.min(limits / np.abs(z))))
        np.testing.assert_allclose(u, s * z, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(u, un, rtol=1e-9, atol=1e-14)
        assert bool(st & SATURATED) == (s < 1)
        bits.add(st)
    if expect_bit:
        assert all(b & expect_bit for b in bits)
    else:
        assert not any(b & UNREALISABLE for b in bits) and any(b & SATURATED for b in bits) and 0 in bits
