"""The C chunk kernel of ``ukgen sweep --controller c`` (issue 16) against independent references.

- ``NAME_plant.c`` (ukgen/codegen/plant_c.py): its accelerations against :class:`ukgen.sim.plant.Plant`
  (SymPy lambdify + NumPy) at random states, and, with every parameter / random variable moved off its
  nominal value, against SymPy's exact evaluation solved in 30-digit mpmath.
- The chunk loop (templates/c/chunk.c.jinja): one plant against ``ukgen simulate`` (``System.simulate``
  with the C controller, the Python RK4 loop) on summaries, final state and ``||beta||(t)``; plants that
  blow up (a singular true mass, overflowing forces) stop as ``simulate`` stops them; a chunk's rows do
  not depend on the chunk they are in.
- gcc and clang ``-Werror``, cppcheck, deterministic output, escaping.
"""
from __future__ import annotations

import pickle
import subprocess

import mpmath
import numpy as np
import pytest
import sympy as sp

import ukgen
from conftest import SPECS, have
from ukgen.analysis.sweep.c_kernel import KERNEL_FLAGS, ChunkKernel, CPlant, chunk_sources
from ukgen.core.errors import UkgenError
from ukgen.sim.plant import Plant
from ukgen.spec.loader import load_spec
from ukgen.symbolic.casadi_check import valid_states


def _plain(path) -> bool:
    """A spec the C plant covers: M q'' + C q' + G + f = tau (no actuators, no plant constraints)."""
    spec = load_spec(path)
    return getattr(spec, "actuators", None) is None and not getattr(spec, "plant_constraints", None)


PLANT_SPECS = [p for p in SPECS if _plain(p)]
PLANT_IDS = [p.stem for p in PLANT_SPECS]
#: compiled for real with the kernel's flags (inlining brings warnings such as maybe-uninitialized that
#: -fsyntax-only never sees)
WARN = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wshadow", "-Wunused", "-fPIC", *KERNEL_FLAGS,
        "-c", "-o", "/dev/null"]
_CACHE: dict[str, tuple] = {}


def _system(spec):
    """(System, derivation, ChunkSources) per spec file, built once per session."""
    key = str(spec)
    if key not in _CACHE:
        s = ukgen.load(spec)
        d = s.derive()
        _CACHE[key] = (s, d, chunk_sources(s.spec, d, s.plan()))
    return _CACHE[key]


def _from_text(text: str, name: str, tmp_path):
    path = tmp_path / f"{name}.yaml"
    path.write_text(text, encoding="utf-8")
    s = ukgen.load(path)
    d = s.derive()
    return s, d, chunk_sources(s.spec, d, s.plan())


def _rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


# ------------------------------------------------------------------------------------------------ plant
@pytest.mark.parametrize("spec", PLANT_SPECS, ids=PLANT_IDS)
def test_plant_accel_matches_numpy_plant(spec):
    """Nominal values: the C plant's q'' equals ukgen.sim.plant.Plant's (lambdify) to 1e-12 relative."""
    _, d, src = _system(spec)
    cp, plant = CPlant(src), Plant(d)
    rng = np.random.default_rng(3)
    worst = 0.0
    for t, q, qd in valid_states(d, 40, seed=11):
        tau = rng.normal(0, 10, d.model.n)
        a_c, st = cp.accel(t, q, qd, tau)
        a_p = plant.accel(t, q, qd, tau)
        assert st == 0 and np.all(np.isfinite(a_c))
        worst = max(worst, _rel(a_c, a_p))
    assert worst <= 1e-12, worst


def _exact_accel(d, values: dict[str, float], t, q, qd, tau) -> np.ndarray:
    """SymPy's M + dM and F with every field substituted, evaluated to 30 digits, solved in mpmath."""
    syms = {**d.params, **getattr(d, "random", {})}
    subs = {syms[k]: sp.Float(v, 30) for k, v in values.items()}
    subs.update({d.t: sp.Float(t, 30)})
    subs.update({s: sp.Float(float(v), 30) for s, v in zip(d.q, q)})
    subs.update({s: sp.Float(float(v), 30) for s, v in zip(d.qd, qd)})
    M = (d.M + d.dM).subs(subs).evalf(30)
    F = ((d.C + d.dC) * sp.Matrix(d.qd) + d.G + d.dG + d.f + d.df).subs(subs).evalf(30)
    with mpmath.workdps(30):
        Mm = mpmath.matrix([[mpmath.mpf(str(M[i, j])) for j in range(M.cols)] for i in range(M.rows)])
        r = mpmath.matrix([mpmath.mpf(float(tau[i])) - mpmath.mpf(str(F[i])) for i in range(F.rows)])
        x = mpmath.lu_solve(Mm, r)
        return np.array([float(x[i]) for i in range(F.rows)])


