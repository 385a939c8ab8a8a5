"""The C chunk kernel of ``ukgen sweep --controller c``: a whole chunk of plants in closed loop in C.

:func:`chunk_sources` generates, for one spec, the controller C (double), the true plant
(:mod:`ukgen.codegen.plant_c`, every parameter and random variable a field) and the chunk loop
(``templates/c/chunk.c.jinja``, a runtime-only translation unit that includes both);
:class:`ChunkKernel` compiles them once into the per-user cache (keyed by the sources' content, see
:func:`ukgen.codegen.runtime.compile_shared`) and runs chunks: arrays of per-plant values and initial
states in, per-plant summaries, final states, band ranges and a decimated ``||beta||(t)`` out.

The loop is the sampled-data RK4 of ``ukgen simulate`` (:func:`ukgen.sim.integrators.run_rk4`): the
controller once per step at ``t_k = k dt``, tau and alpha_hat_dot held over one classical RK4 step,
the same operations in the same order; the summaries follow :func:`ukgen.sim.report.summarize`
(transient, NaN where ``simulate`` reports None). A :class:`ChunkSources` is plain data: it pickles
cheaply to Dask workers, which compile it (or find it in their cache) on first use.
"""
from __future__ import annotations

import ctypes
import hashlib
import math
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ukgen.codegen.plant_c import CHUNK_STOPS, CHUNK_SUMMARY, emit_chunk_c, emit_plant_c
from ukgen.core.errors import UkgenError
from ukgen.sim.integrators import horizon_steps
from ukgen.sim.report import TRANSIENT_FRACTION
from ukgen.spec.loader import Spec, load_spec
from ukgen.symbolic.derivation import Derivation, derive
from ukgen.symbolic.model import build_model
from ukgen.synthesis.controller import Plan, synthesize

#: On top of compile_shared's -std=c99 -O2 -fPIC: -O3, and -fno-semantic-interposition so that the
#: controller and plant functions (extern in their own files, included here) may be inlined into the
#: time loop although the library is position-independent: without it GCC keeps every call, and
#: callgrind counts 1625 instructions per plant-step on formation_random instead of 1312 (results are
#: bit-identical). -fno-math-errno: sqrt becomes the sqrtsd instruction without the errno branch and
#: call for a negative argument (the kernel never reads errno; the value, NaN there, is the same):
#: bit-identical final states; +9 % plant-steps/s on formation_random in an A/B under load, no measurable
#: change on a quiet host with the plant's reciprocal masses and oscillator rotations in. No fast-math, so every
#: operation is rounded as written (ISO C mode keeps -ffp-contract=off: no fused multiply-adds either);
#: no -march, so a cached library runs on any x86-64.
KERNEL_FLAGS = ("-O3", "-fno-semantic-interposition", "-fno-math-errno")
#: default number of envelope intervals (the envelope has about this many + 1 points)
ENVELOPE_POINTS = 500


@dataclass(frozen=True)
class ChunkSources:
    """Everything a worker needs to compile and call the kernel (plain, picklable data)."""

    name: str
    files: tuple[tuple[str, str], ...]     # (file name, text): NAME.c/.h, NAME_plant.c/.h, NAME_chunk.c
    nq: int
    nc: int
    nalpha: int
    fields: tuple[str, ...]                # NAME_plant_params: spec parameters, then random variables
    nrandom: int
    defaults: tuple[float, ...]            # nominal value of every field
    bands: tuple[str, ...]
    alpha0: tuple[float, ...]
    t_final: float
    dt: float
    q0: tuple[float, ...]
    qd0: tuple[float, ...]

    @property
    def key(self) -> str:
        """sha256 of the sources (what the compiled library depends on, with the compiler)."""
        h = hashlib.sha256()
        for fname, text in self.files:
            for part in (fname.encode(), text.encode("utf-8")):
                h.update(len(part).to_bytes(8, "little"))
                h.update(part)
        return h.hexdigest()

    @property
    def random(self) -> tuple[str, ...]:
        return self.fields[len(self.fields) - self.nrandom:] if self.nrandom else ()


