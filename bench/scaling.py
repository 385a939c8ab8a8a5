"""Family ``scaling``: ``ukgen build`` of chain formations of N robots (and of the paper's spec).

``measure_build`` runs ``ukgen build`` in a fresh process through a small wrapper
process that times it (process start included) and reads
``resource.getrusage(RUSAGE_CHILDREN).ru_maxrss`` afterwards, so the peak resident
memory is that of the one build. ``stage_times`` runs the pipeline stage by stage in
another fresh process (SymPy's cache is per process, so nothing carries over). The
scaled controllers (and CasADi's, up to ``--casadi-max-n``) are timed in one C program;
growth exponents in k are fitted; ``--profile`` adds a cProfile of the largest build.
Targets: build times of the paper's spec, N = 16 and N = 32; about linear symbolic part.
"""
from __future__ import annotations

import argparse
import json
import math
import random
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from bench import cbench
from bench.common import PAPER, fmt_exponent, fmt_ns, log, make_impl, table
from bench.context import Context, Family

_WRAPPER = r"""
import json, resource, subprocess, sys, time
t0 = time.perf_counter()
res = subprocess.run(sys.argv[1:], capture_output=True, text=True)
wall = time.perf_counter() - t0
ru = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"rc": res.returncode, "wall": wall, "maxrss_kb": ru.ru_maxrss, "user": ru.ru_utime,
                  "sys": ru.ru_stime, "stderr": res.stderr[-2000:]}))
"""

_STAGES = r"""
import json, sys, time
t0 = time.perf_counter()
from ukgen.spec.loader import load_spec
from ukgen.symbolic.model import build_model
from ukgen.symbolic.derivation import derive
from ukgen.synthesis.controller import synthesize
from ukgen.codegen.c import emit_c
from ukgen.codegen.numpy_emitter import emit_numpy
T = {"import": time.perf_counter() - t0}
def lap(name, fn, *a):
    t = time.perf_counter(); out = fn(*a); T[name] = time.perf_counter() - t; return out
s = lap("load", load_spec, sys.argv[1])
m = lap("model", build_model, s)
d = lap("derive", derive, m)
p = lap("synthesize", synthesize, d)
lap("emit_c", emit_c, p)
lap("emit_numpy", emit_numpy, p)
T["k"] = m.k
T["n"] = m.n
print(json.dumps(T))
"""


def ukgen_command() -> list[str]:
    """The ``ukgen`` executable next to this Python, on PATH, or ``python -m ukgen``."""
    exe = Path(sys.executable).with_name("ukgen")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("ukgen")
    return [found] if found else [sys.executable, "-m", "ukgen"]


def measure_build(spec: Path, out_dir: Path) -> dict[str, Any]:
    """``ukgen build spec -o out_dir`` in a fresh process: ``wall`` seconds, ``maxrss_kb``, ``user``, ``sys``."""
    cmd = [sys.executable, "-c", _WRAPPER, *ukgen_command(), "build", str(spec), "-o", str(out_dir)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=True)
    rep = json.loads(res.stdout.strip().splitlines()[-1])
    if rep["rc"] != 0:
        raise RuntimeError(f"ukgen build {spec} failed: {rep['stderr']}")
    return rep


