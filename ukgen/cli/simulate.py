"""``ukgen simulate``: closed-loop simulation of a spec's true plant with its generated controller."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ukgen.analysis.check.run import precheck_line
from ukgen.cli.main import command, path_arg, positive_float
from ukgen.core.errors import UkgenError
from ukgen.core.fsutil import check_output_dir, staged_folder
from ukgen.sim.report import summary_lines, write_outputs
from ukgen.sim.simulation import CONTROLLERS, INTEGRATORS, generated_controller, simulate
from ukgen.system import load


def _add(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", help="spec file (YAML)")
    p.add_argument("--controller", choices=list(CONTROLLERS), default="numpy",
                   help="which generated controller drives the plant: the NumPy module or the C (compiled with "
                        "the system compiler); default numpy")
    p.add_argument("--t-final", type=positive_float, default=None, help="horizon in s (default: the spec's simulation.t_final)")
    p.add_argument("--dt", type=positive_float, default=None,
                   help="control period / output step in s (default: the spec's simulation.dt)")
    p.add_argument("--plant", choices=["builtin", "mujoco"], default=None,
                   help="builtin: the spec's own true plant (default); mujoco: a MuJoCo model (--mjcf, or "
                        "simulation.mujoco.model in the spec) as an independent physics plant")
    p.add_argument("--mjcf", type=path_arg, default=None, metavar="MODEL.xml",
                   help="the MuJoCo model (MJCF) for --plant mujoco (implies it); the spec's simulation.mujoco.map "
                        "still applies")
    p.add_argument("--integrator", choices=list(INTEGRATORS), default="rk4",
                   help="rk4: fixed step, control held over each step (zero-order hold); rk45: scipy adaptive, "
                        "controller evaluated inside the right-hand side (default rk4)")
    p.add_argument("--drop", nargs="+", action="extend", default=[], metavar="NAME",
                   help="remove these constraints before generating the controller (all of them: tau = 0)")
    p.add_argument("--out", type=path_arg, default=None, help="output folder (default out/<name>/)")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 1 when any event happened or the run did not complete")
    p.add_argument("--no-compare", action="store_true",
                   help="skip the comparison run without constraints (tau = 0) used in distance.png and paths.png")
    p.add_argument("--no-plots", action="store_true", help="write only trajectory.csv and summary.json")
    p.add_argument("--tau-limit", type=positive_float, default=None, metavar="TAU",
                   help="force_growth event when the largest |tau_j| exceeds TAU (default: the spec's "
                        "simulation.tau_limit, if any)")


def _fmt(x) -> str:
    return "n/a" if x is None else f"{x:.3g}"


def _plant(args: argparse.Namespace, system):
    """None (the built-in plant) or the MuJoCo plant of ``--plant mujoco`` / ``--mjcf``."""
    if args.plant == "builtin" and args.mjcf is not None:
        raise UkgenError("--mjcf is for the MuJoCo plant: drop it or use --plant mujoco")
    if args.plant != "mujoco" and args.mjcf is None:
        return None
    from ukgen.sim.mujoco_plant import MujocoPlant

    return MujocoPlant.from_spec(system.spec, args.mjcf)


@command("simulate", "simulate the true plant in closed loop with the generated controller")(_add)
def _run(args: argparse.Namespace) -> int:
    started = time.perf_counter()  # summary.json's wall_time_total_s counts from here
    system = load(args.spec)  # read and parsed once
    check_output_dir(args.out or Path("out") / system.name)  # before the run, not after it
    plant = _plant(args, system)
    line = precheck_line(system, args.drop)  # fast path of `ukgen check`: initial and steady state
    if line:
        print(line, flush=True)
    # the controller's generated files from the per-user cache when this spec was generated before by this
    # ukgen (ukgen.sim.gencache, keyed by content); with --drop, simulate() generates the reduced one
    ctrl = None if args.drop else generated_controller(system.spec, args.controller, system=system)
    res = simulate(system.spec, controller=args.controller, t_final=args.t_final, dt=args.dt,
                   integrator=args.integrator, drop=args.drop, progress=None, plant=plant,
                   tau_limit=args.tau_limit, derivation=system.derive(), ctrl=ctrl)
    inner = res.summary.setdefault("wall_time_phases_s", {})
    inner_cpu = res.summary.setdefault("cpu_time_phases_s", {})
    # loading, the precheck, the derivation and the code generation (System does them before the run)
    res.summary["wall_time_phases_s"] = {
        "load_derive_generate": round(time.perf_counter() - started - sum(inner.values()), 3), **inner}
    res.summary["cpu_time_phases_s"] = {  # from the process start: imports included
        "load_derive_generate": round(time.process_time() - sum(inner_cpu.values()), 3), **inner_cpu}
    if ctrl is not None:  # whether load_derive_generate skipped the synthesis and emitters (ukgen.sim.gencache)
        res.summary["generated_files_from_cache"] = bool(getattr(ctrl, "generated_files_from_cache", False))
    compare = None
    wants_compare = res.constraints and (res.bands or res.robots)
    if wants_compare and not args.no_compare:
        compare = system.simulate(controller=args.controller, t_final=args.t_final, dt=args.dt,
                                  integrator=args.integrator, drop=res.constraints + res.dropped, progress=False,
                                  plant=plant, vectorized_plant=True)
    out = Path(args.out) if args.out else Path("out") / res.name
    check_output_dir(out)
    with staged_folder(out) as stage:  # all files appear together (or none), never through a symlink
        staged = write_outputs(res, stage, compare, plots=not args.no_plots, started=started)
    files = {key: out / path.name for key, path in staged.items()}
    s = res.summary
    print("\n".join(summary_lines(s, args.spec)))
    if s.get("plant") == "mujoco":
        mj = s["mujoco"]
        print(f"  plant: MuJoCo {mj['mujoco_version']} model {mj['model']}, {mj['substeps']} step(s) of "
              f"{mj['timestep']:g} s ({mj['integrator']}) per control step"
              + (f"; note: {mj['note']}" if mj["note"] else ""))
    print(f"  wrote {', '.join(str(p) for p in files.values())}")
    if args.strict and (s["events"] or not res.completed):
        print(f"ukgen: simulate --strict: {len(s['events'])} event(s)"
              f"{'' if res.completed else ', run did not complete'}", file=sys.stderr)
        return 1
    return 0
