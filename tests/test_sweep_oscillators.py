"""Oscillators of the C chunk kernel (issue 16): ``sin``/``cos`` of arguments affine in ``t`` advance by
rotations along the time grid instead of libm calls (ukgen/codegen/plant_c.py ``find_oscillators``,
templates/c/chunk.c.jinja). Checked against a hand list of the spec's oscillators, against ``ukgen
simulate`` (libm at every stage, NumPy plant), and against the same kernel built without rotations.
"""
from __future__ import annotations

import subprocess

import numpy as np
import pytest
import sympy as sp

import ukgen.codegen.plant_c as plant_c
from test_sweep_c import WARN, _compare_with_simulate, _from_text
from ukgen.analysis.sweep.c_kernel import ChunkKernel, chunk_sources

OSC = """version: 1
name: osc
parameters: {m: 2.0, c: 0.4}
system:
  coordinates: [q1, q2]
  M: {diag: [m, m]}
  C: {diag: [c, c]}
uncertainty:
  random:
    w:   {uniform: [3, 40], nominal: 37}
    ph:  {uniform: [0, 6], nominal: 1.3}
    amp: {uniform: [0.1, 0.5], nominal: 0.4}
  dM: {diag: [0.2*m*sin(w*t + ph), 0]}
  df:
    - amp*sin(w*t + ph) + 0.1*cos(2*w*t)
    - amp*cos(3*t)*sin(w*t + ph) + 0.05*sin(t**2) + 0.01*sin(q1)*cos(w*t*q2)
constraints:
  - {name: s1, servo: {h: q1 - 0.5*sin(t), gain: 2}}
  - {name: s2, servo: {h: q2 - 0.2, gain: 1}}
controller: {kappa: 5, lambda: 0.05, k1: 1, k2: 0.5, alpha0: 1}
simulation:
  initial: {q: [0.1, 0.3], qd: [0, 0]}
  t_final: 6
"""


@pytest.fixture(scope="module")
def osc(tmp_path_factory):
    return _from_text(OSC, "osc", tmp_path_factory.mktemp("osc"))


def test_oscillators_are_the_affine_arguments(osc):
    """Hand list: w t + ph (in dM and df), 2 w t, 3 t; not t**2 (not affine), not w t q2 (state)."""
    _, d, src = osc
    Mt, F = plant_c.plant_expressions(d)
    found = plant_c.find_oscillators([*Mt, *F], d.t, set(d.q) | set(d.qd))
    r = d.random
    w, ph, t = r["w"], r["ph"], d.t
    want = {w * t + ph: w, 2 * w * t: 2 * w, 3 * t: sp.Integer(3)}
    assert {u: rate for u, rate in found} == want
    header = dict(src.files)["osc_plant.h"]
    assert "#define OSC_PLANT_NOSC 3 " in header
    code = dict(src.files)["osc_plant.c"]
    assert code.count("sin(") + code.count("cos(") > 0  # libm still computes the anchors and sin(t**2)


def test_kernel_with_rotations_matches_simulate(osc):
    """37 rad/s over 6 s (6000 steps, 94 anchors, 12 000 rotations): the same 1e-9 as the other specs."""
    s, _, src = osc
    _compare_with_simulate(s, src, 6.0, 1e-9)


def test_rotations_against_libm_kernel(osc, monkeypatch):
    """200 random plants (w up to 40 rad/s) over 6 s: the kernel with rotations against the same kernel
    built with libm sin/cos at every stage; final states within 1e-12 relative, same stops."""
    s, d, src = osc
    monkeypatch.setattr(plant_c, "find_oscillators", lambda *a: [])
    plain = chunk_sources(s.spec, d, s.plan())
    monkeypatch.undo()
    assert "NOSC" not in dict(plain.files)["osc_plant.h"]
    rng = np.random.default_rng(4)
    B = 200
    values = {"w": rng.uniform(3, 40, B), "ph": rng.uniform(0, 6, B), "amp": rng.uniform(0.1, 0.5, B)}
    q0 = np.array([0.1, 0.3]) + rng.normal(0, 0.05, (B, 2))
    a = ChunkKernel(src).run(values=values, q0=q0, t_final=6.0)
    b = ChunkKernel(plain).run(values=values, q0=q0, t_final=6.0)
    assert np.array_equal(a["completed"], b["completed"]) and a["completed"].all()
    rel = np.abs(a["y_final"] - b["y_final"]) / (1 + np.abs(b["y_final"]))
    assert rel.max() <= 1e-12, rel.max()
    assert rel.max() > 0  # the rotations are really in use (libm and rotations round differently)
    for key in ("beta_norm_max", "tau_abs_max"):
        assert np.allclose(a[key], b[key], rtol=1e-10, atol=0), key


