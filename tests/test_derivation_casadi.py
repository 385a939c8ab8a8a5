"""SymPy vs CasADi: the two independent lowerings of every spec agree, and the
``ukgen derive`` output formats are faithful to the derivation."""
from __future__ import annotations

import io
import json
import subprocess
import sys
from contextlib import redirect_stdout
from pathlib import Path

import pytest
import sympy as sp
from sympy.parsing.sympy_parser import parse_expr

import ukgen
from ukgen.symbolic.casadi_check import check_against_casadi
from ukgen.cli.main import main as cli_main

ROOT = Path(__file__).resolve().parents[1]
SPEC_FILES = sorted((ROOT / "specs").glob("*.yaml"))
STATES = 500
TOL = 1e-10

INLINE = {
    # planar 2-link arm, configuration-dependent M(q), Coriolis C(q, q'), gravity; the end effector follows
    # a circle: servo rows with explicit time dependence
    "arm_circle": """\
version: 1
name: arm_circle
parameters: {m1: 1.2, m2: 0.8, a1: 1.0, a2: 0.7, g: 9.81, cx: 0.9, cy: 0.4, rad: 0.3, w: 1.5}
system:
  coordinates: [th1, th2]
  M:
    - [(m1 + m2)*a1**2 + m2*a2**2 + 2*m2*a1*a2*cos(th2), m2*a2**2 + m2*a1*a2*cos(th2)]
    - [m2*a2**2 + m2*a1*a2*cos(th2), m2*a2**2]
  C:
    - [-m2*a1*a2*sin(th2)*th2_dot, -m2*a1*a2*sin(th2)*(th1_dot + th2_dot)]
    - [m2*a1*a2*sin(th2)*th1_dot, 0]
  G: [(m1 + m2)*g*a1*cos(th1) + m2*g*a2*cos(th1 + th2), m2*g*a2*cos(th1 + th2)]
uncertainty:
  dM: {diag: [0.1*m1, 0.05*m2]}
  df: [0.1*sin(3*t), 0.1*cos(2*t)]
constraints:
  - name: ee_x
    servo: {h: a1*cos(th1) + a2*cos(th1 + th2) - (cx + rad*cos(w*t)), gain: 2}
  - name: ee_y
    servo: {h: a1*sin(th1) + a2*sin(th1 + th2) - (cy + rad*sin(w*t)), gain: 2}
controller: {kappa: 10, lambda: 0.05, k1: 1, k2: 0.3, alpha0: 2, phi_hat: [1]}
simulation:
  t_final: 5
  dt: 0.001
  initial: {q: [0.3, 0.8], qd: [0, 0]}
""",
    # raw velocity rows, one with explicit time and configuration dependence, one given as a mapping
    "raw_velocity": """\
version: 1
name: raw_velocity
parameters: {m: 2, k: 0.7, om: 1.3}
system:
  coordinates: [p, q1, q2]
  M: {diag: [m, m*(1 + q1**2), m]}
  f: [k*p_dot, 0, k*sin(q2)]
constraints:
  - name: rolling
    velocity: {A: [cos(om*t)*q1, sin(t) + q2**2, exp(-p**2)], c: sin(2*t)*q1 + k*cos(p)}
  - name: partial
    velocity:
      A: {q2: 1 + t*q1, p: "atan2(q1, 1 + q2**2)"}
      c: t**2 - q1
controller: {kappa: 5, lambda: 0.1, k1: 1, k2: 0.3, alpha0: [1, 2], phi_hat: [1, p_dot**2 + q1_dot**2]}
simulation:
  initial: {q: [0.1, 0.5, -0.2], qd: [0, 0.1, 0]}
""",
    # a 3-D formation: spacing band between robots 1 and 2, moving arrival target for robot 3
    "formation_3d": """\
version: 1
name: formation_3d
parameters: {m: 3, c_d: 0.4, lo: 0.5, hi: 5, cx: 1, cy: 2, cz: 0.5, s: 0.3, l: 0.8}
formation:
  dim: 3
  robots:
    - {name: a, mass: m, damping: c_d, position: [0, 0, 0]}
    - {name: b, mass: 1.5*m, position: [1, 1, 1], velocity: [0.1, 0, -0.2]}
    - {name: c, mass: m, damping: 2*c_d, position: [2, -1, 0.5]}
constraints:
  - name: spacing
    band: {d: (x1 - x2)**2 + (y1 - y2)**2 + (z1 - z2)**2, lower: lo, upper: hi}
  - name: arrive_c
    arrival: {robot: c, target: [cx + cos(t), cy, cz + 0.2*sin(2*t)], radius: s, gain: l}
  - name: height
    servo: {h: z1 + z2 + z3 - 1.5 - 0.1*t, gain: 1}
controller: {kappa: 20, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 3}
""",
    # a band with gain and target (beta = e' + g (e - e*)) whose d depends on time, plus a servo
    "band_gain_target": """\
version: 1
name: band_gain_target
parameters: {m: 1, r: 1, R: 4, g_b: 1.5, Dstar: 2.5}
formation:
  robots:
    - {name: a, mass: m, position: [0, 0]}
    - {name: b, mass: m, position: [2, 0.5]}
constraints:
  - name: spacing
    band:
      d: (x1 - x2)**2 + (y1 - y2 - 0.2*sin(t))**2
      lower: r
      upper: R
      gain: g_b
      target: log((R**2 - Dstar**2)*(Dstar**2 - r**2))
  - name: line
    servo: {h: y1 + y2 - 0.5*x1, gain: 0.5}
controller: {kappa: 20, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 3}
""",
}


