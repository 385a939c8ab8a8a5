"""Engines of a sweep: run the :class:`ChunkJob` s in-process (``local``) or on Dask (``dask``).

``dask`` uses an existing cluster when given its scheduler address (``tcp://host:port``, started with
the real ``dask scheduler`` / ``dask worker`` commands), else a ``dask.distributed.LocalCluster`` of
``workers`` processes with one thread each, closed at the end. Tasks return :class:`ChunkSummary`
objects only (per-plant figures and a decimated envelope, never trajectories). A progress bar counts
chunks; Ctrl-C (KeyboardInterrupt) stops cleanly: the chunks finished so far are returned with
``interrupted = True`` and the caller writes them.
"""
from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, field

from ukgen.analysis.sweep.chunk import ChunkJob, ChunkSummary, run_chunk
from ukgen.core.errors import UkgenError

ENGINES = ("local", "dask")


@dataclass
class EngineRun:
    """What came back: the finished chunks (any order), whether Ctrl-C stopped the run, engine facts."""

    results: list[ChunkSummary] = field(default_factory=list)
    interrupted: bool = False
    engine: str = "local"
    workers: int = 1
    scheduler: str | None = None
    errors: list[str] = field(default_factory=list)


def _bar(total: int, enabled: bool | None):
    from tqdm import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, disable=not enabled, desc="sweep", unit="chunk", file=sys.stderr, leave=False)


def execute(jobs: list[ChunkJob], engine: str = "local", workers: int | None = None,
            scheduler: str | None = None, progress: bool | None = None,
            on_chunk: Callable[[ChunkSummary], None] | None = None) -> EngineRun:
    """Run every job on the chosen engine (see the module docstring)."""
    if engine not in ENGINES:
        raise UkgenError(f"unknown engine {engine!r} ({', '.join(ENGINES)})")
    if engine == "local":
        if scheduler is not None or (workers not in (None, 1)):
            raise UkgenError("--workers and --scheduler need --engine dask")
        return _local(jobs, progress, on_chunk)
    return _dask(jobs, workers, scheduler, progress, on_chunk)


def _local(jobs: list[ChunkJob], progress: bool | None, on_chunk) -> EngineRun:
    run = EngineRun(engine="local", workers=1)
    with _bar(len(jobs), progress) as bar:
        try:
            for job in jobs:
                res = run_chunk(job)
                run.results.append(res)
                if on_chunk:
                    on_chunk(res)
                bar.update(1)
        except KeyboardInterrupt:
            run.interrupted = True
    return run


def _dask(jobs: list[ChunkJob], workers: int | None, scheduler: str | None, progress: bool | None,
          on_chunk) -> EngineRun:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as exc:  # pragma: no cover - dask is a dependency of the 'sweep' and 'test' extras
        raise UkgenError(f"--engine dask needs dask.distributed (pip install 'ukgen[sweep]'): {exc}") from None
    if scheduler is not None and workers is not None:
        raise UkgenError("give either --workers (a local cluster) or --scheduler (an existing one), not both")
    cluster = None
    run = EngineRun(engine="dask", scheduler=scheduler)
    try:
        if scheduler is None:
            cluster = LocalCluster(n_workers=workers or 1, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=40)
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout=10)
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                raise UkgenError(f"cannot reach the dask scheduler at {scheduler}: {exc}") from None
        with client:
            run.workers = len(client.nthreads()) if scheduler else (workers or 1)
            futures = [client.submit(run_chunk, job, pure=False, key=f"ukgen-sweep-{job.seed}-{job.start}-{id(jobs)}")
                       for job in jobs]
            with _bar(len(jobs), progress) as bar:
                try:
                    for fut in as_completed(futures):
                        if fut.status == "error":
                            run.errors.append(f"chunk {fut.key}: {fut.exception()!r}")
                            continue
                        res = fut.result()
                        run.results.append(res)
                        if on_chunk:
                            on_chunk(res)
                        bar.update(1)
                except KeyboardInterrupt:
                    run.interrupted = True
                    client.cancel(futures)
    finally:
        if cluster is not None:
            cluster.close()
    if run.errors and not run.interrupted:
        raise UkgenError("dask: " + "; ".join(run.errors[:3]))
    return run
