"""One sampled plant of a sweep as a plant for :func:`ukgen.sim.simulation.simulate` (``plant=``): the
spec's true plant at the sample's random values, started from the sample's perturbed initial state, under
the same zero-order-hold RK4 loop (:func:`ukgen.sim.integrators.run_rk4`). ``--worst K`` uses it to write
the full trajectory and the usual plots of the worst plants."""
from __future__ import annotations

from typing import Any

import numpy as np

from ukgen.sim.integrators import run_rk4
from ukgen.sim.plant import Plant
from ukgen.spec.loader import Spec
from ukgen.symbolic.derivation import Derivation, derive
from ukgen.symbolic.model import build_model


class SampledPlant:
    """Sample ``index`` of a campaign: ``values`` of ``uncertainty.random``, initial offsets ``dq0``, ``dqd0``."""

    name = "sampled"
    integrator = "rk4"

    def __init__(self, spec: Spec, index: int, values: dict[str, float], dq0: np.ndarray, dqd0: np.ndarray,
                 derivation: Derivation | None = None) -> None:
        self.d = derivation or derive(build_model(spec))
        self.index, self.values = index, dict(values)
        self.dq0, self.dqd0 = np.asarray(dq0, dtype=float), np.asarray(dqd0, dtype=float)
        self.plant = Plant(self.d, self.values)

    def run(self, ctrl, y0: np.ndarray, n: int, dt: float, steps: int, names: list[str], bar) -> tuple[list, Any]:
        y = np.array(y0, dtype=float)
        y[:n] += self.dq0
        y[n:2 * n] += self.dqd0
        return run_rk4(self.plant, ctrl, y, n, dt, steps, names, bar)

    def summary(self) -> dict[str, Any]:
        return {"plant": "sweep sample", "sample": {"index": self.index, "values": self.values,
                                                     "dq0": [float(x) for x in self.dq0],
                                                     "dqd0": [float(x) for x in self.dqd0]}}