@pytest.fixture(scope="module")
def inline_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("inline_specs")
    out = {}
    for name, text in INLINE.items():
        path = folder / f"{name}.yaml"
        path.write_text(text)
        out[name] = path
    return out


ALL = [("file", p.stem) for p in SPEC_FILES] + [("inline", n) for n in INLINE]


def _path(kind: str, name: str, inline_files) -> Path:
    return ROOT / "specs" / f"{name}.yaml" if kind == "file" else inline_files[name]


@pytest.fixture(scope="module")
def derivations():
    return {}


def _derive(kind, name, inline_files, cache):
    key = (kind, name)
    if key not in cache:
        cache[key] = ukgen.derive_file(str(_path(kind, name, inline_files)))
    return cache[key]


def test_specs_found():
    assert any(p.name == "zhu_yang_2022.yaml" for p in SPEC_FILES)


@pytest.mark.parametrize("kind,name", ALL, ids=[f"{k}:{n}" for k, n in ALL])
def test_sympy_matches_casadi(kind, name, inline_files, derivations):
    d = _derive(kind, name, inline_files, derivations)
    rep = check_against_casadi(d, count=STATES, seed=11)
    assert rep.states >= STATES, f"only {rep.states} valid states"
    assert rep.max_rel_A <= TOL and rep.max_rel_b <= TOL and rep.max_rel_c <= TOL, rep


def test_inline_specs_exercise_what_they_should(inline_files, derivations):
    arm = _derive("inline", "arm_circle", inline_files, derivations)
    th2 = sp.Symbol("th2")
    assert arm.M[0, 0].has(th2) and arm.M[0, 1] == arm.M[1, 0]          # configuration-dependent M
    assert all(arm.c[i].has(arm.t) for i in range(2))                      # time in the servo rows
    raw = _derive("inline", "raw_velocity", inline_files, derivations)
    assert raw.A[0, 0].has(raw.t) and raw.b[0].has(raw.t)
    assert raw.A[1, 1] == 0 and raw.A[1, 2] != 0                            # mapping form, q1 omitted
    f3 = _derive("inline", "formation_3d", inline_files, derivations)
    assert [str(s) for s in f3.q] == ["x1", "y1", "z1", "x2", "y2", "z2", "x3", "y3", "z3"]
    assert f3.A.shape == (3, 9) and f3.c[1].has(f3.t)
    band = _derive("inline", "band_gain_target", inline_files, derivations)
    assert band.c[0] != 0 and band.c[0].has(band.t) and band.domains