@pytest.mark.parametrize("spec", PLANT_SPECS, ids=PLANT_IDS)
def test_plant_fields_against_exact_evaluation(spec):
    """Every parameter and random variable is a run-time field: moved off its nominal value (x 0.8..1.2),
    the C plant agrees with the exact evaluation of the spec's symbolic dynamics to 1e-12."""
    _, d, src = _system(spec)
    cp = CPlant(src)
    rng = np.random.default_rng(5)
    worst = 0.0
    for t, q, qd in valid_states(d, 6, seed=12):
        values = {f: v * rng.uniform(0.8, 1.2) + (rng.uniform(0.05, 0.2) if v == 0 else 0.0)
                  for f, v in zip(src.fields, src.defaults)}
        tau = rng.normal(0, 10, d.model.n)
        a_c, st = cp.accel(t, q, qd, tau, values)
        assert st == 0
        worst = max(worst, _rel(a_c, _exact_accel(d, values, t, q, qd, tau)))
    assert worst <= 1e-12, worst


def test_plant_singular_mass_is_reported():
    """A zero true mass (the field m1 = 0 on a formation) is status SINGULAR with q'' NaN, as
    Plant.accel returns NaN there; a full mass matrix (the arm) with zero masses and lengths too."""
    _, _, src = _system(next(p for p in SPECS if p.stem == "formation_well_posed"))
    a, st = CPlant(src).accel(0.0, [1, 5, 2, 2], [0, 0, 0, 0], [1, 1, 1, 1], {"m1": 0.0})
    assert st == 1 and np.all(np.isnan(a))
    _, _, src = _system(next(p for p in SPECS if p.stem == "two_link_arm_circle"))
    a, st = CPlant(src).accel(0.0, [0.1, 1.0], [0, 0], [1, 1], {"m1": 0.0, "m2": 0.0})
    assert st == 1 and np.all(np.isnan(a))


def test_actuated_plant_is_refused():
    """A derivation with an input matrix B (issue 17's actuators) is not the plant the C emitter writes:
    refused with a message naming the spec, never emitted wrongly."""
    import dataclasses

    from ukgen.codegen.plant_c import emit_plant_c

    _, d, _ = _system(next(p for p in SPECS if p.stem == "formation_well_posed"))
    if not any(f.name == "B" for f in dataclasses.fields(d)):
        pytest.fail("Derivation has no field B any more: update the guard in ukgen/codegen/plant_c.py")
    fake = dataclasses.replace(d, B=sp.eye(d.model.n))
    with pytest.raises(UkgenError, match="formation_well_posed.yaml: the C plant has no actuators"):
        emit_plant_c(fake)


def test_band_d_matches_spec_expression():
    """NAME_plant_band_d is the band's d: (x1 - x2)^2 + (y1 - y2)^2 on the formation, by hand."""
    _, _, src = _system(next(p for p in SPECS if p.stem == "formation_well_posed"))
    assert src.bands == ("spacing",)
    q = np.array([1.25, 5.5, 2.0, 2.125])
    assert CPlant(src).band_d(0.3, q)[0] == pytest.approx((1.25 - 2.0) ** 2 + (5.5 - 2.125) ** 2, rel=1e-15)


