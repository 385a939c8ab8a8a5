"""Formation scale (issue 19): scaffold conditioning, build CPU and generated size against N.

    .venv/bin/python bench/scale_bench.py scaffold [--robots 16,64,256,1024]
    .venv/bin/python bench/scale_bench.py build [--robots 4,8,16,32] [--topology chain,ring,grid]
    .venv/bin/python bench/scale_bench.py simulate --robots 64 [--controller c]

Prints figures measured in this run (no timing asserts anywhere):

* ``scaffold``: sigma_min of the row-normalised A at q0 and where a translation reaches the
  targets, for ``ukgen scaffold formation`` chains, rings and grids (A computed here with NumPy
  from the written spec: band rows F'(d) dd/dq, arrival rows 2 (p - target));
* ``build``: CPU seconds per stage (load, model, derive, synthesize, emit C, emit NumPy), k, n,
  generated C bytes, and the fitted exponents of CPU and C size in N (log-log least squares);
* ``simulate``: wall time of ``ukgen simulate`` against its integration loop and the peak RSS of
  the process (getrusage of the child).
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _rows(spec, q: np.ndarray) -> np.ndarray:
    dim, r = spec.dim, len(spec.robots)
    p = spec.parameters
    P = q.reshape(r, dim)
    lo2, hi2 = p["d_min"] ** 2, p["d_max"] ** 2
    out = []
    for c in spec.constraints:
        row = np.zeros(dim * r)
        if c.kind == "band":
            i, j = (int(x) - 1 for x in c.name.split("_")[1:])
            d = float(np.sum((P[i] - P[j]) ** 2))
            g = (hi2 + lo2 - 2 * d) / ((hi2 - d) * (d - lo2)) * 2 * (P[i] - P[j])
            row[i * dim:(i + 1) * dim], row[j * dim:(j + 1) * dim] = g, -g
        else:
            i = int(c.fields["robot"])
            t = np.array([p[f"{ax}t{i + 1}" if ax != "z" else "zt"] for ax in "xyz"[:dim]])
            row[i * dim:(i + 1) * dim] = 2 * (P[i] - t)
        out.append(row)
    A = np.array(out)
    return A / np.linalg.norm(A, axis=1, keepdims=True)


def scaffold_table(robots: list[int]) -> None:
    from ukgen.spec.loader import parse_spec
    from ukgen.spec.scaffold import scaffold_formation

    print("topology  N     k     n   sigma_min(q0)  sigma_min(targets)  parse s")
    for topo in ("chain", "ring", "grid"):
        for N in robots:
            t0 = time.process_time()
            spec = parse_spec(scaffold_formation(N, topo, 2), "s.yaml")
            tp = time.process_time() - t0
            q0 = np.array(spec.simulation.q0)
            P0 = q0.reshape(N, 2)
            T = np.array([[spec.parameters[f"xt{i + 1}"], spec.parameters[f"yt{i + 1}"]] for i in range(N)])
            off = T - P0
            qt = (T - spec.parameters["s_arr"] * off / np.linalg.norm(off, axis=1, keepdims=True)).ravel()
            s0 = np.linalg.svd(_rows(spec, q0), compute_uv=False)[-1]
            st = np.linalg.svd(_rows(spec, qt), compute_uv=False)[-1]
            print(f"{topo:8s} {N:5d} {len(spec.constraints):5d} {2 * N:5d}   {s0:11.3g}  {st:14.3g}  {tp:9.1f}",
                  flush=True)


def _fit(xs: list[float], ys: list[float]) -> float:
    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0]) if len(xs) > 1 else float("nan")


def build_table(robots: list[int], topologies: list[str]) -> None:
    code = r"""
import json, sys, time
from ukgen.spec.loader import load_spec
from ukgen.symbolic.model import build_model
from ukgen.symbolic.derivation import derive
from ukgen.synthesis.controller import synthesize
from ukgen.codegen.c import emit_c
from ukgen.codegen.numpy_emitter import emit_numpy
T = {}
def lap(name, fn, *a):
    t = time.process_time(); out = fn(*a); T[name] = time.process_time() - t; return out