def chunk_sources(spec: Spec | str | Path, derivation: Derivation | None = None, plan: Plan | None = None,
                  random_nominal: Mapping[str, float] | None = None) -> ChunkSources:
    """Generate the kernel's sources for a spec (a loaded :class:`Spec` or a path)."""
    from ukgen.codegen.c import emit_c

    if not isinstance(spec, Spec):
        spec = load_spec(spec)
    d = derivation or derive(build_model(spec))
    plan = plan or synthesize(d)
    files = dict(emit_c(plan, "double"))
    plant_files, layout = emit_plant_c(d, random_nominal)
    files.update(plant_files)
    files.update(emit_chunk_c(layout, spec.file, spec.sha256))
    sim = spec.simulation
    n = spec.n
    return ChunkSources(
        name=spec.name, files=tuple(sorted(files.items())), nq=n, nc=plan.k, nalpha=plan.nalpha,
        fields=layout.fields, nrandom=len(layout.random), defaults=layout.defaults, bands=layout.bands,
        alpha0=tuple(float(a) for a in plan.alpha0), t_final=float(sim.t_final), dt=float(sim.dt),
        q0=tuple(float(x) for x in sim.q0), qd0=tuple(float(x) for x in (sim.qd0 or [0.0] * n)),
    )


def transient_index(steps: int, dt: float, t_transient: float) -> int:
    """The first sample ``k`` with ``k dt >= t_transient - 1e-12`` (ukgen.sim.report's test), or
    ``steps + 1`` if none."""
    k = max(0, int(math.floor(t_transient / dt)) - 1)
    while k <= steps and k * dt < t_transient - 1e-12:
        k += 1
    return k


