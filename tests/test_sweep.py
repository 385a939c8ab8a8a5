"""``ukgen sweep`` (issue 16): random uncertainty in the spec, the batched plant, engines, statistics.

Independent references: ``ukgen simulate``'s single-plant loop (``run_rk4`` with :class:`Plant`) for the
batched loop; the same spec written with numbers in place of the random variables for the nominal values;
NumPy's own ``SeedSequence.spawn`` for the sampling; a real ``dask scheduler`` and two ``dask worker``
processes for the distributed engine.
"""
from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import ukgen
from ukgen.analysis.sweep.run import sweep
from ukgen.analysis.sweep.chunk import context_for, run_chunk_numpy, transient_index
from ukgen.analysis.sweep.output import sample_rows
from ukgen.analysis.sweep.sampling import generator, initial_states, sample
from ukgen.cli.main import main
from ukgen.core.errors import SpecError
from ukgen.sim.integrators import run_rk4
from ukgen.sim.plant import Plant
from ukgen.spec.loader import parse_spec

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "specs" / "formation_random.yaml"

ONE_DOF = """version: 1
name: dist1
system:
  coordinates: [x]
  M: [[1]]
  C: [[0.5]]
uncertainty:
  random:
{random}
  dM: [[{dm}]]
  df: [{df}]
constraints:
  - name: s
    servo: {{h: x - 1, gain: 2}}
controller: {{kappa: 50, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 5}}
simulation: {{t_final: 2, dt: 0.001, initial: {{q: [0.9]}}}}
"""


def _one_dof(tmp_path: Path, random: str, dm: str = "0", df: str = "amp*sin(3*t)", name: str = "d.yaml") -> Path:
    p = tmp_path / name
    p.write_text(ONE_DOF.format(random=random, dm=dm, df=df), encoding="utf-8")
    return p


def _csv(res) -> str:
    head, rows = sample_rows(res)
    return "\n".join(",".join(r) for r in [head, *rows])


# ---------------------------------------------------------------------------
# The spec language
# ---------------------------------------------------------------------------
def test_example_spec_random_set():
    spec = ukgen.load(EXAMPLE).spec
    assert list(spec.random) == ["dm1", "dm2", "amp", "w", "mu"]
    assert spec.random["dm1"].kind == "uniform" and spec.random["dm1"].params == (-0.1, 0.2)
    assert spec.random["dm1"].nominal == 0.15
    assert spec.random["amp"].truncate == (0.0, 0.4) and spec.random["amp"].nominal == 0.2  # the mean
    assert spec.random["mu"].nominal == 0.0  # the first choice
    assert spec.random_initial.q_std == (0.05,) * 4 and spec.random_initial.qd_std == (0.02,) * 4
    d = ukgen.load(EXAMPLE).derive()
    names = set(d.random.values())
    for m in (d.A, d.b, d.c, d.M, d.C, d.G, d.f, d.phi_hat):
        assert not (m.free_symbols & names)
    assert {s.name for s in (d.dM.free_symbols | d.df.free_symbols | d.dC.free_symbols) & names} == set(spec.random)


@pytest.mark.parametrize("entry, at, words", [
    # ``at``: the text the error must point at (its first column), on the entry's line 9
    ("    amp: {uniform: [2, 1]}", "[2, 1]", "lo <= hi"),
    ("    amp: {normal: {mean: 0, std: -1}}", "-1", "std must be >= 0"),
    ("    amp: {choice: []}", "[]", "at least one value"),
    ("    amp: {gauss: [0, 1]}", "gauss", "unknown distribution 'gauss'"),
    ("    amp: {uniform: [0, 1], nominal: 3}", "3}", "outside the distribution's support"),
    ("    amp: {normal: {mean: 0, std: 1, truncate: [1, 0]}}", "[1, 0]", "lo < hi"),
    ("    amp: {choice: [1, 2], nominal: 3}", "3}", "not one of the choices"),
    ("    amp: {uniform: [0, 1], truncate: [0, 2]}", "[0, 2]", "normal distribution only"),
    ("    amp: {uniform: [0, 1], choice: [1]}", "{", "exactly one distribution"),
])
def test_bad_distributions_are_located(tmp_path, entry, at, words):
    p = _one_dof(tmp_path, entry)
    with pytest.raises(SpecError) as exc:
        ukgen.load(p)
    assert (exc.value.location.line, exc.value.location.col) == (9, entry.index(at) + 1), str(exc.value)
    assert words in exc.value.message
    assert exc.value.path.startswith("uncertainty.random.amp")
    # the CLI: exit 2, file:line:col in the message, no traceback
    assert main(["derive", str(p)]) == 2


