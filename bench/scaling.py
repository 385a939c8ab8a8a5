"""Scaling: ``ukgen build`` wall time and peak memory per spec, and where the time goes.

``measure_build`` runs ``ukgen build`` in a fresh process through a small wrapper
process that times it (process start included) and reads
``resource.getrusage(RUSAGE_CHILDREN).ru_maxrss`` afterwards, so the peak resident
memory is that of the one build. ``stage_times`` runs the pipeline stage by stage in
another fresh process (SymPy's cache is per process, so nothing carries over).
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

_WRAPPER = r"""
import json, resource, subprocess, sys, time
t0 = time.perf_counter()
res = subprocess.run(sys.argv[1:], capture_output=True, text=True)
wall = time.perf_counter() - t0
ru = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"rc": res.returncode, "wall": wall, "maxrss_kb": ru.ru_maxrss, "user": ru.ru_utime,
                  "sys": ru.ru_stime, "stderr": res.stderr[-2000:]}))
"""

_STAGES = r"""
import json, sys, time
t0 = time.perf_counter()
from ukgen.spec.loader import load_spec
from ukgen.symbolic.model import build_model
from ukgen.symbolic.derivation import derive
from ukgen.synthesis.controller import synthesize
from ukgen.codegen.c import emit_c
from ukgen.codegen.numpy_emitter import emit_numpy
T = {"import": time.perf_counter() - t0}
def lap(name, fn, *a):
    t = time.perf_counter(); out = fn(*a); T[name] = time.perf_counter() - t; return out
s = lap("load", load_spec, sys.argv[1])
m = lap("model", build_model, s)
d = lap("derive", derive, m)
p = lap("synthesize", synthesize, d)
lap("emit_c", emit_c, p)
lap("emit_numpy", emit_numpy, p)
T["k"] = m.k
T["n"] = m.n
print(json.dumps(T))
"""


def ukgen_command() -> list[str]:
    exe = Path(sys.executable).with_name("ukgen")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("ukgen")
    return [found] if found else [sys.executable, "-m", "ukgen"]


def measure_build(spec: Path, out_dir: Path) -> dict:
    cmd = [sys.executable, "-c", _WRAPPER, *ukgen_command(), "build", str(spec), "-o", str(out_dir)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=True)
    rep = json.loads(res.stdout.strip().splitlines()[-1])
    if rep["rc"] != 0:
        raise RuntimeError(f"ukgen build {spec} failed: {rep['stderr']}")
    return rep


def stage_times(spec: Path) -> dict:
    res = subprocess.run([sys.executable, "-c", _STAGES, str(spec)], capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"stage timing of {spec} failed: {res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def profile_build(spec: Path, top: int = 25) -> str:
    """cProfile of the in-process pipeline (generate_files), the top functions by cumulative and own time."""
    code = (
        "import cProfile, io, pstats, sys\n"
        "from ukgen.codegen.build import generate_files\n"
        "pr = cProfile.Profile(); pr.enable(); generate_files(sys.argv[1]); pr.disable()\n"
        "for key in ('cumulative', 'tottime'):\n"
        "    s = io.StringIO(); pstats.Stats(pr, stream=s).sort_stats(key).print_stats(int(sys.argv[2]))\n"
        "    print(s.getvalue())\n"
    )
    res = subprocess.run([sys.executable, "-c", code, str(spec), str(top)], capture_output=True, text=True)
    return res.stdout + res.stderr[-2000:]


def growth_exponent(ks: list[float], ys: list[float]) -> float | None:
    """Least-squares slope of log(y) against log(k): 1 is linear, 2 quadratic."""
    import math

    pts = [(math.log(k), math.log(y)) for k, y in zip(ks, ys) if k > 0 and y > 0]
    if len(pts) < 2:
        return None
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    sxx = sum((p[0] - mx) ** 2 for p in pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx if sxx else None
