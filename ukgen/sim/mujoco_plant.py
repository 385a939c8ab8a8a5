"""MuJoCo as the plant of ``ukgen simulate --plant mujoco``: a physics engine whose equations nobody
here wrote, so a wrong ``M(q)`` or a sign slip in ``C`` of a spec shows up as a controller that
no longer follows (the built-in plant is built from the same spec as the controller and shares
its mistakes).

Sampling: the generated controller runs at the spec's ``dt`` (zero-order hold). At each control
step ``t_k = k dt`` the state is read from MuJoCo through the map (:mod:`ukgen.sim.mujoco_map`),
``tau_k, beta_k, alpha_hat_dot_k = control(t_k, q_k, q'_k, alpha_hat_k)`` is computed once,
``tau_k`` is written to ``qfrc_applied`` / ``ctrl`` and held while MuJoCo takes ``N`` steps of its
own ``timestep`` (``N dt_mj = dt``), and ``alpha_hat`` takes the explicit Euler step
``alpha_hat_k + dt alpha_hat_dot_k`` (as in the built-in RK4 loop and the generated ``NAME_step``).
When ``dt`` is not a whole number of MuJoCo timesteps, MuJoCo steps at ``dt / N`` with
``N = ceil(dt / timestep)`` (never coarser than the model asks) and the summary says so.
MuJoCo's integrator, contacts, friction and solver settings are the model's own.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ukgen.core.errors import UkgenError
from ukgen.core.fsutil import check_input_file
from ukgen.sim.integrators import Stop
from ukgen.sim.mujoco_map import CoordinateMap, build_map
from ukgen.sim.result import TRANSIENT_FRACTION
from ukgen.spec.mujoco_section import MapEntry

#: MuJoCo's integrators by their mjtIntegrator value
_INTEGRATORS = {0: "Euler", 1: "RK4", 2: "implicit", 3: "implicitfast"}


def import_mujoco():
    """The ``mujoco`` module, or a UkgenError saying how to install it."""
    try:
        import mujoco
    except ImportError as exc:
        raise UkgenError("the MuJoCo plant needs the 'mujoco' package (pip install -e '.[mujoco]'); "
                         f"importing it failed: {exc}") from None
    return mujoco


def load_model(path: str | Path):
    """An ``MjModel`` from an MJCF file; MuJoCo's own complaint names the file."""
    mujoco = import_mujoco()
    p = check_input_file(path, "MuJoCo model")  # a directory, no such file, permission denied, an empty path
    try:
        return mujoco.MjModel.from_xml_path(str(p))
    except ValueError as exc:
        raise UkgenError(f"MuJoCo model {p}: {' '.join(str(exc).split())}") from None


def substeps(dt: float, timestep: float) -> tuple[int, float, str | None]:
    """``(N, dt / N, note)``: MuJoCo steps per control step, the timestep used, and why it differs."""
    ratio = dt / timestep
    k = int(round(ratio))
    if k >= 1 and abs(k * timestep - dt) <= 1e-9 * dt:
        return k, timestep, None
    k = max(1, int(math.ceil(ratio - 1e-9)))
    return k, dt / k, (f"the control period dt = {dt:g} s is not a whole number of MuJoCo timesteps "
                       f"({timestep:g} s, ratio {ratio:.6g}): MuJoCo steps at dt / {k} = {dt / k:.6g} s instead")


def robot_bodies(spec) -> dict[str, str]:
    """Default targets of a planar formation's coordinates: robot ``i`` named ``NAME`` has ``x_i, y_i``
    (and a unicycle's ``th_i``) on the body ``NAME``: ``body:NAME:x``, ``body:NAME:y``, ``body:NAME:yaw``."""
    if not spec.robots or (spec.dim or 2) != 2:
        return {}
    coords = set(spec.coordinates)
    out: dict[str, str] = {}
    for i, robot in enumerate(spec.robots, start=1):
        for c, axis in ((f"x{i}", "x"), (f"y{i}", "y"), (f"th{i}", "yaw")):
            if c in coords:
                out[c] = f"body:{robot.name}:{axis}"
    return out