@pytest.mark.parametrize("where, text", [
    ("constraint", "    servo: {h: x - amp, gain: 2}"),
    ("controller", "controller: {kappa: 50, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 5, phi_hat: [1 + amp]}"),
    ("plant", "  M: [[1 + amp]]"),
])
def test_random_variable_only_in_uncertainty(tmp_path, where, text):
    p = _one_dof(tmp_path, "    amp: {uniform: [0, 1]}")
    lines = p.read_text().splitlines()
    key = {"constraint": "    servo:", "controller": "controller:", "plant": "  M:"}[where]
    i = next(j for j, ln in enumerate(lines) if ln.startswith(key))
    lines[i] = text
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(SpecError) as exc:
        ukgen.load(p)
    assert "random variable 'amp' may be used only in 'uncertainty'" in exc.value.message
    assert exc.value.location.line == i + 1
    assert exc.value.location.col == text.index("amp") + 1
    assert exc.value.path.split(".")[0] in ("constraints[0]", "controller", "system")


def test_random_name_clash_is_located(tmp_path):
    p = _one_dof(tmp_path, "    x: {uniform: [0, 1]}", df="x")
    with pytest.raises(SpecError) as exc:
        ukgen.load(p)
    assert "duplicate name 'x'" in exc.value.message and exc.value.location.line == 9


def test_simulate_uses_the_nominal_values(tmp_path):
    """The random spec under ``ukgen simulate`` == the same spec with the nominal numbers written in."""
    rnd = _one_dof(tmp_path, "    amp: {uniform: [0, 1], nominal: 0.25}\n    k: {choice: [0.5, 2]}",
                   dm="k - 0.5", df="amp*sin(3*t)")
    fixed = tmp_path / "f.yaml"
    fixed.write_text(ONE_DOF.format(random="    z: {choice: [0]}", dm="0.5 - 0.5", df="0.25*sin(3*t)"))
    a = ukgen.load(rnd).simulate(t_final=0.5)
    b = ukgen.load(fixed).simulate(t_final=0.5)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.tau, b.tau)
    # and a perturbed initial state is for the sweep only
    assert a.q[0, 0] == 0.9


def test_controller_never_sees_the_random_set(tmp_path):
    """The generated controller of formation_random equals that of the same spec without the random set
    (all but the header's spec hash)."""
    from ukgen.codegen.build import generate_files

    text = EXAMPLE.read_text()
    start, end = text.index("\nuncertainty:") + 1, text.index("\nconstraints:") + 1
    plain = text[:start] + "uncertainty:\n  dM: {diag: [0.15*m1, 0.15*m1, -0.1*m2, -0.1*m2]}\n\n" + text[end:]
    a = generate_files(parse_spec(text, "formation_random.yaml"))
    b = generate_files(parse_spec(plain, "formation_random.yaml"))
    assert sorted(a) == sorted(b)
    strip = lambda s: "\n".join(ln for ln in s.splitlines() if "sha256" not in ln)
    for name in a:
        assert strip(a[name]) == strip(b[name]), name


# ---------------------------------------------------------------------------
# Sampling
# ---------------------------------------------------------------------------
def test_sampling_is_seedsequence_spawn(tmp_path):
    spec = ukgen.load(EXAMPLE).spec
    children = np.random.SeedSequence(7).spawn(12)
    values, dq, dqd = sample(spec, 7, np.arange(12))
    for i, child in enumerate(children):
        rng = np.random.default_rng(child)
        assert values[i, 0] == rng.uniform(-0.1, 0.2)
        assert values[i, 1] == rng.uniform(-0.1, 0.2)
        rng.random()  # amp: truncated normal through one uniform
        assert values[i, 3] == rng.uniform(3, 8)
        assert values[i, 4] == (0.0, 0.1, 0.3)[rng.integers(3)]
        assert np.array_equal(dq[i], rng.normal(0.0, np.full(4, 0.05), size=4))
        assert np.array_equal(dqd[i], rng.normal(0.0, np.full(4, 0.02), size=4))
    assert generator(7, 3).random() == np.random.default_rng(children[3]).random()


