"""`ukgen scaffold formation`: every scaffold loads, builds, and its SymPy derivation agrees with CasADi."""
from __future__ import annotations

import itertools
import math
import re
import shutil
import subprocess

import numpy as np
import pytest

from ukgen.symbolic.casadi_check import check_against_casadi
from ukgen.cli.main import main
from ukgen.synthesis.controller import synthesize
from ukgen.symbolic.derivation import derive
from ukgen.codegen.c import emit_c
from ukgen.codegen.numpy_emitter import emit_numpy
from ukgen.core.errors import UkgenError
from ukgen.symbolic.model import build_model
from ukgen.codegen.runtime import load_numpy_module
from ukgen.spec.scaffold import formation_layout, scaffold_formation
from ukgen.spec.loader import parse_spec

CASES = list(itertools.product((2, 3, 5), ("chain", "ring", "grid"), (2, 3)))


def _expected_edges(n: int, topology: str) -> int:
    if topology == "chain" or (topology == "ring" and n == 2):
        return n - 1
    if topology == "ring":
        return n
    cols = math.ceil(math.sqrt(n))
    rows = [min(cols, n - r * cols) for r in range(math.ceil(n / cols))]
    return sum(r - 1 for r in rows) + sum(min(rows[i], rows[i + 1]) for i in range(len(rows) - 1))


