"""``ukgen derive``: print A, b, c; ``--check`` cross-checks SymPy against CasADi."""
from __future__ import annotations

import argparse
import sys

from ukgen.cli.main import command, positive_int


def _add_derive(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", help="spec file (YAML)")
    p.add_argument("--format", choices=["text", "latex", "json"], default="text")
    p.add_argument("--check", action="store_true", help="cross-check SymPy against CasADi at random valid states")
    p.add_argument("--states", type=positive_int, default=200, help="states for --check (default 200)")


@command("derive", "derive A, b, c symbolically and print them")(_add_derive)
def _run_derive(args: argparse.Namespace) -> int:
    from ukgen.symbolic.derivation import derive_file
    from ukgen.symbolic.derivation import to_json, to_latex, to_text

    d = derive_file(args.spec)
    out = {"text": to_text, "latex": to_latex, "json": to_json}[args.format](d)
    sys.stdout.write(out)
    if args.check:
        from ukgen.symbolic.casadi_check import check_against_casadi

        rep = check_against_casadi(d, args.states)
        tol = 1e-10
        status = "ok" if rep.worst <= tol and rep.states > 0 else "FAILED"
        print(f"check: SymPy vs CasADi at {rep.states} valid states: max relative error "
              f"A {rep.max_rel_A:.2e}, b {rep.max_rel_b:.2e}, c {rep.max_rel_c:.2e} (tolerance {tol:g}): {status}",
              file=sys.stderr)
        return 0 if status == "ok" else 1
    return 0
