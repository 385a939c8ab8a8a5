"""``ukgen check``: feasibility, rank and domain analysis of specs before any code runs."""
from __future__ import annotations

import argparse
import json
import sys

from ukgen.cli.main import command, nonnegative_int, positive_int
from ukgen.core.errors import SpecError


def _add(p: argparse.ArgumentParser) -> None:
    p.add_argument("specs", nargs="+", help="spec files (YAML)")
    p.add_argument("--format", choices=["text", "json"], default="text",
                   help="text, or json: one object per spec, one per line (default text)")
    p.add_argument("--t-samples", type=positive_int, default=21,
                   help="times over [0, t_final] at which time-dependent rows are checked (default 21)")
    p.add_argument("--starts", type=positive_int, default=20,
                   help="seeded random starts of the IPOPT search, besides q0 (default 20)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the random starts (default 0)")
    p.add_argument("--strict", action="store_true", help="exit with status 1 on any warning too")


@command("check", "will this constraint set work? feasibility, rank and domain analysis (IPOPT)")(_add)
def _run(args: argparse.Namespace) -> int:
    from ukgen.analysis.check.run import check_file
    from ukgen.analysis.check.report import format_text

    status = 0
    for path in args.specs:
        try:
            rep = check_file(path, t_samples=args.t_samples, starts=args.starts, seed=args.seed)
        except SpecError as exc:
            print(f"ukgen: error: {exc}", file=sys.stderr)
            status = 2
            continue
        if args.format == "json":
            sys.stdout.write(json.dumps(rep.as_dict(), allow_nan=False, default=_finite) + "\n")
        else:
            sys.stdout.write(format_text(rep))
        sys.stdout.flush()
        if status < 2 and (not rep.feasible or (args.strict and rep.warnings)):
            status = 1
    return status


def _finite(x: object) -> object:  # pragma: no cover - json.dumps only calls it for unknown types
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")
