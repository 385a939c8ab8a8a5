"""``ukgen build``: generate the C99 and NumPy controllers for specs."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ukgen.cli.main import command, path_arg
from ukgen.codegen.build import BACKENDS, TARGETS
from ukgen.core.errors import UkgenError
from ukgen.core.fsutil import check_output_dir
from ukgen.spec.floatrange import check_float_range
from ukgen.system import System, load

def parse_targets(text: str) -> tuple[str, ...]:
    """``--target``: comma-separated names from TARGETS (at least one; no empty or unknown item)."""
    items = [t.strip() for t in text.split(",")]
    bad = [t for t in items if t not in TARGETS]
    if bad:
        raise argparse.ArgumentTypeError(
            f"{'empty target' if bad[0] == '' else f'unknown target {bad[0]!r}'} in {text!r} "
            f"(comma-separated: {', '.join(TARGETS)})")
    return tuple(dict.fromkeys(items))


def _add(p: argparse.ArgumentParser) -> None:
    p.add_argument("specs", nargs="+", help="spec files (YAML)")
    p.add_argument("-o", "--out", type=path_arg, default="generated", help="output folder (default generated/)")
    p.add_argument("--target", type=parse_targets, default=None,
                   help="comma-separated targets: c, numpy (default both; c with --backend casadi)")
    p.add_argument("--precision", choices=["double", "float"], default="double")
    p.add_argument("--backend", choices=list(BACKENDS), default="ukgen",
                   help="ukgen's own emitters, or CasADi's code generator (C only, a cross-check)")
    p.add_argument("--check", action="store_true", help="regenerate in memory; fail with a diff if files differ")


@command("build", "generate the C99 and NumPy controllers for specs")(_add)
def _run(args: argparse.Namespace) -> int:
    targets = args.target or (("c",) if args.backend == "casadi" else TARGETS)
    if args.backend == "casadi" and targets != ("c",):
        raise UkgenError("--backend casadi generates C only (use --target c)")
    if not args.check:
        check_output_dir(args.out)
    systems: dict[str, tuple[str, System]] = {}
    seen: set[Path] = set()
    failed = 0
    for spec in args.specs:
        if Path(spec).resolve() in seen:  # the same file twice: build it once
            continue
        seen.add(Path(spec).resolve())
        system = load(spec)  # each spec is read and parsed once
        if args.precision == "float":  # a number float cannot hold, at its line (before the derivation)
            check_float_range(system.spec)
        name = system.name
        if name in systems:  # the second would silently replace the first one's files
            raise UkgenError(f"{spec}: spec name {name!r} is also the name of {systems[name][0]}; "
                             f"both would write {Path(args.out) / name}/")
        systems[name] = (spec, system)
        if not args.check:
            check_output_dir(Path(args.out) / name)  # before the (slow) generation, not after it
    for spec, system in systems.values():
        folder, problems = system.build(args.out, targets, args.precision, args.backend, args.check)
        if problems:
            failed += 1
            for pr in problems:
                print(pr, file=sys.stderr)
        else:
            print(f"{spec}: {'up to date' if args.check else 'wrote'} {folder}/")
    return 1 if failed else 0
