"""Closed-loop simulation: the TRUE plant driven by the GENERATED controller.

The plant is ``(Mb + dM) q'' + (Cb + dC) q' + Gb + dG + fb + df = tau`` built from a
:class:`ukgen.symbolic.derivation.Derivation` (lambdified with NumPy at the nominal parameter
values), integrated together with the adaptive parameter: the state is
``y = [q, q', alpha_hat]``. The controller only sees nominal quantities: it is the
code that ``ukgen build`` emits (the NumPy module, or the C compiled on the fly and
loaded with ctypes), generated afresh from the spec for every run into a temporary
folder (so it can never be stale with respect to the spec or the emitters; the
compiled C is cached by content in the runtime's cache). The plant is always the
original spec's, also when constraints are dropped with ``drop``.

Sampling (documented behaviour):

* ``rk4`` (default): a sampled-data loop. At the start of every step ``t_k`` the
  controller is evaluated once, ``tau_k, beta_k, alpha_hat_dot_k = control(t_k, q_k,
  q'_k, alpha_hat_k)``; ``tau_k`` is held constant over ``[t_k, t_k + dt)`` (zero-order
  hold) while the plant is integrated with one classical RK4 step, and so is
  ``alpha_hat_dot_k`` (which makes the ``alpha_hat`` update an explicit Euler step, the
  same as the generated ``NAME_step``). The recorded ``tau``, ``beta``, ``status`` at
  ``t_k`` are the ones computed there.
* ``rk45``: scipy's adaptive Dormand-Prince (``scipy.integrate.RK45``) with the
  controller evaluated inside the right-hand side (continuous-time control); samples
  are taken from the dense output on the grid ``k dt`` and the controller outputs
  recorded there are evaluated at the sampled states.

The run never dies on a NaN: a non-finite state (or a singular true mass matrix)
stops the integration at the last good sample with ``completed = False`` and an event
telling when and why. Events are de-duplicated: one entry per (kind, detail) with the
time of the first occurrence, the time of the last and a count of samples.

Metrics (``summary.json``):

* the *transient* is the first 25 % of the requested horizon
  (``t_transient = 0.25 t_final``, 5 s for the paper's 20 s);
  ``beta_norm_max_after_transient`` is ``max ||beta(t)||`` over ``t >= t_transient``;
* ``arrival_error_final[name] = |p_robot(t_end) - target(t_end)| - radius`` (the
  arrival constraint drives the squared distance to ``radius^2``, i.e. the robot onto
  the circle, so the error tends to 0; negative means inside the disc). An arrival
  counts as reached when the error is ``<= arrival_tol`` (default 1e-2);
* ``bands[name]``: per band constraint, the robots its ``d`` involves (and whether ``d`` is
  exactly their squared distance), the range of ``d`` and of ``sqrt(d)`` (the distance the band
  keeps in ``(lower, upper)``) and whether it stayed inside; ``distance_all_pairs`` is the
  min / max over every robot pair (banded or not), with the pair and the time;
* ``constraint_errors[name]``: each constraint's error from its rest value (``h``;
  ``|p - target|^2 - radius^2``; a band's barrier minus its target; ``e - e(0)`` for gain 0;
  ``beta`` for velocity rows), see :mod:`ukgen.sim.quantities`;
* ``wall_time_integration_s``: this run's integration loop; ``ukgen simulate`` adds
  ``wall_time_total_s``, the whole command (see :func:`ukgen.sim.report.write_outputs`);
* events: controller status bits (rank loss of ``A Mb^-1 A^T`` / ``A A^T``, mass not
  positive definite, non-finite input/output, state outside a band's domain),
  ``cond_aat_above_limit`` when ``cond(A A^T) > cond_limit`` (default 1e8; ``A`` from the
  generated ``constraints()``; not the controller's own ``ill_conditioned`` status bit),
  ``left_band`` when a band's ``d`` leaves ``(lower^2, upper^2)`` (checked for every band of
  the original spec, also when it was dropped), ``force_growth`` (``|tau_j|`` above ``tau_limit``,
  ``||tau||`` sustained above 100x its post-transient median, or ``cond(A A^T)`` passing 1e6, with the
  rows involved: :mod:`ukgen.sim.events`), and the stop events
  ``nonfinite_state`` / ``plant_singular``.
"""
from __future__ import annotations

import io
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import sympy as sp

