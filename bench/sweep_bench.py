"""Speed of ``ukgen sweep`` (issue 16), ratios measured in one run (printed, never asserted):

1. the batched NumPy chunk (one batch of ``--chunk`` plants, the generated NumPy controller on a trailing
   batch axis) against ``ukgen simulate``'s single-plant loop (``run_rk4`` with ``Plant`` at the sample's
   values) run once per sample, in plant-steps/s; the single loop is timed without (loop only) and with
   the per-sample plant set-up (``Plant(d, values)``: SymPy lambdify); both in interleaved rounds, the best
   of each reported;
2. the Dask engine with 2 workers against 1 worker (each a ``LocalCluster`` started and warmed before the
   timing: the figures are the campaign's steady state, the workers' start-up is printed apart).

Usage: ``.venv/bin/python -m bench.sweep_bench [--spec specs/formation_random.yaml] [--chunks 1000,2000,4000]
[--chunk 1000] [--t-final 0.5] [--single 5] [--dask-samples 4000] [--no-dask]``. The C chunk kernel
(``--controller c``) is timed on the same chunks in the same rounds, so the three rates (single loop,
batched NumPy, C) and their ratios come from one run; bench/sweep_c_bench.py has its rounds and the
10 000 x 20 s figure.
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


class _Bar:
    def update(self, k: int) -> None:
        pass


def batched(ctx, chunk: int, steps: int, dt: float) -> float:
    """plant-steps/s of one batched NumPy chunk (context and controller already built)."""
    from ukgen.analysis.sweep.chunk import run_chunk_numpy, transient_index
    from ukgen.analysis.sweep.sampling import initial_states, sample

    idx = np.arange(chunk)
    values, dq, dqd = sample(ctx.spec, 0, idx)
    y0 = initial_states(ctx.spec, ctx.alpha0, dq, dqd)
    run_chunk_numpy(ctx, idx[:2], values[:2], y0[:2], 5, dt, 1, 0)  # warm-up
    t0 = time.perf_counter()
    run_chunk_numpy(ctx, idx, values, y0, steps, dt, max(1, steps // 400), transient_index(steps, dt, steps * dt))
    return chunk * steps / (time.perf_counter() - t0)


def single(ctx, samples: int, steps: int, dt: float) -> tuple[float, float]:
    """plant-steps/s of ``ukgen simulate``'s loop per sample: (loop only, with the plant's set-up)."""
    from ukgen.analysis.sweep.sampling import initial_states, sample
    from ukgen.sim.integrators import run_rk4
    from ukgen.sim.plant import Plant

    idx = np.arange(samples)
    values, dq, dqd = sample(ctx.spec, 0, idx)
    y0 = initial_states(ctx.spec, ctx.alpha0, dq, dqd)
    names = [str(i) for i in range(y0.shape[1])]
    loop = setup = 0.0
    for j in range(samples):
        t0 = time.perf_counter()
        plant = Plant(ctx.d, dict(zip(ctx.random_names, values[j]))).vectorized()  # as simulate runs it
        t1 = time.perf_counter()
        rec, stop = run_rk4(plant, ctx.ctrl, y0[j], ctx.n, dt, steps, names, _Bar())
        t2 = time.perf_counter()
        assert stop is None and len(rec) == steps + 1
        setup += t1 - t0
        loop += t2 - t1
    return samples * steps / loop, samples * steps / (loop + setup)


def c_kernel(ctx, chunk: int, steps: int, dt: float) -> float:
    """plant-steps/s of the C chunk kernel on the same chunk (compiled or found in the cache first)."""
    from ukgen.analysis.sweep.c_kernel import kernel_for, run_chunk_c
    from ukgen.analysis.sweep.chunk import transient_index
    from ukgen.analysis.sweep.sampling import initial_states, sample

    kernel_for(ctx)
    idx = np.arange(chunk)
    values, dq, dqd = sample(ctx.spec, 0, idx)
    y0 = initial_states(ctx.spec, ctx.alpha0, dq, dqd)
    t0 = time.perf_counter()
    run_chunk_c(ctx, idx, values, y0, steps, dt, max(1, steps // 400), transient_index(steps, dt, steps * dt))
    return chunk * steps / (time.perf_counter() - t0)


def dask_rate(spec, workers: int, samples: int, chunk: int, t_final: float) -> tuple[float, float]:
    """(plant-steps/s of a warmed campaign, the cluster's start-up + warm-up in s) on a LocalCluster."""
    from dask.distributed import LocalCluster

    from ukgen.analysis.sweep.run import sweep

    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                      silence_logs=40) as cluster:
        addr = cluster.scheduler_address
        sweep(spec, 4 * workers, engine="dask", scheduler=addr, chunk=1, t_final=0.01, progress=False)  # warm-up
        warm = time.perf_counter() - t0
        res = sweep(spec, samples, engine="dask", scheduler=addr, chunk=chunk, t_final=t_final, progress=False)
    s = res.summary
    assert s["samples_done"] == samples and s["workers"] == workers
    return s["plant_steps"] / s["wall_time_s"], warm


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "formation_random.yaml"))
    ap.add_argument("--chunk", type=int, default=1000, help="chunk of the Dask figure")
    ap.add_argument("--chunks", default="1000,2000,4000",
                    help="chunk sizes of the batched NumPy and C figures (comma-separated)")
    ap.add_argument("--t-final", type=float, default=0.5)
    ap.add_argument("--single", type=int, default=5, help="samples of the single-plant loop")
    ap.add_argument("--dask-samples", type=int, default=4000)
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (best of each is reported)")
    a = ap.parse_args()

    import ukgen
    from ukgen.analysis.sweep.run import horizon
    from ukgen.analysis.sweep.chunk import context_for
    from ukgen.sim.simulation import generated_controller

    spec = ukgen.load(a.spec).spec
    ctx = context_for(spec.text, spec.file)
    ctx.ctrl = generated_controller(spec, "numpy")
    T, dt, steps = horizon(spec, a.t_final, None)
    print(f"# ukgen sweep speed: {spec.name}, {steps} steps of dt = {dt:g} s, {os.cpu_count()} CPU(s), "
          f"load average {os.getloadavg()[0]:.2f} at the start")
    chunks = [int(c) for c in a.chunks.split(",")]
    rb = dict.fromkeys(chunks, 0.0)
    rc = dict.fromkeys(chunks, 0.0)
    r1 = r1s = 0.0
    for _ in range(a.rounds):  # interleaved, best of each: a busy machine slows all alike
        for c in chunks:
            rb[c] = max(rb[c], batched(ctx, c, steps, dt))
            rc[c] = max(rc[c], c_kernel(ctx, c, steps, dt))
        x, y = single(ctx, a.single, steps, dt)
        r1, r1s = max(r1, x), max(r1s, y)
    print(f"single-plant loop (ukgen simulate's run_rk4), {a.single} samples: {r1:,.0f} plant-steps/s loop only, "
          f"{r1s:,.0f} with the per-sample plant set-up (best of {a.rounds} interleaved rounds, as every figure)")
    print("| chunk | batched NumPy plant-steps/s | batched / single (loop only, with set-up) [>= 100x] "
          "| C kernel plant-steps/s | C / batched [>= 10x] | C / single |")
    print("|---|---|---|---|---|---|")
    for c in chunks:
        print(f"| {c} | {rb[c]:,.0f} | {rb[c] / r1:.1f}x, {rb[c] / r1s:.1f}x | {rc[c]:,.0f} | {rc[c] / rb[c]:.1f}x "
              f"| {rc[c] / r1:.0f}x |")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    if not a.no_dask:
        chunk = a.chunk  # the same batch size as the local figure: the ratio is the engine's
        d1, w1 = dask_rate(spec, 1, a.dask_samples, chunk, T)
        d2, w2 = dask_rate(spec, 2, a.dask_samples, chunk, T)
        print(f"dask, {a.dask_samples} plants in chunks of {chunk}: 1 worker {d1:,.0f} plant-steps/s, "
              f"2 workers {d2:,.0f} plant-steps/s (start-up + warm-up {w1:.1f} s / {w2:.1f} s, not timed)")
        print(f"ratio dask 2 workers / 1 worker: {d2 / d1:.2f}x   [target >= 1.6x]")


if __name__ == "__main__":
    main()
