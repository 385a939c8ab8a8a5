"""Formation scale (issue 19): scaffold conditioning, build CPU and generated size against N.

    .venv/bin/python bench/scale_bench.py scaffold [--robots 16,64,256,1024]
    .venv/bin/python bench/scale_bench.py build [--robots 4,8,16,32] [--topology chain,ring,grid]
    .venv/bin/python bench/scale_bench.py simulate --robots 64 [--controller c]
    .venv/bin/python bench/scale_bench.py percall [--robots 64,256,512,1024] [--topology chain,ring]

Prints figures measured in this run (no timing asserts anywhere):

* ``scaffold``: sigma_min of the row-normalised A at q0 and where a translation reaches the
  targets, for ``ukgen scaffold formation`` chains, rings and grids (A computed here with NumPy
  from the written spec: band rows F'(d) dd/dq, arrival rows 2 (p - target));
* ``build``: CPU seconds per stage (load, model, derive, synthesize, emit C, emit NumPy), k, n,
  generated C bytes, and the fitted exponents of CPU and C size in N (log-log least squares);
* ``percall``: build CPU (in one process: derive, synthesize, emit C), the C file's size, gcc -O2
  compile CPU time (and wall), the number of parts the straight-line code is split into
  (``ukgen.codegen.c.SPLIT_ABOVE``), whether the straight-line factorisation or the looped sparse
  routine runs, instructions per call (valgrind callgrind, when installed: deterministic),
  NAME_WORK_SIZE, gcc's -fstack-usage of NAME_control, and the time per call of NAME_control at the
  spec's initial state (CPU time of the process, CLOCK_PROCESS_CPUTIME_ID: on a shared host the
  wall time per call includes other tenants' time slices), run under ``ulimit -s 8192`` (the
  default stack), with the fitted exponents in N; ``--keep DIR`` keeps the files;
* ``simulate``: wall time of ``ukgen simulate`` against its integration loop and the peak RSS of
  the process (getrusage of the child).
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

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _rows(spec, q: np.ndarray, topology: str) -> np.ndarray:
    """The row-normalised A of a scaffolded formation at q: band rows F'(d) dd/dq, servo rows the
    constant directions of ``ukgen.spec.scaffold.servo_rows``."""
    from ukgen.spec.scaffold import formation_layout, servo_rows

    dim, r = spec.dim, len(spec.robots)
    p = spec.parameters
    P = q.reshape(r, dim)
    lo2, hi2 = p["d_min"] ** 2, p["d_max"] ** 2
    pos, _ = formation_layout(r, topology, dim)
    servo = {f"pin_{tag}_r{i + 1}": (i, np.array(w)) for i, w, tag in servo_rows(r, topology, pos, dim)}
    out = []
    for c in spec.constraints:
        row = np.zeros(dim * r)
        if c.kind == "band":
            i, j = (int(x) - 1 for x in c.name.split("_")[1:])
            d = float(np.sum((P[i] - P[j]) ** 2))
            g = (hi2 + lo2 - 2 * d) / ((hi2 - d) * (d - lo2)) * 2 * (P[i] - P[j])
            row[i * dim:(i + 1) * dim], row[j * dim:(j + 1) * dim] = g, -g
        else:
            i, w = servo[c.name]
            row[i * dim:(i + 1) * dim] = w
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
            T = np.array([[spec.parameters[f"xt{i + 1}"], spec.parameters[f"yt{i + 1}"]] for i in range(N)])
            s0 = np.linalg.svd(_rows(spec, q0, topo), compute_uv=False)[-1]
            st = np.linalg.svd(_rows(spec, T.ravel(), topo), compute_uv=False)[-1]
            print(f"{topo:8s} {N:5d} {len(spec.constraints):5d} {2 * N:5d}   {s0:11.3g}  {st:14.3g}  {tp:9.1f}",
                  flush=True)


def _fit(xs: list[float], ys: list[float]) -> float:
    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0]) if len(xs) > 1 else float("nan")


def build_table(robots: list[int], topologies: list[str], keep: str | None = None) -> None:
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
        if keep:
            tmp = keep
            Path(tmp).mkdir(parents=True, exist_ok=True)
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


PERCALL_HARNESS = r"""
#include <stdio.h>
#include <time.h>
#include "NAME.h"
static const double q0[] = {Q0};
static const double qd0[] = {QD0};
int main(void)
{
    NAME_params p;
    NAME_real q[UP_NQ], qd[UP_NQ], a[UP_NALPHA], tau[UP_NQ], beta[UP_NC], ad[UP_NALPHA];
    struct timespec t0, t1;
    long i, n = 1;
    int status = 0;
    double sec = 0, sink = 0;
    NAME_default_params(&p);
    NAME_default_alpha(a);
    for (i = 0; i < UP_NQ; ++i) {
        q[i] = q0[i];
        qd[i] = qd0[i];
    }
#ifdef NCALLS  /* callgrind: a fixed number of calls */
    for (i = 0; i < NCALLS; ++i) {
        q[0] = q0[0] + 0 * tau[0];
        status |= NAME_control(0.0, q, qd, a, &p, tau, beta, ad);
        sink += tau[0];
    }
#else
    for (;;) {  /* calibrate to about 0.3 s */
        clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t0);
        for (i = 0; i < n; ++i) {
            q[0] = q0[0] + 0 * tau[0];
            status |= NAME_control(0.0, q, qd, a, &p, tau, beta, ad);
            sink += tau[0];
        }
        clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t1);
        sec = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
        if (sec > 0.3 || n > 100000000) break;
        n *= 4;
    }