class ChunkKernel:
    """The compiled chunk kernel of one spec (compiled lazily, on first :meth:`run`)."""

    def __init__(self, sources: ChunkSources) -> None:
        self.sources = sources
        self._fn = None
        self._lib: ctypes.CDLL | None = None

    @classmethod
    def for_spec(cls, spec: Spec | str | Path, derivation: Derivation | None = None,
                 plan: Plan | None = None) -> ChunkKernel:
        return cls(chunk_sources(spec, derivation, plan))

    def __getstate__(self) -> dict:  # a worker gets the sources and compiles (or hits its cache)
        return {"sources": self.sources}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["sources"])  # type: ignore[misc]

    @property
    def ny(self) -> int:
        return 2 * self.sources.nq + self.sources.nalpha

    def compile(self) -> None:
        """Compile (or load from the per-user cache) and bind ``NAME_chunk``."""
        if self._fn is not None:
            return
        from ukgen.codegen.runtime import compile_shared, load_shared

        src = self.sources
        with tempfile.TemporaryDirectory(prefix="ukgen-chunk-") as tmp:
            folder = Path(tmp)
            for fname, text in src.files:
                (folder / fname).write_text(text, encoding="utf-8")
            chunk = folder / f"{src.name}_chunk.c"
            deps = tuple(folder / f for f, _ in src.files if f != chunk.name)
            lib = load_shared(compile_shared(chunk, KERNEL_FLAGS, deps=deps))
        fn = getattr(lib, f"{src.name}_chunk")
        dptr = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
        lng = ctypes.c_long
        fn.argtypes = [lng, lng, ctypes.c_double, lng, lng, lng, dptr, dptr, dptr, dptr, dptr, dptr, dptr]
        fn.restype = ctypes.c_int
        self._lib, self._fn = lib, fn

    def default_values(self) -> np.ndarray:
        """The nominal value of every plant field, shape ``(NFIELDS,)``."""
        return np.array(self.sources.defaults, dtype=float)

    def values_array(self, values: Mapping[str, object] | np.ndarray | None, B: int) -> np.ndarray:
        """Per-plant field values as a C-contiguous ``(B, NFIELDS)`` array: a mapping name -> scalar or
        ``(B,)`` (missing fields at their nominal value), or an array in field order."""
        src = self.sources
        if values is None or isinstance(values, Mapping):
            out = np.tile(self.default_values(), (B, 1))
            index = {f: i for i, f in enumerate(src.fields)}
            for key, v in (values or {}).items():
                if key not in index:
                    raise UkgenError(f"unknown plant field {key!r} (known: {', '.join(src.fields)})")
                col = np.asarray(v, dtype=float)
                if col.ndim > 1 or (col.ndim == 1 and col.shape[0] != B):
                    raise UkgenError(f"plant field {key!r}: expected a scalar or shape ({B},), got {col.shape}")
                out[:, index[key]] = col
            return np.ascontiguousarray(out)
        arr = np.asarray(values, dtype=float)
        if arr.shape != (B, len(src.fields)):
            raise UkgenError(f"plant values: expected shape ({B}, {len(src.fields)}), got {arr.shape}")
        return np.ascontiguousarray(arr)

    def run(self, values: Mapping[str, object] | np.ndarray | None = None, q0: np.ndarray | None = None,
            qd0: np.ndarray | None = None, t_final: float | None = None, dt: float | None = None,
            t_transient: float | None = None, every: int | None = None, alpha0: np.ndarray | None = None,
            batch: int | None = None) -> dict[str, np.ndarray]:
        """Simulate a chunk of ``B`` plants (``B`` from ``q0``/``qd0``/``values``, or ``batch``).

        ``q0``, ``qd0``: ``(B, NQ)`` (or ``(NQ,)`` for all; default the spec's initial state);
        ``alpha0``: ``(NALPHA,)`` or ``(B, NALPHA)`` (default the spec's); ``t_final``, ``dt``: default the
        spec's; ``t_transient`` default ``0.25 t_final``; ``every``: envelope decimation in steps (default
        about ``ENVELOPE_POINTS`` intervals). Returns :meth:`run_arrays`'s dict.
        """
        src = self.sources
        n, na = src.nq, src.nalpha
        T = float(t_final if t_final is not None else src.t_final)
        h = float(dt if dt is not None else src.dt)
        steps = horizon_steps(T, h)
        t_tr = float(t_transient if t_transient is not None else TRANSIENT_FRACTION * T)
        if every is None:
            every = max(1, steps // ENVELOPE_POINTS)
        sizes = [np.shape(x)[0] for x in (q0, qd0) if x is not None and np.ndim(x) == 2]
        if isinstance(values, np.ndarray) and values.ndim == 2:
            sizes.append(values.shape[0])
        elif isinstance(values, Mapping):
            sizes += [np.shape(v)[0] for v in values.values() if np.ndim(v) == 1]
        if batch is not None:
            sizes.append(int(batch))
        B = sizes[0] if sizes else 1
        if any(s != B for s in sizes):
            raise UkgenError(f"inconsistent batch sizes {sorted(set(sizes))}")
        y0 = np.empty((B, 2 * n + na))
        y0[:, :n] = self._rows(q0, src.q0, n, B, "q0")
        y0[:, n:2 * n] = self._rows(qd0, src.qd0, n, B, "qd0")
        y0[:, 2 * n:] = self._rows(alpha0, src.alpha0, na, B, "alpha0")
        return self.run_arrays(self.values_array(values, B), y0, steps, h, transient_index(steps, h, t_tr), every)

    def run_arrays(self, V: np.ndarray, y0: np.ndarray, steps: int, dt: float, k_transient: int,
                   every: int) -> dict[str, np.ndarray]:
        """The kernel on ready arrays: ``V`` ``(B, NFIELDS)`` plant values, ``y0`` ``(B, NY)`` initial
        ``[q, qd, alpha_hat]``; samples ``k = 0 .. steps`` at ``t_k = k dt``, those with ``k >= k_transient``
        after the transient, the envelope at ``k = j every``.

        Returns one array per summary field (``CHUNK_SUMMARY``; ``completed`` bool, ``stop`` int with
        ``stop_kind`` names, ``status_or`` int), ``y_final`` (and its ``q_final``, ``qd_final``,
        ``alpha_hat_final`` parts), ``band_d_min`` / ``band_d_max`` ``(B, NBANDS)``, ``envelope``
        ``(B, steps // every + 1)`` at times ``envelope_t``, ``plant_steps`` and ``wall_time_s``.
        """
        src = self.sources
        n = src.nq
        V = np.ascontiguousarray(V, dtype=np.float64)
        y0 = np.ascontiguousarray(y0, dtype=np.float64)
        B = V.shape[0] if V.ndim == 2 else -1
        if V.shape != (B, len(src.fields)) or y0.shape != (B, self.ny):
            raise UkgenError(f"chunk arrays: expected ({B}, {len(src.fields)}) values and ({B}, {self.ny}) "
                             f"initial states, got {V.shape} and {y0.shape}")
        if int(every) < 1 or int(steps) < 0:
            raise UkgenError(f"every = {every}, steps = {steps}: need every >= 1 and steps >= 0")
        every = int(every)
        nenv = int(steps) // every + 1
        summary = np.zeros((B, len(CHUNK_SUMMARY)))
        y_final = np.zeros((B, self.ny))
        nb = len(src.bands)
        bmin = np.zeros((B, max(nb, 1)))
        bmax = np.zeros((B, max(nb, 1)))
        env = np.zeros((B, nenv))
        self.compile()
        t0 = time.perf_counter()
        rc = self._fn(B, int(steps), float(dt), int(k_transient), every, nenv, V, y0, summary, y_final, bmin, bmax, env)
        wall = time.perf_counter() - t0
        if rc != 0:
            raise UkgenError(f"the chunk kernel refused its arguments (B={B}, steps={steps}, dt={dt!r})")
        out: dict[str, np.ndarray] = {f: summary[:, i].copy() for i, f in enumerate(CHUNK_SUMMARY)}
        out["completed"] = out["completed"] != 0
        for key in ("stop", "status_or", "samples", "status_nonzero_samples", "beta_undefined_samples"):
            out[key] = out[key].astype(np.int64)
        out["stop_kind"] = np.array(CHUNK_STOPS, dtype=object)[out["stop"]]
        out["y_final"] = y_final
        out["q_final"], out["qd_final"], out["alpha_hat_final"] = y_final[:, :n], y_final[:, n:2 * n], y_final[:, 2 * n:]
        out["band_d_min"], out["band_d_max"] = bmin[:, :nb], bmax[:, :nb]
        out["envelope"] = env
        out["envelope_t"] = np.arange(nenv) * every * float(dt)
        out["plant_steps"] = np.array(int(np.sum(out["samples"] - 1)))
        out["wall_time_s"] = np.array(wall)
        return out

    @staticmethod
    def _rows(x, default: tuple[float, ...], n: int, B: int, what: str) -> np.ndarray:
        a = np.asarray(default if x is None else x, dtype=float)
        if a.ndim == 1:
            a = a[None, :]
        if a.ndim != 2 or a.shape[1] != n or a.shape[0] not in (1, B):
            raise UkgenError(f"{what}: expected shape ({n},) or ({B}, {n}), got {np.shape(x)}")
        return np.broadcast_to(a, (B, n))


class CPlant:
    """``NAME_plant.c`` alone, compiled and loaded: the true plant's accelerations and band ``d`` at single
    states (for tests and checks; the chunk kernel calls the same code in-process)."""

    def __init__(self, sources: ChunkSources) -> None:
        from ukgen.codegen.runtime import compile_shared, load_shared

        self.sources = sources
        files = dict(sources.files)
        stem = f"{sources.name}_plant"
        with tempfile.TemporaryDirectory(prefix="ukgen-plant-") as tmp:
            for fname in (f"{stem}.c", f"{stem}.h"):
                (Path(tmp) / fname).write_text(files[fname], encoding="utf-8")
            self._lib = load_shared(compile_shared(Path(tmp) / f"{stem}.c"))
        self._Params = type("PlantParams", (ctypes.Structure,),
                            {"_fields_": [(f, ctypes.c_double) for f in sources.fields] or [("unused_", ctypes.c_double)]})
        dptr = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
        self._accel = getattr(self._lib, f"{stem}_accel")
        self._accel.argtypes = [ctypes.c_double, dptr, dptr, dptr, ctypes.POINTER(self._Params), dptr]
        self._accel.restype = ctypes.c_int
        self._band = getattr(self._lib, f"{stem}_band_d", None) if sources.bands else None
        if self._band is not None:
            self._band.argtypes = [ctypes.c_double, dptr, ctypes.POINTER(self._Params), dptr]
            self._band.restype = None

    def _params(self, values: Mapping[str, float] | None) -> ctypes.Structure:
        p = self._Params()
        merged = dict(zip(self.sources.fields, self.sources.defaults))
        unknown = set(values or {}) - set(merged)
        if unknown:
            raise UkgenError(f"unknown plant field(s) {', '.join(sorted(unknown))}")
        merged.update(values or {})
        for f, v in merged.items():
            setattr(p, f, float(v))
        return p

    def accel(self, t: float, q, qd, tau, values: Mapping[str, float] | None = None) -> tuple[np.ndarray, int]:
        """(qdd, status) at one state; status ``1`` (NAME_PLANT_SINGULAR) with qdd NaN at a zero pivot."""
        n = self.sources.nq
        vec = [np.ascontiguousarray(np.asarray(x, dtype=float).reshape(n)) for x in (q, qd, tau)]
        out = np.zeros(n)
        st = self._accel(float(t), vec[0], vec[1], vec[2], ctypes.byref(self._params(values)), out)
        return out, int(st)

    def band_d(self, t: float, q, values: Mapping[str, float] | None = None) -> np.ndarray:
        """Every band constraint's ``d`` at ``(t, q)``."""
        out = np.zeros(len(self.sources.bands))
        if self._band is not None:
            qq = np.ascontiguousarray(np.asarray(q, dtype=float).reshape(self.sources.nq))
            self._band(float(t), qq, ctypes.byref(self._params(values)), out)
        return out


#: the kernel's stop codes (CHUNK_STOPS order) -> the sweep's (0 none, 1 nonfinite_state, 2 plant_singular,
#: 3 nonfinite_control; see ukgen.analysis.sweep.chunk.ChunkSummary)
_SWEEP_STOP = np.array([0, 3, 1, 2], dtype=np.int8)


def kernel_for(ctx) -> ChunkKernel:
    """The compiled kernel of a sweep context (``ukgen.analysis.sweep.chunk.SweepContext``), built once per
    process and kept in ``ctx.scratch``."""
    kern = ctx.scratch.get("sweep_c")
    if kern is None:
        kern = ctx.scratch["sweep_c"] = ChunkKernel(chunk_sources(ctx.spec, ctx.d))
        kern.compile()
    return kern


def run_chunk_c(ctx, index: np.ndarray, values: np.ndarray, y0: np.ndarray, steps: int, dt: float, every: int,
                k_transient: int) -> dict[str, np.ndarray]:
    """One sweep chunk in C: ``values`` ``(B, R)`` random values in spec order, ``y0`` ``(B, 2n + nalpha)``.

    Returns the fields of ``ukgen.analysis.sweep.chunk.ChunkSummary`` as a dict (that module calls this one,
    so it wraps the dict itself: importing it here would be an import cycle)."""
    kern = kernel_for(ctx)
    src = kern.sources
    names = list(getattr(ctx, "random_names", src.random))
    if tuple(names) != src.random:
        raise UkgenError(f"random variables {names} do not match the kernel's {list(src.random)}")
    B = len(index)
    V = np.tile(kern.default_values(), (B, 1))
    if src.nrandom:
        V[:, len(src.fields) - src.nrandom:] = np.asarray(values, dtype=float).reshape(B, src.nrandom)
    r = kern.run_arrays(V, np.asarray(y0, dtype=float).reshape(B, kern.ny), steps, dt, k_transient, every)
    return dict(
        index=np.asarray(index, dtype=np.int64), completed=r["completed"], k_end=r["samples"] - 1,
        stop=_SWEEP_STOP[r["stop"]], beta_norm_final=r["beta_norm_final"],
        beta_norm_max_after=r["beta_norm_max_after_transient"], tau_abs_max=r["tau_abs_max"],
        status_or=r["status_or"], y_final=r["y_final"], band_d_min=r["band_d_min"], band_d_max=r["band_d_max"],
        envelope=r["envelope"],
    )
