"""Robustness campaigns (``ukgen sweep``): N sampled plants of a spec's random uncertainty set, each in
closed loop with the generated controller, reduced to per-plant figures and an envelope of ``||beta||``.

Plant ``i`` draws its values from ``numpy.random.SeedSequence(seed).spawn(N)[i]``
(:mod:`ukgen.analysis.sweep.sampling`); chunks of ``chunk`` plants are integrated together in one batch
(:mod:`ukgen.analysis.sweep.chunk`, the same zero-order-hold RK4 as ``ukgen simulate``) on an engine
(:mod:`ukgen.analysis.sweep.engine`), so the rows are the same for any chunk size, worker count or engine.
Files and plots: :mod:`ukgen.analysis.sweep.output`.

A plant *passes* when it completed the horizon and ``max ||beta||`` after the transient (the first 25 % of
the horizon, as in ``ukgen simulate``) is at most ``beta_tol``. A plant that blows up (non-finite state,
singular true mass matrix, non-finite control) is a result: ``completed = false`` with its stop reason.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ukgen.analysis.sweep.chunk import (
    TRANSIENT_FRACTION,
    ChunkJob,
    ChunkSummary,
    transient_index,
)
from ukgen.analysis.sweep.engine import EngineRun, execute
from ukgen.core.errors import UkgenError
from ukgen.sim.batch_plant import STOP_KINDS
from ukgen.sim.integrators import horizon_steps
from ukgen.sim.result import STATUS_EVENTS
from ukgen.spec.loader import Spec

CONTROLLERS = ("numpy", "c")
DEFAULT_BETA_TOL = 1e-2
DEFAULT_CHUNK = 1000
#: the NumPy controller's default chunk: the batched loop is bound by NumPy's per-call overhead, so larger
#: batches are faster up to about 4000 plants (formation_random: 4.6e5 plant-steps/s at 1000, 7.3e5 at
#: 4000, 7.2e5 at 8000; bench/sweep_bench.py --chunks), capped so that a batch of the controller's n x n,
#: k x n and k x k arrays stays near NUMPY_CHUNK_ENTRIES doubles (large formations)
NUMPY_CHUNK = 4000
NUMPY_CHUNK_ENTRIES = 4_000_000


def default_chunk(spec: Spec, controller: str, engine: str, samples: int, workers: int | None) -> int:
    """The chunk size when ``--chunk`` is not given (results are the same for any chunk size): the C
    kernel runs plant after plant, so 1000 (progress and Ctrl-C granularity); the NumPy batch as large as
    pays (:data:`NUMPY_CHUNK`, fewer for large systems); a Dask campaign at least 4 chunks per worker."""
    if controller == "c":
        chunk = DEFAULT_CHUNK
    else:
        n, k = spec.n, len(spec.constraints)
        chunk = min(NUMPY_CHUNK, max(100, NUMPY_CHUNK_ENTRIES // (n * n + k * n + k * k)))
    if engine != "local":
        chunk = max(1, min(chunk, -(-samples // (4 * (workers or 2)))))
    return chunk
#: points of the envelope's time grid (the decimation of ||beta||(t) the tasks return)
DEFAULT_ENVELOPE_POINTS = 400


@dataclass
class SweepResult:
    """A finished (or interrupted) campaign: per-plant columns sorted by index, the envelope, the summary."""

    spec: Spec
    columns: dict[str, np.ndarray]
    random_names: list[str]
    t_grid: np.ndarray
    envelope: np.ndarray  # (plants, grid) ||beta|| at the grid times, NaN where undefined / stopped
    summary: dict[str, Any]
    passed: np.ndarray
    events: list[str] = field(default_factory=list)
    dt: float = 1e-3
    t_final: float = 1.0

    def worst(self, k: int) -> list[int]:
        """Positions (into the columns) of the ``k`` worst plants: not completed or undefined first, then by
        decreasing post-transient max of ||beta||; ties by index."""
        key = np.where(np.isfinite(self.columns["beta_norm_max_after_transient"]) & self.columns["completed"],
                       self.columns["beta_norm_max_after_transient"], np.inf)
        order = sorted(range(len(key)), key=lambda j: (-key[j], int(self.columns["index"][j])))
        return order[:k]


def horizon(spec: Spec, t_final: float | None, dt: float | None) -> tuple[float, float, int]:
    """(T, dt, steps) exactly as ``ukgen simulate`` rounds them."""
    T = float(t_final if t_final is not None else spec.simulation.t_final)
    h = float(dt if dt is not None else spec.simulation.dt)
    return T, h, horizon_steps(T, h)


def plan_jobs(spec: Spec, samples: int, seed: int, chunk: int, steps: int, dt: float, T: float,
              envelope_points: int, controller: str) -> list[ChunkJob]:
    """The chunks ``[start, stop)`` of the campaign."""
    every = max(1, math.ceil(steps / max(1, envelope_points - 1)))
    k_tr = transient_index(steps, dt, T)
    return [ChunkJob(spec.text, spec.file, seed, s, min(s + chunk, samples), steps, dt, every, k_tr, controller)
            for s in range(0, samples, chunk)]


def sweep(spec: Spec, samples: int, seed: int = 0, engine: str = "local", workers: int | None = None,
          scheduler: str | None = None, chunk: int | None = None, controller: str = "numpy",
          t_final: float | None = None, dt: float | None = None, beta_tol: float = DEFAULT_BETA_TOL,
          envelope_points: int = DEFAULT_ENVELOPE_POINTS, progress: bool | None = None) -> SweepResult:
    """Run a campaign (see the module docstring); Ctrl-C returns what finished (``summary['interrupted']``)."""
    if samples < 1:
        raise UkgenError("--samples must be at least 1")
    if controller not in CONTROLLERS:
        raise UkgenError(f"unknown controller {controller!r} ({', '.join(CONTROLLERS)})")
    if not spec.text:
        raise UkgenError("the spec has no source text (load it with ukgen.load or parse_spec)")
    if spec.actuators is not None or spec.plant_constraints:
        raise UkgenError(f"{spec.file}: ukgen sweep has no batched plant with actuators or plant constraints "
                         "(wheeled robots, issue 17) yet; simulate such a spec one plant at a time with ukgen simulate")
    head = sample_header(spec, list(spec.random))
    clash = sorted({c for c in head if head.count(c) > 1})
    if clash:
        raise UkgenError(f"{spec.file}: random variable name(s) {', '.join(clash)} clash with samples.csv columns "
                         "of the same name: rename them")
    if not spec.random and spec.random_initial is None:
        raise UkgenError(f"{spec.file}: no uncertainty.random or uncertainty.initial: every sampled plant would "
                         "be the same (see 'Robustness campaigns' in the README; one plant: ukgen simulate)")
    T, h, steps = horizon(spec, t_final, dt)
    if chunk is None:
        chunk = default_chunk(spec, controller, engine, samples, workers)
    if chunk < 1:
        raise UkgenError("--chunk must be at least 1")
    jobs = plan_jobs(spec, samples, seed, chunk, steps, h, T, envelope_points, controller)
    t0 = time.perf_counter()
    run = execute(jobs, engine, workers, scheduler, progress)
    wall = time.perf_counter() - t0
    return collect(spec, run, jobs, samples, seed, chunk, controller, T, h, steps, beta_tol, wall)


def sample_header(spec: Spec, random_names: list[str]) -> list[str]:
    """The columns of samples.csv, in order (see ukgen.analysis.sweep.output.sample_rows)."""
    coords = list(spec.coordinates)
    pert = spec.random_initial
    head = ["index", *random_names]
    if pert is not None and pert.q_std is not None:
        head += [f"dq0_{x}" for x in coords]
    if pert is not None and pert.qd_std is not None:
        head += [f"dqd0_{x}" for x in coords]
    head += ["completed", "t_end", "stop_reason", "beta_norm_final", "beta_norm_max_after_transient", "tau_max",
             "status_bits", "events", "within_tol"]
    arrivals = [cs.name for cs in spec.constraints if cs.kind == "arrival"]
    bands = [cs.name for cs in spec.constraints if cs.kind == "band"]
    return head + [f"arrival_error_{a}" for a in arrivals] + [f"band_margin_{b}" for b in bands]


def _cat(results: list[ChunkSummary], name: str, width: int | None = None) -> np.ndarray:
    arrs = [getattr(r, name) for r in results]
    if not arrs:
        return np.zeros((0,) if width is None else (0, width))
    return np.concatenate(arrs, axis=0)


def collect(spec: Spec, run: EngineRun, jobs: list[ChunkJob], samples: int, seed: int, chunk: int,
            controller: str, T: float, h: float, steps: int, beta_tol: float, wall: float) -> SweepResult:
    """Merge the chunks (any order) into per-plant columns sorted by index, and summarise."""
    res = sorted(run.results, key=lambda r: int(r.index[0]) if len(r.index) else -1)
    n = spec.n
    names = list(spec.random)
    nbands = sum(cs.kind == "band" for cs in spec.constraints)  # widths also when no chunk finished (Ctrl-C)
    idx = _cat(res, "index")
    every = jobs[0].every
    G = steps // every + 1
    cols: dict[str, np.ndarray] = {
        "index": idx, "values": _cat(res, "values", len(names)), "dq0": _cat(res, "dq0", n),
        "dqd0": _cat(res, "dqd0", n), "completed": _cat(res, "completed").astype(bool),
        "t_end": _cat(res, "k_end") * h, "stop": _cat(res, "stop"),
        "beta_norm_final": _cat(res, "beta_norm_final"),
        "beta_norm_max_after_transient": _cat(res, "beta_norm_max_after"),
        "tau_max": _cat(res, "tau_abs_max"), "status_bits": _cat(res, "status_or").astype(np.int64),
        "y_final": _cat(res, "y_final", 2 * n + len(spec.controller.alpha0)),
        "band_d_min": _cat(res, "band_d_min", nbands), "band_d_max": _cat(res, "band_d_max", nbands),
    }
    env = _cat(res, "envelope", G).reshape(len(idx), G)
    from ukgen.analysis.sweep.metrics import arrival_errors, band_margins, plant_events

    ctx_bands, arrivals = _geometry(spec)
    cols["arrival_error"] = arrival_errors(spec, arrivals, cols["y_final"], cols["t_end"])
    cols["band_margin"] = band_margins(ctx_bands, cols["band_d_min"], cols["band_d_max"])
    events = plant_events(cols, ctx_bands, STOP_KINDS, STATUS_EVENTS)
    bmax = cols["beta_norm_max_after_transient"]
    with np.errstate(invalid="ignore"):
        passed = cols["completed"] & np.isfinite(bmax) & (bmax <= beta_tol)
    t_grid = np.arange(G) * every * h
    result = SweepResult(spec, cols, names, t_grid, env, {}, passed, events, h, T)
    from ukgen.analysis.sweep.metrics import summarize

    result.summary = summarize(result, run, jobs, samples, seed, chunk, controller, steps, beta_tol, wall,
                               TRANSIENT_FRACTION * T)
    return result


def _geometry(spec: Spec):
    from ukgen.analysis.sweep.chunk import context_for

    ctx = context_for(spec.text, spec.file)
    return ctx.bands, ctx.arrivals
