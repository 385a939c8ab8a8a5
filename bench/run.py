#!/usr/bin/env python
"""ukgen benchmarks: per-call cost of the generated controllers against CasADi and naive SymPy,
op counts, NumPy throughput, and how ``ukgen build`` scales with the number of robots.

    python bench/run.py            # full run (a few minutes), prints markdown tables
    python bench/run.py --quick    # smoke run (seconds): fewer rounds, paper's spec only, N = 2, 4
    python bench/run.py --json out.json --profile

All ratios are measured in one run: the C implementations are linked into one program
and timed in interleaved rounds (median reported); the Python cases likewise. Nothing
here asserts on timings; targets are printed as PASS/FAIL with the measured numbers.
See docs/performance.md.
"""
from __future__ import annotations

import argparse
import json
import platform
import random
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from bench import casadi_ref, cbench, naive, pybench, scaling  # noqa: E402

PAPER = ROOT / "specs" / "zhu_yang_2022.yaml"
GAINS = ("kappa", "lambda", "k1", "k2")


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------
def log(msg: str) -> None:
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


def struct_fields(header: str, params_type: str) -> list[str]:
    m = re.search(r"typedef struct \{(.*?)\}\s*" + re.escape(params_type) + r"\s*;", header, re.S)
    if not m:
        raise RuntimeError(f"no struct {params_type} in header")
    body = re.sub(r"/\*.*?\*/", "", m.group(1), flags=re.S)
    return re.findall(r"(\w+)\s*;", body)


def param_values(model) -> dict[str, float]:
    ctrl = model.spec.controller
    return {**{k: float(v) for k, v in model.parameters.items()},
            "kappa": ctrl.kappa, "lambda": ctrl.lam, "k1": ctrl.k1, "k2": ctrl.k2}


def states_for(d, count: int, seed: int = 7) -> list:
    """``count`` valid states (t, q, qd, alpha_hat); alpha_hat varied around alpha0."""
    from ukgen.symbolic.casadi_check import valid_states

    base = valid_states(d, count, seed)
    if not base:
        raise RuntimeError(f"no valid states found for {d.model.name}")
    rng = random.Random(seed)
    alpha0 = list(d.model.spec.controller.alpha0)
    out = []
    for i in range(count):
        t, q, qd = base[i % len(base)]
        out.append((float(t), [float(x) for x in q], [float(x) for x in qd], [a * rng.uniform(0.5, 1.5) for a in alpha0]))
    return out


def fmt_ns(x: float | None) -> str:
    if x is None:
        return "-"
    return f"{x:,.1f} ns" if x < 1e4 else f"{x / 1e3:,.1f} µs"


def fmt_s(x: float) -> str:
    if x < 1e-6:
        return f"{x * 1e9:.1f} ns"
    if x < 1e-3:
        return f"{x * 1e6:.2f} µs"
    return f"{x * 1e3:.2f} ms"


def table(headers: list[str], rows: list[list[object]]) -> str:
    cells = [[str(c) for c in r] for r in rows]
    w = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
    line = lambda r: "| " + " | ".join(c.ljust(w[i]) for i, c in enumerate(r)) + " |"  # noqa: E731
    return "\n".join([line(headers), "|" + "|".join("-" * (x + 2) for x in w) + "|", *map(line, cells)])


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


