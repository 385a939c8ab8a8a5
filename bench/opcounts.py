"""Family ``ops``: operation counts after CSE of ukgen, CasADi (with and without its CSE) and naive SymPy.

Counts only, nothing timed except the naive SymPy build. With the ``c`` family in the same
run the counts come from the implementations it made; alone, they are made here.
"""
from __future__ import annotations

from bench.common import PAPER, table
from bench.context import Context, Family
from bench.specbench import SpecBench


def row(sb: SpecBench) -> list[object]:
    info = sb.op_counts(naive_too=sb.path == PAPER)
    return [sb.name, info["n"], info["k"], info["ops_ukgen"], info["casadi_ops"], info["casadi_instructions"],
            info["casadi_cse_ops"], f"{info['ops_ukgen'] / info['casadi_ops']:.2f}"]


def run(ctx: Context) -> None:
    emit = ctx.emit
    rows = ctx.each_spec(row)
    emit("## Operation counts after CSE")
    emit()
    emit(table(["spec", "n", "k", "ukgen ops", "CasADi ops", "CasADi n_instructions", "CasADi cse=True ops",
                "ukgen / CasADi ops"], rows))
    emit()
    p = ctx.paper().op_counts(naive_too=True)
    emit(f"Naive SymPy for {p['name']}: {p['naive_tree_ops']:,} ops as one tree (no CSE), "
         f"{p['ops_sympy_cse']:,} after sympy.cse; built in {p['naive_build_seconds']:.1f} s, "
         f"C file {p['sympy_cse_c_bytes']:,} B with CSE, {p['sympy_nocse_c_bytes']:,} B without.")
    emit("ukgen ops: `ukgen.codegen.build.plan_for(spec).op_count()` (straight-line kernel, sparse products, the "
         "written-out k x k solves and tau, after CSE; the looped fallback routine is not counted). CasADi ops: SX "
         "instructions of the controller Function other than input, output and constant "
         "(`n_instructions()` counts those too). Naive SymPy: ukgen's op counter on the sympy.cse output.")
    emit()


FAMILY = Family("ops", "operation counts after CSE (ukgen, CasADi, naive SymPy)", run)
