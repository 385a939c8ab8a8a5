"""What each speed-up of the C chunk kernel buys (issue 16): the kernel as built against the same kernel
without one of them, interleaved rounds in one process, CPU time (printed, never asserted).

    .venv/bin/python bench/sweep_c_ab.py [--spec specs/formation_random.yaml] [--rounds 12] [--chunk 500]

Variants: ``now`` (as ``ukgen sweep --controller c`` builds it); ``division`` (the true plant's constant
diagonal mass divided, not multiplied by its reciprocal); ``no_osc`` (no oscillator rotations: libm
sin/cos at every RK4 stage time); ``errno`` (without -fno-math-errno). Prints each variant's median
plant-steps/s and now / variant.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import re
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "formation_random.yaml"))
    ap.add_argument("--rounds", type=int, default=12)
    ap.add_argument("--chunk", type=int, default=500)
    ap.add_argument("--t-final", type=float, default=0.5)
    a = ap.parse_args(argv)

    import ukgen.analysis.sweep.c_kernel as ck
    import ukgen.codegen.plant_c as pc
    from ukgen.analysis.sweep.c_kernel import ChunkKernel, chunk_sources

    src = chunk_sources(a.spec)
    name = src.name
    files = dict(src.files)
    plant = files[f"{name}_plant.c"]
    files[f"{name}_plant.c"] = re.sub(r"\) \* \(1\.0 / (mass_\d+_\d+)\);", r") / \1;", plant)
    variants = {"now": ChunkKernel(src)}
    if files[f"{name}_plant.c"] != plant:
        variants["division"] = ChunkKernel(dataclasses.replace(src, files=tuple(sorted(files.items()))))
    orig = pc.find_oscillators
    pc.find_oscillators = lambda *args: []
    try:
        no_osc = chunk_sources(a.spec)
    finally:
        pc.find_oscillators = orig
    if no_osc.files != src.files:
        variants["no_osc"] = ChunkKernel(no_osc)
    for k in variants.values():
        k.compile()
    flags = ck.KERNEL_FLAGS
    ck.KERNEL_FLAGS = tuple(f for f in flags if f != "-fno-math-errno")
    try:
        variants["errno"] = ChunkKernel(src)
        variants["errno"].compile()
    finally:
        ck.KERNEL_FLAGS = flags
    print(f"spec {a.spec}: variants {', '.join(variants)}; chunk {a.chunk} x {a.t_final} s; "
          f"load average {os.getloadavg()[0]:.2f}")
    rates: dict[str, list[float]] = {k: [] for k in variants}
    for k in variants.values():
        k.run(batch=10, t_final=0.01)
    steps = ck.horizon_steps(a.t_final, src.dt)
    for _ in range(a.rounds):
        for label, k in variants.items():
            c0 = time.process_time()
            k.run(batch=a.chunk, t_final=a.t_final)
            rates[label].append(a.chunk * steps / (time.process_time() - c0))
    med = {k: statistics.median(v) for k, v in rates.items()}
    for k in variants:
        print(f"{k:9s} median {med[k]:,.0f} plant-steps/s   now / {k} = {med['now'] / med[k]:.3f}")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