from ukgen.symbolic.derivation import Derivation, derive
from ukgen.core.errors import UkgenError
from ukgen.sim.events import force_growth_events
from ukgen.sim.integrators import horizon_steps, progress_bar, run_rk4, run_rk45
from ukgen.sim.plant import Plant
from ukgen.sim.actuated import ActuatedController, NaturalPlant, finish, is_actuated, limit_values
from ukgen.sim.report import summarize
from ukgen.sim.result import (DEFAULT_ARRIVAL_TOL, DEFAULT_COND_LIMIT, ERROR_BITS, STATUS_EVENTS,
                              Arrival, Band, EventLog, SimulationResult)
from ukgen.symbolic.model import build_model
from ukgen.sim.quantities import (ColumnFunction, band_geometry, cached, cond_aat, nominal, constraint_residuals, pair_distances, pair_extremes,
                                  reported_pairs)
from ukgen.spec.loader import Spec, parse_spec

CONTROLLERS = ("numpy", "c")
INTEGRATORS = ("rk4", "rk45")


# ---------------------------------------------------------------------------
# Spec handling: loading, dropping constraints
# ---------------------------------------------------------------------------
def read_spec_text(spec_path: str | Path) -> str:
    try:
        return Path(spec_path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UkgenError(f"cannot read spec {spec_path}: {exc}") from None


def drop_constraints(text: str, names: Sequence[str], filename: str = "<spec>") -> str | None:
    """The spec text without the named constraint entries (ruamel round trip, comments kept).

    Returns ``None`` when no constraint is left (the controller is then ``tau = 0``).
    Unknown names raise :class:`UkgenError` listing the valid ones.
    """
    from ruamel.yaml import YAML

    yaml = YAML(typ="rt")
    data = yaml.load(text)
    cons = data.get("constraints") if hasattr(data, "get") else None
    if not cons:
        raise UkgenError(f"{filename}: the spec has no 'constraints' list")
    valid = [str(c.get("name")) for c in cons]
    unknown = [n for n in names if n not in valid]
    if unknown:
        raise UkgenError(f"{filename}: cannot drop unknown constraint(s) {', '.join(map(repr, unknown))}; "
                         f"valid names: {', '.join(valid)}")
    drop = set(names)
    for i in reversed(range(len(cons))):
        if str(cons[i].get("name")) in drop:
            del cons[i]
    if len(cons) == 0:
        return None
    buf = io.StringIO()
    yaml.dump(data, buf)
    out = buf.getvalue()
    parse_spec(out, f"{filename} (without {', '.join(names)})")  # re-check the reduced spec
    return out


# ---------------------------------------------------------------------------
# Controllers
# ---------------------------------------------------------------------------
class ZeroController:
    """tau = 0: the paper's "without constraints" case (every constraint dropped)."""

    kind = "zero"

    def __init__(self, nq: int, alpha0: Sequence[float]) -> None:
        self.NQ, self.NC, self.NALPHA = nq, 0, len(alpha0)
        self._alpha0 = np.array(alpha0, dtype=float)
        self.CONSTRAINTS: tuple[str, ...] = ()

    def default_alpha(self) -> np.ndarray:
        return self._alpha0.copy()

    def control(self, t, q, qd, alpha_hat, params=None):
        return np.zeros(self.NQ), np.zeros(0), np.zeros(self.NALPHA), 0

    def constraints(self, t, q, qd, params=None):
        return np.zeros((0, self.NQ)), np.zeros(0), np.zeros(0), 0


def _check_column_names(spec: Spec) -> None:
    """trajectory.csv names its columns after coordinates, constraints and inputs (``tau_x``, ``beta_s``,
    ``u_tau_R``, ``status``, ...): a spec whose names produce one column name twice is refused before the run,
    since a reader (csv.DictReader, pandas) would silently keep only one of the two."""
    coords = list(spec.coordinates)
    rows = [c.name for c in [*spec.plant_constraints, *spec.constraints]]
    cols = ["t", *coords, *[f"{c}_dot" for c in coords], *[f"tau_{c}" for c in coords], *[f"beta_{r}" for r in rows],
            *[f"alpha_hat_{i}" for i in range(len(spec.controller.alpha0))], "status", "cond_AAT"]
    if spec.actuators is not None:
        cols += [f"u_{nm}" for nm in spec.actuators.names] + ["plant_constraint_residual"]
    seen: set[str] = set()
    dup = sorted({c for c in cols if c in seen or seen.add(c)})  # type: ignore[func-returns-value]
    if dup:
        raise UkgenError(f"{spec.file}: the names of coordinates, constraints or inputs make the trajectory.csv "
                         f"column(s) {', '.join(dup)} twice (e.g. a coordinate 'beta_s' next to a constraint "
                         "'s', or a coordinate 'status'): rename them")


def generated_controller(spec: Spec | str, kind: str = "numpy", filename: str = "spec.yaml", system=None):
    """Generate the controller for a spec (a loaded :class:`Spec`, or spec text) and load it.

    ``kind`` is ``numpy`` (the generated module, imported) or ``c`` (the generated C,
    compiled with the system compiler by :class:`ukgen.codegen.runtime.CController`). The generated files
    come from the per-user cache of :mod:`ukgen.sim.gencache` when the same spec was generated before by
    the same ukgen (keyed by content); ``system``: the :class:`ukgen.System` of ``spec``, whose derivation
    a miss reuses.
    """
    from ukgen.codegen.build import generate_files
    from ukgen.codegen.runtime import compile_controller
    from ukgen.sim.gencache import generated_files

    if kind not in CONTROLLERS:
        raise UkgenError(f"unknown controller {kind!r} ({', '.join(CONTROLLERS)})")
    if not isinstance(spec, Spec):
        spec = parse_spec(spec, filename)
    targets = ("numpy",) if kind == "numpy" else ("c",)
    make = (lambda: system.generate(targets)) if system is not None else (lambda: generate_files(spec, targets=targets))
    files, hit = generated_files(spec, targets, make)
    ctrl = compile_controller(files, kind)
    ctrl.generated_files_from_cache = hit  # ukgen simulate reports it in summary.json
    return ctrl


# ---------------------------------------------------------------------------
# The true plant and the spec-derived checks
# ---------------------------------------------------------------------------
def _bands_and_arrivals(d: Derivation, active: set[str]) -> tuple[list[Band], list[Arrival]]:
    spec = d.model.spec
    bands: list[Band] = []
    arrivals: list[Arrival] = []

    def value(field_) -> float:
        return float(nominal(d, field_.expr))

    for cs in spec.constraints:
        if cs.kind == "band":
            def band(cs=cs):
                expr = nominal(d, cs.fields["d"].expr)
                robots, is_distance = band_geometry(d, expr)
                return (value(cs.fields["lower"]), value(cs.fields["upper"]), ColumnFunction(d, cs.fields["d"].expr),
                        sp.sstr(expr), robots, is_distance)
            lo, hi, fn, text, robots, is_distance = cached(d, ("band", cs.name), band)
            bands.append(Band(cs.name, lo, hi, fn, cs.name in active, text, robots, is_distance))
        elif cs.kind == "arrival":
            def arrival(cs=cs):
                target = sp.Matrix([nominal(d, f.expr) for f in cs.fields["target"]])
                return int(cs.fields["robot"]), value(cs.fields["radius"]), sp.lambdify([d.t], target, "numpy")
            robot, radius, fn = cached(d, ("arrival", cs.name), arrival)
            arrivals.append(Arrival(cs.name, robot, radius, fn, cs.name in active))
    return bands, arrivals


# ---------------------------------------------------------------------------
# Running a simulation (the integrators are in ukgen/sim/integrators.py)
# ---------------------------------------------------------------------------
def simulate(spec_path: Spec | str | Path, controller: str = "numpy", t_final: float | None = None,
             dt: float | None = None, integrator: str = "rk4", drop: Sequence[str] = (),
             progress: bool | None = None, cond_limit: float = DEFAULT_COND_LIMIT,
             arrival_tol: float = DEFAULT_ARRIVAL_TOL, rtol: float = 1e-8, atol: float = 1e-10,
             derivation: Derivation | None = None, ctrl=None, plant=None,
             tau_limit: float | None = None, vectorized_plant: bool = True) -> SimulationResult:
    """Simulate the true plant of a spec in closed loop with its generated controller.

    ``drop`` names constraints to remove before generating the controller (all of them:
    ``tau = 0``). ``derivation`` / ``ctrl`` may be passed to reuse work between runs.
    ``plant``: another plant that runs the sampled loop itself (``plant.run(ctrl, y0, n, dt, steps,
    names, bar)`` -> the samples of :func:`run_rk4`; ``plant.integrator``, ``plant.summary()``), such
    as :class:`ukgen.sim.mujoco_plant.MujocoPlant`; ``None``: the built-in plant of the spec.
    ``vectorized_plant``: the built-in plant's F by array operations across its entries
    (:mod:`ukgen.sim.vector_eval`, bit-identical to the per-entry function; 2.4x faster loop at 64 robots).
    """
    if integrator not in INTEGRATORS:
        raise UkgenError(f"unknown integrator {integrator!r} ({', '.join(INTEGRATORS)})")
    if plant is not None and integrator != "rk4":
        raise UkgenError(f"the {plant.name} plant steps with its own integrator (integrator {integrator!r} is "
                         "for the built-in plant)")
    if controller not in CONTROLLERS:
        raise UkgenError(f"unknown controller {controller!r} ({', '.join(CONTROLLERS)})")
    if isinstance(spec_path, Spec):  # loaded once by the caller (ukgen.System)
        spec = spec_path
        spec_path, text = Path(spec.file), spec.text
    else:
        spec_path = Path(spec_path)
        text = read_spec_text(spec_path)
        spec = parse_spec(text, str(spec_path))
    d = derivation or derive(build_model(spec))
    sim = spec.simulation
    T = float(t_final if t_final is not None else sim.t_final)
    h = float(dt if dt is not None else sim.dt)
    steps = horizon_steps(T, h)
    _check_column_names(spec)
    drop = list(dict.fromkeys(drop))
    all_names = [c.name for c in spec.constraints]
    phases: dict[str, float] = {}
    cpu: dict[str, float] = {}  # the same phases in CPU seconds of the process (steadier on a loaded host)
    lap, cpu_lap = time.perf_counter(), time.process_time()
    if ctrl is None:
        if drop:
            # every constraint dropped (the run without constraints): tau = 0, no spec text to rewrite
            # (the YAML round trip of a 64-robot spec costs ~2 s)
            reduced = None if set(drop) == set(all_names) else drop_constraints(text, drop, str(spec_path))
            ctrl = (ZeroController(spec.n, spec.controller.alpha0) if reduced is None
                    else generated_controller(reduced, controller, spec_path.name))
        else:
            ctrl = generated_controller(spec, controller)
    if is_actuated(d) and not isinstance(ctrl, ActuatedController):  # issue 17: u, natural rows of beta
        ctrl = ActuatedController(ctrl, d.model.n_natural, d.B.shape[1] if d.B is not None else spec.n)
    active = [c for c in all_names if c not in drop]
    if ctrl.NQ != spec.n or ctrl.NC != len(active):
        raise UkgenError(f"controller sizes (NQ={ctrl.NQ}, NC={ctrl.NC}) do not match the spec "
                         f"({spec.n} coordinates, {len(active)} active constraints)")
    builtin = plant is None
    phases["generate_controller"] = time.perf_counter() - lap
    cpu["generate_controller"] = time.process_time() - cpu_lap
    lap, cpu_lap = time.perf_counter(), time.process_time()
    if builtin and vectorized_plant and not is_actuated(d):  # F by array operations, bit-identical (vector_eval)
        plant = cached(d, "plant_vectorized", lambda: cached(d, "plant", lambda: Plant(d)).vectorized())
    elif builtin:
        plant = cached(d, "plant", lambda: NaturalPlant(d) if is_actuated(d) else Plant(d))
    phases["plant_setup"] = time.perf_counter() - lap
    cpu["plant_setup"] = time.process_time() - cpu_lap
    n = spec.n
    q0 = np.array(sim.q0, dtype=float)
    qd0 = np.array(sim.qd0 if sim.qd0 is not None else [0.0] * n, dtype=float)
    y0 = np.concatenate([q0, qd0, np.asarray(ctrl.default_alpha(), dtype=float)])
    nalpha = len(y0) - 2 * n
    names = list(spec.coordinates) + list(spec.velocities) + [f"alpha_hat_{i}" for i in range(nalpha)]

    t0, cpu0 = time.perf_counter(), time.process_time()
    with progress_bar(steps, progress, f"simulate {spec.name}") as bar:
        if not builtin:
            rec, stop = plant.run(ctrl, y0, n, h, steps, names, bar)
        elif integrator == "rk4":
            rec, stop = run_rk4(plant, ctrl, y0, n, h, steps, names, bar)
        else:
            rec, stop = run_rk45(plant, ctrl, y0, n, h, steps, names, bar, rtol, atol)
    runtime = time.perf_counter() - t0
    cpu_loop = time.process_time() - cpu0  # on a loaded host the CPU time is the steadier figure
    phases["integration"] = runtime
    cpu["integration"] = cpu_loop

    t = np.array([r[0] for r in rec])
    Y = np.array([r[1] for r in rec]).reshape(len(rec), 2 * n + nalpha)
    tau = np.array([r[2] for r in rec]).reshape(len(rec), -1)  # u (m columns) with actuators
    beta = np.array([r[3] for r in rec]).reshape(len(rec), ctrl.NC)
    status = np.array([r[4] for r in rec], dtype=np.int64)
    Q, QD, AL = Y[:, :n], Y[:, n:2 * n], Y[:, 2 * n:]
    invalid = (status & ERROR_BITS) != 0  # the controller zeroed its outputs: beta is undefined there
    beta[invalid] = np.nan
    cond, cond_stride = cond_aat(ctrl, t, Q, QD)  # every sample, or a decimated grid for large systems
    cond[invalid] = np.nan

    events = EventLog()
    for bit, (kind, text_) in STATUS_EVENTS.items():
        events.add_mask(t, (status & bit) != 0, kind, f"controller status bit {bit}: {text_}")
    if ctrl.NC:
        # inf (A A^T exactly singular) counts; NaN (A not evaluated) does not
        events.add_mask(t, ~invalid & (cond > cond_limit), "cond_aat_above_limit",
                        f"cond(A A^T) > {cond_limit:g} (A from the generated constraints())")
        for ev in force_growth_events(t, tau, beta, ~invalid, cond, lambda i: ctrl.constraints(t[i], Q[i], QD[i])[0],
                                      active, T, tau_limit if tau_limit is not None else getattr(sim, "tau_limit", None)):
            events.add(ev["t"], ev["kind"], ev["detail"], ev["count"], ev["t_last"])  # issue 15, ukgen/sim/events.py
    bands, arrivals = _bands_and_arrivals(d, set(active))
    band_d: dict[str, np.ndarray] = {}
    with np.errstate(all="ignore"):
        for b in bands:
            dv = np.broadcast_to(np.asarray(b.d(t, *Q.T), dtype=float), t.shape).copy()
            band_d[b.name] = dv
            lo2, hi2 = b.lower ** 2, b.upper ** 2
            tag = "" if b.active else " (constraint dropped)"
            events.add_mask(t, ~((dv > lo2) & (dv < hi2)), "left_band",
                            f"{b.name}{tag}: d outside ({lo2:g}, {hi2:g})")
    if stop is not None:
        events.add(stop.t, stop.kind, stop.detail)

    res = SimulationResult(
        name=spec.name, spec_file=str(spec_path), controller=getattr(ctrl, "kind", controller),
        integrator=integrator if builtin else plant.integrator, dt=h, t_final=T, coordinates=list(spec.coordinates), constraints=active,
        dropped=drop, t=t, q=Q, qd=QD, tau=tau, beta=beta, alpha_hat=AL, status=status, cond_AAT=cond,
        completed=stop is None and len(t) == steps + 1, stop_reason=None if stop is None else f"{stop.kind}: {stop.detail}",
        events=events.as_list(), runtime_s=runtime, bands=bands, band_d=band_d, arrivals=arrivals,
        arrival_tol=arrival_tol, cond_limit=cond_limit,
    )
    res.wall_time_integration_s = runtime
    res.cond_stride = cond_stride
    res.residuals = constraint_residuals(d, t, Q, QD, set(active) | {c.name for c in spec.plant_constraints})
    res.errors = {k: r.e for k, r in res.residuals.items() if r.e is not None}
    if spec.robots is not None:
        dim = spec.dim or 2
        res.robots = [r.name for r in spec.robots]
        res.dim = dim
        index = {r: i for i, r in enumerate(res.robots)}
        band_pairs = [tuple(sorted(index[r] for r in b.robots)) for b in bands if b.is_distance]
        res.pair_names, res.distances = pair_distances(Q, res.robots, dim, reported_pairs(res.robots, band_pairs))
        res.pair_extremes = pair_extremes(t, Q, res.robots, dim)
        for a in arrivals:
            res.targets_final[a.name] = [float(x) for x in np.asarray(a.target(t[-1] if len(t) else 0.0),
                                                                      dtype=float).ravel()]

    # another plant (MuJoCo): the inputs, B u and the natural rows' residual from the spec along its trajectory
    extra = finish(res, plant if builtin else NaturalPlant(d), ctrl,
                   d.model.u_names or [f"tau_{c}" for c in spec.coordinates],
                   limit_values(d)) if isinstance(ctrl, ActuatedController) else {}
    res.summary = summarize(res)
    res.summary.update(extra)
    phases["post_processing"] = time.perf_counter() - t0 - runtime
    cpu["post_processing"] = time.process_time() - cpu0 - cpu_loop
    res.summary["wall_time_phases_s"] = {k: round(v, 3) for k, v in phases.items()}
    res.summary["cpu_time_phases_s"] = {k: round(v, 3) for k, v in cpu.items()}
    res.summary["cpu_time_integration_s"] = round(cpu_loop, 3)
    if not builtin:
        res.summary.update(plant.summary())  # 'plant', 'mujoco' (or the plant's own key), 'sampling'
    return res
