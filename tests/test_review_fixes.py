"""What an outside review of the commands found (2026-12-15), each fixed and pinned here.

Every test fails on the code before its fix: a crash (exit 3) on valid input, a check that let a spec through
which every other command refuses, command-line horizons past the step limit, a truncated normal whose samples
all sat on one bound, duplicate CSV columns, PNGs written despite ``--no-plots``.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import truncnorm

from ukgen.cli.main import main
from ukgen.spec.random import _truncated_normal_ppf

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "specs" / "formation_random.yaml"

TWO_DOF = """version: 1
name: {name}
parameters: {{a: 1.0}}
system:
  coordinates: [x, y]
  M: {M}
constraints:
  - name: s
    servo: {{h: {h}, gain: 1}}
{extra}controller: {{kappa: 1, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 1}}
simulation: {{t_final: 1, dt: 0.001, initial: {{q: [0, 0], qd: [0, 0]}}}}
"""


def _spec(tmp_path, name="rv", M="{diag: [1, 1]}", h="x - a", extra=""):
    path = tmp_path / f"{name}.yaml"
    path.write_text(TWO_DOF.format(name=name, M=M, h=h, extra=extra), encoding="utf-8")
    return path


@pytest.mark.parametrize("M, h, why", [
    ("[[1, 2], [2, 1]]", "x - a", "M is not positive definite at the initial state"),
    ("{diag: [1, 1]}", "1/x", "divides by zero at the initial state"),
])
def test_check_refuses_what_derive_refuses(tmp_path, capsys, M, h, why):
    """``ukgen check`` ran its analysis on specs the load-time checks of derive/build/simulate refuse
    (exit 0 'ok' for an indefinite M); now the same located error and exit 2."""
    path = _spec(tmp_path, M=M, h=h)
    assert main(["derive", str(path)]) == 2
    derive_err = capsys.readouterr().err
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert why in err and why in derive_err and f"{path}:" in err


def test_negative_seeds_are_argument_errors(capsys):
    for cmd in (["check", str(EXAMPLE)], ["sweep", str(EXAMPLE), "--samples", "2"]):
        with pytest.raises(SystemExit) as exc:
            main([*cmd, "--seed", "-4"])
        assert exc.value.code == 2
        assert "expected a non-negative integer, got -4" in capsys.readouterr().err


@pytest.mark.parametrize("args", [
    ["simulate", str(EXAMPLE), "--t-final", "1e9", "--no-plots"],
    ["sweep", str(EXAMPLE), "--samples", "2", "--t-final", "0.05", "--dt", "1e-12", "--no-plots"],
])
def test_command_line_horizons_obey_the_step_limit(tmp_path, capsys, args):
    """The spec's own t_final / dt is limited at load; overrides on the command line ran unbounded."""
    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    assert "steps: at most 10000000" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("lo, hi", [(5, 6), (-6, -5), (40, 41), (-41, -40), (3, 8), (0, 0.4), (-0.5, 0.5)])
def test_truncated_normal_in_far_tails_matches_scipy(lo, hi):
    """Windows 50 to 400 standard deviations out returned the far bound for every u (ndtr underflow);
    the reference is scipy.stats.truncnorm (mean 0, std 0.1 for the first four windows)."""
    std = 0.1 if abs(lo) >= 5 else 1.0
    for u in (0.0, 1e-9, 0.1, 0.5, 0.9, 0.999999):
        ref = truncnorm.ppf(u, lo / std, hi / std, loc=0.0, scale=std)
        assert abs(_truncated_normal_ppf(u, 0.0, std, lo, hi) - ref) <= 1e-9 * max(1.0, abs(ref))


def test_sweep_samples_spread_inside_a_far_truncation(tmp_path):
    extra = ("uncertainty:\n  random:\n    u: {normal: {mean: 0, std: 0.1, truncate: [5, 6]}, nominal: 5.5}\n"
             "  df: [u, 0]\n")
    out = tmp_path / "sw"
    assert main(["sweep", str(_spec(tmp_path, extra=extra)), "--samples", "20", "--t-final", "0.01",
                 "--no-plots", "--out", str(out)]) == 0
    u = np.genfromtxt(out / "samples.csv", delimiter=",", names=True)["u"]
    # 50 standard deviations out the density falls by e^-50 per 0.1 over the window: all near 5, none at 6
    assert np.all((u >= 5.0) & (u < 5.01)) and len(set(u.tolist())) == 20