class MujocoPlant:
    """A MuJoCo model as the true plant, with the map from the spec's coordinates and forces."""

    name = "mujoco"

    def __init__(self, model_path: str | Path, coordinates: Sequence[str],
                 states: dict[str, MapEntry] | None = None, forces: dict[str, MapEntry] | None = None,
                 inputs: Sequence[str] | None = None, defaults: dict[str, str] | None = None) -> None:
        mujoco = import_mujoco()
        self.model_path = Path(model_path)
        self.model = load_model(model_path)
        self.map: CoordinateMap = build_map(self.model, list(coordinates), states, forces,
                                            f"the MuJoCo model {self.model_path}",
                                            None if inputs is None else list(inputs), defaults)
        self.version = mujoco.__version__
        self.timestep_model = float(self.model.opt.timestep)
        self.engine = _INTEGRATORS.get(int(self.model.opt.integrator), str(int(self.model.opt.integrator)))
        self.integrator = f"mujoco {self.engine}"
        self.last: dict[str, Any] = {}

    @classmethod
    def from_spec(cls, spec, mjcf: str | Path | None = None) -> "MujocoPlant":
        """The plant of ``spec.simulation.mujoco``; ``mjcf`` (``--mjcf``) replaces its model, the map stays."""
        sec = getattr(spec.simulation, "mujoco", None)
        path = Path(mjcf) if mjcf is not None else (sec.model_path if sec is not None else None)
        if mjcf is None and sec is not None:
            sec.check_model()  # the spec's own model path: an error at its line (file:line:col: simulation.mujoco.model)
        if path is None:
            raise UkgenError(f"{spec.file}: the MuJoCo plant needs a model: --mjcf MODEL.xml, or "
                             "simulation.mujoco.model in the spec")
        act = getattr(spec, "actuators", None)  # a spec with actuators: the forces are its inputs u
        return cls(path, spec.coordinates, sec.coordinates if sec else None, sec.forces if sec else None,
                   act.names if act is not None else None, robot_bodies(spec))

    # -- the closed loop ----------------------------------------------------------
    def run(self, ctrl, y0: np.ndarray, n: int, dt: float, steps: int, names: list[str],
            bar) -> tuple[list, Stop | None]:
        """The sampled-data loop (same samples as :func:`ukgen.sim.integrators.run_rk4`)."""
        mujoco = import_mujoco()
        m = self.model
        nsub, ts, note = substeps(dt, self.timestep_model)
        self.last = {"substeps": nsub, "timestep": ts, "note": note, "ctrl_clamped_steps": 0,
                     "mujoco_warnings": {}}
        saved = m.opt.timestep
        m.opt.timestep = ts
        # MuJoCo's default warning handler appends to ./MUJOCO_LOG.TXT: collect the texts instead (the
        # warnings themselves are counted in d.warning and reported as mujoco_warnings)
        texts: list[str] = []
        handler = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(texts.append)
        try:
            rec, stop = self._loop(mujoco, m, ctrl, y0, n, dt, steps, names, bar, nsub)
        finally:
            mujoco.set_mju_user_warning(handler)
            m.opt.timestep = saved
        if texts:
            self.last["mujoco_warning_texts"] = sorted(set(texts))[:10]
        self.last.update(self._lateral_speeds(rec, n, steps * dt))
        return rec, stop

    def _lateral_speeds(self, rec: list, n: int, t_final: float) -> dict[str, Any]:
        """For each body mapped with x, y and yaw: the largest sideways speed of its origin,
        ``|-x' sin(yaw) + y' cos(yaw)|`` (a wheeled robot's slip), over the run and after the transient."""
        axes: dict[str, dict[str, int]] = {}
        for i, s in enumerate(self.map.states):
            if s.kind == "body":
                axes.setdefault(s.target.split(":")[1], {})[s.axis] = i
        bodies = {b: ax for b, ax in axes.items() if len(ax) == 3}
        if not bodies or not rec:
            return {}
        t = np.array([r[0] for r in rec])
        Y = np.array([r[1] for r in rec])
        after = t >= TRANSIENT_FRACTION * t_final - 1e-12
        out: dict[str, Any] = {"lateral_speed_max": {}, "lateral_speed_max_after_transient": {}}
        for b, ax in bodies.items():
            yaw, xd, yd = Y[:, ax["yaw"]], Y[:, n + ax["x"]], Y[:, n + ax["y"]]
            lat = np.abs(-xd * np.sin(yaw) + yd * np.cos(yaw))
            out["lateral_speed_max"][b] = float(np.max(lat))
            out["lateral_speed_max_after_transient"][b] = float(np.max(lat[after])) if after.any() else None
        return out

    def _loop(self, mujoco, m, ctrl, y0, n, dt, steps, names, bar, nsub) -> tuple[list, Stop | None]:
        d = mujoco.MjData(m)
        self.map.place(m, d, np.asarray(y0[:n], dtype=float), np.asarray(y0[n:2 * n], dtype=float))
        alpha = np.asarray(y0[2 * n:], dtype=float).copy()
        bodies = any(s.kind == "body" for s in self.map.states)
        watch = {w: int(getattr(mujoco.mjtWarning, w)) for w in ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL")}
        rec: list = []
        tick = max(1, steps // 200)
        with np.errstate(all="ignore"):
            for k in range(steps + 1):
                t = k * dt
                if bodies and k:
                    mujoco.mj_forward(m, d)  # body poses and velocities of the current state
                q, qd = self.map.read(m, d)
                tau, beta, ahd, st = ctrl.control(t, q, qd, alpha)
                tau = np.asarray(tau, dtype=float)
                ahd = np.asarray(ahd, dtype=float)
                rec.append((t, np.concatenate([q, qd, alpha]), tau, np.asarray(beta, dtype=float), int(st)))
                if k == steps:
                    break
                if not (np.all(np.isfinite(tau)) and np.all(np.isfinite(ahd))):
                    return rec, Stop(t, "nonfinite_control", "the controller returned a non-finite tau or alpha_hat_dot")
                if self.map.apply(d, tau):
                    self.last["ctrl_clamped_steps"] += 1
                for _ in range(nsub):
                    mujoco.mj_step(m, d)
                warned = {w: int(d.warning[i].number) for w, i in watch.items() if d.warning[i].number}
                if warned:
                    self.last["mujoco_warnings"] = warned
                    return rec, Stop(t + dt, "nonfinite_state",
                                     f"MuJoCo warned {', '.join(warned)} (unstable simulation; MuJoCo resets "
                                     "the state then): stopped at the last good sample")
                alpha = alpha + dt * ahd
                if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)) and np.all(np.isfinite(alpha))):
                    return rec, Stop(t + dt, "nonfinite_state", "non-finite MuJoCo state or alpha_hat")
                if k % tick == 0:
                    bar.update(tick)
        return rec, None

    # -- what the summary says about this plant --------------------------------------
    def summary(self) -> dict[str, Any]:
        """The keys ``plant``, ``mujoco`` and ``sampling`` of summary.json (after :meth:`run`)."""
        last = self.last
        info = {"model": str(self.model_path), "mujoco_version": self.version, "integrator": self.engine,
                "timestep_model": self.timestep_model, "timestep": last.get("timestep"),
                "substeps": last.get("substeps"), "note": last.get("note"), "map": self.map.describe(),
                "ctrl_clamped_steps": last.get("ctrl_clamped_steps", 0),
                "mujoco_warnings": last.get("mujoco_warnings", {})}
        for key in ("lateral_speed_max", "lateral_speed_max_after_transient", "mujoco_warning_texts"):
            if key in last:
                info[key] = last[key]
        sampling = (f"zero-order hold: tau and alpha_hat_dot computed at the start of each control step dt, "
                    f"tau held over {last.get('substeps')} MuJoCo step(s) of {last.get('timestep'):g} s "
                    f"({self.engine}), alpha_hat by an explicit Euler step") if last else None
        return {"plant": "mujoco", "mujoco": info, "sampling": sampling}