# ------------------------------------------------------------------------------------------- chunk loop
def _compare_with_simulate(s, src, T, rtol=1e-9, **run):
    """The kernel's one-plant summaries against System.simulate(controller='c') on the same horizon
    (the controller is the same C; only the plant's rounding differs, amplified by the closed loop)."""
    res = s.simulate(t_final=T, controller="c")
    summ = res.summary
    r = ChunkKernel(src).run(t_final=T, **run)
    assert bool(r["completed"][0]) == summ["completed"]
    assert r["t_end"][0] == summ["t_end"] and r["samples"][0] == len(res.t)
    assert int(r["status_or"][0]) == int(np.bitwise_or.reduce(res.status))
    assert r["status_nonzero_samples"][0] == summ["status_nonzero_samples"]
    assert r["beta_undefined_samples"][0] == summ["beta_undefined_samples"]
    for key in ("beta_norm_initial", "beta_norm_final", "beta_norm_max_after_transient",
                "beta_norm_max_defined_after_transient", "beta_norm_max", "tau_abs_max", "tau_norm_max"):
        want = summ.get(key)
        got = float(r[key][0])
        if want is None:
            assert np.isnan(got), (key, got)
        else:
            assert got == pytest.approx(want, rel=rtol, abs=1e-15), key
    y_ref = np.concatenate([res.q[-1], res.qd[-1], res.alpha_hat[-1]])
    assert np.max(np.abs(r["y_final"][0] - y_ref) / (1 + np.abs(y_ref))) <= rtol
    every = int(round(r["envelope_t"][1] / res.dt))
    ref = res.beta_norm[::every]
    env = r["envelope"][0][:len(ref)]
    assert np.array_equal(np.isnan(env), np.isnan(ref))
    ok = ~np.isnan(ref)
    assert np.all(np.abs(env[ok] - ref[ok]) <= 10 * rtol * np.abs(ref[ok]) + 1e-13)
    assert np.all(np.isnan(r["envelope"][0][len(ref):]))
    for i, b in enumerate(src.bands):
        assert r["band_d_min"][0, i] == pytest.approx(np.min(res.band_d[b]), rel=rtol)
        assert r["band_d_max"][0, i] == pytest.approx(np.max(res.band_d[b]), rel=rtol)
    return r, res


@pytest.mark.parametrize("stem,T,rtol", [("formation_well_posed", 5.0, 1e-9), ("two_link_arm_circle", 1.0, 1e-9),
                                         ("coupled_carts", 3.0, 1e-9), ("zhu_yang_2022", 5.0, 1e-7)])
def test_one_plant_matches_simulate(stem, T, rtol):
    """Diagonal and full true mass matrices. zhu_yang_2022 (the paper's infeasible constraint set)
    diverges: the robots fly off (|q| ~ 1e5 at 20 s) and leave the band's domain at ~4.9 s (status 16,
    beta undefined: NaN where simulate says None); its growing trajectory amplifies the plants'
    rounding differences (1.3e-9 relative in tau_abs_max at 5 s), hence 1e-7 there."""
    s, _, src = _system(next(p for p in SPECS if p.stem == stem))
    r, _ = _compare_with_simulate(s, src, T, rtol)
    if stem == "zhu_yang_2022":
        assert int(r["status_or"][0]) & 16 and np.isnan(r["beta_norm_final"][0])


BLOWUP = """version: 1
name: blowup
parameters: {m1: 2.0, m2: 1.0}
formation:
  dim: 2
  robots:
    - {name: r1, mass: m1, damping: 0.5, position: [0, 0], velocity: [1, 0]}
    - {name: r2, mass: m2, damping: 0.5, position: [2, 0.5]}
uncertainty:
  UNC
constraints:
  - {name: go, arrival: {robot: r1, target: [3, 1], radius: 0.5, gain: 1}}
controller: {kappa: 5, lambda: 0.05, k1: 1, k2: 0.5, alpha0: 1}
simulation: {t_final: 0.5, dt: 0.01}
"""


@pytest.mark.parametrize("case,unc,kind", [
    ("singular", "dM: {diag: [0, 0, -m2, -m2]}", "plant_singular"),
    ("overflow", "df: [0, 0, exp(2000*t), 0]", "nonfinite_state"),
])
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # simulate's own cond(A A^T) of a blown-up state
def test_blowup_is_a_result_like_simulate(case, unc, kind, tmp_path):
    """A plant that blows up stops at the same sample with the same reason as ukgen simulate."""
    s, _, src = _from_text(BLOWUP.replace("UNC", unc), f"blowup_{case}", tmp_path)
    r, res = _compare_with_simulate(s, src, 0.5)
    assert not r["completed"][0] and r["stop_kind"][0] == kind
    assert any(e["kind"] == kind for e in res.events)
    assert r["stop_t"][0] == pytest.approx(res.t[-1] + res.dt)


