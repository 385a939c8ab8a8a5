"""The report of ``ukgen check`` (:mod:`ukgen.analysis.check.run`): findings, the JSON interface, thresholds."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

FEAS_TOL = 1e-6
#: sigma_min of the row-normalised A below which the controller's double build flags ILL_CONDITIONED
#: (its COND_TOL 1e-6 is a pivot of A A^T, i.e. sigma^2)
SIGMA_WARN = 1e-3
#: ||A_i|| / s_i below which a row counts as vanished (the controller's VANISH is 1e-3 of the typical norm)
VANISH_TOL = 1e-5
COND_WARN = 1e6


@dataclass
class Finding:
    level: str  # error | warning | info
    constraint: str | None
    message: str

    def as_dict(self) -> dict[str, Any]:
        return {"level": self.level, "constraint": self.constraint, "message": self.message}


@dataclass
class CheckReport:
    """What ``ukgen check`` reports for one spec (:meth:`as_dict` is the JSON interface)."""

    spec: str
    name: str
    feasible: bool
    initial: dict[str, Any]
    rest_values: dict[str, float | None]
    solution: dict[str, Any] | None
    conflicts: list[str]
    reason: str | None
    vanishing_rows: list[dict[str, Any]]
    sigma_min: float | None
    findings: list[Finding]
    sigma_min_best: float | None = None
    times: list[float] = field(default_factory=list)
    infeasible_times: list[float] = field(default_factory=list)
    least_residual: dict[str, Any] | None = None
    starts: int = 0
    seed: int = 0
    fast: bool = False

    @property
    def warnings(self) -> int:
        return sum(f.level == "warning" for f in self.findings)

    @property
    def summary(self) -> str:
        if not self.feasible:
            return "infeasible"
        return f"warnings: {self.warnings}" if self.warnings else "ok"

    def summary_line(self) -> str:
        """One line: ``name: ok`` / ``warnings: N`` / ``infeasible: {..} - reason``."""
        if not self.feasible:
            why = f" \u2014 {self.reason}" if self.reason else ""
            return f"{self.name}: infeasible: {{{', '.join(self.conflicts)}}}{why}"
        return f"{self.name}: {self.summary}"

    def as_dict(self) -> dict[str, Any]:
        """The JSON interface (non-finite numbers, e.g. ``cond`` of a singular ``A A^T``, become ``null``)."""
        return _json_safe({
            "spec": self.spec, "name": self.name, "feasible": self.feasible, "summary": self.summary,
            "initial": self.initial, "rest_values": self.rest_values, "solution": self.solution,
            "conflicts": self.conflicts, "reason": self.reason, "vanishing_rows": self.vanishing_rows,
            "sigma_min": self.sigma_min,
            "sigma_min_best": self.sigma_min_best, "findings": [f.as_dict() for f in self.findings],
            "times": self.times, "infeasible_times": self.infeasible_times,
            "least_residual": self.least_residual, "starts": self.starts, "seed": self.seed,
            "fast": self.fast,
        })


def _json_safe(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _g(x: float, digits: int = 4) -> str:
    """A number for messages: 4 significant digits (or ``digits``), tiny values against 1 as 0."""
    if not math.isfinite(x):
        return "inf" if x > 0 else ("-inf" if x < 0 else "nan")
    if abs(x) < 5e-10:
        x = 0.0
    return f"{x:.{digits}g}"


def digits_apart(values: list[float], bounds: list[float]) -> int:
    """Significant digits (4 to 10) that print every value differently from every finite bound."""
    for p in range(4, 11):
        if all(_g(v, p) != _g(b, p) for v in values for b in bounds if math.isfinite(b)):
            return p
    return 10


def _names(names: list[str]) -> str:
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
