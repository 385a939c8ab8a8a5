"""One chunk of a sweep: B sampled plants integrated together, reduced to per-plant summaries.

A :class:`ChunkJob` is what an engine ships to a worker (the spec text, the sample indices, the horizon);
:func:`run_chunk` draws the samples (:mod:`ukgen.analysis.sweep.sampling`), integrates them in one batch
(:func:`ukgen.sim.batch_plant.run_rk4_batch` with the generated NumPy controller, or the C chunk kernel
``ukgen.analysis.sweep.c_kernel.run_chunk_c`` for ``controller="c"``) and returns a :class:`ChunkSummary`:
per-plant figures and a decimated ``||beta||(t)``, never trajectories. The per-process
:class:`SweepContext` (spec, derivation, controller, plant) is built once per worker and cached.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import sympy as sp

from ukgen.analysis.sweep.sampling import initial_states, sample
from ukgen.sim.batch_plant import BatchPlant, run_rk4_batch
from ukgen.sim.result import ERROR_BITS
from ukgen.sim.simulation import _bands_and_arrivals, generated_controller
from ukgen.spec.loader import Spec, parse_spec
from ukgen.symbolic.derivation import Derivation, derive
from ukgen.symbolic.model import build_model

#: the transient is the first 25 % of the horizon, as in ``ukgen simulate`` (ukgen.sim.report)
TRANSIENT_FRACTION = 0.25


@dataclass
class ChunkJob:
    """The work of one task: samples ``start .. stop - 1`` of the campaign with seed ``seed``."""

    spec_text: str
    spec_file: str
    seed: int
    start: int
    stop: int
    steps: int
    dt: float
    every: int
    k_transient: int
    controller: str = "numpy"


@dataclass
class ChunkSummary:
    """Per-plant results of one chunk: arrays over the batch, one entry per plant (envelope: decimated ||beta||)."""

    index: np.ndarray
    completed: np.ndarray
    k_end: np.ndarray
    stop: np.ndarray
    beta_norm_final: np.ndarray
    beta_norm_max_after: np.ndarray
    tau_abs_max: np.ndarray
    status_or: np.ndarray
    y_final: np.ndarray
    band_d_min: np.ndarray
    band_d_max: np.ndarray
    envelope: np.ndarray
    values: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    dq0: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    dqd0: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    wall_s: float = 0.0


class SweepContext:
    """Everything a worker needs for the chunks of one spec (built once per process)."""

    def __init__(self, spec: Spec) -> None:
        self.spec = spec
        self.d: Derivation = derive(build_model(spec))
        self.n = spec.n
        self.random_names = list(spec.random)
        self.ctrl = None  # the generated NumPy controller, on first use
        self.nalpha = len(spec.controller.alpha0)
        self.alpha0 = np.array(spec.controller.alpha0, dtype=float)
        bands, arrivals = _bands_and_arrivals(self.d, {c.name for c in spec.constraints})
        self.band_objs, self.arrivals = bands, arrivals
        self.bands = [(b.name, b.lower, b.upper) for b in bands]
        subs = {self.d.params[k]: v for k, v in self.d.model.parameters.items()}
        self.band_d = [self.d.lower(c.fields["d"].expr).subs(subs) for c in spec.constraints  # type: ignore[union-attr]
                       if c.kind == "band"]
        self.nc = len(spec.constraints)
        self.scratch: dict[str, Any] = {}
        self._plant: BatchPlant | None = None

    @property
    def plant(self) -> BatchPlant:
        if self._plant is None:
            self._plant = BatchPlant(self.d)
        return self._plant


_CONTEXTS: dict[tuple[str, str], SweepContext] = {}


def context_for(spec_text: str, spec_file: str) -> SweepContext:
    """The cached :class:`SweepContext` of a spec text in this process."""
    key = (hashlib.sha256(spec_text.encode("utf-8")).hexdigest(), spec_file)
    ctx = _CONTEXTS.get(key)
    if ctx is None:
        ctx = _CONTEXTS[key] = SweepContext(parse_spec(spec_text, spec_file))
    return ctx


class _Reducer:
    """The observer of :func:`run_rk4_batch`: running per-plant figures over the recorded samples."""

    def __init__(self, ctx: SweepContext, B: int, steps: int, every: int, k_transient: int) -> None:
        self.ctx, self.every, self.k_tr = ctx, every, k_transient
        nb = len(ctx.band_objs)
        self.bn_final = np.full(B, np.nan)
        self.bn_max = np.full(B, -np.inf)
        self.after_seen = np.zeros(B, dtype=bool)
        self.tau_max = np.full(B, -np.inf)
        self.status = np.zeros(B, dtype=np.int64)
        self.dmin = np.full((B, nb), np.inf)
        self.dmax = np.full((B, nb), -np.inf)
        self.env = np.full((B, steps // every + 1), np.nan)

    def __call__(self, k: int, t: float, y: np.ndarray, tau: np.ndarray, beta: np.ndarray,
                 st: np.ndarray, rec: np.ndarray) -> None:
        n = self.ctx.n
        ss = np.zeros(len(st))
        for row in beta:  # row by row: a column's value does not depend on the batch size
            ss = ss + row * row
        bn = np.sqrt(ss)
        bad = (st & ERROR_BITS) != 0
        if bad.any():
            bn = np.where(bad, np.nan, bn)
        tm = np.max(np.abs(tau), axis=0)
        if rec.all():  # every plant recorded (the usual case): the same values without the masks
            self.bn_final = bn
            if k >= self.k_tr:
                self.bn_max = np.maximum(self.bn_max, bn)
                self.after_seen[:] = True
            self.tau_max = np.maximum(self.tau_max, tm)
            self.status |= st
            for j, b in enumerate(self.ctx.band_objs):
                dv = np.asarray(b.d(t, *y[:n]), dtype=float)
                np.minimum(self.dmin[:, j], dv, out=self.dmin[:, j])
                np.maximum(self.dmax[:, j], dv, out=self.dmax[:, j])
            if k % self.every == 0:
                self.env[:, k // self.every] = bn
            return
        self.bn_final = np.where(rec, bn, self.bn_final)
        if k >= self.k_tr:
            self.bn_max = np.where(rec, np.maximum(self.bn_max, bn), self.bn_max)
            self.after_seen |= rec
        self.tau_max = np.where(rec, np.maximum(self.tau_max, tm), self.tau_max)
        self.status[rec] |= st[rec]
        for j, b in enumerate(self.ctx.band_objs):
            dv = np.broadcast_to(np.asarray(b.d(t, *y[:n]), dtype=float), rec.shape)
            self.dmin[:, j] = np.where(rec, np.minimum(self.dmin[:, j], dv), self.dmin[:, j])
            self.dmax[:, j] = np.where(rec, np.maximum(self.dmax[:, j], dv), self.dmax[:, j])
        if k % self.every == 0:
            self.env[:, k // self.every] = np.where(rec, bn, np.nan)


def run_chunk_numpy(ctx: SweepContext, index: np.ndarray, values: np.ndarray, y0: np.ndarray, steps: int,
                    dt: float, every: int, k_transient: int) -> ChunkSummary:
    """Integrate one batch with the generated NumPy controller. ``values`` (B, R), ``y0`` (B, 2n + nalpha)."""
    if ctx.ctrl is None:
        ctx.ctrl = generated_controller(ctx.spec, "numpy")
    B = len(index)
    red = _Reducer(ctx, B, steps, every, k_transient)
    stop, k_end, y = run_rk4_batch(ctx.plant, ctx.ctrl, np.asarray(y0, dtype=float).T,
                                   np.asarray(values, dtype=float).reshape(B, -1).T, dt, steps, red)
    bn_max = np.where(red.after_seen, red.bn_max, np.nan)
    return ChunkSummary(
        index=np.asarray(index, dtype=np.int64), completed=(stop == 0) & (k_end == steps), k_end=k_end, stop=stop,
        beta_norm_final=red.bn_final, beta_norm_max_after=bn_max, tau_abs_max=red.tau_max,
        status_or=red.status, y_final=y.T.copy(), band_d_min=red.dmin, band_d_max=red.dmax, envelope=red.env,
    )


def run_chunk(job: ChunkJob) -> ChunkSummary:
    """The task an engine runs: sample, integrate, summarise (see the module docstring)."""
    import time

    ctx = context_for(job.spec_text, job.spec_file)
    t0 = time.perf_counter()  # the chunk's own work (a worker's one-time set-up is not in it)
    index = np.arange(job.start, job.stop, dtype=np.int64)
    values, dq, dqd = sample(ctx.spec, job.seed, index)
    y0 = initial_states(ctx.spec, ctx.alpha0, dq, dqd)
    if job.controller == "c":
        from ukgen.analysis.sweep.c_kernel import run_chunk_c  # helper H3's C chunk kernel

        fields = run_chunk_c(ctx, index, values, y0, job.steps, job.dt, job.every, job.k_transient)
        out = fields if isinstance(fields, ChunkSummary) else ChunkSummary(**fields)
    else:
        out = run_chunk_numpy(ctx, index, values, y0, job.steps, job.dt, job.every, job.k_transient)
    out.values, out.dq0, out.dqd0 = values, dq, dqd
    out.wall_s = time.perf_counter() - t0
    return out


def transient_index(steps: int, dt: float, t_final: float) -> int:
    """The first sample ``k`` with ``k dt >= 0.25 t_final`` (``ukgen simulate``'s transient, to 1e-12)."""
    t_tr = TRANSIENT_FRACTION * t_final
    k = max(0, math.floor(t_tr / dt) - 1)
    while k <= steps and k * dt < t_tr - 1e-12:
        k += 1
    return k


def band_d_exprs(ctx: SweepContext) -> list[sp.Expr]:
    """Each band's d in the coordinates (parameters substituted): for the C kernel."""
    return list(ctx.band_d)