def test_rows_do_not_depend_on_the_chunk():
    """Seven perturbed plants in one call, in calls of 1, 2 and 4, and again: identical rows."""
    _, _, src = _system(next(p for p in SPECS if p.stem == "formation_well_posed"))
    rng = np.random.default_rng(1)
    B = 7
    q0 = np.array(src.q0) + 0.05 * rng.standard_normal((B, src.nq))
    values = {"c_d": 1.1 * rng.uniform(0.8, 1.2, B)}
    k = ChunkKernel(src)
    whole = k.run(values, q0=q0, t_final=1.0)
    parts = [k.run({"c_d": values["c_d"][a:b]}, q0=q0[a:b], t_final=1.0) for a, b in ((0, 1), (1, 3), (3, 7))]
    again = pickle.loads(pickle.dumps(k)).run(values, q0=q0, t_final=1.0)
    for key in ("beta_norm_final", "beta_norm_max_after_transient", "tau_abs_max", "y_final", "envelope"):
        joined = np.concatenate([p[key] for p in parts])
        assert np.array_equal(whole[key], joined, equal_nan=True), key
        assert np.array_equal(whole[key], again[key], equal_nan=True), key
    assert len(set(np.round(whole["beta_norm_final"], 12))) == B  # the plants really differ


def test_bad_arguments_are_errors():
    _, _, src = _system(next(p for p in SPECS if p.stem == "formation_well_posed"))
    k = ChunkKernel(src)
    with pytest.raises(UkgenError, match="unknown plant field"):
        k.run({"nope": 1.0})
    with pytest.raises(UkgenError, match="inconsistent batch"):
        k.run({"c_d": np.ones(3)}, q0=np.zeros((2, 4)))
    with pytest.raises(UkgenError, match="positive"):
        k.run(t_final=0.0)


