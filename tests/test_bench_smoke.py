"""The benchmark (bench/run.py and its families) compiles, runs in --quick mode and prints its tables.

No timing asserts: only that each family runs and prints, that every implementation computes the
same controller, and that the helpers the families share compute what they say (hand values).
"""
from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench import cbench  # noqa: E402
from bench.common import make_impl, struct_fields, table  # noqa: E402
from bench.run import FAMILY_MODULES, load_families  # noqa: E402
from bench.run import main as bench_main  # noqa: E402
from bench.scaling import growth_exponent  # noqa: E402

needs_cc = pytest.mark.skipif(not (shutil.which("cc") or shutil.which("gcc")), reason="needs a C compiler")


@needs_cc
def test_bench_quick_runs_and_prints_tables(tmp_path):
    out_json = tmp_path / "bench.json"
    work = tmp_path / "work"
    res = subprocess.run([sys.executable, str(ROOT / "bench" / "run.py"), "--quick", "--robots", "2", "--profile",
                          "--json", str(out_json), "--workdir", str(work)],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    text = res.stdout
    for heading in ("## C: per-call time of NAME_control", "## Operation counts after CSE", "## Python",
                    "## Scaling", "## Profile of generate_files(N=2)", "## Targets"):
        assert heading in text
    for label in ("ukgen C (double)", "ukgen C (float)", "CasADi C", "SymPy C printer, sympy.cse",
                  "SymPy C printer, no CSE", "numpy module, batch 10000", "sympy.lambdify"):
        assert label in text
    verdicts = [line for line in text.splitlines() if line.startswith(("- PASS", "- FAIL"))]
    assert len(verdicts) >= 6
    assert (work / "profile.txt").read_text(encoding="utf-8").strip()

    rep = json.loads(out_json.read_text(encoding="utf-8"))
    keys = set(rep["c_times"])
    assert {"s0_ukgen_d", "s0_ukgen_f", "s0_casadi", "s0_casadi_cse", "s0_sympy_cse", "s0_sympy_nocse"} <= keys
    for t in rep["c_times"].values():
        assert t["median"] > 0 and t["latency"] > 0
    # every implementation computes the same controller (a correctness check, not a timing one)
    errs = rep["c_check"]
    assert errs["s0_ukgen_f"] < 1e-3
    for k in ("s0_casadi", "s0_casadi_cse", "s0_sympy_cse", "s0_sympy_nocse"):
        assert errs[k] < 1e-9, (k, errs[k])
    assert rep["py_check"] < 1e-9
    info = rep["specs"]["zhu_yang_2022"]
    assert info["ops_ukgen"] > 0 and info["casadi_ops"] > 0 and info["ops_sympy_cse"] > 0
    assert info["ops_sympy_cse"] < info["naive_tree_ops"]  # sympy.cse removes work from the one tree
    assert info["casadi_cse_ops"] <= info["casadi_ops"] < info["casadi_instructions"]  # + inputs, outputs
    assert set(rep["scaling"]) == {"paper", "N=2"}
    assert rep["scaling"]["N=2"]["build"]["maxrss_kb"] > 0
    assert {"n1_ukgen", "n1_casadi"} <= set(rep["scaling_c_times"])


def test_a_family_runs_alone_as_a_module(tmp_path):
    """``python -m bench.run --families ...``: the Python family needs nothing from the C one;
    ``--no-scaling`` drops the scaling family even when named."""
    out_json = tmp_path / "bench.json"
    res = subprocess.run([sys.executable, "-m", "bench.run", "--quick", "--families", "python,scaling",
                          "--no-scaling", "--json", str(out_json), "--workdir", str(tmp_path / "work")],
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    text = res.stdout
    assert "## Python (zhu_yang_2022)" in text and "numpy module, batch 10000" in text
    assert "## C: per-call" not in text and "## Operation counts" not in text and "## Scaling" not in text
    verdicts = [line for line in text.splitlines() if line.startswith(("- PASS", "- FAIL"))]
    assert len(verdicts) == 1 and "NumPy batch 10000" in verdicts[0]
    rep = json.loads(out_json.read_text(encoding="utf-8"))
    assert "c_times" not in rep and "scaling" not in rep
    assert rep["py_check"] < 1e-9  # generated NumPy module == lambdified naive SymPy formulas


def test_help_lists_every_family_and_rejects_unknown_ones(capsys):
    names = [f.name for f in load_families()]
    assert len(names) == len(FAMILY_MODULES) == len(set(names))
    res = subprocess.run([sys.executable, "-m", "bench.run", "--help"], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0
    for name in names:
        assert f"\n  {name} " in res.stdout
    with pytest.raises(SystemExit) as exc:
        bench_main(["--families", "c,nope"])
    assert exc.value.code == 2 and "unknown families nope" in capsys.readouterr().err


def test_table_pads_columns_to_the_widest_cell():
    assert table(["a", "bbb"], [[1, 2], ["long", 3]]).splitlines() == [
        "| a    | bbb |", "|------|-----|", "| 1    | 2   |", "| long | 3   |"]


def test_struct_fields_reads_a_params_struct_in_order():
    header = ("typedef struct { double x; } other_params;\n"
              "typedef struct {\n    double m1; /* mass; */\n    double kappa;\n} demo_params;\n")
    assert struct_fields(header, "demo_params") == ["m1", "kappa"]
    with pytest.raises(RuntimeError):
        struct_fields(header, "missing_params")


def test_make_impl_rejects_a_struct_field_the_spec_does_not_define():
    class Ctrl:
        kappa, lam, k1, k2, phi_hat = 1.0, 2.0, 3.0, 4.0, ["1"]

    class Model:
        parameters = {"m1": 1.5}
        n, k = 2, 1
        spec = type("S", (), {"controller": Ctrl})

    states = [(0.0, [0.0, 0.0], [0.0, 0.0], [1.0])]
    files = {"demo.h": "typedef struct { double m1; double lambda; } demo_params;"}
    im = make_impl("k", "demo", "g", "double", "demo", files, Model, states)
    assert im.params == {"m1": 1.5, "lambda": 2.0} and im.func == "demo_control"
    bad = {"demo.h": "typedef struct { double m1; double m9; } demo_params;"}
    with pytest.raises(RuntimeError, match="m9"):
        make_impl("k", "demo", "g", "double", "demo", bad, Model, states)


def test_growth_exponent_and_paired_ratio_on_hand_values():
    assert math.isclose(growth_exponent([2, 4, 8], [3.0, 12.0, 48.0]), 2.0)  # y = 0.75 k^2
    assert growth_exponent([4], [1.0]) is None
    times = {"a": {"samples": [2.0, 3.0, 4.0]}, "b": {"samples": [1.0, 1.0, 1.0]}}
    assert cbench.paired_ratio(times, "a", "b") == (3.0, 2.0, 4.0)  # median, and the range for < 4 rounds