# ---------------------------------------------------------------------------
# implementations of one spec
# ---------------------------------------------------------------------------
def spec_impls(path: Path, idx: int, workdir: Path, extra: bool, report: dict) -> list[cbench.CImpl]:
    from ukgen.codegen.build import generate_files, plan_for
    from ukgen.symbolic.derivation import derive
    from ukgen.symbolic.model import build_model
    from ukgen.spec.loader import load_spec

    spec = load_spec(path)
    model = build_model(spec)
    d = derive(model)
    name = spec.name
    n, k, na = model.n, model.k, len(spec.controller.phi_hat)
    states = states_for(d, cbench.NS, seed=11 + idx)
    pv = param_values(model)
    info: dict = {"spec": str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path), "name": name,
                  "n": n, "k": k, "impls": {}}
    report["specs"][name] = info
    impls: list[cbench.CImpl] = []

    def add(variant: str, label: str, real: str, func: str, header: str, ptype: str, files: dict[str, str],
            struct_header: str | None = None) -> None:
        fields = struct_fields(files[struct_header or header], ptype)
        vals = pv
        missing = [f for f in fields if f not in vals]
        if missing:
            raise RuntimeError(f"{label}: unknown struct fields {missing}")
        sts = states
        if real == "float":
            sts = [(float(np.float32(t)), [float(np.float32(x)) for x in q], [float(np.float32(x)) for x in qd],
                    [float(np.float32(x)) for x in a]) for t, q, qd, a in states]
        impls.append(cbench.CImpl(f"s{idx}_{variant}", label, name, real, func, header, ptype,
                                  {f: vals[f] for f in fields}, n, k, na, sts, files))
        info["impls"][f"s{idx}_{variant}"] = label

    # (1) ukgen C, double
    t0 = time.perf_counter()
    files = generate_files(path, targets=("c",), precision="double")
    info["generate_c_seconds"] = time.perf_counter() - t0
    info["c_bytes"] = len(files[f"{name}.c"])
    add("ukgen_d", "ukgen C (double)", "double", f"{name}_control", f"{name}.h", f"{name}_params", files)
    ukgen_header = files[f"{name}.h"]
    info["ops_ukgen"] = plan_for(path).op_count()

    # (2) CasADi's code generator through ukgen's backend
    cfiles = generate_files(path, backend="casadi")
    add("casadi", "CasADi C (ukgen --backend casadi)", "double", f"{name}_casadi_control", f"{name}_casadi.h",
        f"{name}_casadi_params", cfiles)
    info["casadi_source"] = "ukgen.codegen.build.generate_files(spec, backend='casadi')"
    fn = casadi_ref.controller_function(model, f"{name}_cas_count")
    info["casadi_instructions"] = fn.n_instructions()
    info["casadi_ops"] = casadi_ref.arithmetic_ops(fn)
    # (2b) the same with CasADi's own CSE
    fcse = casadi_ref.with_cse(fn, f"{name}_cascse_impl")
    info["casadi_cse_instructions"] = fcse.n_instructions()
    info["casadi_cse_ops"] = casadi_ref.arithmetic_ops(fcse)
    add("casadi_cse", "CasADi C, Function option cse=True", "double", f"{name}_cascse_control", f"{name}_cascse.h",
        f"{name}_cascse_params", casadi_ref.c_files(model, fcse, f"{name}_cascse"))

    if not extra:
        return impls
    # (1b) ukgen C, float (the spec renamed so both precisions link into one program)
    text = path.read_text(encoding="utf-8")
    fname = f"{name}_f32"
    renamed = re.sub(r"(?m)^name:\s*\S+", f"name: {fname}", text, count=1)
    tmp = workdir / "specs"
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / f"{fname}.yaml").write_text(renamed, encoding="utf-8")
    ffiles = generate_files(tmp / f"{fname}.yaml", targets=("c",), precision="float")
    add("ukgen_f", "ukgen C (float)", "float", f"{fname}_control", f"{fname}.h", f"{fname}_params", ffiles)

    # (3) naive SymPy: one symbolic expression, SymPy's C printer, with and without sympy.cse
    t0 = time.perf_counter()
    nc = naive.naive_controller(d)
    info["naive_build_seconds"] = time.perf_counter() - t0
    info["naive_tree_ops"] = naive.op_count(nc.outputs)
    for use_cse, variant, label in ((True, "sympy_cse", "SymPy C printer, sympy.cse"),
                                    (False, "sympy_nocse", "SymPy C printer, no CSE")):
        t0 = time.perf_counter()
        src, ops = naive.c_source(nc, f"{name}_{variant}_control", f"{name}.h", f"{name}_params", use_cse)
        info[f"{variant}_print_seconds"] = time.perf_counter() - t0
        info[f"ops_{variant}"] = ops
        info[f"{variant}_c_bytes"] = len(src)
        hdr = (f'#include "{name}.h"\nint {name}_{variant}_control(double t, const double q[], const double qd[], '
               f"const double alpha_hat[], const {name}_params *p, double tau[], double beta[], double alpha_hat_dot[]);\n")
        add(variant, label, "double", f"{name}_{variant}_control", f"{name}_{variant}.h", f"{name}_params",
            {f"{name}.h": ukgen_header, f"{name}_{variant}.h": hdr, f"{name}_{variant}.c": src},
            struct_header=f"{name}.h")
    report["naive"] = nc
    report["paper_states"] = states
    report["paper_pv"] = pv
    return impls