def test_random_names_that_clash_with_sample_columns_are_refused(tmp_path, capsys):
    extra = ("uncertainty:\n  random:\n    completed: {uniform: [0, 1]}\n    index: {uniform: [0, 1]}\n"
             "  df: [completed + index, 0]\n")
    assert main(["sweep", str(_spec(tmp_path, extra=extra)), "--samples", "2", "--t-final", "0.01",
                 "--out", str(tmp_path / "o")]) == 2
    assert "completed, index clash with samples.csv columns" in capsys.readouterr().err


def test_sweep_refuses_specs_with_actuators_cleanly(tmp_path, capsys):
    text = (ROOT / "specs" / "wheeled" / "unicycle_circle.yaml").read_text(encoding="utf-8")
    text = text.replace("constraints:", "uncertainty:\n  random: {dm: {uniform: [-0.4, 0.4]}}\n"
                                        "  dM: {diag: [dm, dm, 0]}\nconstraints:", 1)
    path = tmp_path / "uni_random.yaml"
    path.write_text(text, encoding="utf-8")
    for controller in ("numpy", "c"):
        assert main(["sweep", str(path), "--samples", "2", "--t-final", "0.01", "--controller", controller,
                     "--out", str(tmp_path / controller)]) == 2  # was an internal error (exit 3) with numpy
        assert "no batched plant with actuators or plant constraints" in capsys.readouterr().err


def test_interrupt_before_the_first_chunk_writes_an_empty_campaign(tmp_path, monkeypatch):
    """Ctrl-C before any chunk finished, on a spec with a band: collect() built (0,) band arrays and
    band_margins raised IndexError (exit 3, nothing written)."""
    import ukgen.analysis.sweep.run as run
    from ukgen.analysis.sweep.engine import EngineRun

    monkeypatch.setattr(run, "execute", lambda *a, **k: EngineRun(results=[], interrupted=True))
    out = tmp_path / "sw"
    assert main(["sweep", str(EXAMPLE), "--samples", "4", "--t-final", "0.01", "--no-plots",
                 "--out", str(out)]) == 130
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] and s["samples_done"] == 0
    assert len((out / "samples.csv").read_text().splitlines()) == 1  # the header only


def test_worst_without_plots_writes_no_png(tmp_path):
    out = tmp_path / "sw"
    assert main(["sweep", str(EXAMPLE), "--samples", "3", "--t-final", "0.05", "--worst", "1", "--no-plots",
                 "--out", str(out)]) == 0
    (folder,) = (out / "worst").iterdir()
    assert (folder / "trajectory.csv").exists() and not list(folder.glob("*.png"))


@pytest.mark.parametrize("coords, names, clash", [
    ("[x, y, z, status]", ("s", "s2"), "status"),
    ("[x, beta_s, tau_x, w]", ("s", "s2"), "beta_s, tau_x"),
])
def test_simulate_refuses_names_that_repeat_a_csv_column(tmp_path, capsys, coords, names, clash):
    """A coordinate 'status' crashed the CSV writer (exit 3); 'beta_s' beside a constraint 's' wrote the column
    twice (a csv reader keeps one of them)."""
    n = coords.count(",") + 1
    text = (f"version: 1\nname: cols\nsystem:\n  coordinates: {coords}\n  M: {{diag: [{', '.join(['1'] * n)}]}}\n"
            "constraints:\n"
            + "".join(f"  - name: {nm}\n    servo: {{h: x - {i + 1}, gain: 1}}\n" for i, nm in enumerate(names))
            + "controller: {kappa: 1, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 1}\n"
            f"simulation: {{t_final: 0.05, dt: 0.001, initial: {{q: [{', '.join(['0'] * n)}], "
            f"qd: [{', '.join(['0'] * n)}]}}}}\n")
    path = tmp_path / "cols.yaml"
    path.write_text(text, encoding="utf-8")
    assert main(["simulate", str(path), "--no-plots", "--out", str(tmp_path / "o")]) == 2
    assert f"column(s) {clash} twice" in capsys.readouterr().err


