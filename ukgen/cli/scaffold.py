"""``ukgen scaffold``: write a starting spec."""
from __future__ import annotations

import argparse
import sys

from ukgen.cli.main import command, positive_int
from ukgen.core.errors import UkgenError
from ukgen.core.fsutil import check_output_file, write_file
from ukgen.core.limits import MAX_ROBOTS
from ukgen.spec.scaffold import TOPOLOGIES, scaffold_formation

GUARANTEES = """N point-mass robots with spacing bands and arrival targets.

What every scaffold guarantees (written as comments at the top of the spec too):
  targets: the initial formation translated; every band distance is the same at
  q0 and where the formation arrives (1.43..2.48, inside the band (1, 4) and off
  its centre, where the band row vanishes); all robots start with one velocity.
  chain, ring: arrivals on every second robot, so sigma_min of the row-normalised
  A is >= sqrt((1 - c)/6) (>= 0.15 at q0, >= 0.22 from N = 6) for every N, at q0 and on the target
  set, whatever the arrival directions (c: |cos| of the band angle at a robot
  without arrival, written into the spec).
  grid: square lattice, arrivals on row 0 and column 0: full row rank at q0 and
  on the translation to the targets; sigma_min decays like N^-0.7 (0.041 at
  N = 64, 0.0055 at N = 1024)."""

def _add(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="kind", required=True)
    f = sub.add_parser("formation", help="N point-mass robots with spacing bands and arrival targets",
                       description=GUARANTEES, formatter_class=argparse.RawDescriptionHelpFormatter)
    f.add_argument("--robots", type=positive_int, required=True, help="number of robots N (>= 2)")
    f.add_argument("--topology", choices=list(TOPOLOGIES), default="chain",
                   help="neighbour pairs that get a spacing band (default chain)")
    f.add_argument("--dim", type=int, choices=[2, 3], default=2, help="plane or space (default 2)")
    f.add_argument("-o", "--out", help="output file (default: standard output)")
    f.add_argument("--name", help="spec name (default formation_<topology>_<N>_<dim>d)")


@command("scaffold", "write a starting spec (a formation of N robots on a chain, ring or grid)")(_add)
def _run(args: argparse.Namespace) -> int:
    if args.robots > MAX_ROBOTS:  # the spec loader's limit: a larger scaffold would not load
        raise UkgenError(f"--robots {args.robots}: a formation has at most {MAX_ROBOTS} robots "
                         "(see 'Limits' in the README)")
    if args.out:
        check_output_file(args.out)
    text = scaffold_formation(args.robots, args.topology, args.dim, args.name)
    if args.out:
        write_file(args.out, text)
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0