def check_table(impls: list[cbench.CImpl], checks: dict) -> tuple[str, dict]:
    """Max norm-wise relative difference of tau against the group's ukgen C (double)."""
    from ukgen.symbolic.casadi_check import relative_error

    rows, errs = [], {}
    by_group: dict[str, list[cbench.CImpl]] = {}
    for im in impls:
        by_group.setdefault(im.group, []).append(im)
    for group, ims in by_group.items():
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
    return table(["spec", "implementation", "max rel. diff of tau vs ukgen double", "states with status != 0"], rows), errs


# ---------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smoke run: few rounds, the paper's spec, N = 2, 4")
    ap.add_argument("--rounds", type=int, help="interleaved rounds (default 31, quick 3)")
    ap.add_argument("--target-ms", type=float, help="duration of one C measurement (default 10, quick 2)")
    ap.add_argument("--robots", default=None, help="comma-separated N for the scaling run (default 2,4,8,16,32)")
    ap.add_argument("--casadi-max-n", type=int, default=8,
                    help="largest N whose CasADi controller is also timed in the scaling run (default 8)")
    ap.add_argument("--no-scaling", action="store_true", help="skip the scaling run")
    ap.add_argument("--profile", action="store_true", help="cProfile the build of the largest N")
    ap.add_argument("--workdir", help="keep generated files and programs here (default: a temporary folder)")
    ap.add_argument("--json", help="also write all measurements to this JSON file")
    args = ap.parse_args(argv)
    quick = args.quick
    rounds = args.rounds or (3 if quick else 31)
    target_ms = args.target_ms or (2.0 if quick else 10.0)
    robots = [int(x) for x in (args.robots or ("2,4" if quick else "2,4,8,16,32")).split(",") if x.strip()]
    tmpctx = None
    if args.workdir:
        workdir = Path(args.workdir).resolve()
        workdir.mkdir(parents=True, exist_ok=True)
    else:
        tmpctx = tempfile.TemporaryDirectory(prefix="ukgen-bench-")
        workdir = Path(tmpctx.name)

    import casadi
    import sympy

    import ukgen

    report: dict = {"specs": {}, "targets": []}
    env = {"python": platform.python_version(), "numpy": np.__version__, "sympy": sympy.__version__,
           "casadi": casadi.__version__, "ukgen": ukgen.__version__, "cc": cbench.compiler_version(),
           "cflags": " ".join(cbench.CFLAGS), "machine": f"{platform.machine()} {_cpu_name()}",
           "cpus": _ncpu(), "mode": "quick" if quick else "full", "rounds": rounds, "target_ms": target_ms,
           "commit": _git_commit()}
    report["environment"] = env
    out: list[str] = []

    def emit(s: str = "") -> None:
        print(s, flush=True)
        out.append(s)

    emit("# ukgen benchmark" + (" (quick mode: indicative numbers only)" if quick else ""))
    emit()
    emit(f"{env['machine']}, {env['cpus']} CPUs; {env['cc']}, flags {env['cflags']}; Python {env['python']}, "
         f"NumPy {env['numpy']}, SymPy {env['sympy']}, CasADi {env['casadi']}, ukgen {env['ukgen']}.")
    emit(f"ukgen tree: {env['commit']}.")
    emit(f"C: {rounds} interleaved rounds of ~{target_ms:g} ms per implementation, median per call; "
         f"{cbench.NS} different valid states cycled per implementation.")
    emit()

    # ---- C per-call ---------------------------------------------------------
    spec_paths = [PAPER] if quick else [PAPER] + sorted(p for p in (ROOT / "specs").glob("*.yaml") if p != PAPER)
    impls: list[cbench.CImpl] = []
    skipped: list[str] = []
    for i, p in enumerate(spec_paths):
        log(f"generating implementations for {p.name}")
        try:
            impls += spec_impls(p, i, workdir, p == PAPER, report)
        except Exception as exc:
            if p == PAPER:
                raise
            skipped.append(f"{p.name}: {type(exc).__name__}: {exc}")
            log(f"skipping {p.name}: {exc}")
    log(f"compiling {len(impls)} implementations into one program")
    t0 = time.perf_counter()
    exe = cbench.build_program(impls, workdir / "c", "bench_controllers")
    report["compile_seconds"] = time.perf_counter() - t0
    checks = cbench.run_check(exe)
    log("timing C")
    ctime = cbench.run_timing(exe, rounds, target_ms)
    report["c_times"] = ctime
    paper_name = next(iter(report["specs"]))

    emit("## C: per-call time of NAME_control")
    emit()
    emit("Throughput: back-to-back calls on independent inputs (calls may overlap in the CPU). "
         "Latency: each call's q[0] depends on the previous call's tau[0], so calls run one after another.")
    emit()
    rows = []
    for im in impls:
        grp = [x for x in impls if x.group == im.group]
        ref = grp[0].key
        cas = next((x.key for x in grp if x.key.endswith("_casadi")), None)
        t = ctime[im.key]
        rows.append([im.group, im.label, fmt_ns(t["median"]), f"{fmt_ns(t['min'])} .. {fmt_ns(t['max'])}",
                     f"{cbench.paired_ratio(ctime, im.key, ref)[0]:.2f}",
                     f"{cbench.paired_ratio(ctime, im.key, cas)[0]:.2f}" if cas else "-",
                     fmt_ns(t["latency"]), f"{cbench.paired_ratio(ctime, im.key, cas, 'latency')[0]:.2f}" if cas else "-"])
    emit(table(["spec", "implementation", "throughput: median per call", "range over rounds", "x ukgen double",
                "x CasADi C", "latency: median per call", "x CasADi C"], rows))
    emit()
    emit("Ratios are medians over rounds of the ratio of the two times measured in the same round (paired).")
    emit()
    if skipped:
        emit("Skipped specs: " + "; ".join(skipped))
        emit()
    log("counting instructions (callgrind)")
    icount = cbench.run_instructions(exe, [im.key for im in impls])
    report["c_instructions"] = icount
    if icount:
        rows = []
        for im in impls:
            cas = next((x.key for x in impls if x.group == im.group and x.key.endswith("_casadi")), None)
            n = icount.get(im.key)
            rows.append([im.group, im.label, f"{n:,.0f}" if n else "-",
                         f"{n / icount[cas]:.2f}" if n and cas and icount.get(cas) else "-"])
        emit("Instructions executed per call (valgrind callgrind, one loop over the 64 states; deterministic, "
             "unlike the times above; includes libm calls and the timing loop's few instructions):")
        emit()
        emit(table(["spec", "implementation", "instructions per call", "x CasADi C"], rows))
        emit()
    else:
        emit("Instructions per call: not measured (valgrind's callgrind is not installed).")
        emit()
    ctab, errs = check_table(impls, checks)
    emit("Agreement (same states, same parameters):")
    emit()
    emit(ctab)
    emit()
    report["c_check"] = errs

    # ---- op counts ----------------------------------------------------------
    emit("## Operation counts after CSE")
    emit()
    rows = []
    for name, info in report["specs"].items():
        rows.append([name, info["n"], info["k"], info["ops_ukgen"], info["casadi_ops"], info["casadi_instructions"],
                     info["casadi_cse_ops"], f"{info['ops_ukgen'] / info['casadi_ops']:.2f}"])
    emit(table(["spec", "n", "k", "ukgen ops", "CasADi ops", "CasADi n_instructions", "CasADi cse=True ops",
                "ukgen / CasADi ops"], rows))
    emit()
    pinfo = report["specs"][paper_name]
    emit(f"Naive SymPy for {paper_name}: {pinfo['naive_tree_ops']:,} ops as one tree (no CSE), "
         f"{pinfo['ops_sympy_cse']:,} after sympy.cse; built in {pinfo['naive_build_seconds']:.1f} s, "
         f"C file {pinfo['sympy_cse_c_bytes']:,} B with CSE, {pinfo['sympy_nocse_c_bytes']:,} B without.")
    emit("ukgen ops: `ukgen.codegen.build.plan_for(spec).op_count()` (straight-line kernel, sparse products, the "
         "written-out k x k solves and tau, after CSE; the looped fallback routine is not counted). CasADi ops: SX "
         "instructions of the controller Function other than input, output and constant "
         "(`n_instructions()` counts those too). Naive SymPy: ukgen's op counter on the sympy.cse output.")
    emit()

    # ---- Python -------------------------------------------------------------
    log("timing Python")
    from ukgen.codegen.build import generate_files
    from ukgen.codegen.runtime import load_numpy_module

    pyfiles = generate_files(PAPER, targets=("numpy",))
    pydir = workdir / "py"
    pydir.mkdir(parents=True, exist_ok=True)
    for fname, text in pyfiles.items():
        (pydir / fname).write_text(text, encoding="utf-8")
    mod = load_numpy_module(pydir / f"{paper_name}_numpy.py")
    states = report["paper_states"]
    batches = [1, 100, 10000]
    cases = pybench.numpy_cases(mod, states, batches)
    nc = report.pop("naive")
    t0 = time.perf_counter()
    lam_f = naive.lambdified(nc, use_cse=True)
    lambdify_seconds = time.perf_counter() - t0
    pvals = [report["paper_pv"][nm] for nm in nc.param_names]
    cases.update(pybench.lambdify_cases(lam_f, pvals, states, batches))
    _check_python(mod, lam_f, pvals, states, report)
    ptime = pybench.time_cases(cases, rounds=3 if quick else 9, min_seconds=0.02 if quick else 0.2)
    report["py_times"] = ptime
    emit(f"## Python ({paper_name})")
    emit()
    rows = []
    for label, t in ptime.items():
        rows.append([label, fmt_s(t["median"]), f"{1.0 / t['median']:,.0f}"])
    emit(table(["case", "median per controller evaluation", "evaluations / s"], rows))
    emit()
    emit(f"NumPy module vs sympy.lambdify of the naive formulas: max rel. diff of tau "
         f"{report['py_check']:.1e}; lambdify took {lambdify_seconds:.1f} s.")
    emit()

    # ---- scaling ------------------------------------------------------------
    if not args.no_scaling:
        _scaling(robots, args, workdir, rounds, target_ms, report, emit)

    # ---- targets ------------------------------------------------------------
    emit("## Targets")
    emit()
    tg = report["targets"]
    g = [x for x in impls if x.group == paper_name]
    key = {x.key.split("_", 1)[1]: x.key for x in g}
    def rat(a: str, b: str, metric: str) -> tuple[float, str]:
        r, q1, q3 = cbench.paired_ratio(ctime, a, b, metric)
        return r, f"{r:.2f}x (interquartile range over rounds {q1:.2f} .. {q3:.2f})"

    for metric, mlabel in (("median", "throughput"), ("latency", "latency")):
        for cv, clabel in (("casadi", "CasADi C (ukgen --backend casadi)"), ("casadi_cse", "CasADi C with cse=True")):
            r, txt = rat(key["ukgen_d"], key[cv], metric)
            tg.append((f"ukgen C <= 0.7x {clabel}, paper's spec, {mlabel}", r <= 0.7, txt))
    groups = sorted({x.group for x in impls})
    for grp in groups:
        gk = {x.key.split("_", 1)[1]: x.key for x in impls if x.group == grp}
        for metric, mlabel in (("median", "throughput"), ("latency", "latency")):
            r, txt = rat(gk["ukgen_d"], gk["casadi"], metric)
            tg.append((f"ukgen C not slower than CasADi C: {grp}, {mlabel}", r <= 1.0, txt))
    b = ptime["numpy module, batch 10000"]["median"]
    tg.append(("NumPy batch 10000 >= 1,000,000 evaluations/s", 1.0 / b >= 1e6, f"{1.0 / b:,.0f}/s"))
    for label, ok, measured in tg:
        emit(f"- {verdict(ok)}  {label}: {measured}")
    emit()
    if args.json:
        from ukgen.core.fsutil import write_file  # atomic, never through a symlink

        write_file(args.json, json.dumps(_jsonable(report), indent=1))
        log(f"wrote {args.json}")
    if tmpctx is not None:
        tmpctx.cleanup()
    return 0


