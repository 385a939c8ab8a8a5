"""``ukgen scaffold``: write a starting spec."""
from __future__ import annotations

import argparse
import sys

from ukgen.cli.main import command, path_arg, positive_int
from ukgen.core.errors import UkgenError
from ukgen.core.fsutil import check_output_file, write_file
from ukgen.core.limits import MAX_ROBOTS
from ukgen.spec.scaffold import MODELS, TOPOLOGIES, scaffold_formation

GUARANTEES = """N robots with spacing bands and servo rows that move the formation to its targets.

What every scaffold guarantees (written as comments at the top of the spec too):
  k = n: the rows fix every robot's motion, and A is square and invertible at q0.
  targets: the initial formation translated; every servo has the same gain and
  offset and every robot the same velocity, so the nominal motion is that
  translation, along which A(q(t)) = A(q0): the margin below holds at q0, on
  the way and at the targets. Every band spacing is 2 there (inside the band
  (1, 4), off its centre 2.92 where the band row vanishes).
  chain, ring: pins (x and y servos) on r1, r3, ..., the others held by two
  bands at right angles; sigma_min of the row-normalised A >= 0.34 for every N
  (0.541 chains; rings 0.348 at N = 3, >= 0.35 from N = 4, 0.54 at 1024).
  grid: square lattice, one x servo per lattice row and one y servo per column;
  sigma_min decays like N^-0.4 (0.354 at N = 16, 0.214 at 64, 0.121 at 256).
  --model unicycle: differential-drive robots (wheel torques with limits, the
  no-slip row as a plant constraint); the same rows act on each robot's reference
  point, and each robot starts facing its target."""

def _add(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="kind", required=True)
    f = sub.add_parser("formation", help="N robots with spacing bands and servo rows to their targets",
                       description=GUARANTEES, formatter_class=argparse.RawDescriptionHelpFormatter)
    f.add_argument("--robots", type=positive_int, required=True, help="number of robots N (>= 2)")
    f.add_argument("--topology", choices=list(TOPOLOGIES), default="chain",
                   help="neighbour pairs that get a spacing band (default chain)")
    f.add_argument("--dim", type=int, choices=[2, 3], default=2, help="plane or space (default 2)")
    f.add_argument("--model", choices=list(MODELS), default="point",
                   help="point: point masses pushed by forces (default); unicycle: differential-drive robots "
                        "(issue 17 shorthand: wheel torques, no slip, rows on the reference point; --dim 2)")
    f.add_argument("-o", "--out", type=path_arg, help="output file (default: standard output)")
    f.add_argument("--name", help="spec name (default formation_<topology>_<N>_<dim>d)")


@command("scaffold", "write a starting spec (a formation of N robots on a chain, ring or grid)")(_add)
def _run(args: argparse.Namespace) -> int:
    if args.robots > MAX_ROBOTS:  # the spec loader's limit: a larger scaffold would not load
        raise UkgenError(f"--robots {args.robots}: a formation has at most {MAX_ROBOTS} robots "
                         "(see 'Limits' in the README)")
    if args.out is not None:
        check_output_file(args.out)
    text = scaffold_formation(args.robots, args.topology, args.dim, args.name, args.model)
    if args.out is not None:
        write_file(args.out, text)
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0