# ---------------------------------------------------------------------------------- compilers, style
def _cppcheck(folder, files) -> None:
    assert have("cppcheck"), "cppcheck is needed (apt-get install cppcheck)"
    cmd = ["cppcheck", "--enable=warning,style,performance,portability", "--error-exitcode=1", "--std=c99",
           "--quiet", *files]
    res = subprocess.run(cmd, cwd=folder, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and not res.stderr.strip(), res.stderr + res.stdout


@pytest.mark.parametrize("spec", PLANT_SPECS, ids=PLANT_IDS)
def test_plant_and_chunk_compile_cleanly(spec, tmp_path):
    """gcc and clang with -Werror -Wextra -Wpedantic -Wshadow on NAME_plant.c and on the chunk translation
    unit (which includes the controller's C); cppcheck on NAME_plant.c/.h."""
    _, _, src = _system(spec)
    for fname, text in src.files:
        (tmp_path / fname).write_text(text, encoding="utf-8")
    name = src.name
    errors = []
    for cc in ("gcc", "clang"):
        assert have(cc), f"{cc} is needed (apt-get install {cc})"
        for c in (f"{name}_plant.c", f"{name}_chunk.c"):
            res = subprocess.run([cc, *WARN, c], cwd=tmp_path, capture_output=True, text=True)
            if res.returncode or res.stderr:
                errors.append(f"{cc} {c}: {res.stderr}")
    assert not errors, "\n".join(errors)
    _cppcheck(tmp_path, [f"{name}_plant.c", f"{name}_plant.h"])


@pytest.mark.parametrize("stem", ["formation_random", "two_link_arm_circle"])
def test_chunk_cppcheck_clean(stem, tmp_path):
    """cppcheck on the chunk translation unit with the controller and plant it includes (diagonal and
    full true mass; ~20 s each, so two specs rather than all)."""
    _, _, src = _system(next(p for p in SPECS if p.stem == stem))
    for fname, text in src.files:
        (tmp_path / fname).write_text(text, encoding="utf-8")
    _cppcheck(tmp_path, [f"{src.name}_chunk.c"])


def test_sources_deterministic_and_escaped(tmp_path):
    """Two generations are byte-identical; a hostile file name only reaches comments, escaped."""
    text = next(p for p in SPECS if p.stem == "formation_well_posed").read_text(encoding="utf-8")
    odd = tmp_path / "we*ird ?? name"
    odd.mkdir()
    path = odd / "x*/ .yaml".replace("/", "_")
    path.write_text(text, encoding="utf-8")
    a = chunk_sources(path)
    b = chunk_sources(path)
    assert a.files == b.files and a.key == b.key
    for fname, code in a.files:
        if fname.endswith(("_plant.c", "_plant.h", "_chunk.c")):
            assert "x*_" not in code and "x%2A_ .yaml" in code
            assert "??" not in code


def test_chunk_c_matches_numpy_sweep_path():
    """run_chunk_c against the sweep's batched NumPy path (ukgen.analysis.sweep.chunk.run_chunk_numpy, its
    own plant and the generated NumPy controller) on the same sampled plants of formation_random."""
    from ukgen.analysis.sweep.c_kernel import run_chunk_c, transient_index
    from ukgen.analysis.sweep.chunk import context_for, run_chunk_numpy
    from ukgen.analysis.sweep.sampling import initial_states, sample

    spec = next(p for p in SPECS if p.stem == "formation_random")
    ctx = context_for(spec.read_text(encoding="utf-8"), str(spec))
    index = np.arange(6, dtype=np.int64)
    values, dq, dqd = sample(ctx.spec, 4, index)
    y0 = initial_states(ctx.spec, ctx.alpha0, dq, dqd)
    dt = ctx.spec.simulation.dt
    steps, every = 1500, 50
    k_tr = transient_index(steps, dt, 0.25 * steps * dt)
    a = run_chunk_numpy(ctx, index, values, y0, steps, dt, every, k_tr)
    b = run_chunk_c(ctx, index, values, y0, steps, dt, every, k_tr)
    for key in ("index", "completed", "k_end", "stop", "status_or"):
        assert np.array_equal(getattr(a, key), b[key]), key
    for key in ("beta_norm_final", "beta_norm_max_after", "tau_abs_max", "y_final", "band_d_min", "band_d_max",
                "envelope"):
        x, y = np.asarray(getattr(a, key)), np.asarray(b[key])
        assert x.shape == y.shape and np.array_equal(np.isnan(x), np.isnan(y)), key
        ok = ~np.isnan(x)
        assert np.all(np.abs(x[ok] - y[ok]) <= 1e-9 * np.abs(x[ok]) + 1e-14), key
    assert len(set(np.round(values[:, 0], 12))) == len(index)  # the random values differ per plant


FUNCS = """version: 1
name: funcs
parameters: {m: 2.0, a: 0.3}
system:
  coordinates: [q1, q2]
  M: {diag: [m, m]}
  C: {diag: [0.1, 0.1]}
  G: [0, sin(q2)]
uncertainty:
  random:
    r: {uniform: [0.5, 1.5]}
  dM: [[0, 0.5*m*r], [2.5*m, 0.2*cos(q1)]]
  dG:
    - a*atan2(q2, 1 + q1**2) + sqrt(1 + q1**2)
    - min(q1, q2) - max(q1, 2*q2)
  df:
    - r*abs(q1_dot)*sign(q2_dot) + exp(-t)*tanh(q2)
    - log(2 + q2**2)*q1_dot**3 + r**(1/3)
constraints:
  - {name: s1, servo: {h: q1 - a*sin(t), gain: 2}}
controller: {kappa: 5, lambda: 0.05, k1: 1, k2: 0.5, alpha0: 1}
simulation:
  initial: {q: [0.1, 0.2], qd: [0, 0]}
"""


def test_plant_functions_and_pivoting(tmp_path):
    """abs, sign, min, max, atan2, sqrt, exp, tanh, log, a cube root and a true mass matrix that is not
    symmetric and needs a row swap (|M_10| > |M_00|): C against Plant and against the exact evaluation,
    at nominal and at random values of r."""
    _, d, src = _from_text(FUNCS, "funcs", tmp_path)
    assert src.random == ("r",)
    cp = CPlant(src)
    rng = np.random.default_rng(9)
    for t, q, qd in valid_states(d, 8, seed=3):
        tau = rng.normal(0, 5, 2)
        a_c, st = cp.accel(t, q, qd, tau)
        assert st == 0 and _rel(a_c, Plant(d).accel(t, q, qd, tau)) <= 1e-12
        r = rng.uniform(0.5, 1.5)
        a_c, st = cp.accel(t, q, qd, tau, {"r": r})
        assert st == 0
        assert _rel(a_c, _exact_accel(d, {"m": 2.0, "a": 0.3, "r": r}, t, q, qd, tau)) <= 1e-12
    for fname, text in src.files:
        (tmp_path / fname).write_text(text, encoding="utf-8")
    for cc in ("gcc", "clang"):
        res = subprocess.run([cc, *WARN, "funcs_plant.c"], cwd=tmp_path, capture_output=True, text=True)
        assert res.returncode == 0 and not res.stderr, res.stderr
    _cppcheck(tmp_path, ["funcs_plant.c", "funcs_plant.h"])