def _check_python(mod, f, pvals, states, report) -> None:
    from ukgen.symbolic.casadi_check import relative_error

    worst = 0.0
    for t, q, qd, a in states:
        tau, _beta, _ahd, st = mod.control(t, np.array(q), np.array(qd), np.array(a))
        if int(np.max(st)) & ~3:
            continue
        outs = f(t, q, qd, a, pvals)
        worst = max(worst, relative_error(np.array([float(x) for x in outs[:len(q)]]), np.asarray(tau).ravel()))
    report["py_check"] = worst


def _scaling(robots: list[int], args, workdir: Path, rounds: int, target_ms: float, report: dict, emit) -> None:
    from ukgen.spec.scaffold import scaffold_formation

    sdir = workdir / "scaling"
    sdir.mkdir(parents=True, exist_ok=True)
    rows_in: list[tuple[str, Path]] = [("paper", PAPER)]
    for N in robots:
        p = sdir / f"chain_{N}.yaml"
        p.write_text(scaffold_formation(N, "chain", 2, f"chain{N}"), encoding="utf-8")
        rows_in.append((f"N={N}", p))
    res: dict = {}
    for label, p in rows_in:
        log(f"ukgen build {label}")
        b = scaling.measure_build(p, sdir / "gen")
        st = scaling.stage_times(p)
        from ukgen.spec.loader import load_spec

        name = load_spec(p).name
        cfile = sdir / "gen" / name / f"{name}.c"
        text = cfile.read_text(encoding="utf-8")
        m = re.search(r"(\d+) operations", text)
        res[label] = {"spec": p, "name": name, "build": b, "stages": st, "c_bytes": len(text.encode()),
                      "ops": int(m.group(1)) if m else None, "k": st["k"], "n": st["n"]}
    # per-call time of the scaled controllers, all in one program
    impls: list[cbench.CImpl] = []
    from ukgen.codegen.build import generate_files
    from ukgen.symbolic.model import build_model
    from ukgen.spec.loader import load_spec

    rng = random.Random(5)
    for j, (label, p) in enumerate(rows_in):
        if label == "paper":
            continue
        r = res[label]
        name = r["name"]
        model = build_model(load_spec(p))
        gen = sdir / "gen" / name
        files = {f.name: f.read_text(encoding="utf-8") for f in gen.iterdir() if f.suffix in (".c", ".h")}
        sim = model.spec.simulation
        sts = []
        for _ in range(cbench.NS):
            q = [x + rng.uniform(-0.1, 0.1) for x in sim.q0]
            qd = [rng.uniform(-1, 1) for _ in q]
            sts.append((rng.uniform(0, 10), q, qd, list(model.spec.controller.alpha0)))
        pv = param_values(model)
        hdr = files[f"{name}.h"]
        fields = struct_fields(hdr, f"{name}_params")
        na = len(model.spec.controller.phi_hat)
        impls.append(cbench.CImpl(f"n{j}_ukgen", f"{label} ukgen C", label, "double", f"{name}_control", f"{name}.h",
                                  f"{name}_params", {f: pv[f] for f in fields}, model.n, model.k, na, sts, files))
        N = int(label[2:])
        if N <= args.casadi_max_n:
            try:
                cf = generate_files(p, backend="casadi")
            except Exception as exc:  # the backend is optional here
                log(f"{label}: no CasADi backend ({type(exc).__name__}: {exc})")
                continue
            cfields = struct_fields(cf[f"{name}_casadi.h"], f"{name}_casadi_params")
            impls.append(cbench.CImpl(f"n{j}_casadi", f"{label} CasADi C", label, "double", f"{name}_casadi_control",
                                      f"{name}_casadi.h", f"{name}_casadi_params", {f: pv[f] for f in cfields},
                                      model.n, model.k, na, sts, cf))
    log(f"compiling the scaling program ({len(impls)} controllers)")
    exe = cbench.build_program(impls, workdir / "c_scaling", "bench_scaling")
    checks = cbench.run_check(exe)
    ct = cbench.run_timing(exe, rounds, target_ms)
    emit("## Scaling: chain formations in 2-D (ukgen scaffold formation --topology chain), and the paper's spec")
    emit()
    rows = []
    for label, r in res.items():
        b, st = r["build"], r["stages"]
        ukk = next((im.key for im in impls if im.group == label and im.key.endswith("_ukgen")), "")
        cak = next((im.key for im in impls if im.group == label and im.key.endswith("_casadi")), "")
        uk, ca_ = ct.get(ukk, {}), ct.get(cak, {})
        bad = sum(1 for s, _ in checks.get(next((im.key for im in impls if im.group == label
                                                 and im.key.endswith("_ukgen")), ""), []) if s)
        symb = st["derive"] + st["synthesize"]
        r["symbolic_seconds"] = symb
        rows.append([label, r["n"], r["k"], f"{b['wall']:.2f} s", f"{b['maxrss_kb'] / 1024:.0f} MiB",
                     f"{st['derive']:.2f} / {st['synthesize']:.2f} / {st['emit_c'] + st['emit_numpy']:.2f} s",
                     f"{r['c_bytes'] / 1024:.0f} KiB", r["ops"] if r["ops"] is not None else "-",
                     f"{fmt_ns(uk['median'])} / {fmt_ns(uk['latency'])}" if uk else "(see above)",
                     f"{fmt_ns(ca_['median'])} / {fmt_ns(ca_['latency'])}" if ca_ else "-",
                     (f"{cbench.paired_ratio(ct, ukk, cak)[0]:.2f} / "
                      f"{cbench.paired_ratio(ct, ukk, cak, 'latency')[0]:.2f}") if uk and ca_ else "-",
                     bad if uk else "-"])
    emit(table(["spec", "n", "k", "ukgen build (wall)", "peak RSS", "derive / synthesize / emit",
                "C size", "ops", "ukgen C per call (thr. / lat.)", "CasADi C per call (thr. / lat.)",
                "ukgen / CasADi", "status != 0"], rows))
    emit()
    emit("Build wall time includes process start (Python, SymPy and CasADi imports: about "
         f"{res['paper']['stages']['import']:.1f} s of import in a fresh process). "
         "Stage times come from a second fresh process.")
    emit()
    Ns = [lbl for lbl in res if lbl != "paper"]
    ks = [res[lbl]["k"] for lbl in Ns]
    big = [i for i, lbl in enumerate(Ns) if int(lbl[2:]) >= 8]
    if len(big) < 2:
        big = list(range(len(Ns)))
    e_sym = scaling.growth_exponent([ks[i] for i in big], [res[Ns[i]]["symbolic_seconds"] for i in big])
    e_wall = scaling.growth_exponent([ks[i] for i in big], [res[Ns[i]]["build"]["wall"] for i in big])
    e_ops = scaling.growth_exponent([ks[i] for i in big], [res[Ns[i]]["ops"] or 0 for i in big])
    e_call = scaling.growth_exponent([ks[i] for i in big], [ct[f"n{i + 1}_ukgen"]["median"] for i in big])
    emit(f"Growth exponents (slope of log cost vs log k, N >= 8 where available; 1 = linear): "
         f"symbolic part (derive + synthesize) {_fe(e_sym)}, build wall time {_fe(e_wall)}, op count {_fe(e_ops)}, "
         f"C per call {_fe(e_call)}.")
    emit()
    tg = report["targets"]
    tg.append(("ukgen build of the paper's spec < 3 s", res["paper"]["build"]["wall"] < 3.0,
               f"{res['paper']['build']['wall']:.2f} s"))
    for N, lim in ((16, 20.0), (32, 60.0)):
        if f"N={N}" in res:
            w = res[f"N={N}"]["build"]["wall"]
            tg.append((f"ukgen build N={N} chain < {lim:g} s", w < lim, f"{w:.2f} s"))
    if e_sym is not None:
        tg.append(("symbolic part grows about linearly in k (exponent <= 1.25)", e_sym <= 1.25, f"exponent {e_sym:.2f}"))
    report["scaling"] = {lbl: {kk: (str(v) if isinstance(v, Path) else v) for kk, v in r.items()} for lbl, r in res.items()}
    report["scaling_c_times"] = ct
    report["growth"] = {"symbolic": e_sym, "wall": e_wall, "ops": e_ops, "c_per_call": e_call}
    if args.profile:
        last = rows_in[-1][1]
        log(f"profiling the build of {last.name}")
        prof = scaling.profile_build(last)
        report["profile"] = prof
        (workdir / "profile.txt").write_text(prof, encoding="utf-8")
        emit(f"## Profile of generate_files({rows_in[-1][0]}) (cProfile, top functions)")
        emit()
        emit("```")
        emit("\n".join(prof.splitlines()[:60]))
        emit("```")
        emit()


def _git_commit() -> str:
    import subprocess

    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()
        return head + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"


def _fe(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def _ncpu() -> int:
    import os

    return os.cpu_count() or 1


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    if isinstance(x, Path):
        return str(x)
    return repr(x)


if __name__ == "__main__":
    sys.exit(main())
