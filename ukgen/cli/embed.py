"""``ukgen embed-check``: cross-build, QEMU run and footprint report of a spec's C."""
from __future__ import annotations

import argparse
import json
import sys

from ukgen.cli.main import command, path_arg, positive_int
from ukgen.core.fsutil import check_output_dir
from ukgen.embedded.check import embed_check, format_report
from ukgen.spec.floatrange import check_float_range
from ukgen.spec.loader import load_spec

# --------------------------------------------------------------------------- CLI


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", help="spec file (YAML)")
    p.add_argument("--precision", choices=["float", "double"], default="float",
                   help="real type of the generated C (default float, the Cortex-M4F's FPU precision)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--states", type=positive_int, default=32, help="valid states the QEMU run evaluates (default 32)")
    p.add_argument("--no-qemu", action="store_true", help="only build and analyse, do not run on QEMU")
    p.add_argument("--keep", type=path_arg, metavar="DIR", help="build in DIR and keep the image, map, .su and .ci files")


def run(args: argparse.Namespace) -> int:
    spec = load_spec(args.spec)  # the spec's own errors first, before the toolchain's
    if args.precision == "float":  # a number float cannot hold, at its line
        check_float_range(spec)
    if args.keep is not None:
        check_output_dir(args.keep, "--keep folder")  # before the build, not after it
    rep = embed_check(args.spec, args.precision, nstates=args.states, run_qemu=not args.no_qemu,
                      workdir=args.keep)
    if args.json:
        json.dump(rep.to_json(), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(format_report(rep))
    return 0 if not rep.errors else 1


command("embed-check", "cross-compile the generated C for a Cortex-M4F, run it on QEMU and report "
        "flash, RAM, worst-case stack and op counts")(add_args)(run)
