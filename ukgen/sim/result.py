"""What a simulation produces: the result record, its events, bands and arrivals, the shared constants."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ukgen.synthesis.controller import STATUS_FLAGS
from ukgen.sim.quantities import Residual

DEFAULT_COND_LIMIT = 1e8
TRANSIENT_FRACTION = 0.25
DEFAULT_ARRIVAL_TOL = 1e-2

#: status bit -> (event kind, description)
STATUS_EVENTS = {bit: (name.lower(), text) for name, bit, text in STATUS_FLAGS}
#: status bits with which the generated controller sets its outputs to zero
ERROR_BITS = 4 | 8 | 16 | 32


@dataclass
class Band:
    name: str
    lower: float
    upper: float
    d: Callable[..., Any]
    active: bool
    d_text: str = ""  # the spec's d at nominal parameter values
    robots: list[str] = field(default_factory=list)  # the robots d involves
    is_distance: bool = False  # d is exactly |p_i - p_j|^2 of the two robots


@dataclass
class Arrival:
    name: str
    robot: int
    radius: float
    target: Callable[..., Any]
    active: bool


# ---------------------------------------------------------------------------
# Events
# ---------------------------------------------------------------------------
class EventLog:
    """De-duplicated events: one entry per (kind, detail) with first time, last time and count."""

    def __init__(self) -> None:
        self._events: dict[tuple[str, str], dict[str, Any]] = {}

    def add(self, t: float, kind: str, detail: str, count: int = 1, t_last: float | None = None) -> None:
        key = (kind, detail)
        ev = self._events.get(key)
        if ev is None:
            self._events[key] = {"t": float(t), "kind": kind, "detail": detail, "count": int(count),
                                 "t_last": float(t if t_last is None else t_last)}
        else:
            ev["t"] = min(ev["t"], float(t))
            ev["t_last"] = max(ev["t_last"], float(t if t_last is None else t_last))
            ev["count"] += int(count)

    def add_mask(self, t: np.ndarray, mask: np.ndarray, kind: str, detail: str) -> None:
        idx = np.flatnonzero(mask)
        if idx.size:
            self.add(t[idx[0]], kind, detail, int(idx.size), t[idx[-1]])

    def as_list(self) -> list[dict[str, Any]]:
        return sorted(self._events.values(), key=lambda e: (e["t"], e["kind"]))

    def __len__(self) -> int:
        return len(self._events)


# ---------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------
@dataclass
class SimulationResult:
    name: str
    spec_file: str
    controller: str
    integrator: str
    dt: float
    t_final: float
    coordinates: list[str]
    constraints: list[str]
    dropped: list[str]
    t: np.ndarray
    q: np.ndarray  # (N, n)
    qd: np.ndarray
    tau: np.ndarray
    beta: np.ndarray  # (N, k)
    alpha_hat: np.ndarray  # (N, nalpha)
    status: np.ndarray  # (N,)
    cond_AAT: np.ndarray  # (N,)
    completed: bool
    stop_reason: str | None
    events: list[dict[str, Any]]
    runtime_s: float  # the integration loop only (see wall_time_integration_s)
    robots: list[str] = field(default_factory=list)
    dim: int | None = None
    pair_names: list[str] = field(default_factory=list)
    distances: np.ndarray | None = None  # (N, pairs)
    bands: list[Band] = field(default_factory=list)
    band_d: dict[str, np.ndarray] = field(default_factory=dict)
    arrivals: list[Arrival] = field(default_factory=list)
    targets_final: dict[str, list[float]] = field(default_factory=dict)
    arrival_tol: float = DEFAULT_ARRIVAL_TOL
    cond_limit: float = DEFAULT_COND_LIMIT
    errors: dict[str, np.ndarray] = field(default_factory=dict)  # e(q, t) of every error-function constraint
    residuals: dict[str, Residual] = field(default_factory=dict)  # every spec constraint's error from rest
    wall_time_integration_s: float = 0.0
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def beta_norm(self) -> np.ndarray:
        return np.sqrt(np.sum(self.beta ** 2, axis=1)) if self.beta.shape[1] else np.zeros(len(self.t))
