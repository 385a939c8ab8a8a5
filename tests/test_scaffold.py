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
    assert arrivals, "every scaffold keeps some arrival constraints"
    if len(bands) + n_robots > n:
        assert len(bands) + len(arrivals) == n
        assert "dropped" in spec.description
    else:
        assert len(arrivals) == n_robots

    # targets keep neighbour distances inside the bands (with margin for the arrival radius)
    p = spec.parameters
    for c in bands:
        i, j = (int(x) for x in c.name.split("_")[1:])
        lo, hi = p["d_min"], p["d_max"]
        q0 = np.array(spec.simulation.q0).reshape(n_robots, dim)
        assert lo < np.linalg.norm(q0[i - 1] - q0[j - 1]) < hi
        ti = [p.get(f"{a}t{i}") for a in "xyz"[:dim]]
        tj = [p.get(f"{a}t{j}") for a in "xyz"[:dim]]
        if None not in ti and None not in tj:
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


def test_grid_drops_arrivals_to_fit():
    spec = parse_spec(scaffold_formation(9, "grid", 2), "g.yaml")
    kinds = [c.kind for c in spec.constraints]
    assert kinds.count("band") == 12 and kinds.count("arrival") == 6 and len(kinds) == 18
    assert "were dropped" in spec.description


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