def test_mujoco_warnings_leave_no_log_file_in_the_working_directory(tmp_path, monkeypatch):
    """MuJoCo's default warning handler appends to ./MUJOCO_LOG.TXT; ukgen collects the texts instead."""
    text = (ROOT / "specs" / "two_link_arm_circle.yaml").read_text(encoding="utf-8")
    assert text.count("  kappa: 2500") == 1
    path = tmp_path / "hot.yaml"
    path.write_text(text.replace("  kappa: 2500", "  kappa: 100000"), encoding="utf-8")  # unstable on purpose
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "o"
    assert main(["simulate", str(path), "--t-final", "0.1", "--dt", "0.01", "--no-plots", "--no-compare",
                 "--mjcf", str(ROOT / "specs" / "mujoco" / "two_link_arm.xml"), "--out", str(out)]) == 0
    mj = json.loads((out / "summary.json").read_text())["mujoco"]
    assert mj["mujoco_warnings"] and mj["mujoco_warning_texts"]
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


@pytest.mark.parametrize("where, text", [
    ("parameters", "parameters: {a: 1e-400}"),
    ("an expression", "parameters: {a: 1.0}\n# x - 1.5e-310 below"),
])
def test_literals_below_the_double_range_are_refused(tmp_path, capsys, where, text):
    """1e-400 became 0 silently (a parameter, a constant in h) while 1e309 and 10**(-400) were refused."""
    h = "x - 1.5e-310" if where == "an expression" else "x - a"
    spec = TWO_DOF.format(name="tiny", M="{diag: [1, 1]}", h=h, extra="").replace("parameters: {a: 1.0}",
                                                                                   text.split("\n")[0])
    path = tmp_path / "tiny.yaml"
    path.write_text(spec, encoding="utf-8")
    assert main(["derive", str(path)]) == 2
    err = capsys.readouterr().err
    assert "is below the double range" in err and f"{path}:" in err


@pytest.mark.parametrize("literal", ["0", "0.0", "0e5", "1e-300", "2.5e-3"])
def test_zero_and_small_normal_literals_still_load(tmp_path, literal):
    from ukgen.spec.loader import load_spec

    path = tmp_path / "ok.yaml"
    path.write_text(TWO_DOF.format(name="ok", M="{diag: [1, 1]}", h=f"x - a + {literal}*y", extra="")
                    .replace("parameters: {a: 1.0}", f"parameters: {{a: 1.0, b: {literal}}}"), encoding="utf-8")
    assert load_spec(path).parameters["b"] == float(literal)


@pytest.mark.parametrize("spec", ["formation_random.yaml", "zhu_yang_2022.yaml", "two_link_arm_circle.yaml",
                                  "wheeled/unicycle_triangle.yaml"])
def test_column_function_program_equals_the_tree_walk(spec):
    """ColumnFunction (called at every sample of a sweep) runs a flat program compiled once; it must give
    the floats of ukgen.spec.expr.lower with ArrayBackend, bit for bit."""
    import ukgen
    from ukgen.sim.quantities import ArrayBackend, ColumnFunction
    from ukgen.spec.expr import lower
    from ukgen.spec.loader import TIME

    s = ukgen.load(ROOT / "specs" / spec)
    d = s.derive()
    rng = np.random.default_rng(1)
    seen = 0
    for cs in s.spec.constraints:
        for key in ("d", "h"):
            f = cs.fields.get(key)
            if f is None:
                continue
            t, Q = rng.random(64), [3 * rng.random(64) - 1 for _ in d.model.coordinates]
            env = {**d.model.parameters, **dict(zip(d.model.coordinates, Q)), TIME: t}
            with np.errstate(all="ignore"):
                ref = np.broadcast_to(lower(f.expr, ArrayBackend(env)), t.shape)
            got = np.broadcast_to(ColumnFunction(d, f.expr)(t, *Q), t.shape)
            assert np.array_equal(ref, got, equal_nan=True), cs.name
            seen += 1
    assert seen
