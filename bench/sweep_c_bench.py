"""C chunk kernel vs the batched NumPy sweep (issue 16), plant-steps per second measured in one run.

    .venv/bin/python bench/sweep_c_bench.py [--spec specs/formation_random.yaml] [--chunk 1000]
        [--horizon 0.5] [--plants 1000] [--full]

1. Throughput: the same chunk of ``--chunk`` sampled plants (the sweep's own sampling, seed 0) over
   ``--horizon`` seconds at the spec's dt, once with the batched NumPy path
   (``ukgen.analysis.sweep.chunk.run_chunk_numpy``) and once with the C kernel
   (``ukgen.analysis.sweep.c_kernel.run_chunk_c``), alternating, 3 rounds; prints the plant-steps/s of each
   and their ratio per round (median), and the largest difference between the two paths' results.
2. The absolute figure: 10 000 plants x 20 s at dt = 1e-3, C kernel, one process. Without ``--full`` it
   runs ``--plants`` of them over the whole 20 s and extrapolates linearly in the number of plants
   (each plant is integrated independently, so the time is proportional), and says so.

Compilation and code generation are done before any timing. Numbers depend on the machine and its
load (the load average is printed); nothing here asserts a time.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _inputs(ctx, seed: int, start: int, B: int):
    from ukgen.analysis.sweep.sampling import initial_states, sample

    index = np.arange(start, start + B, dtype=np.int64)
    values, dq, dqd = sample(ctx.spec, seed, index)
    return index, values, initial_states(ctx.spec, ctx.alpha0, dq, dqd)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "formation_random.yaml"))
    ap.add_argument("--chunk", type=int, default=1000, help="plants per chunk for the throughput comparison")
    ap.add_argument("--horizon", type=float, default=0.5, help="seconds simulated in the comparison")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--plants", type=int, default=1000, help="plants run for the 10 000 x 20 s figure")
    ap.add_argument("--full", action="store_true", help="run all 10 000 plants x 20 s (no extrapolation)")
    args = ap.parse_args(argv)

    from ukgen.analysis.sweep.c_kernel import horizon_steps, kernel_for, run_chunk_c, transient_index
    from ukgen.analysis.sweep.chunk import context_for, run_chunk_numpy

    text = Path(args.spec).read_text(encoding="utf-8")
    ctx = context_for(text, args.spec)
    dt = float(ctx.spec.simulation.dt)
    print(f"spec {args.spec} ({ctx.spec.name}: n = {ctx.n}, k = {ctx.nc}, {len(ctx.random_names)} random "
          f"variables), dt = {dt:g}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    t0 = time.perf_counter()
    kernel_for(ctx)
    print(f"C kernel generated and compiled (or found in the cache) in {time.perf_counter() - t0:.1f} s")

    steps = horizon_steps(args.horizon, dt)
    every = max(1, steps // 100)
    k_tr = transient_index(steps, dt, 0.25 * args.horizon)
    index, values, y0 = _inputs(ctx, 0, 0, args.chunk)
    run_chunk_numpy(ctx, index[:2], values[:2], y0[:2], 2, dt, 1, 0)  # NumPy controller generated, warm
    ps = args.chunk * steps
    rows = []
    for r in range(args.rounds):
        t0, c0 = time.perf_counter(), time.process_time()
        out_np = run_chunk_numpy(ctx, index, values, y0, steps, dt, every, k_tr)
        t_np, c_np = time.perf_counter() - t0, time.process_time() - c0
        t0, c0 = time.perf_counter(), time.process_time()
        out_c = run_chunk_c(ctx, index, values, y0, steps, dt, every, k_tr)
        t_c, c_c = time.perf_counter() - t0, time.process_time() - c0
        rows.append((ps / t_np, ps / t_c, t_np / t_c, c_np / c_c))
        print(f"round {r + 1}: chunk {args.chunk} x {steps} steps: NumPy {ps / t_np:,.0f} plant-steps/s "
              f"({t_np:.2f} s wall, {c_np:.2f} s CPU), C {ps / t_c:,.0f} plant-steps/s ({t_c:.3f} s wall, "
              f"{c_c:.3f} s CPU), C / NumPy {t_np / t_c:.1f}x wall, {c_np / c_c:.1f}x CPU")
    med = [statistics.median(x) for x in zip(*rows)]
    print(f"median over {args.rounds} rounds: NumPy {med[0]:,.0f} plant-steps/s, C {med[1]:,.0f} plant-steps/s, "
          f"C / NumPy {med[2]:.1f}x wall time, {med[3]:.1f}x CPU time (issue 16 asks >= 10x; on a loaded host "
          f"the CPU-time ratio is the steadier one)")
    yf_np, yf_c = out_np.y_final, out_c["y_final"]
    dif = float(np.max(np.abs(yf_np - yf_c) / (1 + np.abs(yf_np))))
    same = bool(np.array_equal(out_np.completed, out_c["completed"]) and np.array_equal(out_np.stop, out_c["stop"]))
    print(f"NumPy vs C on the same plants: max relative difference of the final states {dif:.2e}; "
          f"completed/stop identical: {same}")

    T, total = 20.0, 10_000
    steps = horizon_steps(T, dt)
    every = max(1, steps // 500)
    k_tr = transient_index(steps, dt, 0.25 * T)
    B = total if args.full else min(args.plants, total)
    wall = 0.0
    done = 0
    for start in range(0, B, 1000):
        b = min(1000, B - start)
        idx, vals, yy = _inputs(ctx, 0, start, b)
        t0 = time.perf_counter()
        run_chunk_c(ctx, idx, vals, yy, steps, dt, every, k_tr)
        wall += time.perf_counter() - t0
        done += b
    rate = done * steps / wall
    if done == total:
        print(f"10 000 plants x 20 s at dt = {dt:g} ({total * steps:.3g} plant-steps), C kernel, one process: "
              f"{wall:.1f} s wall ({rate:,.0f} plant-steps/s)")
    else:
        print(f"10 000 plants x 20 s at dt = {dt:g} ({total * steps:.3g} plant-steps), C kernel, one process: "
              f"about {wall * total / done:.0f} s wall, EXTRAPOLATED from {done} plants x 20 s measured in "
              f"{wall:.1f} s ({rate:,.0f} plant-steps/s; run with --full to measure all)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
