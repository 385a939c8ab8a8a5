"""`ukgen scaffold formation`: every scaffold loads, builds, and its SymPy derivation agrees with CasADi."""
from __future__ import annotations

import itertools
import math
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
    arrivals = [c for c in spec.constraints if c.kind == "arrival"]
    assert len(bands) == _expected_edges(n_robots, topology)
    cols = math.ceil(math.sqrt(n_robots))
    want = n_robots // 2 if topology != "grid" else cols + math.ceil(n_robots / cols) - 1
    assert len(arrivals) == want and model.k < n
    # targets keep neighbour distances inside the bands (with margin for the arrival radius)
    p = spec.parameters
    for c in bands:
        i, j = (int(x) for x in c.name.split("_")[1:])
        lo, hi = p["d_min"], p["d_max"]
        q0 = np.array(spec.simulation.q0).reshape(n_robots, dim)
        assert lo < np.linalg.norm(q0[i - 1] - q0[j - 1]) < hi
        ti = [p[f"{a}t{i}" if a != "z" else "zt"] for a in "xyz"[:dim]]
        tj = [p[f"{a}t{j}" if a != "z" else "zt"] for a in "xyz"[:dim]]
        if True:  # every robot has a target (arrival robots steer to theirs)
            dist = np.linalg.norm(np.array(ti) - np.array(tj))
            assert lo + 2 * p["s_arr"] < dist < hi - 2 * p["s_arr"]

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
    # A (from the generated module) has full row rank at the initial state
    A0, _, _, _ = mod.constraints(0.0, np.array(spec.simulation.q0), np.array(spec.simulation.qd0))
    assert np.linalg.matrix_rank(A0) == model.k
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


def test_grid_arrivals_are_row_0_and_column_0():
    spec = parse_spec(scaffold_formation(9, "grid", 2), "g.yaml")
    kinds = [c.kind for c in spec.constraints]
    assert kinds.count("band") == 12 and kinds.count("arrival") == 5 and len(kinds) == 17
    assert [c.name for c in spec.constraints if c.kind == "arrival"] == [f"arrive_r{i}" for i in (1, 2, 3, 4, 7)]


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
# A is built with NumPy from the loaded spec (band rows F'(d) dd/dq, arrival rows 2 (p - target));
# test_numpy_rows_equal_the_derived_A checks that formula against SymPy's derived A at small N.

def _rows(spec, q: np.ndarray) -> np.ndarray:
    """A(q) of a scaffold, from the spec's constraints, band pairs and arrival robots."""
    dim, n_robots = spec.dim, len(spec.robots)
    p = spec.parameters
    P = q.reshape(n_robots, dim)
    lo2, hi2 = p["d_min"] ** 2, p["d_max"] ** 2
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
            i = int(c.fields["robot"])
            t = np.array([p[f"{ax}t{i + 1}" if ax != "z" else "zt"] for ax in "xyz"[:dim]])
            row[i * dim:(i + 1) * dim] = 2 * (P[i] - t)
        out.append(row)
    return np.array(out)


def _sigma_min(A: np.ndarray) -> float:
    An = A / np.linalg.norm(A, axis=1, keepdims=True)
    return float(np.linalg.svd(An, compute_uv=False)[-1])


def _targets(spec) -> np.ndarray:
    p, dim = spec.parameters, spec.dim
    return np.array([[p[f"{ax}t{i + 1}" if ax != "z" else "zt"] for ax in "xyz"[:dim]]
                     for i in range(len(spec.robots))])


def _target_states(spec, count: int, seed: int):
    """States on the target set: the formation at its targets moved back by s_arr along the offset
    (where a translation arrives), then ``count`` states with every arrival robot at a random point of
    its arrival circle (sphere in 3-D) and the others at their targets."""
    dim, n_robots = spec.dim, len(spec.robots)
    T = _targets(spec)
    q0 = np.array(spec.simulation.q0).reshape(n_robots, dim)
    s = spec.parameters["s_arr"]
    off = T - q0
    yield (T - s * off / np.linalg.norm(off, axis=1, keepdims=True)).ravel()
    arr = [int(c.fields["robot"]) for c in spec.constraints if c.kind == "arrival"]
    rng = np.random.default_rng(seed)
    for _ in range(count):
        P = T.copy()
        w = rng.normal(size=(len(arr), dim))
        P[arr] += s * w / np.linalg.norm(w, axis=1, keepdims=True)
        yield P.ravel()


