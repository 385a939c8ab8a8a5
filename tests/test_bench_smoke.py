"""The benchmark (bench/run.py) compiles, runs in --quick mode and prints its tables. No timing asserts."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.skipif(not (shutil.which("cc") or shutil.which("gcc")), reason="needs a C compiler")
def test_bench_quick_runs_and_prints_tables(tmp_path):
    out_json = tmp_path / "bench.json"
    res = subprocess.run([sys.executable, str(ROOT / "bench" / "run.py"), "--quick", "--robots", "2",
                          "--json", str(out_json), "--workdir", str(tmp_path / "work")],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    text = res.stdout
    for heading in ("## C: per-call time of NAME_control", "## Operation counts after CSE", "## Python",
                    "## Scaling", "## Targets"):
        assert heading in text
    for label in ("ukgen C (double)", "ukgen C (float)", "CasADi C", "SymPy C printer, sympy.cse",
                  "SymPy C printer, no CSE", "numpy module, batch 10000", "sympy.lambdify"):
        assert label in text
    verdicts = [line for line in text.splitlines() if line.startswith("- PASS") or line.startswith("- FAIL")]
    assert len(verdicts) >= 6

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
    assert set(rep["scaling"]) == {"paper", "N=2"}
    assert rep["scaling"]["N=2"]["build"]["maxrss_kb"] > 0