def test_distribution_properties():
    spec = parse_spec(ONE_DOF.format(
        random="    amp: {normal: {mean: 1, std: 2, truncate: [0, 1.5]}}\n    u: {uniform: [-1, 3]}\n"
               "    g: {normal: {mean: -2, std: 0.5}}\n    c: {choice: [4, 5, 6]}", dm="0", df="amp + u + g + c"),
        "p.yaml")
    v, _, _ = sample(spec, 1, np.arange(4000))
    assert v[:, 0].min() >= 0 and v[:, 0].max() <= 1.5
    # the truncated normal's mean, from scipy's formula (independent of the sampler's inverse CDF)
    from scipy.stats import truncnorm
    m_ref = truncnorm.mean(-0.5, 0.25, loc=1, scale=2)
    assert abs(v[:, 0].mean() - m_ref) < 5 * v[:, 0].std() / math.sqrt(4000)
    assert v[:, 1].min() >= -1 and v[:, 1].max() <= 3 and abs(v[:, 1].mean() - 1) < 0.1
    assert abs(v[:, 2].mean() + 2) < 5 * 0.5 / math.sqrt(4000) and abs(v[:, 2].std() - 0.5) < 0.03
    assert set(v[:, 3]) == {4.0, 5.0, 6.0}


# ---------------------------------------------------------------------------
# The batched loop against ukgen simulate's loop
# ---------------------------------------------------------------------------
class _Bar:
    def update(self, k: int) -> None:
        pass


def test_one_plant_batch_equals_simulate_loop():
    ctx = context_for(EXAMPLE.read_text(), str(EXAMPLE))
    idx = np.arange(3, 4)
    values, dq, dqd = sample(ctx.spec, 5, idx)
    y0 = initial_states(ctx.spec, ctx.alpha0, dq, dqd)
    steps, dt = 400, 1e-3
    k_tr = transient_index(steps, dt, steps * dt)
    out = run_chunk_numpy(ctx, idx, values, y0, steps, dt, 1, k_tr)
    plant = Plant(ctx.d, dict(zip(ctx.random_names, values[0])))
    rec, stop = run_rk4(plant, ctx.ctrl, y0[0], ctx.n, dt, steps, [str(i) for i in range(len(y0[0]))], _Bar())
    assert stop is None and out.completed[0]
    Y = np.array([r[1] for r in rec])
    scale = np.maximum(1.0, np.abs(Y[-1]))
    assert np.max(np.abs(Y[-1] - out.y_final[0]) / scale) < 1e-12
    bn = np.array([np.linalg.norm(r[3]) for r in rec])
    assert np.max(np.abs(bn - out.envelope[0])) < 1e-12 * max(1.0, bn.max())
    assert abs(bn[k_tr:].max() - out.beta_norm_max_after[0]) < 1e-12
    assert abs(max(np.abs(r[2]).max() for r in rec) - out.tau_abs_max[0]) < 1e-12 * out.tau_abs_max[0]


def test_chunk_sizes_give_identical_rows():
    spec = ukgen.load(EXAMPLE).spec
    rows = [_csv(sweep(spec, 70, seed=3, chunk=c, t_final=0.03, progress=False)) for c in (1, 7, 64)]
    assert rows[0] == rows[1] == rows[2]
    assert rows[0].count("\n") == 70


# ---------------------------------------------------------------------------
# Statistics against properties
# ---------------------------------------------------------------------------
def test_nominal_sample_reproduces_simulate(tmp_path):
    """A random set that contains the nominal plant: the sweep's rows at the nominal values are
    ``ukgen simulate``'s figures."""
    p = _one_dof(tmp_path, "    amp: {choice: [0.2, 0.05]}\n    k: {choice: [0, 0.3]}", dm="k")
    system = ukgen.load(p)
    sim = system.simulate(t_final=1.0).summary
    res = sweep(system.spec, 12, seed=1, chunk=5, t_final=1.0, progress=False)
    c = res.columns
    nominal = (c["values"][:, 0] == 0.2) & (c["values"][:, 1] == 0.0)
    assert nominal.any() and not nominal.all()
    for j in np.flatnonzero(nominal):
        assert c["completed"][j] and c["t_end"][j] == sim["t_end"]
        assert abs(c["beta_norm_final"][j] - sim["beta_norm_final"]) < 1e-12
        assert abs(c["beta_norm_max_after_transient"][j] - sim["beta_norm_max_after_transient"]) < 1e-12
        assert abs(c["tau_max"][j] - sim["tau_abs_max"]) < 1e-12 * sim["tau_abs_max"]
    other = ~nominal & (c["values"][:, 0] == 0.05)
    assert np.all(c["beta_norm_max_after_transient"][other] != sim["beta_norm_max_after_transient"])