s = lap("load", load_spec, sys.argv[1]); m = lap("model", build_model, s); d = lap("derive", derive, m)
p = lap("synthesize", synthesize, d); c = lap("emit_c", emit_c, p); lap("emit_numpy", emit_numpy, p)
T.update(k=m.k, n=m.n, c_bytes=sum(len(v) for v in c.values()))
print(json.dumps(T))
"""
    from ukgen.spec.scaffold import scaffold_formation

    with tempfile.TemporaryDirectory() as tmp:
        for topo in topologies:
            rows = []
            print(f"{topo}: N  k  n  load model derive synthesize emit_c emit_numpy total(CPU s)  C bytes", flush=True)
            for N in robots:
                path = Path(tmp) / f"{topo}{N}.yaml"
                path.write_text(scaffold_formation(N, topo, 2, f"{topo}{N}"), encoding="utf-8")
                out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True,
                                     cwd=ROOT)
                if out.returncode:
                    print(f"  N = {N}: failed: {out.stderr.strip().splitlines()[-1:]}")
                    continue
                T = json.loads(out.stdout.strip().splitlines()[-1])
                total = sum(T[s] for s in ("load", "model", "derive", "synthesize", "emit_c", "emit_numpy"))
                rows.append((N, total, T["c_bytes"]))
                print(f"  {N:5d} {T['k']:5d} {T['n']:5d} " + " ".join(f"{T[s]:7.2f}" for s in (
                    "load", "model", "derive", "synthesize", "emit_c", "emit_numpy")) + f" {total:8.2f} {T['c_bytes']:10d}",
                    flush=True)
            if len(rows) > 1:
                Ns = [r[0] for r in rows]
                print(f"  exponents in N ({Ns[0]}..{Ns[-1]}): build CPU {_fit(Ns, [r[1] for r in rows]):.2f}, "
                      f"C size {_fit(Ns, [r[2] for r in rows]):.2f}", flush=True)


def simulate_figures(N: int, topology: str, controller: str, t_final: float) -> None:
    from ukgen.spec.scaffold import scaffold_formation

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "f.yaml"
        path.write_text(scaffold_formation(N, topology, 2, f"sim{N}"), encoding="utf-8")
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-m", "ukgen", "simulate", str(path), "--controller", controller,
                              "--t-final", repr(t_final), "--out", str(Path(tmp) / "out")],
                             capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - t0
        rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2 ** 20  # GiB (ru_maxrss in KiB)
        print(out.stdout[-2000:])
        s = json.loads((Path(tmp) / "out" / "summary.json").read_text()) if out.returncode in (0, 1) else {}
        loop = s.get("wall_time_integration_s", float("nan"))
        print(f"simulate {topology} N = {N}, {t_final} s at the spec's dt, {controller}: wall {wall:.1f} s, "
              f"integration loop {loop:.1f} s, ratio {wall / loop:.2f}; peak RSS {rss:.2f} GiB; "
              f"cond_AAT every {s.get('cond_AAT_every')} samples")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["scaffold", "build", "simulate"])
    ap.add_argument("--robots", default=None)
    ap.add_argument("--topology", default="chain,ring,grid")
    ap.add_argument("--controller", default="c")
    ap.add_argument("--t-final", type=float, default=20.0)
    a = ap.parse_args()
    if a.what == "scaffold":
        scaffold_table([int(x) for x in (a.robots or "16,64,256,1024").split(",")])
    elif a.what == "build":
        build_table([int(x) for x in (a.robots or "4,8,16,32").split(",")], a.topology.split(","))
    else:
        simulate_figures(int(a.robots or 64), a.topology.split(",")[0], a.controller, a.t_final)


if __name__ == "__main__":
    main()
