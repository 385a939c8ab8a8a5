"""The Python API (README "Using ukgen from Python"): the example runs as written, and every call agrees
with what the command line produces for the same spec."""
from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

import ukgen
from conftest import ROOT

PAPER = ROOT / "specs" / "zhu_yang_2022.yaml"
WELL = ROOT / "specs" / "formation_well_posed.yaml"
ARM = ROOT / "specs" / "two_link_arm_circle.yaml"


def _readme_example() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Using ukgen from Python", 1)[1]
    m = re.search(r"```python\n(.*?)```", section, re.S)
    assert m, "README: no python block under 'Using ukgen from Python'"
    return m.group(1)


def test_readme_example_runs_as_written(tmp_path):
    """The block is run unchanged in a scratch folder holding specs/zhu_yang_2022.yaml; what it wrote
    (`system.build("generated")`) is byte-identical to the committed generated/ folder."""
    (tmp_path / "specs").mkdir()
    shutil.copy(PAPER, tmp_path / "specs" / PAPER.name)
    probe = ("\nimport json, numpy\n"
             "print(json.dumps({'A_shape': list(d.A.shape), 'files': sorted(files), 'tau': list(map(float, tau)),\n"
             "  'status': int(status), 'completed': bool(result.completed), 't_end': float(result.t[-1]),\n"
             "  'controller': result.controller, 'first_outside': float(result.t[(result.status & 16) != 0][0])}))\n")
    res = subprocess.run([sys.executable, "-c", _readme_example() + probe], cwd=tmp_path, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["A_shape"] == [3, 4]
    assert out["files"] == ["zhu_yang_2022.c", "zhu_yang_2022.h", "zhu_yang_2022_numpy.py"]
    assert out["controller"] == "c" and np.all(np.isfinite(out["tau"]))
    # the paper's constraint set is infeasible (docs/reproduction.md): the state leaves the band's domain
    # (status OUTSIDE_DOMAIN, 16) at t = 4.9 s; the run itself goes on to t_final
    assert out["completed"] and out["t_end"] == pytest.approx(20.0)
    assert out["first_outside"] == pytest.approx(4.9, abs=0.05)
    for name in out["files"]:
        assert (tmp_path / "generated" / "zhu_yang_2022" / name).read_bytes() == \
            (ROOT / "generated" / "zhu_yang_2022" / name).read_bytes(), name


@pytest.mark.parametrize("spec", [PAPER, ARM], ids=lambda p: p.stem)
def test_generate_is_what_build_committed(spec):
    system = ukgen.load(spec)
    files = system.generate()
    for name, text in files.items():
        assert (ROOT / "generated" / system.name / name).read_text() == text, name
    assert system.build(ROOT / "generated", check=True)[1] == []


def test_stage_results_are_computed_once():
    system = ukgen.load(WELL)
    assert system.derive() is system.derive() and system.plan() is system.plan()
    assert system.model() is system.derive().model
    first = system.generate("c")
    assert system.generate("c") == first and system.plan() is system.plan()
    assert system.compile("numpy") is system.compile("numpy")


def test_bad_input_is_a_spec_error(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\ncoordinates: [q1]\nM: [[1]]\nconstraints: [{name: s, servo: {h: q1 +}}]\n")
    with pytest.raises(ukgen.SpecError) as exc:
        ukgen.load(bad)
    assert "bad.yaml" in str(exc.value) and ":5:" not in str(exc.value)
    with pytest.raises(ukgen.UkgenError):
        ukgen.load(WELL).generate("fortran")


def _states(system: ukgen.System, B: int, seed: int = 3):
    from ukgen.symbolic.casadi_check import valid_states

    states = valid_states(system.derive(), B, seed)
    t = np.array([s[0] for s in states])
    q = np.stack([s[1] for s in states], axis=1)
    qd = np.stack([s[2] for s in states], axis=1)
    return t, q, qd


@pytest.mark.parametrize("spec", [PAPER, ARM, WELL], ids=lambda p: p.stem)
def test_compiled_c_batch_matches_its_single_calls_and_numpy(spec):
    """The C batch loop gives the C single-state results bit for bit; NumPy agrees to rounding."""
    system = ukgen.load(spec)
    c, npy = system.compile("c"), system.compile("numpy")
    t, q, qd = _states(system, 12)
    B = q.shape[1]
    alpha = np.linspace(0.5, 2.0, B)[None, :] * np.ones((c.NALPHA, 1))
    tau, beta, ahd, status = c.control(t, q, qd, alpha)
    assert tau.shape == (c.NQ, B) and beta.shape == (c.NC, B) and status.shape == (B,)
    for i in range(B):
        one = c.control(t[i], q[:, i], qd[:, i], alpha[:, i])
        assert np.array_equal(one[0], tau[:, i]) and np.array_equal(one[1], beta[:, i])
        assert np.array_equal(one[2], ahd[:, i]) and one[3] == status[i]
    ntau, nbeta, nahd, nstatus = npy.control(t, q, qd, alpha)
    assert np.array_equal(np.asarray(nstatus).reshape(B), status)
    scale = max(1.0, float(np.max(np.abs(tau))))
    assert np.max(np.abs(ntau - tau)) <= 1e-9 * scale


def test_compiled_c_batch_broadcasts_time_and_alpha():
    system = ukgen.load(PAPER)
    c = system.compile("c")
    _, q, qd = _states(system, 5)
    tau, *_ = c.control(0.7, q, qd, c.default_alpha())
    for i in range(q.shape[1]):
        assert np.array_equal(c.control(0.7, q[:, i], qd[:, i], c.default_alpha())[0], tau[:, i])
    with pytest.raises(ValueError):
        c.control(np.zeros(3), q, qd, c.default_alpha())


def test_simulate_matches_the_command_line(tmp_path):
    """System.simulate and `ukgen simulate` give the same summary numbers (the command line is the API)."""
    system = ukgen.load(WELL)
    res = system.simulate(t_final=0.5, controller="c")
    subprocess.run([sys.executable, "-m", "ukgen", "simulate", str(WELL), "--t-final", "0.5", "--controller", "c",
                    "--no-plots", "--no-compare", "--out", str(tmp_path / "o")], check=True, capture_output=True,
                   timeout=600)
    cli = json.loads((tmp_path / "o" / "summary.json").read_text())
    from ukgen.sim.report import summarize

    api = summarize(res)
    for key in ("beta_norm_final", "beta_norm_max_after_transient", "completed", "steps"):
        if key in cli:
            assert api[key] == cli[key], key
    assert np.isclose(api["beta_norm_final"], cli["beta_norm_final"], rtol=0, atol=0)
