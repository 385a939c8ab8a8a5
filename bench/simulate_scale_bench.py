"""``ukgen simulate`` of large scaffolded formations (issue 19 item 6): wall time against the integration
loop, peak RSS, and where the rest of the time goes.

    .venv/bin/python bench/simulate_scale_bench.py [--robots 16,64] [--topology chain] [--controller c]
                                                   [--t-final 20] [--dt 0.001] [--keep DIR] [--repeat K]

For each N: ``ukgen scaffold formation --robots N --topology T`` and ``ukgen simulate`` of it in a child
process (``--controller c`` by default, the spec's dt 1e-3 and 20 s unless given); prints the command's
wall time, its integration loop (summary.json ``wall_time_integration_s``), their ratio (the issue's
target: <= 3 at N = 64), the child's peak RSS (getrusage, target <= 1 GiB), the phases of
summary.json ``wall_time_phases_s`` and ``cpu_time_phases_s`` (CPU seconds: steadier on a loaded host),
the size of trajectory.csv, whether the controller's generated files came from the cache
(``generated_files_from_cache``, ukgen.sim.gencache; ``--repeat 2`` shows a run without and one with) and
whether matplotlib warned (the child's stderr). Figures come from this one run: no timing asserts anywhere.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_one(N: int, topology: str, controller: str, t_final: float, dt: float | None, keep: Path | None) -> dict:
    from ukgen.spec.scaffold import scaffold_formation

    tmp = Path(tempfile.mkdtemp(prefix=f"simscale{N}_", dir=keep))
    spec = tmp / f"{topology}{N}.yaml"
    spec.write_text(scaffold_formation(N, topology, 2, f"{topology}{N}"), encoding="utf-8")
    cmd = [sys.executable, "-m", "ukgen", "simulate", str(spec), "--controller", controller, "--t-final",
           repr(t_final), "--out", str(tmp / "out")] + (["--dt", repr(dt)] if dt else [])
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, stdin=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    s = json.loads((tmp / "out" / "summary.json").read_text()) if out.returncode in (0, 1) else {}
    csv = tmp / "out" / "trajectory.csv"
    return {
        "N": N, "topology": topology, "returncode": out.returncode, "wall_s": wall,
        "cpu_s": (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime),
        "loop_s": s.get("wall_time_integration_s"), "total_s": s.get("wall_time_total_s"),
        "loop_cpu_s": s.get("cpu_time_integration_s"), "process_cpu_s": s.get("cpu_time_process_s"),
        "peak_rss_gib": after.ru_maxrss / 2 ** 20,  # ru_maxrss in KiB: the largest child so far
        "phases": s.get("wall_time_phases_s", {}), "cpu_phases": s.get("cpu_time_phases_s", {}),
        "compare_loop_s": (s.get("without_constraints") or {}).get("wall_time_integration_s"),
        "from_cache": s.get("generated_files_from_cache"),
        "events": len(s.get("events", [])),
        "csv_mb": csv.stat().st_size / 1e6 if csv.exists() else None,
        "cond_every": s.get("cond_AAT_every"),
        "warnings": [ln for ln in out.stderr.splitlines() if "Warning" in ln],
        "stderr_tail": out.stderr.strip().splitlines()[-3:] if out.returncode not in (0, 1) else [],
        "folder": str(tmp) if keep else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", default="16,64")
    ap.add_argument("--topology", default="chain")
    ap.add_argument("--controller", default="c")
    ap.add_argument("--t-final", type=float, default=20.0)
    ap.add_argument("--dt", type=float, default=None)
    ap.add_argument("--keep", type=Path, default=None, help="keep the specs and outputs under this folder")
    ap.add_argument("--repeat", type=int, default=1,
                    help="runs per N (the first may generate the controller, the next take it from the cache)")
    a = ap.parse_args()
    if a.keep:
        a.keep.mkdir(parents=True, exist_ok=True)
    print(f"ukgen simulate of scaffolded {a.topology} formations, --controller {a.controller}, {a.t_final:g} s"
          f"{'' if a.dt is None else f' at dt {a.dt:g}'}; host load {os.getloadavg()[0]:.1f}", flush=True)
    if a.controller not in ("c", "numpy"):
        ap.error("--controller is c or numpy")
    for N in (int(x) for x in a.robots.split(",") for _ in range(max(1, a.repeat))):
        r = run_one(N, a.topology, a.controller, a.t_final, a.dt, a.keep)
        if r["returncode"] not in (0, 1):
            print(f"N = {N}: ukgen simulate failed ({r['returncode']}): {r['stderr_tail']}", flush=True)
            continue
        ratio = r["wall_s"] / r["loop_s"] if r["loop_s"] else float("nan")
        print(f"N = {N:4d}: wall {r['wall_s']:.1f} s (CPU {r['cpu_s']:.1f} s), integration loop {r['loop_s']:.1f} s, "
              f"wall / loop {ratio:.2f} (target <= 3 at N = 64); peak RSS {r['peak_rss_gib']:.2f} GiB "
              f"(target <= 1); trajectory.csv {r['csv_mb']:.0f} MB; cond(A A^T) every {r['cond_every']} samples; "
              f"{r['events']} events; matplotlib warnings: {len(r['warnings'])}; generated files from the cache: "
              f"{r['from_cache']}; host load {os.getloadavg()[0]:.1f} after the run", flush=True)
        if r["loop_cpu_s"]:
            print(f"         CPU: ukgen process {r['process_cpu_s']:.1f} s (without gcc), integration loop "
                  f"{r['loop_cpu_s']:.1f} s, ratio {r['process_cpu_s'] / r['loop_cpu_s']:.2f}", flush=True)
        if r["phases"]:
            print("         phases (s): " + ", ".join(f"{k} {v:.2f}" for k, v in r["phases"].items())
                  + (f"; the run without constraints' own loop {r['compare_loop_s']:.2f}" if r["compare_loop_s"] else ""),
                  flush=True)
        if r["cpu_phases"]:
            print("         CPU phases (s): " + ", ".join(f"{k} {v:.2f}" for k, v in r["cpu_phases"].items()),
                  flush=True)
        for w in r["warnings"][:3]:
            print(f"         {w.strip()}")


if __name__ == "__main__":
    main()