def test_disturbance_beyond_the_gains_fails_exactly_those_samples(tmp_path):
    """amp uniform in [0, 40]: the samples above what the gains reject fail, the others pass, and
    ``ukgen simulate`` on the spec with the sampled amplitude written in agrees at both sides."""
    p = _one_dof(tmp_path, "    amp: {uniform: [0, 40]}")
    system = ukgen.load(p)
    res = sweep(system.spec, 16, seed=2, chunk=16, t_final=2.0, progress=False)
    amp = res.columns["values"][:, 0]
    passed = res.passed
    assert passed.any() and (~passed).any()
    assert amp[passed].max() < amp[~passed].min()  # failing = exceeding a threshold, nothing else
    assert res.summary["within_tol"] == int(passed.sum())
    for j in (int(np.argmax(np.where(passed, amp, -1))), int(np.argmin(np.where(~passed, amp, 99)))):
        q = _one_dof(tmp_path, "    z: {choice: [0]}", df=f"{float(amp[j])!r}*sin(3*t)", name=f"fixed{j}.yaml")
        s = ukgen.load(q).simulate(t_final=2.0).summary
        assert (s["beta_norm_max_after_transient"] <= 1e-2) == bool(passed[j])
        assert abs(s["beta_norm_max_after_transient"] - res.columns["beta_norm_max_after_transient"][j]) < 1e-9


def test_blown_up_plant_is_a_result(tmp_path):
    """A true mass of 0 (dm = -1) stops that plant as ``ukgen simulate`` stops it; the others complete."""
    p = _one_dof(tmp_path, "    dm: {choice: [0, -1]}\n    amp: {choice: [0.1]}", dm="dm")
    system = ukgen.load(p)
    res = sweep(system.spec, 8, seed=0, chunk=3, t_final=0.3, progress=False)
    c = res.columns
    bad = c["values"][:, 0] == -1
    assert bad.any() and (~bad).any()
    assert not c["completed"][bad].any() and c["completed"][~bad].all()
    q = _one_dof(tmp_path, "    z: {choice: [0]}", dm="-1", df="0.1*sin(3*t)", name="singular.yaml")
    s = ukgen.load(q).simulate(t_final=0.3).summary
    assert not s["completed"] and "plant_singular" in s["stop_reason"]
    assert np.all(c["t_end"][bad] == s["t_end"])
    head, rows = sample_rows(res)
    col = head.index("stop_reason")
    assert {rows[j][col] for j in np.flatnonzero(bad)} == {"plant_singular"}
    assert res.summary["blown_up"] == int(bad.sum())


