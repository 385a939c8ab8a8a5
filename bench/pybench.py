"""Family ``python``: the generated NumPy module against sympy.lambdify of the naive formulas.

Every case is a callable doing a fixed amount of work (``elements`` controller
evaluations); cases are calibrated to a minimum duration, then timed in rounds with
a rotated order (interleaved) and the median per evaluation is reported. Target: the
NumPy module evaluates >= 1,000,000 controllers per second in a batch of 10,000.
"""
from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from bench import naive
from bench.common import PAPER, State, fmt_s, log, param_values, table
from bench.context import Context, Family

Case = tuple[Callable[[], object], int]  # (callable, controller evaluations per call)
BATCHES = (1, 100, 10000)


def _stack(states: Sequence[State], B: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Batch arrays (t (B,), q (NQ, B), qd (NQ, B), alpha (NA, B)) tiled from the states."""
    idx = np.arange(B) % len(states)
    t = np.array([states[i][0] for i in idx])
    q = np.array([states[i][1] for i in idx]).T.copy()
    qd = np.array([states[i][2] for i in idx]).T.copy()
    a = np.array([states[i][3] for i in idx]).T.copy()
    return t, q, qd, a


def _cases(call: Callable[..., object], label: str, single_label: str, singles: Sequence[tuple[Any, ...]],
           states: Sequence[State], batches: Sequence[int], extra: tuple[Any, ...] = ()) -> dict[str, Case]:
    """One case calling ``call(*single, *extra)`` for each of ``singles``, and one per batch size."""
    singles = [(*s, *extra) for s in singles]

    def single() -> None:
        for args in singles:
            call(*args)

    cases: dict[str, Case] = {f"{label}, {single_label}": (single, len(singles))}
    for B in batches:
        args = (*_stack(states, B), *extra)
        cases[f"{label}, batch {B}"] = ((lambda args=args: call(*args)), B)
    return cases


def numpy_cases(mod: Any, states: Sequence[State], batches: Sequence[int], single_calls: int = 64
                ) -> dict[str, Case]:
    """Cases for the generated NumPy module's ``control`` (single calls on (NQ,) arrays, and batches)."""
    singles = [(t, np.asarray(q, float), np.asarray(qd, float), np.asarray(a, float))
               for t, q, qd, a in states[:single_calls]]
    return _cases(mod.control, "numpy module", "single call (NQ,)", singles, states, batches)


def lambdify_cases(f: Callable[..., object], pvals: list[float], states: Sequence[State], batches: Sequence[int],
                   single_calls: int = 64) -> dict[str, Case]:
    """Cases for ``f(t, q, qd, alpha_hat, p)`` made by sympy.lambdify (single calls on lists, and batches)."""
    singles = [(float(t), [float(x) for x in q], [float(x) for x in qd], [float(x) for x in a])
               for t, q, qd, a in states[:single_calls]]
    return _cases(f, "sympy.lambdify (cse=True)", "single call", singles, states, batches, extra=(pvals,))


def time_cases(cases: dict[str, Case], rounds: int, min_seconds: float) -> dict[str, dict[str, float]]:
    """Median seconds per evaluation over ``rounds`` interleaved rounds."""
    reps: dict[str, int] = {}
    for name, (fn, _) in cases.items():
        fn()  # warm up
        r = 1
        while True:
            t0 = time.perf_counter()
            for _ in range(r):
                fn()
            dt = time.perf_counter() - t0
            if dt >= min_seconds or r >= 1 << 20:
                break
            r = max(r * 2, int(r * min_seconds / max(dt, 1e-9) * 1.1))
        reps[name] = r
    names = list(cases)
    samples: dict[str, list[float]] = {n: [] for n in names}
    for rnd in range(rounds):
        for j in range(len(names)):
            name = names[(j + rnd) % len(names)]
            fn, elements = cases[name]
            r = reps[name]
            t0 = time.perf_counter()
            for _ in range(r):
                fn()
            samples[name].append((time.perf_counter() - t0) / (r * elements))
    return {n: {"median": statistics.median(v), "min": min(v), "max": max(v), "rounds": len(v)}
            for n, v in samples.items()}


def check_python(mod: Any, f: Callable[..., Any], pvals: list[float], states: Sequence[State]) -> float:
    """Max relative difference of tau between the NumPy module and the lambdified naive formulas."""
    from ukgen.symbolic.casadi_check import relative_error

    worst = 0.0
    for t, q, qd, a in states:
        tau, _beta, _ahd, st = mod.control(t, np.array(q), np.array(qd), np.array(a))
        if int(np.max(st)) & ~3:
            continue
        outs = f(t, q, qd, a, pvals)
        worst = max(worst, relative_error(np.array([float(x) for x in outs[:len(q)]]), np.asarray(tau).ravel()))
    return worst


def numpy_module(ctx: Context) -> Any:
    """The paper's generated NumPy module, written to the work folder and imported."""
    from ukgen.codegen.build import generate_files
    from ukgen.codegen.runtime import load_numpy_module

    pydir = ctx.workdir / "py"
    pydir.mkdir(parents=True, exist_ok=True)
    for fname, text in generate_files(PAPER, targets=("numpy",)).items():
        (pydir / fname).write_text(text, encoding="utf-8")
    return load_numpy_module(pydir / f"{ctx.paper().name}_numpy.py")


def run(ctx: Context) -> None:
    log("timing Python")
    sb = ctx.paper()
    mod = numpy_module(ctx)
    cases = numpy_cases(mod, sb.states, BATCHES)
    t0 = time.perf_counter()
    lam_f = naive.lambdified(sb.naive, use_cse=True)
    lambdify_seconds = time.perf_counter() - t0
    pv = param_values(sb.model)
    pvals = [pv[nm] for nm in sb.naive.param_names]
    cases.update(lambdify_cases(lam_f, pvals, sb.states, BATCHES))
    ctx.report["py_check"] = check_python(mod, lam_f, pvals, sb.states)
    ptime = time_cases(cases, rounds=3 if ctx.quick else 9, min_seconds=0.02 if ctx.quick else 0.2)
    ctx.report["py_times"] = ptime
    emit = ctx.emit
    emit(f"## Python ({sb.name})")
    emit()
    emit(table(["case", "median per controller evaluation", "evaluations / s"],
               [[label, fmt_s(t["median"]), f"{1.0 / t['median']:,.0f}"] for label, t in ptime.items()]))
    emit()
    emit(f"NumPy module vs sympy.lambdify of the naive formulas: max rel. diff of tau "
         f"{ctx.report['py_check']:.1e}; lambdify took {lambdify_seconds:.1f} s.")
    emit()
    b = ptime["numpy module, batch 10000"]["median"]
    ctx.targets.append(("NumPy batch 10000 >= 1,000,000 evaluations/s", 1.0 / b >= 1e6, f"{1.0 / b:,.0f}/s"))


FAMILY = Family("python", "NumPy module and sympy.lambdify: time per controller evaluation", run)
