#!/usr/bin/env python
"""ukgen benchmarks: per-call cost of the generated controllers against CasADi and naive SymPy,
op counts, NumPy throughput, and how ``ukgen build`` scales with the number of robots.

    python bench/run.py            # full run (a few minutes), prints markdown tables
    python bench/run.py --quick    # smoke run (seconds): fewer rounds, paper's spec only, N = 2, 4
    python bench/run.py --json out.json --profile
    python bench/run.py --quick --families ops,python   # only some measurement families

All ratios are measured in one run: the C implementations are linked into one program
and timed in interleaved rounds (median reported); the Python cases likewise. Nothing
here asserts on timings; targets are printed as PASS/FAIL with the measured numbers.
See docs/performance.md.
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if sys.path and sys.path[0] and Path(sys.path[0]).resolve() == ROOT / "bench":
    sys.path[0] = str(ROOT)  # run as a script (python bench/run.py): import bench.*, not bench/'s modules bare
elif str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.common import jsonable, log, verdict  # noqa: E402
from bench.context import Context, Family  # noqa: E402
from bench.environment import environment, header  # noqa: E402

# The measurement families, in the order they run and print. To add one, write a module
# bench/NAME.py that defines ``FAMILY = Family(name, summary, run[, add_arguments])`` (see
# bench/context.py: ``run(ctx)`` prints its section through ``ctx.emit``, stores numbers in
# ``ctx.report`` and appends (label, ok, measured) to ``ctx.targets``), and add NAME here.
FAMILY_MODULES = ("cpercall", "opcounts", "pybench", "scaling")


def load_families() -> list[Family]:
    """The ``FAMILY`` of every module in :data:`FAMILY_MODULES`, in that order."""
    return [importlib.import_module(f"bench.{m}").FAMILY for m in FAMILY_MODULES]


def parser(families: list[Family]) -> argparse.ArgumentParser:
    epilog = "families (--families, default all):\n" + "\n".join(f"  {f.name:<9} {f.summary}" for f in families)
    ap = argparse.ArgumentParser(description=__doc__, epilog=epilog, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smoke run: few rounds, the paper's spec, N = 2, 4")
    ap.add_argument("--rounds", type=int, help="interleaved rounds (default 31, quick 3)")
    ap.add_argument("--target-ms", type=float, help="duration of one C measurement (default 10, quick 2)")
    ap.add_argument("--families", help="comma-separated families to run (default: all, in the order below)")
    ap.add_argument("--no-scaling", action="store_true", help="skip the scaling run")
    ap.add_argument("--workdir", help="keep generated files and programs here (default: a temporary folder)")
    ap.add_argument("--json", help="also write all measurements to this JSON file")
    for fam in families:
        if fam.add_arguments is not None:
            fam.add_arguments(ap)
    return ap


def select(families: list[Family], args: argparse.Namespace, ap: argparse.ArgumentParser) -> list[Family]:
    """The families named by ``--families`` (all by default), without scaling under ``--no-scaling``."""
    names = [f.name for f in families]
    wanted = [x.strip() for x in args.families.split(",") if x.strip()] if args.families else names
    unknown = [x for x in wanted if x not in names]
    if unknown:
        ap.error(f"unknown families {', '.join(unknown)} (known: {', '.join(names)})")
    if args.no_scaling:
        wanted = [x for x in wanted if x != "scaling"]
    return [f for f in families if f.name in wanted]


def main(argv: list[str] | None = None) -> int:
    families = load_families()
    ap = parser(families)
    args = ap.parse_args(argv)
    selected = select(families, args, ap)
    quick = args.quick
    rounds = args.rounds or (3 if quick else 31)
    target_ms = args.target_ms or (2.0 if quick else 10.0)
    with tempfile.TemporaryDirectory(prefix="ukgen-bench-") as tmp:
        workdir = Path(args.workdir).resolve() if args.workdir else Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)

        def emit(s: str = "") -> None:
            print(s, flush=True)

        ctx = Context(args, quick, rounds, target_ms, workdir, emit)
        env = environment(quick, rounds, target_ms)
        ctx.report["environment"] = env
        for line in header(env):
            emit(line)
        for fam in selected:
            fam.run(ctx)
        if ctx.targets:
            emit("## Targets")
            emit()
            for label, ok, measured in ctx.targets:
                emit(f"- {verdict(ok)}  {label}: {measured}")
            emit()
    if args.json:
        from ukgen.core.fsutil import write_file  # atomic, never through a symlink

        write_file(args.json, json.dumps(jsonable(ctx.report), indent=1))
        log(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