def test_oscillator_code_compiles_warning_free(osc, tmp_path):
    _, _, src = osc
    for fname, text in src.files:
        (tmp_path / fname).write_text(text, encoding="utf-8")
    for cc in ("gcc", "clang"):
        for f in ("osc_plant.c", "osc_chunk.c"):
            res = subprocess.run([cc, *WARN, f], cwd=tmp_path, capture_output=True, text=True)
            assert res.returncode == 0 and not res.stderr, (cc, f, res.stderr)


DRIVER = r"""
#include "osc_chunk.c"
#include <stdio.h>
int main(void)
{
    osc_plant_params p;
    double rate[OSC_PLANT_NOSC], rc[OSC_PLANT_NOSC], rs[OSC_PLANT_NOSC], o1[2 * OSC_PLANT_NOSC], o2[2 * OSC_PLANT_NOSC];
    const double dt = 1e-3, h2 = dt / 2;
    const long k0 = 19968;  /* an anchor near t = 20 s */
    int i, j;
    osc_plant_default_params(&p);
    p.w = 200.0;
    p.ph = 1.0;
    osc_plant_osc_rate(&p, rate);
    for (j = 0; j < OSC_PLANT_NOSC; ++j) {
        rc[j] = cos(rate[j] * h2);
        rs[j] = sin(rate[j] * h2);
    }
    osc_plant_osc((double)k0 * dt, &p, o1);
    for (i = 1; i <= 2 * OSC_CHUNK_OSC_ANCHOR; ++i) {
        osc_chunk_rotate(o1, rc, rs, o2);
        for (j = 0; j < 2 * OSC_PLANT_NOSC; ++j) {
            printf("%.17g%c", o2[j], j + 1 < 2 * OSC_PLANT_NOSC ? ' ' : '\n');
            o1[j] = o2[j];
        }
    }
    return 0;
}
"""


def test_rotated_values_as_close_to_exact_as_libm(osc, tmp_path):
    """The emitted NAME_plant_osc and the kernel's rotation, compiled and run over the 128 rotations
    between two anchors at t ~ 20 s with w = 200 rad/s: every value within 2x (+1e-13) of what libm gives
    at the rounded stage times, both against SymPy's exact sin/cos at the exact times (30 digits)."""
    import math

    s, d, src = osc
    for fname, text in src.files:
        (tmp_path / fname).write_text(text, encoding="utf-8")
    (tmp_path / "driver.c").write_text(DRIVER, encoding="utf-8")
    subprocess.run(["gcc", "-std=c99", "-O2", "-o", "driver", "driver.c", "-lm"], cwd=tmp_path, check=True)
    rows = np.loadtxt(subprocess.run(["./driver"], cwd=tmp_path, capture_output=True, text=True,
                                     check=True).stdout.splitlines())
    Mt, F = plant_c.plant_expressions(d)
    oscs = plant_c.find_oscillators([*Mt, *F], d.t, set(d.q) | set(d.qd))
    r = d.random
    dt, h2, k0 = 1e-3, 1e-3 / 2, 19968
    worst_rot = worst_libm = 0.0
    for i in range(rows.shape[0]):
        t_exact = sp.Integer(k0) * sp.Float(dt, 40) + (i + 1) * sp.Float(h2, 40)
        t_round = k0 * dt + (i + 1) * h2  # the kernel's libm path rounds the stage time
        for j, (u, _) in enumerate(oscs):
            ue = u.subs({r["w"]: 200, r["ph"]: sp.Float(1.0, 40), d.t: t_exact})
            ur = float(u.subs({r["w"]: 200.0, r["ph"]: 1.0, d.t: t_round}))
            for col, fn, mfn in ((2 * j, sp.sin, math.sin), (2 * j + 1, sp.cos, math.cos)):
                exact = float(fn(ue).evalf(30))
                worst_rot = max(worst_rot, abs(rows[i, col] - exact))
                worst_libm = max(worst_libm, abs(mfn(ur) - exact))
    print(f"rotations {worst_rot:.2e}, libm at the rounded times {worst_libm:.2e}")
    assert worst_rot <= 2 * worst_libm + 1e-13, (worst_rot, worst_libm)