#endif
    printf("%.6g %d %g\n", sec / n * 1e6, status, sink);
    return 0;
}
"""


def _instructions(folder: Path, name: str, cc: str, calls: int = 3) -> float | None:
    """Instructions per call of NAME_control (valgrind callgrind, collecting inside NAME_control
    only, over ``calls`` calls; deterministic and insensitive to the host's load), None without
    valgrind."""
    import re
    import shutil

    if shutil.which("valgrind") is None:
        return None
    subprocess.run([cc, "-std=c99", "-O2", "-D_POSIX_C_SOURCE=200809L", f"-DNCALLS={calls}", "main.c", f"{name}.o",
                    "-lm", "-o", "main_cg"], cwd=folder, check=True)
    out = subprocess.run(["valgrind", "--tool=callgrind", f"--toggle-collect={name}_control",
                          "--callgrind-out-file=callgrind.out", "./main_cg"], cwd=folder, capture_output=True,
                         text=True, stdin=subprocess.DEVNULL)
    m = re.search(r"Collected : (\d+)", out.stderr)
    return int(m.group(1)) / calls if m else None


def percall_table(robots: list[int], topologies: list[str], keep: str | None = None) -> None:
    from ukgen.codegen.c import emit_c
    from ukgen.spec.loader import load_spec
    from ukgen.spec.scaffold import scaffold_formation
    from ukgen.symbolic.derivation import derive
    from ukgen.symbolic.model import build_model
    from ukgen.synthesis.controller import synthesize

    cc = os.environ.get("CC", "gcc")
    with tempfile.TemporaryDirectory() as tmp:
        if keep:
            tmp = keep
            Path(tmp).mkdir(parents=True, exist_ok=True)
        for topo in topologies:
            rows = []
            print(f"{topo}: N  k  build CPU s  C bytes  gcc -O2 CPU s (wall)  parts  solve  WORK bytes  stack bytes  "
                  "us/call  instructions/call  status", flush=True)
            for N in robots:
                name = f"{topo}{N}"
                path = Path(tmp) / f"{name}.yaml"
                path.write_text(scaffold_formation(N, topo, 2, name), encoding="utf-8")
                t0 = time.process_time()
                spec = load_spec(path)
                plan = synthesize(derive(build_model(spec)))
                files = emit_c(plan)
                build_s = time.process_time() - t0
                folder = Path(tmp) / name
                folder.mkdir(exist_ok=True)
                for fn, text in files.items():
                    (folder / fn).write_text(text, encoding="utf-8")
                c_bytes = len(files[f"{name}.c"])
                solve = "straight" if all(plan.fast[S] is not None for S in ("S1", "S2")) else "looped"
                src = PERCALL_HARNESS.replace("UP_", name.upper() + "_").replace("NAME", name)
                src = src.replace("{Q0}", "{" + ", ".join(repr(float(v)) for v in spec.simulation.q0) + "}")
                src = src.replace("{QD0}", "{" + ", ".join(repr(float(v)) for v in spec.simulation.qd0) + "}")
                (folder / "main.c").write_text(src)
                t0 = time.perf_counter()
                r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                subprocess.run([cc, "-std=c99", "-O2", "-D_POSIX_C_SOURCE=200809L", "-fstack-usage", "-c",
                                f"{name}.c", "-o", f"{name}.o"], cwd=folder, check=True)
                r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                compile_s = time.perf_counter() - t0
                compile_cpu = r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime
                nparts = sum(files[f"{name}.c"].count(f"PART {t} {name}_") for t in ("void", "int"))
                subprocess.run([cc, "-std=c99", "-O2", "-D_POSIX_C_SOURCE=200809L", "main.c", f"{name}.o", "-lm",
                                "-o", "main"], cwd=folder, check=True)
                su = (folder / f"{name}.su").read_text()
                stack = max([int(line.split("\t")[1]) for line in su.splitlines()
                             if f":{name}_control\t" in line or f":{name}_run\t" in line] or [-1])
                out = subprocess.run(["bash", "-c", "ulimit -s 8192 && exec ./main"], cwd=folder,
                                     capture_output=True, text=True, stdin=subprocess.DEVNULL)
                if out.returncode:
                    print(f"  {N:5d} {plan.k:5d}  FAILED with the default stack: exit {out.returncode}", flush=True)
                    continue
                us, status = float(out.stdout.split()[0]), int(out.stdout.split()[1])
                work = 8 * int(files[f"{name}.h"].split(f"#define {name.upper()}_WORK_SIZE ")[1].split()[0])
                ins = _instructions(folder, name, cc)
                rows.append((N, build_s, c_bytes, us, compile_cpu, ins or float("nan")))
                print(f"  {N:5d} {plan.k:5d} {build_s:10.1f} {c_bytes:9d} {compile_cpu:8.1f} ({compile_s:.1f}) {nparts:5d}  "
                      f"{solve:8s} {work:9d} {stack:10d} {us:9.2f}  {ins if ins is None else round(ins)}  {status}",
                      flush=True)
            if len(rows) > 1:
                Ns = [r[0] for r in rows]
                print(f"  exponents in N ({Ns[0]}..{Ns[-1]}): build CPU {_fit(Ns, [r[1] for r in rows]):.2f}, "
                      f"C size {_fit(Ns, [r[2] for r in rows]):.2f}, gcc CPU {_fit(Ns, [r[4] for r in rows]):.2f}, "
                      f"per call {_fit(Ns, [r[3] for r in rows]):.2f}, instructions per call "
                      f"{_fit(Ns, [r[5] for r in rows]):.2f}", flush=True)
                for (n0, *a), (n1, *b) in zip(rows, rows[1:]):
                    print(f"    {n0}..{n1}: build {_fit([n0, n1], [a[0], b[0]]):.2f}, C size "
                          f"{_fit([n0, n1], [a[1], b[1]]):.2f}, gcc {_fit([n0, n1], [a[3], b[3]]):.2f}, per call "
                          f"{_fit([n0, n1], [a[2], b[2]]):.2f}, instructions {_fit([n0, n1], [a[4], b[4]]):.2f}",
                          flush=True)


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
    ap.add_argument("what", choices=["scaffold", "build", "simulate", "percall"])
    ap.add_argument("--robots", default=None)
    ap.add_argument("--topology", default="chain,ring,grid")
    ap.add_argument("--controller", default="c")
    ap.add_argument("--t-final", type=float, default=20.0)
    ap.add_argument("--keep", default=None, help="percall: keep the generated files and programs here")
    a = ap.parse_args()
    if a.what == "scaffold":
        scaffold_table([int(x) for x in (a.robots or "16,64,256,1024").split(",")])
    elif a.what == "percall":
        percall_table([int(x) for x in (a.robots or "64,256,512,1024").split(",")],
                      a.topology.split(",") if a.topology != "chain,ring,grid" else ["chain", "ring"], a.keep)
        # grids: N must be a square for a full lattice; `--topology grid --robots 16,64,256`
    elif a.what == "build":
        build_table([int(x) for x in (a.robots or "4,8,16,32").split(",")], a.topology.split(","), a.keep)
    else:
        simulate_figures(int(a.robots or 64), a.topology.split(",")[0], a.controller, a.t_final)


if __name__ == "__main__":
    main()
