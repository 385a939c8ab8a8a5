"""``ukgen sweep``: a robustness campaign over a spec's random uncertainty set (see ukgen.analysis.sweep.run)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ukgen.cli.main import command, nonnegative_int, path_arg, positive_float, positive_int
from ukgen.core.fsutil import check_output_dir, staged_folder


def _count(text: str) -> int:
    return 0 if text == "0" else positive_int(text)


def _address(text: str) -> str:
    """``--scheduler``: not empty (dask would say 'missing port number in address' of nothing)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty address (give the scheduler's tcp://host:port)")
    return text


def _add(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", help="spec file (YAML) with uncertainty.random (and optionally uncertainty.initial)")
    p.add_argument("--samples", type=positive_int, required=True, help="number of sampled plants N")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed S: plant i draws from numpy.random.SeedSequence(S).spawn(N)[i] (default 0)")
    p.add_argument("--engine", choices=["local", "dask"], default="local",
                   help="local: in this process (default); dask: a LocalCluster of --workers processes, or the "
                        "cluster at --scheduler")
    p.add_argument("--workers", type=positive_int, default=None, help="dask LocalCluster worker processes")
    p.add_argument("--scheduler", type=_address, default=None, metavar="ADDR",
                   help="address of a running dask scheduler (tcp://host:port)")
    p.add_argument("--chunk", type=positive_int, default=None,
                   help="plants integrated together in one batch (default: numpy 4000, fewer for large systems; c 1000; on dask at most about N / (4 K))")
    p.add_argument("--controller", choices=["numpy", "c"], default="numpy",
                   help="numpy: the generated NumPy module on a batch; c: the C chunk kernel (default numpy)")
    p.add_argument("--t-final", type=positive_float, default=None, help="horizon in s (default: the spec's)")
    p.add_argument("--dt", type=positive_float, default=None, help="control period in s (default: the spec's)")
    p.add_argument("--beta-tol", type=positive_float, default=1e-2,
                   help="a plant passes when max ||beta|| after the transient is <= this (default 1e-2)")
    p.add_argument("--worst", type=_count, default=0, metavar="K",
                   help="re-simulate the K worst plants in full (trajectory CSV + the usual PNGs)")
    p.add_argument("--out", type=path_arg, default=None, help="output folder (default out/<name>_sweep/)")
    p.add_argument("--no-plots", action="store_true", help="write only the CSVs and summary.json")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar over chunks on stderr (default: when stderr is a terminal)")


@command("sweep", "Monte-Carlo campaign: N sampled plants of the random uncertainty set in closed loop")(_add)
def _run(args: argparse.Namespace) -> int:
    from ukgen.analysis.sweep.run import sweep
    from ukgen.analysis.sweep.output import resimulate_worst, write_outputs
    from ukgen.core.errors import UkgenError
    from ukgen.system import load

    system = load(args.spec)
    if args.engine == "local" and (args.workers is not None or args.scheduler is not None):
        raise UkgenError("--workers and --scheduler need --engine dask")
    out = Path(args.out) if args.out else Path("out") / f"{system.name}_sweep"
    check_output_dir(out)
    res = sweep(system.spec, args.samples, seed=args.seed, engine=args.engine, workers=args.workers,
                scheduler=args.scheduler, chunk=args.chunk, controller=args.controller, t_final=args.t_final,
                dt=args.dt, beta_tol=args.beta_tol, progress=args.progress)
    with staged_folder(out) as stage:
        staged = write_outputs(res, stage, plots=not args.no_plots)
    s = res.summary
    q = s.get("beta_norm_max_after_transient") or {}
    print(f"{args.spec}: {s['samples_done']}/{s['samples_requested']} plants "
          f"({s['engine']}, {s['workers']} worker(s), chunk {s['chunk']}, seed {s['seed']})"
          f"{' INTERRUPTED' if s['interrupted'] else ''}")
    print(f"  completed {s['completed']}, blown up {s['blown_up']}; within beta tol {s['beta_tol']:g} after "
          f"t = {s['transient_end']:g} s: {s['within_tol']} ({_pct(s['fraction_within_tol'])})")
    print(f"  max ||beta|| after the transient: median {_g(q.get('p50'))}, 95 % {_g(q.get('p95'))}, "
          f"max {_g(q.get('max'))}" + (f"; worst plant {s['worst']['index']}" if "worst" in s else ""))
    print(f"  {s['plant_steps']} plant-steps in {s['wall_time_s']:g} s: "
          f"{_g(s['throughput_plant_steps_per_s'])} plant-steps/s")
    print(f"  wrote {', '.join(str(out / p.name) for p in staged.values())}")
    if args.worst and not s["interrupted"]:
        folders = resimulate_worst(res, args.worst, out, controller=args.controller, plots=not args.no_plots)
        print(f"  worst {len(folders)} re-simulated: {', '.join(str(f) for f in folders)}")
    if s["interrupted"]:
        print("ukgen: sweep interrupted: wrote the finished chunks", file=sys.stderr)
        return 130
    return 0


def _g(x) -> str:
    return "n/a" if x is None else f"{x:.3g}"


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"