# ---------------------------------------------------------------------------
# Engines: local, a dask LocalCluster, a real scheduler + two workers
# ---------------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_engines_give_identical_samples_csv(tmp_path):
    spec = ukgen.load(EXAMPLE).spec
    kw = {"seed": 11, "t_final": 0.05, "progress": False}
    local = _csv(sweep(spec, 20, chunk=20, **kw))
    lc = sweep(spec, 20, engine="dask", workers=2, chunk=3, **kw)
    assert lc.summary["engine"] == "dask" and lc.summary["workers"] == 2
    assert _csv(lc) == local

    dask = Path(sys.executable).with_name("dask")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], cwd=tmp_path, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen([str(dask), "worker", addr, "--nthreads", "1", "--no-dashboard",
                                           "--host", "127.0.0.1"], cwd=tmp_path, env=env,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from dask.distributed import Client

        deadline = time.monotonic() + 120
        while True:
            try:
                with Client(addr, timeout=5) as client:
                    client.wait_for_workers(2, timeout=60)
                break
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        res = sweep(spec, 20, engine="dask", scheduler=addr, chunk=4, **kw)
        assert res.summary["workers"] == 2 and res.summary["scheduler"] == addr
        assert _csv(res) == local
        # the CLI on the same cluster writes the same samples.csv
        out = tmp_path / "cli"
        assert main(["sweep", str(EXAMPLE), "--samples", "20", "--seed", "11", "--t-final", "0.05", "--engine", "dask",
                     "--scheduler", addr, "--chunk", "6", "--out", str(out), "--no-plots"]) == 0
        assert (out / "samples.csv").read_text().rstrip("\n") == local
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_cli_outputs_and_worst(tmp_path):
    out = tmp_path / "sw"
    rc = main(["sweep", str(EXAMPLE), "--samples", "6", "--chunk", "4", "--t-final", "0.1", "--worst", "1",
               "--out", str(out)])
    assert rc == 0
    import json

    s = json.loads((out / "summary.json").read_text())
    assert s["samples_done"] == 6 and s["engine"] == "local" and s["throughput_plant_steps_per_s"] > 0
    for f in ("samples.csv", "envelope.csv", "envelope.png", "beta_max_hist.png", "scatter.png"):
        assert (out / f).stat().st_size > 0, f
    env = np.genfromtxt(out / "envelope.csv", delimiter=",", names=True)
    assert np.all(env["p05"] <= env["median"]) and np.all(env["median"] <= env["p95"])
    assert np.all(env["p95"] <= env["max"]) and np.all(env["plants"] == 6)
    worst = list((out / "worst").iterdir())
    assert len(worst) == 1 and worst[0].name == f"01_i{s['worst']['index']}"
    ws = json.loads((worst[0] / "summary.json").read_text())
    # the full re-simulation of the worst plant reproduces its row
    assert abs(ws["beta_norm_max_after_transient"] - s["worst"]["beta_norm_max_after_transient"]) < 1e-12
    assert (worst[0] / "trajectory.csv").stat().st_size > 0 and (worst[0] / "beta.png").exists()
    assert main(["sweep", str(EXAMPLE), "--samples", "2", "--workers", "2"]) == 2  # needs --engine dask


def test_worst_with_the_c_controller_compiles_once(tmp_path, monkeypatch):
    """``--worst K --controller c``: one C controller for the K re-simulations (stateless: alpha_hat is in
    the state), and each re-simulation still reproduces its plant's row of the C sweep."""
    import json

    import ukgen.sim.simulation as simulation

    calls = []
    real = simulation.generated_controller

    def counting(*a, **kw):
        calls.append(kw.get("kind", a[1] if len(a) > 1 else "numpy"))
        return real(*a, **kw)

    monkeypatch.setattr(simulation, "generated_controller", counting)
    out = tmp_path / "swc"
    rc = main(["sweep", str(EXAMPLE), "--samples", "4", "--chunk", "4", "--t-final", "0.1", "--worst", "3",
               "--controller", "c", "--no-plots", "--out", str(out)])
    assert rc == 0
    assert calls == ["c"]
    rows = {int(r["index"]): r for r in np.genfromtxt(out / "samples.csv", delimiter=",", names=True)}
    folders = sorted((out / "worst").iterdir())
    assert len(folders) == 3
    for f in folders:
        ws = json.loads((f / "summary.json").read_text())
        i = int(f.name.split("_i")[1])
        assert abs(ws["beta_norm_max_after_transient"] - rows[i]["beta_norm_max_after_transient"]) < 1e-12


def _default_sigint() -> None:
    """CI may start the suite as a background job, with SIGINT ignored; a child inherits that and Python
    then never raises KeyboardInterrupt. Restore the default so the test sends a real Ctrl-C."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_writes_the_finished_chunks(tmp_path):
    """SIGINT to a running ``ukgen sweep``: exit 130, the chunks finished so far are in the files."""
    import json
    import re
    import signal

    out = tmp_path / "sw"
    p = subprocess.Popen([sys.executable, "-m", "ukgen", "sweep", str(EXAMPLE), "--samples", "20000", "--chunk", "2",
                          "--t-final", "0.05", "--out", str(out), "--no-plots", "--progress"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path,
                         preexec_fn=_default_sigint)
    try:
        os.set_blocking(p.stderr.fileno(), False)
        seen = b""
        deadline = time.monotonic() + 180
        while not re.search(rb"\b([2-9]|\d\d+)/10000\b", seen):  # the bar shows at least 2 chunks done
            assert time.monotonic() < deadline and p.poll() is None, seen.decode(errors="replace")[-500:]
            seen += p.stderr.read() or b""
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        stdout, _ = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] and 2 <= s["chunks_done"] < 10000 and s["samples_done"] == 2 * s["chunks_done"]
    rows = (out / "samples.csv").read_text().splitlines()
    assert len(rows) == 1 + s["samples_done"]
    # the finished rows are the plants an uninterrupted run computes
    ref = sweep(ukgen.load(EXAMPLE).spec, s["samples_done"], chunk=2, t_final=0.05, progress=False)
    assert _csv(ref).splitlines() == rows


def test_engine_argument_errors(capsys):
    base = ["sweep", str(EXAMPLE), "--samples", "2", "--t-final", "0.01", "--no-plots"]
    assert main(base + ["--engine", "dask", "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(base + ["--engine", "dask", "--scheduler", "no-port-here"]) == 2
    assert "cannot reach the dask scheduler at no-port-here" in capsys.readouterr().err


def test_spec_without_random_set_is_refused(capsys):
    spec = ROOT / "specs" / "formation_well_posed.yaml"
    assert main(["sweep", str(spec), "--samples", "2", "--out", "unused"]) == 2
    assert "no uncertainty.random or uncertainty.initial" in capsys.readouterr().err
