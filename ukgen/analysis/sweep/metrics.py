"""Per-plant figures derived from the chunk summaries, and the campaign's ``summary.json`` content."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ukgen.analysis.sweep.chunk import ChunkJob
from ukgen.analysis.sweep.engine import EngineRun
from ukgen.spec.loader import Spec


def arrival_errors(spec: Spec, arrivals: list, y_final: np.ndarray, t_end: np.ndarray) -> np.ndarray:
    """``|p_robot(t_end) - target(t_end)| - radius`` per plant and arrival constraint (as ``ukgen simulate``)."""
    out = np.full((len(t_end), len(arrivals)), np.nan)
    dim = spec.dim or 2
    for j, a in enumerate(arrivals):
        for b in range(len(t_end)):
            p = y_final[b, a.robot * dim:(a.robot + 1) * dim]
            target = np.asarray(a.target(float(t_end[b])), dtype=float).ravel()
            out[b, j] = float(np.linalg.norm(p - target) - a.radius)
    return out


def band_margins(bands: list[tuple[str, float, float]], dmin: np.ndarray, dmax: np.ndarray) -> np.ndarray:
    """Per band: ``min(sqrt(min d) - lower, upper - sqrt(max d))`` over the run (negative: it left the band;
    for a squared distance d this is the closest the distance came to either bound)."""
    out = np.full(dmin.shape, np.nan)
    with np.errstate(invalid="ignore"):
        for j, (_name, lo, hi) in enumerate(bands):
            low = np.sqrt(np.maximum(dmin[:, j], 0.0)) - lo
            low = np.where(dmin[:, j] < 0, -np.inf, low)
            out[:, j] = np.minimum(low, hi - np.sqrt(np.maximum(dmax[:, j], 0.0)))
    return out


def plant_events(cols: dict[str, np.ndarray], bands: list[tuple[str, float, float]], stop_kinds: dict[int, str],
                 status_events: dict[int, tuple[str, str]]) -> list[str]:
    """Each plant's event kinds, ``;``-separated: its stop reason, the controller status bits it saw, the
    bands it left (``left_band:NAME``)."""
    out = []
    for b in range(len(cols["index"])):
        ev = []
        if cols["stop"][b]:
            ev.append(stop_kinds[int(cols["stop"][b])])
        st = int(cols["status_bits"][b])
        ev += [kind for bit, (kind, _text) in sorted(status_events.items()) if st & bit]
        for j, (name, lo, hi) in enumerate(bands):
            if not (cols["band_d_min"][b, j] > lo * lo and cols["band_d_max"][b, j] < hi * hi):
                ev.append(f"left_band:{name}")
        out.append(";".join(ev))
    return out


def _f(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _quantiles(x: np.ndarray) -> dict[str, float | None]:
    x = x[np.isfinite(x)]
    if not x.size:
        return {"p05": None, "p50": None, "p95": None, "max": None}
    p05, p50, p95 = np.quantile(x, [0.05, 0.5, 0.95])
    return {"p05": _f(p05), "p50": _f(p50), "p95": _f(p95), "max": _f(np.max(x))}


def summarize(res: Any, run: EngineRun, jobs: list[ChunkJob], samples: int, seed: int, chunk: int,
              controller: str, steps: int, beta_tol: float, wall: float, t_transient: float) -> dict[str, Any]:
    """``summary.json`` of a :class:`ukgen.analysis.sweep.run.SweepResult` ``res``: counts, the pass fraction, quantiles, the worst plant, throughput, engine facts."""
    c = res.columns
    done = len(c["index"])
    plant_steps = int(np.sum(np.rint(c["t_end"] / res.dt))) if done else 0
    s: dict[str, Any] = {
        "name": res.spec.name, "spec": res.spec.file, "controller": controller, "seed": seed,
        "sampling": "plant i draws from numpy.random.SeedSequence(seed).spawn(N)[i]",
        "samples_requested": samples, "samples_done": done, "interrupted": bool(run.interrupted),
        "chunks_total": len(jobs), "chunks_done": len(run.results), "chunk": chunk,
        "engine": run.engine, "workers": run.workers, "scheduler": run.scheduler,
        "t_final": res.t_final, "dt": res.dt, "steps": steps, "transient_end": t_transient,
        "random_variables": {k: {"kind": d.kind, "params": list(d.params), "nominal": d.nominal,
                                 **({"truncate": list(d.truncate)} if d.truncate else {})}
                             for k, d in res.spec.random.items()},
        "initial_perturbation": (None if res.spec.random_initial is None else
                                 {"q_std": res.spec.random_initial.q_std, "qd_std": res.spec.random_initial.qd_std}),
        "beta_tol": beta_tol,
        "completed": int(np.count_nonzero(c["completed"])) if done else 0,
        "blown_up": int(np.count_nonzero(~c["completed"])) if done else 0,
        "within_tol": int(np.count_nonzero(res.passed)),
        "fraction_within_tol": (_f(np.count_nonzero(res.passed) / done) if done else None),
        "failed_indices_first": [int(i) for i in c["index"][~res.passed][:50]] if done else [],
        "beta_norm_max_after_transient": _quantiles(c["beta_norm_max_after_transient"]) if done else {},
        "beta_norm_final": _quantiles(c["beta_norm_final"]) if done else {},
        "tau_max": _quantiles(c["tau_max"]) if done else {},
        "plants_with_status_bits": int(np.count_nonzero(c["status_bits"])) if done else 0,
        "plants_with_events": int(sum(1 for e in res.events if e)),
        "wall_time_s": round(wall, 3),  # the whole campaign: set-up of the workers, chunks, merging
        "chunk_compute_s": round(float(sum(r.wall_s for r in run.results)), 3),  # summed over the chunks
        "plant_steps": plant_steps,
        "throughput_plant_steps_per_s": (_f(plant_steps / wall) if wall > 0 else None),
    }
    if done:
        j = res.worst(1)[0]
        s["worst"] = {"index": int(c["index"][j]),
                      "values": dict(zip(res.random_names, map(float, c["values"][j]))),
                      "completed": bool(c["completed"][j]),
                      "beta_norm_max_after_transient": _f(c["beta_norm_max_after_transient"][j]),
                      "events": res.events[j]}
    return s