@pytest.mark.parametrize("n_robots,topology,dim", CASES, ids=[f"{t}-{n}-{d}d" for n, t, d in CASES])
def test_scaffold_is_valid_and_builds(n_robots, topology, dim, tmp_path):
    text = scaffold_formation(n_robots, topology, dim, name=f"sc_{topology}_{n_robots}_{dim}")
    spec = parse_spec(text, f"{topology}.yaml")
    model = build_model(spec)  # checks k <= n and that the initial state is inside every band
    n = dim * n_robots
    assert model.n == n and model.k <= n
    bands = [c for c in spec.constraints if c.kind == "band"]
    servos = [c for c in spec.constraints if c.kind == "servo"]
    assert len(bands) == _expected_edges(n_robots, topology)
    assert len(bands) + len(servos) == model.k == n  # k = n: the rows fix every robot's motion
    # targets keep neighbour distances inside the bands: the formation translated
    p = spec.parameters
    T = _targets(spec)
    q0 = np.array(spec.simulation.q0).reshape(n_robots, dim)
    for c in bands:
        i, j = (int(x) for x in c.name.split("_")[1:])
        lo, hi = p["d_min"], p["d_max"]
        assert lo < np.linalg.norm(q0[i - 1] - q0[j - 1]) < hi
        assert abs(np.linalg.norm(T[i - 1] - T[j - 1]) - np.linalg.norm(q0[i - 1] - q0[j - 1])) < 1e-5

    d = derive(model)
    rep = check_against_casadi(d, count=12, seed=3)
    assert rep.states == 12
    assert rep.worst <= 1e-10, rep

    plan = synthesize(d)
    files = {**emit_c(plan), **emit_numpy(plan)}
    name = spec.name
    for fname, body in files.items():
        (tmp_path / fname).write_text(body, encoding="utf-8")
    mod = load_numpy_module(tmp_path / f"{name}_numpy.py")
    # A (from the generated module) is square with full rank at the initial state
    A0, _, _, _ = mod.constraints(0.0, np.array(spec.simulation.q0), np.array(spec.simulation.qd0))
    assert A0.shape == (n, n) and np.linalg.matrix_rank(A0) == model.k
    tau, beta, ahd, status = mod.control(0.0, np.array(spec.simulation.q0), np.array(spec.simulation.qd0),
                                         mod.default_alpha())
    assert int(status) & ~3 == 0 and np.all(np.isfinite(tau))
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc:
        res = subprocess.run([cc, "-std=c99", "-O0", "-Wall", "-c", str(tmp_path / f"{name}.c"), "-o",
                              str(tmp_path / f"{name}.o")], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr


def test_layout_edges_and_errors():
    pos, edges = formation_layout(6, "grid", 2)
    assert len(pos) == 6 and edges == [(0, 1), (0, 3), (1, 2), (1, 4), (2, 5), (3, 4), (4, 5)]
    assert formation_layout(4, "ring", 3)[1] == [(0, 1), (1, 2), (2, 3), (0, 3)]
    assert all(len(p) == 3 for p in formation_layout(4, "chain", 3)[0])
    for bad in ((1, "chain", 2), (3, "star", 2), (3, "chain", 4), (3, "chain", 2, "not a name")):
        with pytest.raises(UkgenError):
            scaffold_formation(*bad)


def test_grid_servos_are_one_per_row_and_column():
    """3 x 3 lattice: x servo on each row's middle robot, y servo on each column's middle robot."""
    spec = parse_spec(scaffold_formation(9, "grid", 2), "g.yaml")
    kinds = [c.kind for c in spec.constraints]
    assert kinds.count("band") == 12 and kinds.count("servo") == 6 and len(kinds) == 18
    assert sorted(c.name for c in spec.constraints if c.kind == "servo") == sorted(
        ["pin_x_r2", "pin_x_r5", "pin_x_r8", "pin_y_r4", "pin_y_r5", "pin_y_r6"])


def test_chain_and_ring_pins():
    """Pins (x and y) on r1, r3, ...; a half pin on a chain's last robot when N is even and on a ring's
    last robot when N is odd (never a band between two pinned robots)."""
    def servos(n, topo):
        spec = parse_spec(scaffold_formation(n, topo, 2), "s.yaml")
        return [c.name for c in spec.constraints if c.kind == "servo"]
    assert servos(5, "chain") == ["pin_x_r1", "pin_y_r1", "pin_x_r3", "pin_y_r3", "pin_x_r5", "pin_y_r5"]
    assert servos(4, "chain") == ["pin_x_r1", "pin_y_r1", "pin_x_r3", "pin_y_r3", "pin_n_r4"]
    assert servos(6, "ring") == ["pin_x_r1", "pin_y_r1", "pin_x_r3", "pin_y_r3", "pin_x_r5", "pin_y_r5"]
    assert servos(5, "ring") == ["pin_x_r1", "pin_y_r1", "pin_x_r3", "pin_y_r3", "pin_n_r5"]
    assert servos(3, "ring") == ["pin_x_r1", "pin_y_r1", "pin_n_r3"]


def test_cli_writes_file_and_stdout(tmp_path, capsys):
    out = tmp_path / "f.yaml"
    assert main(["scaffold", "formation", "--robots", "3", "--topology", "ring", "--dim", "3", "-o", str(out),
                 "--name", "three"]) == 0
    spec = parse_spec(out.read_text(encoding="utf-8"), str(out))
    assert spec.name == "three" and spec.dim == 3 and len(spec.robots) == 3
    capsys.readouterr()
    assert main(["scaffold", "formation", "--robots", "2"]) == 0
    text = capsys.readouterr().out
    assert parse_spec(text).name == "formation_chain_2_2d"
    with pytest.raises(SystemExit):
        main(["scaffold", "formation", "--robots", "3", "--topology", "star"])
    assert main(["scaffold", "formation", "--robots", "1"]) == 2


def test_scaffold_is_deterministic():
    assert scaffold_formation(5, "grid", 3) == scaffold_formation(5, "grid", 3)


def test_scaffold_refuses_what_the_loader_refuses(tmp_path, capsys):
    """--robots beyond the loader's robot limit and a --name the loader refuses: exit 2, nothing written
    (a scaffold that would not load is never produced)."""
    from ukgen.core.limits import MAX_ROBOTS

    out = tmp_path / "s.yaml"
    assert main(["scaffold", "formation", "--robots", str(MAX_ROBOTS + 1), "-o", str(out)]) == 2
    assert f"at most {MAX_ROBOTS} robots" in capsys.readouterr().err and not out.exists()
    for name in ("int", "_"):
        assert main(["scaffold", "formation", "--robots", "2", "--name", name, "-o", str(out)]) == 2
        assert f"--name {name!r}" in capsys.readouterr().err and not out.exists()


# -- what a scaffold guarantees (docstring of ukgen.spec.scaffold), computed here from the spec --------
# A is built with NumPy from the spec (band rows F'(d) dd/dq; servo rows read from the spec's text);
# test_numpy_rows_equal_the_derived_A checks that formula against SymPy's derived A at small N.

_SERVO = re.compile(r"- name: (pin_\w+)\n    servo: \{h: (.*), gain: g_pin\}")
_TERM = re.compile(r"(?:(-?[0-9.]+(?:e-?[0-9]+)?)\*)?\(([xyz])([0-9]+) - (?:([xyz])t([0-9]+)|zt)\)")


def _servo_rows(text: str, dim: int, n_robots: int) -> dict[str, np.ndarray]:
    """Each servo's A row from the spec text: h = sum of w*(axis_i - its target) terms, row = the w's."""
    out = {}
    for name, h in _SERVO.findall(text):
        row = np.zeros(dim * n_robots)
        terms = [t for t in re.split(r" \+ | - (?=[0-9(])", h)]
        signs = [1.0] + [(-1.0 if m == " - " else 1.0) for m in re.findall(r" \+ | - (?=[0-9(])", h)]
        for sign, term in zip(signs, terms):
            m = _TERM.fullmatch(term)
            assert m, (name, term)
            w, ax, i = float(m.group(1) or 1.0), m.group(2), int(m.group(3))
            assert m.group(4) is None or (m.group(4), int(m.group(5))) == (ax, i)  # its own target
            row[(i - 1) * dim + "xyz".index(ax)] += sign * w
        out[name] = row
    return out


def _rows(spec, q: np.ndarray) -> np.ndarray:
    """A(q) of a scaffold, from the spec's band pairs and servo texts."""
    dim, n_robots = spec.dim, len(spec.robots)
    p = spec.parameters
    P = q.reshape(n_robots, dim)
    lo2, hi2 = p["d_min"] ** 2, p["d_max"] ** 2
    servos = _servo_rows(spec.text, dim, n_robots)
    out = []
    for c in spec.constraints:
        row = np.zeros(dim * n_robots)
        if c.kind == "band":
            i, j = (int(x) - 1 for x in c.name.split("_")[1:])
            d = float(np.sum((P[i] - P[j]) ** 2))
            dF = (hi2 + lo2 - 2 * d) / ((hi2 - d) * (d - lo2))
            row[i * dim:(i + 1) * dim] = dF * 2 * (P[i] - P[j])
            row[j * dim:(j + 1) * dim] = -dF * 2 * (P[i] - P[j])
        else:
            assert c.kind == "servo"
            row = servos[c.name]
        out.append(row)
    return np.array(out)


def _sigma_min(A: np.ndarray) -> float:
    An = A / np.linalg.norm(A, axis=1, keepdims=True)
    return float(np.linalg.svd(An, compute_uv=False)[-1])


def _targets(spec) -> np.ndarray:
    p, dim = spec.parameters, spec.dim
    return np.array([[p[f"{ax}t{i + 1}" if ax != "z" else "zt"] for ax in "xyz"[:dim]]
                     for i in range(len(spec.robots))])


def _translated(spec, s: float) -> np.ndarray:
    """q0 moved by s times the way to the targets (s = 1: at the targets)."""
    q0 = np.array(spec.simulation.q0).reshape(len(spec.robots), spec.dim)
    return (q0 + s * (_targets(spec) - q0)).ravel()


def _bands_feasible(spec, q: np.ndarray) -> None:
    """Every band distance inside (d_min, d_max) with margin and away from the band's centre, where
    its row vanishes; the band's target is its barrier at this distance."""
    dim, n_robots = spec.dim, len(spec.robots)
    P = q.reshape(n_robots, dim)
    lo, hi = spec.parameters["d_min"], spec.parameters["d_max"]
    for c in spec.constraints:
        if c.kind == "band":
            i, j = (int(x) - 1 for x in c.name.split("_")[1:])
            r = float(np.linalg.norm(P[i] - P[j]))
            assert lo + 0.2 < r < hi - 1.0 and abs(r * r - (lo * lo + hi * hi) / 2) > 1.5, (c.name, r)
            target = float(re.search(rf"name: {c.name}\n    band: .*target: ([-0-9.e]+)\}}", spec.text).group(1))
            assert abs(math.log((hi * hi - r * r) * (r * r - lo * lo)) - target) < 1e-5


GUARANTEE = [(n, t, d) for t in ("chain", "ring") for n in (3, 4, 5, 8, 17, 64) for d in (2, 3)] + \
    [(n, "grid", d) for n in (4, 7, 16, 30, 64) for d in (2, 3)]


@pytest.mark.parametrize("n_robots,topology,dim", GUARANTEE, ids=[f"{t}-{n}-{d}d" for n, t, d in GUARANTEE])
def test_scaffold_is_well_posed(n_robots, topology, dim):
    """A is square (k = n) and sigma_min of the row-normalised A is >= 0.3 for chains and rings at
    every N, >= 0.8 N^-0.5 for grids, at q0, on the way to the targets and at the targets (the
    nominal motion is a translation). Bands feasible there. The old scaffold failed this: grid
    rank-deficient at N = 16, ring 9e-9 at N = 64, and the ring-16 closed loop folded."""
    spec = parse_spec(scaffold_formation(n_robots, topology, dim), "s.yaml")
    q0 = np.array(spec.simulation.q0)
    A0 = _rows(spec, q0)
    assert A0.shape == (dim * n_robots, dim * n_robots)
    floor = 0.3 if topology != "grid" else 0.8 * n_robots ** -0.5
    qd0 = np.array(spec.simulation.qd0).reshape(n_robots, dim)
    assert np.all(qd0 == qd0[0])  # one common velocity: the bands start with d' = 0
    for s in (0.0, 0.4, 1.0):
        q = _translated(spec, s)
        _bands_feasible(spec, q)
        sig = _sigma_min(_rows(spec, q))
        assert sig >= floor, (s, sig)
        np.testing.assert_allclose(_rows(spec, q), A0, atol=1e-5)  # A(q(t)) = A(q0) on the translation


@pytest.mark.parametrize("n_robots,topology", [(5, "chain"), (4, "chain"), (5, "ring"), (6, "ring"), (7, "grid")])
def test_numpy_rows_equal_the_derived_A(n_robots, topology):
    """The NumPy rows used above are SymPy's derived A (at q0 and at a state off the translation)."""

    spec = parse_spec(scaffold_formation(n_robots, topology, 2), "s.yaml")
    d = derive(build_model(spec))
    rng = np.random.default_rng(n_robots)
    for q in [np.array(spec.simulation.q0), _translated(spec, 0.5) + rng.uniform(-0.1, 0.1, 2 * n_robots)]:
        subs = {**dict(zip(d.q, q)), **{d.params[k]: v for k, v in spec.parameters.items() if k in d.params},
                d.t: 0.0}
        A = np.array(d.A.subs(subs).evalf(), dtype=float)
        np.testing.assert_allclose(A, _rows(spec, q), rtol=1e-12, atol=1e-12)


def test_guarantee_is_written_into_the_spec():
    text = scaffold_formation(8, "ring", 2)
    head = [line for line in text.splitlines() if line.startswith("# Guarantee")]
    assert head and "k = n" in head[0]
    assert "one x servo per row" in scaffold_formation(9, "grid", 2)