def test_raw_velocity_row_b_by_hand(inline_files, derivations):
    """b = -(dA/dt) q' + dc/dt for the raw row, computed here with plain sympy.diff."""
    d = _derive("inline", "raw_velocity", inline_files, derivations)
    p, q1, q2, t = sp.symbols("p q1 q2 t")
    v = sp.Matrix(sp.symbols("p_dot q1_dot q2_dot"))
    k, om = sp.symbols("k om")
    A = sp.Matrix([[sp.cos(om * t) * q1, sp.sin(t) + q2**2, sp.exp(-p**2)]])
    c = sp.sin(2 * t) * q1 + k * sp.cos(p)

    def ddt(e):
        return sp.diff(e, t) + sum(sp.diff(e, x) * vx for x, vx in zip((p, q1, q2), v))

    b = -(A.applyfunc(ddt) * v)[0] + ddt(c)
    assert sp.simplify(d.A.row(0) - A) == sp.zeros(1, 3)
    assert sp.simplify(d.c[0] - c) == 0 and sp.simplify(d.b[0] - b) == 0


# ---------------------------------------------------------------------------
# output formats
# ---------------------------------------------------------------------------
def _run_cli(args: list[str]) -> tuple[int, str]:
    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = cli_main(args)
    return rc, buf.getvalue()


def _same(a: sp.Expr, b: sp.Expr) -> bool:
    diff = sp.sympify(a) - sp.sympify(b)
    return diff == 0 or sp.cancel(diff) == 0 or sp.simplify(diff) == 0


def check_json(text: str, d) -> None:
    data = json.loads(text)
    m = d.model
    assert set(data) == {"name", "coordinates", "velocities", "time", "parameters", "constraints", "A", "b", "c"}
    assert data["name"] == m.name and data["coordinates"] == list(m.coordinates)
    assert data["velocities"] == [c + "_dot" for c in m.coordinates] and data["time"] == "t"
    assert data["parameters"] == {k: float(v) for k, v in m.spec.parameters.items()}
    assert data["constraints"] == [c.name for c in m.spec.constraints]
    names = {n: sp.Symbol(n) for n in [*data["coordinates"], *data["velocities"], data["time"], *data["parameters"]]}
    k, n = len(data["constraints"]), len(data["coordinates"])
    assert len(data["A"]) == k and all(len(r) == n for r in data["A"]) and len(data["b"]) == len(data["c"]) == k
    for i in range(k):
        for j in range(n):
            assert _same(parse_expr(data["A"][i][j], local_dict=names), d.A[i, j]), (i, j)
        assert _same(parse_expr(data["b"][i], local_dict=names), d.b[i]), i
        assert _same(parse_expr(data["c"][i], local_dict=names), d.c[i]), i


@pytest.mark.parametrize("kind,name", ALL, ids=[f"{k}:{n}" for k, n in ALL])
def test_json_output_parses_back(kind, name, inline_files, derivations):
    d = _derive(kind, name, inline_files, derivations)
    rc, out = _run_cli(["derive", str(_path(kind, name, inline_files)), "--format", "json"])
    assert rc == 0
    check_json(out, d)


@pytest.mark.parametrize("fmt", ["text", "latex"])
def test_text_and_latex_formats(fmt, derivations, inline_files):
    d = _derive("file", "zhu_yang_2022", inline_files, derivations)
    rc, out = _run_cli(["derive", str(ROOT / "specs" / "zhu_yang_2022.yaml"), "--format", fmt])
    assert rc == 0 and out.strip()
    for c in d.model.constraints:
        assert c.name.replace("_", r"\_") in out or c.name in out
    if fmt == "latex":
        assert out.count(r"\begin{align}") == 1 and out.count(r"\end{align}") == 1
        assert out.count("A_{") == d.model.k
    else:
        assert "x1" in out and "b[2]" in out


def test_cli_subprocess_json_and_check(inline_files):
    """The real entry point: ``python -m ukgen derive --check`` exits 0, json goes to stdout."""
    spec = ROOT / "specs" / "zhu_yang_2022.yaml"
    arm = inline_files["arm_circle"]
    procs = [subprocess.Popen([sys.executable, "-m", "ukgen", "derive", str(s), "--check", "--format", "json",
                               "--states", "300"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for s in (spec, arm)]
    for s, proc in zip((spec, arm), procs):
        out, err = proc.communicate(timeout=180)
        assert proc.returncode == 0, err
        assert "check:" in err and ": ok" in err and "Traceback" not in err
        check_json(out, ukgen.derive_file(str(s)))