def _bands_feasible(spec, q: np.ndarray) -> None:
    """Every band distance inside (d_min, d_max) with margin and away from the band's centre, where
    its row vanishes."""
    dim, n_robots = spec.dim, len(spec.robots)
    P = q.reshape(n_robots, dim)
    lo, hi = spec.parameters["d_min"], spec.parameters["d_max"]
    for c in spec.constraints:
        if c.kind == "band":
            i, j = (int(x) - 1 for x in c.name.split("_")[1:])
            r = float(np.linalg.norm(P[i] - P[j]))
            assert lo + 0.2 < r < hi - 1.0 and abs(r * r - (lo * lo + hi * hi) / 2) > 1.5, (c.name, r)


GUARANTEE = [(n, t, d) for t in ("chain", "ring") for n in (3, 8, 17, 64) for d in (2, 3)] + \
    [(n, "grid", d) for n in (4, 16, 30, 64) for d in (2, 3)]


@pytest.mark.parametrize("n_robots,topology,dim", GUARANTEE, ids=[f"{t}-{n}-{d}d" for n, t, d in GUARANTEE])
def test_scaffold_is_well_posed(n_robots, topology, dim):
    """sigma_min of the row-normalised A at q0 and on the target set: chain and ring >= 0.2 at q0 and
    >= 0.1 at random points of the target set for every N (the scaffold's bound sqrt((1 - c)/6));
    grid >= 0.25 N^-0.7 at q0 and where a translation arrives. Bands feasible there. The old scaffold
    failed this: grid rank-deficient at N = 16, ring 9e-9 at N = 64."""
    spec = parse_spec(scaffold_formation(n_robots, topology, dim), "s.yaml")
    q0 = np.array(spec.simulation.q0)
    _bands_feasible(spec, q0)
    s0 = _sigma_min(_rows(spec, q0))
    floor = 0.2 if topology != "grid" else 0.25 * n_robots ** -0.7
    assert s0 >= floor, s0
    qd0 = np.array(spec.simulation.qd0).reshape(n_robots, dim)
    assert np.all(qd0 == qd0[0])  # one common velocity: the bands start with d' = 0
    for k, q in enumerate(_target_states(spec, 3 if topology != "grid" else 0, seed=n_robots)):
        _bands_feasible(spec, q)
        s = _sigma_min(_rows(spec, q))
        assert s >= (floor if k == 0 else 0.1), (k, s)


@pytest.mark.parametrize("n_robots,topology", [(5, "chain"), (6, "ring"), (6, "grid")])
def test_numpy_rows_equal_the_derived_A(n_robots, topology):
    """The NumPy rows used above are SymPy's derived A (at q0 and at a target-set state)."""

    spec = parse_spec(scaffold_formation(n_robots, topology, 2), "s.yaml")
    d = derive(build_model(spec))
    for q in [np.array(spec.simulation.q0), next(iter(_target_states(spec, 0, 1)))]:
        subs = {**dict(zip(d.q, q)), **{d.params[k]: v for k, v in spec.parameters.items() if k in d.params},
                d.t: 0.0}
        A = np.array(d.A.subs(subs).evalf(), dtype=float)
        np.testing.assert_allclose(A, _rows(spec, q), rtol=1e-12, atol=1e-12)


def test_guarantee_is_written_into_the_spec():
    text = scaffold_formation(8, "ring", 2)
    head = [line for line in text.splitlines() if line.startswith("# Guarantee")]
    assert head and "sigma_min(row-normalised A) >= sqrt((1 - c)/6)" in text
    assert "Guarantee (grid): A has full row rank" in scaffold_formation(9, "grid", 2)
