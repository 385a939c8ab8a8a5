"""Time integration of the closed loop for :mod:`ukgen.sim.simulation`: the sampled-data RK4 loop and
scipy's adaptive RK45, both stopping cleanly (``Stop``) at the first non-finite state."""
from __future__ import annotations

import math
import sys
from typing import TYPE_CHECKING

import numpy as np

from ukgen.core.errors import UkgenError
from ukgen.core.limits import MAX_SIMULATION_STEPS

if TYPE_CHECKING:
    from ukgen.sim.plant import Plant


def horizon_steps(t_final: float, dt: float) -> int:
    """The number of steps ``ukgen simulate`` (and ``ukgen sweep``) takes for ``t_final`` at ``dt``: the
    nearest integer when ``steps * dt`` hits ``t_final`` to 1e-9 relative, else rounded up."""
    if not (t_final > 0 and dt > 0 and math.isfinite(t_final) and math.isfinite(dt)):
        raise UkgenError("t_final and dt must be positive")
    if dt > t_final:
        raise UkgenError(f"dt = {dt:g} is larger than t_final = {t_final:g}")
    if t_final / dt > MAX_SIMULATION_STEPS:  # the spec's own horizon is checked at load; this covers overrides
        raise UkgenError(f"t_final / dt = {t_final:g} / {dt:g} = {t_final / dt:.3g} steps: at most "
                         f"{MAX_SIMULATION_STEPS} (see 'Limits' in the README)")
    steps = int(round(t_final / dt))
    if abs(steps * dt - t_final) > 1e-9 * t_final:
        steps = int(math.ceil(t_final / dt))
    return steps


def progress_bar(total: int, enabled: bool | None, desc: str):
    """A tqdm bar on stderr (by default only for long runs on a terminal)."""
    from tqdm import tqdm

    if enabled is None:  # only on long runs, and only on a terminal
        enabled = sys.stderr.isatty() and total >= 2000
    return tqdm(total=total, disable=not enabled, desc=desc, unit="step", leave=False, file=sys.stderr,
                mininterval=0.5)


class Stop(Exception):
    """Why and when an integration ended before the horizon (becomes an event)."""

    def __init__(self, t: float, kind: str, detail: str) -> None:
        super().__init__(detail)
        self.t, self.kind, self.detail = t, kind, detail


def bad_state_detail(names: list[str], y: np.ndarray) -> str:
    bad = [nm for nm, v in zip(names, y) if not math.isfinite(v)]
    return "non-finite " + ", ".join(bad[:6]) + (" ..." if len(bad) > 6 else "")


def run_rk4(plant: Plant, ctrl, y0: np.ndarray, n: int, dt: float, steps: int, names: list[str],
             bar) -> tuple[list, Stop | None]:
    """Sampled-data loop: the controller once per step, tau and alpha_hat_dot held over one
    classical RK4 step. Returns the samples (t, y, tau, beta, status) and why it stopped early."""
    rec = []
    y = y0.copy()
    t = 0.0
    tick = max(1, steps // 200)

    def f(tt: float, yy: np.ndarray, tau: np.ndarray, ahd: np.ndarray) -> np.ndarray:
        out = np.empty_like(yy)
        out[:n] = yy[n:2 * n]
        out[n:2 * n] = plant.accel(tt, yy[:n], yy[n:2 * n], tau)
        out[2 * n:] = ahd
        return out

    with np.errstate(all="ignore"):
        for k in range(steps + 1):
            t = k * dt
            q, qd, al = y[:n], y[n:2 * n], y[2 * n:]
            tau, beta, ahd, st = ctrl.control(t, q, qd, al)
            tau = np.asarray(tau, dtype=float)
            ahd = np.asarray(ahd, dtype=float)
            rec.append((t, y.copy(), tau, np.asarray(beta, dtype=float), int(st)))
            if k == steps:
                break
            if not (np.all(np.isfinite(tau)) and np.all(np.isfinite(ahd))):
                return rec, Stop(t, "nonfinite_control", "the controller returned a non-finite tau or alpha_hat_dot")
            k1 = f(t, y, tau, ahd)
            k2 = f(t + dt / 2, y + dt / 2 * k1, tau, ahd)
            k3 = f(t + dt / 2, y + dt / 2 * k2, tau, ahd)
            k4 = f(t + dt, y + dt * k3, tau, ahd)
            y_new = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            if not np.all(np.isfinite(y_new)):
                if not np.all(np.isfinite(k1)) and np.all(np.isfinite(y)):
                    try:
                        np.linalg.solve(plant.mass(t, q, qd), np.ones(n))
                        reason = ("nonfinite_state", "non-finite true acceleration (plant forces overflowed)")
                    except np.linalg.LinAlgError:
                        reason = ("plant_singular", "the true mass matrix Mb + dM is singular")
                else:
                    reason = ("nonfinite_state", bad_state_detail(names, y_new))
                return rec, Stop(t + dt, *reason)
            y = y_new
            if k % tick == 0:
                bar.update(tick)
    return rec, None


def run_rk45(plant: Plant, ctrl, y0: np.ndarray, n: int, dt: float, steps: int, names: list[str], bar,
              rtol: float, atol: float) -> tuple[list, Stop | None]:
    """Continuous-time control under scipy's RK45, sampled from the dense output every ``dt``."""
    from scipy.integrate import RK45

    t_final = steps * dt

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        if not np.all(np.isfinite(y)):
            raise Stop(t, "nonfinite_state", bad_state_detail(names, y))
        tau, _beta, ahd, _st = ctrl.control(t, y[:n], y[n:2 * n], y[2 * n:])
        out = np.empty_like(y)
        out[:n] = y[n:2 * n]
        out[n:2 * n] = plant.accel(t, y[:n], y[n:2 * n], np.asarray(tau, dtype=float))
        out[2 * n:] = ahd
        if not np.all(np.isfinite(out)):
            raise Stop(t, "nonfinite_state", "non-finite right-hand side (true plant or controller)")
        return out

    samples: list[tuple[float, np.ndarray]] = [(0.0, y0.copy())]
    stop: Stop | None = None
    k_next = 1
    with np.errstate(all="ignore"):
        try:
            solver = RK45(rhs, 0.0, y0.copy(), t_final, rtol=rtol, atol=atol, max_step=max(10 * dt, t_final / 100))
            while solver.status == "running" and k_next <= steps:
                msg = solver.step()
                if solver.status == "failed":
                    stop = Stop(solver.t, "integrator_failed", f"RK45: {msg}")
                    break
                dense = solver.dense_output()
                start = k_next
                while k_next <= steps and k_next * dt <= solver.t + 1e-12 * max(1.0, t_final):
                    samples.append((k_next * dt, dense(min(k_next * dt, solver.t))))
                    k_next += 1
                bar.update(k_next - start)
        except Stop as exc:
            stop = exc
    rec = []
    for t, y in samples:
        if not np.all(np.isfinite(y)):
            stop = stop or Stop(t, "nonfinite_state", bad_state_detail(names, y))
            break
        tau, beta, _ahd, st = ctrl.control(t, y[:n], y[n:2 * n], y[2 * n:])
        rec.append((t, y, np.asarray(tau, dtype=float), np.asarray(beta, dtype=float), int(st)))
    return rec, stop