def stage_times(spec: Path) -> dict[str, float]:
    """Seconds of ``import``, ``load``, ``model``, ``derive``, ``synthesize``, ``emit_c``, ``emit_numpy``; ``n``, ``k``."""
    res = subprocess.run([sys.executable, "-c", _STAGES, str(spec)], capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"stage timing of {spec} failed: {res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def profile_build(spec: Path, top: int = 25) -> str:
    """cProfile of the in-process pipeline (generate_files), the top functions by cumulative and own time."""
    code = (
        "import cProfile, io, pstats, sys\n"
        "from ukgen.codegen.build import generate_files\n"
        "pr = cProfile.Profile(); pr.enable(); generate_files(sys.argv[1]); pr.disable()\n"
        "for key in ('cumulative', 'tottime'):\n"
        "    s = io.StringIO(); pstats.Stats(pr, stream=s).sort_stats(key).print_stats(int(sys.argv[2]))\n"
        "    print(s.getvalue())\n"
    )
    res = subprocess.run([sys.executable, "-c", code, str(spec), str(top)], capture_output=True, text=True)
    return res.stdout + res.stderr[-2000:]


def growth_exponent(ks: list[float], ys: list[float]) -> float | None:
    """Least-squares slope of log(y) against log(k): 1 is linear, 2 quadratic."""
    pts = [(math.log(k), math.log(y)) for k, y in zip(ks, ys) if k > 0 and y > 0]
    if len(pts) < 2:
        return None
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    sxx = sum((p[0] - mx) ** 2 for p in pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx if sxx else None


# ---------------------------------------------------------------------------
# the family
# ---------------------------------------------------------------------------
def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--robots", default=None, help="comma-separated N for the scaling run (default 2,4,8,16,32)")
    ap.add_argument("--casadi-max-n", type=int, default=8,
                    help="largest N whose CasADi controller is also timed in the scaling run (default 8)")
    ap.add_argument("--profile", action="store_true", help="cProfile the build of the largest N")


def chain_specs(robots: list[int], sdir: Path) -> list[tuple[str, Path]]:
    """``[("paper", PAPER), ("N=2", chain_2.yaml), ...]``: 2-D chain formations from ``ukgen scaffold``."""
    from ukgen.spec.scaffold import scaffold_formation

    out: list[tuple[str, Path]] = [("paper", PAPER)]
    for N in robots:
        p = sdir / f"chain_{N}.yaml"
        p.write_text(scaffold_formation(N, "chain", 2, f"chain{N}"), encoding="utf-8")
        out.append((f"N={N}", p))
    return out


def measure_builds(specs: list[tuple[str, Path]], gen: Path) -> dict[str, dict[str, Any]]:
    """Per label: the build (:func:`measure_build`), stage times, C size and op count of the generated C."""
    from ukgen.spec.loader import load_spec

    res: dict[str, dict[str, Any]] = {}
    for label, p in specs:
        log(f"ukgen build {label}")
        b = measure_build(p, gen)
        st = stage_times(p)
        name = load_spec(p).name
        text = (gen / name / f"{name}.c").read_text(encoding="utf-8")
        m = re.search(r"(\d+) operations", text)
        res[label] = {"spec": p, "name": name, "build": b, "stages": st, "c_bytes": len(text.encode()),
                      "ops": int(m.group(1)) if m else None, "k": st["k"], "n": st["n"]}
    return res


def scaled_impls(specs: list[tuple[str, Path]], res: dict[str, dict[str, Any]], gen: Path,
                 casadi_max_n: int) -> list[cbench.CImpl]:
    """ukgen's C of every chain (keys ``n{j}_ukgen``) and CasADi's up to ``casadi_max_n`` (``n{j}_casadi``),
    on random states near the spec's q0."""
    from ukgen.codegen.build import generate_files
    from ukgen.spec.loader import load_spec
    from ukgen.symbolic.model import build_model

    impls: list[cbench.CImpl] = []
    rng = random.Random(5)
    for j, (label, p) in enumerate(specs):
        if label == "paper":
            continue
        name = res[label]["name"]
        model = build_model(load_spec(p))
        files = {f.name: f.read_text(encoding="utf-8") for f in (gen / name).iterdir() if f.suffix in (".c", ".h")}
        sim = model.spec.simulation
        sts = []
        for _ in range(cbench.NS):
            q = [x + rng.uniform(-0.1, 0.1) for x in sim.q0]
            qd = [rng.uniform(-1, 1) for _ in q]
            sts.append((rng.uniform(0, 10), q, qd, list(model.spec.controller.alpha0)))
        impls.append(make_impl(f"n{j}_ukgen", f"{label} ukgen C", label, "double", name, files, model, sts))
        if int(label[2:]) <= casadi_max_n:
            try:
                cf = generate_files(p, backend="casadi")
            except Exception as exc:  # the backend is optional here
                log(f"{label}: no CasADi backend ({type(exc).__name__}: {exc})")
                continue
            impls.append(make_impl(f"n{j}_casadi", f"{label} CasADi C", label, "double", f"{name}_casadi", cf,
                                   model, sts))
    return impls


def _key(impls: list[cbench.CImpl], group: str, suffix: str) -> str:
    return next((im.key for im in impls if im.group == group and im.key.endswith(suffix)), "")


def scaling_table(res: dict[str, dict[str, Any]], impls: list[cbench.CImpl], ct: dict[str, dict[str, float]],
                  checks: dict[str, list[tuple[int, list[float]]]]) -> str:
    """One row per spec; also stores ``symbolic_seconds`` (derive + synthesize) in ``res``."""
    rows = []
    for label, r in res.items():
        b, st = r["build"], r["stages"]
        ukk, cak = _key(impls, label, "_ukgen"), _key(impls, label, "_casadi")
        uk, ca_ = ct.get(ukk, {}), ct.get(cak, {})
        bad = sum(1 for s, _ in checks.get(ukk, []) if s)
        r["symbolic_seconds"] = st["derive"] + st["synthesize"]
        rows.append([label, r["n"], r["k"], f"{b['wall']:.2f} s", f"{b['maxrss_kb'] / 1024:.0f} MiB",
                     f"{st['derive']:.2f} / {st['synthesize']:.2f} / {st['emit_c'] + st['emit_numpy']:.2f} s",
                     f"{r['c_bytes'] / 1024:.0f} KiB", r["ops"] if r["ops"] is not None else "-",
                     f"{fmt_ns(uk['median'])} / {fmt_ns(uk['latency'])}" if uk else "(see above)",
                     f"{fmt_ns(ca_['median'])} / {fmt_ns(ca_['latency'])}" if ca_ else "-",
                     (f"{cbench.paired_ratio(ct, ukk, cak)[0]:.2f} / "
                      f"{cbench.paired_ratio(ct, ukk, cak, 'latency')[0]:.2f}") if uk and ca_ else "-",
                     bad if uk else "-"])
    return table(["spec", "n", "k", "ukgen build (wall)", "peak RSS", "derive / synthesize / emit",
                  "C size", "ops", "ukgen C per call (thr. / lat.)", "CasADi C per call (thr. / lat.)",
                  "ukgen / CasADi", "status != 0"], rows)


def growth(res: dict[str, dict[str, Any]], impls: list[cbench.CImpl], ct: dict[str, dict[str, float]]
           ) -> dict[str, float | None]:
    """Growth exponents in k of the symbolic part, build wall time, op count and C per call (N >= 8 if 2 such)."""
    Ns = [lbl for lbl in res if lbl != "paper"]
    big = [lbl for lbl in Ns if int(lbl[2:]) >= 8]
    if len(big) < 2:
        big = Ns
    ks = [res[lbl]["k"] for lbl in big]
    return {"symbolic": growth_exponent(ks, [res[lbl]["symbolic_seconds"] for lbl in big]),
            "wall": growth_exponent(ks, [res[lbl]["build"]["wall"] for lbl in big]),
            "ops": growth_exponent(ks, [res[lbl]["ops"] or 0 for lbl in big]),
            "c_per_call": growth_exponent(ks, [ct[_key(impls, lbl, "_ukgen")]["median"] for lbl in big])}


def add_targets(ctx: Context, res: dict[str, dict[str, Any]], e_sym: float | None) -> None:
    wall = res["paper"]["build"]["wall"]
    ctx.targets.append(("ukgen build of the paper's spec < 3 s", wall < 3.0, f"{wall:.2f} s"))
    for N, lim in ((16, 20.0), (32, 60.0)):
        if f"N={N}" in res:
            w = res[f"N={N}"]["build"]["wall"]
            ctx.targets.append((f"ukgen build N={N} chain < {lim:g} s", w < lim, f"{w:.2f} s"))
    if e_sym is not None:
        ctx.targets.append(("symbolic part grows about linearly in k (exponent <= 1.25)", e_sym <= 1.25,
                            f"exponent {e_sym:.2f}"))


def emit_profile(ctx: Context, label: str, spec: Path) -> None:
    log(f"profiling the build of {spec.name}")
    prof = profile_build(spec)
    ctx.report["profile"] = prof
    (ctx.workdir / "profile.txt").write_text(prof, encoding="utf-8")
    ctx.emit(f"## Profile of generate_files({label}) (cProfile, top functions)")
    ctx.emit()
    ctx.emit("```")
    ctx.emit("\n".join(prof.splitlines()[:60]))
    ctx.emit("```")
    ctx.emit()


def run(ctx: Context) -> None:
    robots = [int(x) for x in (ctx.args.robots or ("2,4" if ctx.quick else "2,4,8,16,32")).split(",") if x.strip()]
    sdir = ctx.workdir / "scaling"
    sdir.mkdir(parents=True, exist_ok=True)
    specs = chain_specs(robots, sdir)
    res = measure_builds(specs, sdir / "gen")
    impls = scaled_impls(specs, res, sdir / "gen", ctx.args.casadi_max_n)
    log(f"compiling the scaling program ({len(impls)} controllers)")
    exe = cbench.build_program(impls, ctx.workdir / "c_scaling", "bench_scaling")
    checks = cbench.run_check(exe)
    ct = cbench.run_timing(exe, ctx.rounds, ctx.target_ms)
    emit = ctx.emit
    emit("## Scaling: chain formations in 2-D (ukgen scaffold formation --topology chain), and the paper's spec")
    emit()
    emit(scaling_table(res, impls, ct, checks))
    emit()
    emit("Build wall time includes process start (Python, SymPy and CasADi imports: about "
         f"{res['paper']['stages']['import']:.1f} s of import in a fresh process). "
         "Stage times come from a second fresh process.")
    emit()
    g = growth(res, impls, ct)
    emit(f"Growth exponents (slope of log cost vs log k, N >= 8 where available; 1 = linear): "
         f"symbolic part (derive + synthesize) {fmt_exponent(g['symbolic'])}, build wall time "
         f"{fmt_exponent(g['wall'])}, op count {fmt_exponent(g['ops'])}, C per call {fmt_exponent(g['c_per_call'])}.")
    emit()
    add_targets(ctx, res, g["symbolic"])
    ctx.report["scaling"] = {lbl: {k: (str(v) if isinstance(v, Path) else v) for k, v in r.items()}
                             for lbl, r in res.items()}
    ctx.report["scaling_c_times"] = ct
    ctx.report["growth"] = g
    if ctx.args.profile:
        emit_profile(ctx, *specs[-1])


FAMILY = Family("scaling", "ukgen build time, memory and per-call time of N-robot chains", run, add_arguments)
