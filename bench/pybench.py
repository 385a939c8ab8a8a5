"""Python-side timing: the generated NumPy module and sympy.lambdify of the naive formulas.

Every case is a callable doing a fixed amount of work (``elements`` controller
evaluations); cases are calibrated to a minimum duration, then timed in rounds with
a rotated order (interleaved) and the median per evaluation is reported.
"""
from __future__ import annotations

import statistics
import time
from typing import Callable

import numpy as np


def _stack(states, B: int):
    """Batch arrays (t (B,), q (NQ, B), qd (NQ, B), alpha (NA, B)) tiled from the states."""
    idx = np.arange(B) % len(states)
    t = np.array([states[i][0] for i in idx])
    q = np.array([states[i][1] for i in idx]).T.copy()
    qd = np.array([states[i][2] for i in idx]).T.copy()
    a = np.array([states[i][3] for i in idx]).T.copy()
    return t, q, qd, a


def numpy_cases(mod, states, batches: list[int], single_calls: int = 64) -> dict[str, tuple[Callable[[], object], int]]:
    """``{label: (callable, evaluations per call)}`` for the generated NumPy module."""
    cases: dict[str, tuple[Callable[[], object], int]] = {}
    singles = [(t, np.asarray(q, float), np.asarray(qd, float), np.asarray(a, float)) for t, q, qd, a in states]
    ns = min(single_calls, len(singles))

    def single() -> None:
        for i in range(ns):
            t, q, qd, a = singles[i]
            mod.control(t, q, qd, a)

    cases["numpy module, single call (NQ,)"] = (single, ns)
    for B in batches:
        t, q, qd, a = _stack(states, B)
        cases[f"numpy module, batch {B}"] = ((lambda t=t, q=q, qd=qd, a=a: mod.control(t, q, qd, a)), B)
    return cases


def lambdify_cases(f, pvals: list[float], states, batches: list[int], single_calls: int = 64
                   ) -> dict[str, tuple[Callable[[], object], int]]:
    cases: dict[str, tuple[Callable[[], object], int]] = {}
    singles = [(float(t), [float(x) for x in q], [float(x) for x in qd], [float(x) for x in a]) for t, q, qd, a in states]
    ns = min(single_calls, len(singles))

    def single() -> None:
        for i in range(ns):
            t, q, qd, a = singles[i]
            f(t, q, qd, a, pvals)

    cases["sympy.lambdify (cse=True), single call"] = (single, ns)
    for B in batches:
        t, q, qd, a = _stack(states, B)
        cases[f"sympy.lambdify (cse=True), batch {B}"] = ((lambda t=t, q=q, qd=qd, a=a: f(t, q, qd, a, pvals)), B)
    return cases


def time_cases(cases: dict[str, tuple[Callable[[], object], int]], rounds: int, min_seconds: float
               ) -> dict[str, dict[str, float]]:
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
