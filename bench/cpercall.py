"""Family ``c``: per-call time of every C implementation of ``NAME_control``, linked into one program.

For each spec (the paper's only with ``--quick``): ukgen C (double), CasADi C through
ukgen's backend, CasADi C with ``cse=True``; for the paper's spec also ukgen C (float)
and the naive SymPy C (with and without sympy.cse). Prints throughput and latency with
paired ratios, instructions per call (callgrind, when installed) and the agreement of tau
between the implementations; targets: ukgen C <= 0.7x CasADi C on the paper's spec, and
not slower than CasADi C on any spec.
"""
from __future__ import annotations

import time

import numpy as np

from bench import cbench
from bench.common import PAPER, fmt_ns, log, table
from bench.context import Context, Family
from bench.specbench import SpecBench

Times = dict[str, dict[str, float]]
Checks = dict[str, list[tuple[int, list[float]]]]


def groups(impls: list[cbench.CImpl]) -> dict[str, list[cbench.CImpl]]:
    """Implementations by group, in order; a group's first one is its reference."""
    out: dict[str, list[cbench.CImpl]] = {}
    for im in impls:
        out.setdefault(im.group, []).append(im)
    return out


def casadi_key(group: list[cbench.CImpl]) -> str | None:
    """Key of the group's CasADi C (backend) implementation, if it has one."""
    return next((x.key for x in group if x.key.endswith("_casadi")), None)


def time_table(impls: list[cbench.CImpl], ctime: Times) -> str:
    """Throughput and latency per call with ratios to the group's reference and to CasADi C."""
    rows = []
    for group in groups(impls).values():
        ref, cas = group[0].key, casadi_key(group)
        for im in group:
            t = ctime[im.key]
            rows.append([im.group, im.label, fmt_ns(t["median"]), f"{fmt_ns(t['min'])} .. {fmt_ns(t['max'])}",
                         f"{cbench.paired_ratio(ctime, im.key, ref)[0]:.2f}",
                         f"{cbench.paired_ratio(ctime, im.key, cas)[0]:.2f}" if cas else "-",
                         fmt_ns(t["latency"]),
                         f"{cbench.paired_ratio(ctime, im.key, cas, 'latency')[0]:.2f}" if cas else "-"])
    return table(["spec", "implementation", "throughput: median per call", "range over rounds", "x ukgen double",
                  "x CasADi C", "latency: median per call", "x CasADi C"], rows)


def instruction_table(impls: list[cbench.CImpl], icount: dict[str, float]) -> str:
    rows = []
    for group in groups(impls).values():
        cas = casadi_key(group)
        for im in group:
            n = icount.get(im.key)
            rows.append([im.group, im.label, f"{n:,.0f}" if n else "-",
                         f"{n / icount[cas]:.2f}" if n and cas and icount.get(cas) else "-"])
    return table(["spec", "implementation", "instructions per call", "x CasADi C"], rows)


def check_table(impls: list[cbench.CImpl], checks: Checks) -> tuple[str, dict[str, float]]:
    """Max norm-wise relative difference of tau against the group's ukgen C (double)."""
    from ukgen.symbolic.casadi_check import relative_error

    rows, errs = [], {}
    for group, ims in groups(impls).items():
        ref = checks[ims[0].key]
        for im in ims:
            got = checks[im.key]
            worst, nz = 0.0, 0
            for (s_ref, o_ref), (s, o) in zip(ref, got):
                if s != 0:
                    nz += 1
                if s_ref & ~3 or s & ~3:
                    continue
                worst = max(worst, relative_error(np.array(o[:im.nq]), np.array(o_ref[:im.nq])))
            errs[im.key] = worst
            rows.append([group, im.label, f"{worst:.1e}" if im is not ims[0] else "(reference)", f"{nz}/{len(got)}"])
    return table(["spec", "implementation", "max rel. diff of tau vs ukgen double", "states with status != 0"],
                 rows), errs


def add_targets(ctx: Context, impls: list[cbench.CImpl], ctime: Times, paper_group: str) -> None:
    def rat(a: str, b: str, metric: str) -> tuple[float, str]:
        r, q1, q3 = cbench.paired_ratio(ctime, a, b, metric)
        return r, f"{r:.2f}x (interquartile range over rounds {q1:.2f} .. {q3:.2f})"

    by_variant = {grp: {x.key.split("_", 1)[1]: x.key for x in ims} for grp, ims in groups(impls).items()}
    paper = by_variant[paper_group]
    metrics = (("median", "throughput"), ("latency", "latency"))
    for metric, mlabel in metrics:
        for cv, clabel in (("casadi", "CasADi C (ukgen --backend casadi)"), ("casadi_cse", "CasADi C with cse=True")):
            r, txt = rat(paper["ukgen_d"], paper[cv], metric)
            ctx.targets.append((f"ukgen C <= 0.7x {clabel}, paper's spec, {mlabel}", r <= 0.7, txt))
    for grp in sorted(by_variant):
        for metric, mlabel in metrics:
            r, txt = rat(by_variant[grp]["ukgen_d"], by_variant[grp]["casadi"], metric)
            ctx.targets.append((f"ukgen C not slower than CasADi C: {grp}, {mlabel}", r <= 1.0, txt))


def collect(ctx: Context) -> list[cbench.CImpl]:
    """The implementations of every spec of the run (a spec that fails, other than the paper's, is skipped)."""
    def impls_of(sb: SpecBench) -> list[cbench.CImpl]:
        log(f"generating implementations for {sb.path.name}")
        return sb.impls(extra=sb.path == PAPER)

    return [im for ims in ctx.each_spec(impls_of) for im in ims]


def run(ctx: Context) -> None:
    impls = collect(ctx)
    log(f"compiling {len(impls)} implementations into one program")
    t0 = time.perf_counter()
    exe = cbench.build_program(impls, ctx.workdir / "c", "bench_controllers")
    ctx.report["compile_seconds"] = time.perf_counter() - t0
    checks = cbench.run_check(exe)
    log("timing C")
    ctime = cbench.run_timing(exe, ctx.rounds, ctx.target_ms)
    ctx.report["c_times"] = ctime
    emit = ctx.emit
    emit("## C: per-call time of NAME_control")
    emit()
    emit("Throughput: back-to-back calls on independent inputs (calls may overlap in the CPU). "
         "Latency: each call's q[0] depends on the previous call's tau[0], so calls run one after another.")
    emit()
    emit(time_table(impls, ctime))
    emit()
    emit("Ratios are medians over rounds of the ratio of the two times measured in the same round (paired).")
    emit()
    if ctx.skipped:
        emit("Skipped specs: " + "; ".join(f"{name}: {why}" for name, why in ctx.skipped.items()))
        emit()
    log("counting instructions (callgrind)")
    icount = cbench.run_instructions(exe, [im.key for im in impls])
    ctx.report["c_instructions"] = icount
    if icount:
        emit("Instructions executed per call (valgrind callgrind, one loop over the 64 states; deterministic, "
             "unlike the times above; includes libm calls and the timing loop's few instructions):")
        emit()
        emit(instruction_table(impls, icount))
    else:
        emit("Instructions per call: not measured (valgrind's callgrind is not installed).")
    emit()
    ctab, errs = check_table(impls, checks)
    emit("Agreement (same states, same parameters):")
    emit()
    emit(ctab)
    emit()
    ctx.report["c_check"] = errs
    add_targets(ctx, impls, ctime, ctx.paper().name)


FAMILY = Family("c", "C per-call time, instructions and agreement of every implementation", run)
