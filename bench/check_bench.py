#!/usr/bin/env python
"""Speed of ``ukgen check`` (issue 15): the paper's spec and N = 16 scaffolded formations.

    python bench/check_bench.py            # paper + N = 16 chain, ring, grid (about a minute)
    python bench/check_bench.py --quick    # paper + N = 16 chain only

Each case runs ``ukgen check`` in a fresh process (Python start-up and imports included), timed by a
wrapper that also reads the child's CPU time (``RUSAGE_CHILDREN``): on a shared machine the wall time
can be several times the CPU time. The check itself is also timed in-process (after the imports and
the spec's load). Targets (issue 15): the paper's spec in under 5 s, N = 16 in under 60 s; printed
as measured, never asserted.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

_WRAPPER = r"""
import json, resource, subprocess, sys, time
t0 = time.perf_counter()
res = subprocess.run(sys.argv[1:], capture_output=True, text=True)
wall = time.perf_counter() - t0
ru = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"rc": res.returncode, "wall": wall, "cpu": ru.ru_utime + ru.ru_stime,
                  "summary": [l for l in res.stdout.splitlines() if l.startswith("  summary:")]}))
"""


def cli_time(spec: Path) -> dict:
    cmd = [sys.executable, "-c", _WRAPPER, sys.executable, "-m", "ukgen", "check", str(spec)]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, check=True)
    return json.loads(out.stdout)


def in_process(spec: Path) -> tuple[float, float, str]:
    from ukgen.analysis.check.run import check_system
    from ukgen.spec.loader import load_spec

    s = load_spec(spec)
    t0, c0 = time.perf_counter(), time.process_time()
    rep = check_system(s)
    return time.perf_counter() - t0, time.process_time() - c0, rep.summary_line()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="the paper's spec and the N = 16 chain only")
    args = ap.parse_args(argv)
    from ukgen.spec.scaffold import scaffold_formation

    tmp = Path(tempfile.mkdtemp(prefix="ukgen-check-bench-"))
    cases = [("paper (zhu_yang_2022)", ROOT / "specs" / "zhu_yang_2022.yaml", 5.0)]
    for topo in ("chain",) if args.quick else ("chain", "ring", "grid"):
        path = tmp / f"formation_{topo}_16.yaml"
        path.write_text(scaffold_formation(16, topo))
        cases.append((f"N = 16 {topo} (scaffold)", path, 60.0))
    print("| case | command wall s | command CPU s | check only (in process) wall / CPU s | target | result |")
    print("| --- | --- | --- | --- | --- | --- |")
    for label, path, target in cases:
        c = cli_time(path)
        wall, cpu, line = in_process(path)
        verdict = "PASS" if c["wall"] < target else ("PASS (CPU)" if c["cpu"] < target else "FAIL")
        print(f"| {label} | {c['wall']:.2f} | {c['cpu']:.2f} | {wall:.2f} / {cpu:.2f} | < {target:g} s | "
              f"{verdict} |")
        print(f"|   | {line[:140]} | | | | |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
