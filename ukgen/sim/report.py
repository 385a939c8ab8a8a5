"""Stage 6b: what a simulation run reports: summary.json, trajectory.csv and the PNG plots."""
from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ukgen.sim.result import ERROR_BITS, TRANSIENT_FRACTION, Band, SimulationResult

# ---------------------------------------------------------------------------
# Summary and output files
# ---------------------------------------------------------------------------
def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _at(t: np.ndarray, x: np.ndarray, pick) -> tuple[float | None, float | None]:
    """(value, time) of ``pick`` (np.nanargmin / np.nanargmax) over the finite samples of ``x``."""
    if not np.isfinite(x).any():
        return None, None
    i = int(pick(np.where(np.isfinite(x), x, np.nan)))
    return _f(x[i]), _f(t[i])


def _band_summary(res: SimulationResult, b: Band) -> dict[str, Any]:
    """One band constraint: what it limits, the range of d and sqrt(d) and whether it stayed inside."""
    t, dv = res.t, res.band_d[b.name]
    with np.errstate(invalid="ignore"):
        inside = (dv > b.lower ** 2) & (dv < b.upper ** 2)
    pair = "_".join(b.robots) if b.is_distance else None
    out: dict[str, Any] = {
        "active": b.active, "d": b.d_text, "robots": b.robots, "pair": pair,
        "limited_distance": (f"sqrt(d) = |p_{b.robots[0]} - p_{b.robots[1]}|" if b.is_distance else "sqrt(d)"),
        "lower": b.lower, "upper": b.upper, "kept_in": "lower < sqrt(d) < upper (lower^2 < d < upper^2)",
    }
    d_min, t_min = _at(t, dv, np.nanargmin)
    d_max, t_max = _at(t, dv, np.nanargmax)
    root = (lambda v: _f(math.sqrt(v)) if v is not None and v >= 0 else None)
    out.update(d_min=d_min, d_min_t=t_min, d_max=d_max, d_max_t=t_max, sqrt_d_min=root(d_min),
               sqrt_d_max=root(d_max), sqrt_d_initial=root(_f(dv[0])) if len(dv) else None,
               sqrt_d_final=root(_f(dv[-1])) if len(dv) else None,
               inside_all_the_time=bool(np.all(inside)),
               first_exit_t=_f(t[np.flatnonzero(~inside)[0]]) if (~inside).any() else None,
               samples_outside=int(np.count_nonzero(~inside)))
    r = res.residuals.get(b.name)
    if r is not None and r.e is not None and len(t):
        out["barrier_e_initial"], out["barrier_e_final"] = _f(r.e[0]), _f(r.e[-1])
    return out


def _constraint_errors(res: SimulationResult, after: np.ndarray) -> dict[str, dict[str, Any]]:
    out = {}
    for name, r in res.residuals.items():
        v = r.values
        tail = v[after]
        out[name] = {
            "kind": r.kind, "active": r.active, "quantity": r.quantity, "rest_value": r.rest, "gain": r.gain,
            "initial": _f(v[0]), "final": _f(v[-1]),
            # None when the error is undefined (a band outside its domain) at some sample after the transient
            "abs_max_after_transient": (_f(np.max(np.abs(tail))) if tail.size and np.isfinite(tail).all()
                                        else None),
            "undefined_samples": int(np.count_nonzero(~np.isfinite(v))),
        }
    return out


def _distances(res: SimulationResult) -> dict[str, Any]:
    D = res.distances
    s: dict[str, Any] = {
        "distance_initial": dict(zip(res.pair_names, map(_f, D[0]))),
        "distance_final": dict(zip(res.pair_names, map(_f, D[-1]))),
        "distance_range": {p: [_f(D[:, i].min()), _f(D[:, i].max())] for i, p in enumerate(res.pair_names)},
    }
    ext = getattr(res, "pair_extremes", None)
    if ext is None:  # a result from elsewhere: the reported pairs are all it has
        imin = np.unravel_index(int(np.argmin(D)), D.shape)
        imax = np.unravel_index(int(np.argmax(D)), D.shape)
        ext = {"pairs": len(res.pair_names),
               "min": D[imin], "min_pair": res.pair_names[imin[1]], "min_t": res.t[imin[0]],
               "max": D[imax], "max_pair": res.pair_names[imax[1]], "max_t": res.t[imax[0]]}
    s["distance_all_pairs"] = {
        "pairs": ext["pairs"],
        "note": "over every robot pair, banded or not; per band constraint see bands[name]",
        **{k: (_f(v) if not isinstance(v, str) else v) for k, v in ext.items() if k != "pairs"},
    }
    if len(res.pair_names) < ext["pairs"]:
        s["distance_pairs_reported"] = "band pairs only (distance_initial/final/range and the CSV columns)"
    return s


def summarize(res: SimulationResult) -> dict[str, Any]:
    """summary.json's figures (without ``wall_time_total_s``, which :func:`write_outputs` adds)."""
    t = res.t
    t_tr = TRANSIENT_FRACTION * res.t_final
    bn = res.beta_norm
    after = t >= t_tr - 1e-12
    s: dict[str, Any] = {
        "name": res.name, "spec": res.spec_file, "controller": res.controller, "integrator": res.integrator,
        "sampling": ("zero-order hold: tau and alpha_hat_dot computed at the start of each step, held over one "
                     "RK4 step" if res.integrator == "rk4" else "controller evaluated inside the RK45 right-hand side"),
        "dt": res.dt, "t_final": res.t_final, "t_end": _f(t[-1]) if len(t) else 0.0, "steps": max(len(t) - 1, 0),
        "samples": len(t), "completed": bool(res.completed), "stop_reason": res.stop_reason,
        # the integration loop of this run only; ukgen simulate adds wall_time_total_s (the whole command)
        "wall_time_integration_s": round(res.wall_time_integration_s, 3),
        "constraints": res.constraints, "dropped": res.dropped,
        "events": res.events,
        "transient_end": t_tr,
    }
    if res.beta.shape[1] and len(t):
        defined = np.isfinite(bn)
        with np.errstate(all="ignore"):
            s["beta_final"] = dict(zip(res.constraints, map(_f, res.beta[-1])))
            s["beta_norm_initial"] = _f(bn[0])
            s["beta_norm_final"] = _f(bn[-1])  # None: beta undefined at t_end (controller outside its domain)
            # None when beta is undefined at some sample after the transient
            s["beta_norm_max_after_transient"] = _f(bn[after].max()) if after.any() else None
            s["beta_norm_max_defined_after_transient"] = (_f(np.nanmax(bn[after])) if (after & defined).any()
                                                          else None)
            s["beta_abs_max_defined_after_transient"] = (
                dict(zip(res.constraints, map(_f, np.nanmax(np.abs(res.beta[after & defined]), axis=0))))
                if (after & defined).any() else None)
            if defined.any():  # over the samples where beta is defined
                imax = int(np.nanargmax(bn))
                s["beta_norm_max"] = _f(bn[imax])
                s["beta_norm_max_t"] = _f(t[imax])
            s["beta_undefined_samples"] = int(np.count_nonzero(~defined))
            s["beta_undefined_first_t"] = _f(t[np.flatnonzero(~defined)[0]]) if (~defined).any() else None
            # cond is inf where A A^T is exactly singular and NaN where the controller is outside its domain:
            # the max is over the finite values, the singular samples are counted apart
            valid = np.isfinite(res.cond_AAT)
            singular = np.isinf(res.cond_AAT)
            s["cond_AAT_max"] = _f(np.max(res.cond_AAT[valid])) if valid.any() else None
            s["cond_AAT_max_t"] = _f(t[valid][np.argmax(res.cond_AAT[valid])]) if valid.any() else None
            s["cond_AAT_final"] = _f(res.cond_AAT[-1])
            s["cond_AAT_every"] = int(getattr(res, "cond_stride", 1))  # computed at every n-th sample (and the last)
            s["cond_AAT_singular_samples"] = int(np.count_nonzero(singular))
            s["cond_AAT_singular_first_t"] = _f(t[np.flatnonzero(singular)[0]]) if singular.any() else None
        s["status_nonzero_samples"] = int(np.count_nonzero(res.status))
    else:
        s.update(beta_final={}, beta_norm_initial=None, beta_norm_final=None, beta_norm_max_after_transient=None)
    if len(t):
        s["alpha_hat_initial"] = [_f(x) for x in res.alpha_hat[0]]
        s["alpha_hat_final"] = [_f(x) for x in res.alpha_hat[-1]]
        s["alpha_hat_max"] = [_f(x) for x in res.alpha_hat.max(axis=0)]
        s["alpha_hat_min"] = [_f(x) for x in res.alpha_hat.min(axis=0)]
        s["q_final"] = dict(zip(res.coordinates, map(_f, res.q[-1])))
        s["qd_final"] = dict(zip(res.coordinates, map(_f, res.qd[-1])))
        s["tau_abs_max"] = _f(np.abs(res.tau).max())  # the largest |tau_j| of any component
        tn = np.linalg.norm(res.tau, axis=1)
        s["tau_norm_max"], s["tau_norm_max_t"] = _at(t, tn, np.nanargmax)  # Euclidean ||tau||
    if res.distances is not None and res.distances.size:
        s.update(_distances(res))
    s["bands"] = {b.name: _band_summary(res, b) for b in res.bands}
    if res.residuals and len(t):
        errs = _constraint_errors(res, after)
        s["constraint_errors"] = errs
        # flat views of the same quantity (each constraint's error from its rest value, see constraint_errors)
        s["constraint_error_initial"] = {k: v["initial"] for k, v in errs.items()}
        s["constraint_error_final"] = {k: v["final"] for k, v in errs.items()}
    s["arrival_error_final"] = {}  # |p - target| - radius at t_end: the distance to the circle, < 0 inside
    s["arrival_reached"] = {}
    s["arrival_tol"] = res.arrival_tol
    points = getattr(res, "points", None)  # each robot's controlled point (wheeled robots: the reference point)
    if res.dim and len(t):
        for a in res.arrivals:
            p = (points[-1, a.robot] if points is not None
                 else res.q[-1, a.robot * res.dim:(a.robot + 1) * res.dim])
            err = float(np.linalg.norm(p - np.array(res.targets_final[a.name])) - a.radius)
            s["arrival_error_final"][a.name] = _f(err)
            s["arrival_reached"][a.name] = bool(err <= res.arrival_tol)
    return s


#: beyond this many bands, distance.png shows their envelope in one panel (64 panels are unreadable)
MAX_BAND_PANELS = 8
#: beyond this many series (rows, coordinates, robots) a plot shows their envelope and FEW_LINES of them,
#: without a legend entry per series (a 128-entry legend collapses the axes)
MAX_LINES = 12
FEW_LINES = 6


def _band_envelope(res: SimulationResult, t: np.ndarray, tag: str, out: Path) -> Path:
    """min, median and max over the bands of sqrt(d) / upper, with lower/upper marked."""
    with np.errstate(invalid="ignore"):
        Y = np.array([np.sqrt(np.maximum(res.band_d[b.name], 0)) / b.upper for b in res.bands])
        lows = sorted({b.lower / b.upper for b in res.bands})
    fig, ax = _figure(1, 1, (8, 4))
    a = ax[0, 0]
    a.fill_between(t, np.nanmin(Y, axis=0), np.nanmax(Y, axis=0), alpha=0.3, label=f"min..max over {len(Y)} bands")
    a.plot(t, np.nanmedian(Y, axis=0), lw=1, label="median")
    for lo in lows:
        a.axhline(lo, color="r", ls=":", lw=0.8)
    a.axhline(1.0, color="r", ls="-.", label="upper (1) and lower / upper")
    a.set_ylabel("sqrt(d) / upper")
    a.set_xlabel("t [s]")
    a.set_title(f"distance against the bands: {tag}", fontsize=9)
    a.legend(fontsize=8)
    return _save(fig, out / "distance.png")


#: rows of trajectory.csv formatted and written at a time (the table is never held as one text or array)
CSV_CHUNK_ROWS = 2000


#: the index of ``res.status`` among csv_columns' parts
STATUS_PART = 6


def csv_columns(res: SimulationResult) -> tuple[list[str], list[np.ndarray]]:
    """trajectory.csv's column names and the arrays (samples first) they come from, in order."""
    cols = ["t"] + res.coordinates + [f"{c}_dot" for c in res.coordinates] + [f"tau_{c}" for c in res.coordinates]
    cols += [f"beta_{c}" for c in res.constraints] + [f"alpha_hat_{i}" for i in range(res.alpha_hat.shape[1])]
    cols += ["status", "cond_AAT"]
    parts = [res.t[:, None], res.q, res.qd, res.tau, res.beta, res.alpha_hat, res.status[:, None], res.cond_AAT[:, None]]
    if res.distances is not None:
        cols += [f"dist_{p}" for p in res.pair_names]
        parts.append(res.distances)
    if getattr(res, "u", None) is not None:  # issue 17: the inputs and the natural rows' residual
        cols += [f"u_{nm}" for nm in res.u_names] + ["plant_constraint_residual"]
        parts += [res.u, res.plant_residual]
    return cols, [np.asarray(p).reshape(len(res.t), -1) for p in parts]


def write_csv(res: SimulationResult, path: str | Path, chunk_rows: int = CSV_CHUNK_ROWS,
              fast: bool | None = None) -> None:
    """trajectory.csv: a header line, then one line per sample, every value ``%.12g`` except the integer
    status; written in chunks of ``chunk_rows`` samples (memory: one chunk of text at a time).

    The values are formatted by the C formatter of :mod:`ukgen.sim.csv_format` (the same bytes, ~10x
    faster) when it can be compiled and the status column holds integers; else (or with ``fast=False``) by
    Python's ``%`` operator."""
    cols, parts = csv_columns(res)
    widths = [p.shape[1] for p in parts]
    st = sum(widths[:STATUS_PART])  # by position: a column name may repeat in results made outside simulate()
    before = sum(widths[:parts_index(cols, widths, st)])
    n_before, n_after = before, sum(widths) - before - 1
    line = ",".join(["%.12g"] * n_before + ["%d"] + ["%.12g"] * n_after) + "\n"
    status_part = parts_index(cols, widths, st)
    fmt = None
    if fast is not False and np.asarray(parts[status_part]).dtype.kind in "iu":
        from ukgen.sim.csv_format import RowFormatter, formatter

        lib = formatter()
        fmt = RowFormatter(lib, chunk_rows, sum(widths)) if lib is not None else None
    with open(path, "w" if fmt is None else "wb", **({"encoding": "utf-8"} if fmt is None else {})) as fh:
        fh.write((",".join(cols) + "\n") if fmt is None else (",".join(cols) + "\n").encode("utf-8"))
        for a in range(0, len(res.t), chunk_rows):
            block = np.hstack([np.asarray(p[a:a + chunk_rows], dtype=float) if k != status_part else
                               np.zeros((len(p[a:a + chunk_rows]), 1)) for k, p in enumerate(parts)])
            status = np.asarray(parts[status_part][a:a + chunk_rows]).ravel()
            if fmt is not None:  # POSIX only (the compile cache needs it): no newline translation to lose
                fh.write(fmt(block, before, status))
                continue
            rows = block.tolist()
            for r, s_ in zip(rows, status.tolist()):
                r[before] = int(s_)
            fh.write("".join(line % tuple(r) for r in rows))


def parts_index(cols: list[str], widths: list[int], col: int) -> int:
    """The index of the part that holds column ``col``."""
    edge = 0
    for k, w in enumerate(widths):
        edge += w
        if col < edge:
            return k
    raise IndexError(col)


def write_outputs(res: SimulationResult, out_dir: str | Path, compare: SimulationResult | None = None,
                  plots: bool = True, started: float | None = None) -> dict[str, Path]:
    """trajectory.csv, the PNG plots and summary.json into ``out_dir``; ``compare`` is the run without
    constraints. ``started`` (a ``time.perf_counter()`` value: when the command began) adds
    ``wall_time_total_s``, measured after the CSVs and plots, just before summary.json is written
    (also stored in ``res.summary``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"trajectory": out / "trajectory.csv", "summary": out / "summary.json"}
    lap, cpu_lap = time.perf_counter(), time.process_time()
    write_csv(res, files["trajectory"])
    summary = dict(res.summary)
    phases = dict(summary.get("wall_time_phases_s", {}))
    cpu = dict(summary.get("cpu_time_phases_s", {}))
    if compare is not None:
        cs = compare.summary
        summary["without_constraints"] = {
            k: cs.get(k) for k in ("t_end", "completed", "distance_all_pairs", "distance_final", "distance_range",
                                   "bands", "events", "q_final", "wall_time_integration_s")
        }
        write_csv(compare, out / "trajectory_without_constraints.csv")
        files["trajectory_without_constraints"] = out / "trajectory_without_constraints.csv"
        phases["run_without_constraints"] = round(sum(compare.summary.get("wall_time_phases_s", {}).values()), 3)
        if "cpu_time_phases_s" in compare.summary:
            cpu["run_without_constraints"] = round(sum(compare.summary["cpu_time_phases_s"].values()), 3)
    phases["csv"] = round(time.perf_counter() - lap, 3)  # both CSVs
    cpu["csv"] = round(time.process_time() - cpu_lap, 3)
    if plots:
        lap, cpu_lap = time.perf_counter(), time.process_time()
        files.update(plot_all(res, out, compare))
        phases["plots"] = round(time.perf_counter() - lap, 3)
        cpu["plots"] = round(time.process_time() - cpu_lap, 3)
    if phases:  # where the command's time went (the whole command: wall_time_total_s)
        summary["wall_time_phases_s"] = phases
        summary["cpu_time_phases_s"] = cpu
    if started is not None:
        total = round(time.perf_counter() - started, 3)
        summary["wall_time_total_s"] = res.summary["wall_time_total_s"] = total
        summary["wall_time_total_covers"] = res.summary["wall_time_total_covers"] = WALL_TIME_TOTAL_COVERS
        # CPU seconds of this process so far (start-up included, the compiler's child processes not)
        summary["cpu_time_process_s"] = res.summary["cpu_time_process_s"] = round(time.process_time(), 3)
    files["summary"].write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return files


WALL_TIME_TOTAL_COVERS = ("the ukgen simulate command from its start (after Python start-up and imports) to "
                          "writing summary.json: code generation, the run, the run without constraints, the "
                          "CSVs and the plots")


def _g(x: Any) -> str:
    return "n/a" if x is None else f"{x:.3g}"


def summary_lines(s: dict[str, Any], spec: str) -> list[str]:
    """The printed summary of a run (``ukgen simulate``), from its summary.json dict."""
    wall = (f"wall time {s['wall_time_total_s']:.1f} s whole command, " if "wall_time_total_s" in s else "wall time ")
    L = [f"{spec}: {s['name']}: t_end {s['t_end']:g} s of {s['t_final']:g} s "
         f"({'completed' if s['completed'] else 'STOPPED: ' + str(s['stop_reason'])}), "
         f"{s['controller']} controller, {s['integrator']}, dt {s['dt']:g}",
         f"  {wall}{s['wall_time_integration_s']:.3g} s integration loop"]
    if s["constraints"]:
        L.append(f"  ||beta||: initial {_g(s.get('beta_norm_initial'))}, final {_g(s.get('beta_norm_final'))}, "
                 f"max after t = {s['transient_end']:g} s: {_g(s.get('beta_norm_max_after_transient'))}")
        if s.get("beta_undefined_first_t") is not None:
            L.append(f"  beta undefined (controller outside its domain, outputs zero) from t = "
                     f"{s['beta_undefined_first_t']:g} s; largest defined ||beta|| {_g(s.get('beta_norm_max'))} "
                     f"at t = {s.get('beta_norm_max_t'):.6g} s")
    for name, b in s.get("bands", {}).items():
        what = b["limited_distance"] if b["pair"] else f"sqrt(d), d = {b['d']}"
        where = ("inside all the time" if b["inside_all_the_time"]
                 else f"LEFT the band at t = {b['first_exit_t']:.6g} s")
        L.append(f"  band {name}{'' if b['active'] else ' (dropped)'}: {what} from {_g(b['sqrt_d_min'])} to "
                 f"{_g(b['sqrt_d_max'])}, limits ({b['lower']:g}, {b['upper']:g}): {where}")
    dp = s.get("distance_all_pairs")
    if dp and (dp["pairs"] > 1 or not s.get("bands")):
        L.append(f"  distance over all {dp['pairs']} robot pair(s), banded or not: min {_g(dp['min'])} "
                 f"({dp['min_pair']}, t = {dp['min_t']:.4g} s), max {_g(dp['max'])} ({dp['max_pair']}, "
                 f"t = {dp['max_t']:.4g} s)")
    arrivals = s.get("arrival_error_final", {})
    for name, e in s.get("constraint_errors", {}).items():
        line = (f"  {e['kind']} {name}{'' if e['active'] else ' (dropped)'}: final error {_g(e['final'])} "
                f"({e['quantity']})")
        if name in arrivals:
            line += (f"; |p - target| - radius = {_g(arrivals[name])} "
                     f"({'reached' if s['arrival_reached'][name] else 'NOT reached'}, tolerance {s['arrival_tol']:g})")
        L.append(line)
    for ev in s["events"]:
        L.append(f"  event t={ev['t']:.6g}: {ev['kind']}: {ev['detail']} (x{ev['count']}, last t={ev['t_last']:.6g})")
    return L


# ---------------------------------------------------------------------------
# Plots (matplotlib's object API with the Agg canvas: no global pyplot state)
# ---------------------------------------------------------------------------
def _figure(rows: int = 1, cols: int = 1, size=(8.0, 4.5)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def _decimate(res: SimulationResult, max_points: int = 4000) -> SimulationResult:
    """A copy with at most about ``max_points`` samples (plots only), keeping the first sample outside
    the domain, the largest ||beta|| and the last sample."""
    import dataclasses

    N = len(res.t)
    if N <= max_points:
        return res
    keep = [np.arange(0, N, int(math.ceil(N / max_points))), [N - 1]]
    bad = np.flatnonzero((res.status & ERROR_BITS) != 0)
    if bad.size:
        keep.append(bad[:1])
        keep.append([max(int(bad[0]) - 1, 0)])
    bn = res.beta_norm
    if np.isfinite(bn).any():
        keep.append([int(np.nanargmax(bn))])
    idx = np.unique(np.concatenate([np.asarray(k, dtype=int) for k in keep]))
    return dataclasses.replace(
        res, t=res.t[idx], q=res.q[idx], qd=res.qd[idx], tau=res.tau[idx], beta=res.beta[idx],
        alpha_hat=res.alpha_hat[idx], status=res.status[idx], cond_AAT=res.cond_AAT[idx],
        distances=None if res.distances is None else res.distances[idx],
        band_d={k: v[idx] for k, v in res.band_d.items()}, errors={k: v[idx] for k, v in res.errors.items()},
        residuals={k: dataclasses.replace(r, values=r.values[idx], e=None if r.e is None else r.e[idx])
                   for k, r in res.residuals.items()})


def plot_all(res: SimulationResult, out: Path, compare: SimulationResult | None = None) -> dict[str, Path]:
    """beta (Fig. 2), distances against the bands (Fig. 3), alpha_hat (Fig. 4), paths, errors, states."""
    files: dict[str, Path] = {}
    if getattr(res, "u", None) is not None:  # issue 17: unicycle paths as triangles, inputs with limits
        from ukgen.sim.wheeled_plots import plot_wheeled

        files.update(plot_wheeled(res, out, _figure, _save))
    res = _decimate(res)
    compare = _decimate(compare) if compare is not None else None
    t = res.t
    tag = f"{res.name} ({res.controller}, {res.integrator}, dt={res.dt:g})"
    bad = np.flatnonzero((res.status & ERROR_BITS) != 0)
    cut = int(bad[0]) + 1 if bad.size else len(t)  # plot states up to the first sample outside the domain
    cut_note = (f" (shown until the controller left its domain at t = {t[cut - 1]:.4g} s)" if cut < len(t) else "")
    if res.beta.shape[1]:
        fig, ax = _figure(2, 1, (8, 6.5))
        many = len(res.constraints) > MAX_LINES
        with np.errstate(all="ignore"):
            absb = np.abs(res.beta)
            shown = (np.argsort(-np.nan_to_num(np.nanmax(absb, axis=0) if len(t) else np.zeros(absb.shape[1]),
                                               nan=np.inf))[:FEW_LINES] if many else range(len(res.constraints)))
        if many:  # the envelope over every row and the rows with the largest |beta|
            ax[0, 0].fill_between(t, np.nanmin(res.beta, axis=1), np.nanmax(res.beta, axis=1), color="0.8",
                                  label=f"min..max over {len(res.constraints)} rows")
        for i in shown:
            c = res.constraints[i]
            ax[0, 0].plot(t, res.beta[:, i], lw=0.9 if many else 1.5,
                          label=f"beta[{i}] {c}" + (" (largest |beta|)" if many and i == shown[0] else ""))
        ax[0, 0].set_ylabel("beta")
        ax[0, 0].legend(fontsize=8)
        ax[0, 0].set_title(f"constraint-following error beta: {tag}", fontsize=9)
        with np.errstate(divide="ignore", invalid="ignore"):
            ax[1, 0].semilogy(t, np.maximum(res.beta_norm, 1e-16), color="k", label="||beta||")
            if many:
                ax[1, 0].semilogy(t, np.maximum(np.nanmax(absb, axis=1), 1e-16), lw=0.8,
                                  label=f"max |beta_i| over {len(res.constraints)} rows")
                ax[1, 0].semilogy(t, np.maximum(np.nanmedian(absb, axis=1), 1e-16), lw=0.8, label="median |beta_i|")
            else:
                for i, c in enumerate(res.constraints):
                    ax[1, 0].semilogy(t, np.maximum(np.abs(res.beta[:, i]), 1e-16), lw=0.6, alpha=0.7,
                                      label=f"|beta[{i}]|")
        ax[1, 0].axvline(res.summary.get("transient_end", 0), color="gray", ls=":", label="end of transient")
        big = np.nanmax(np.abs(res.beta)) if np.isfinite(res.beta).any() else 0.0
        if big > 100 * max(np.nanmax(np.abs(res.beta[0])), 1e-12):
            ax[0, 0].set_yscale("symlog", linthresh=1e-2)
        if cut < len(t):
            for a in (ax[0, 0], ax[1, 0]):
                a.axvspan(t[cut - 1], t[-1], color="0.85", zorder=0,
                          label="beta undefined: controller outside its domain")
            ax[0, 0].legend(fontsize=8)
        for a in (ax[0, 0], ax[1, 0]):
            a.set_xlim(0, max(t[-1], 1e-9))
        ax[1, 0].set_xlabel("t [s]")
        ax[1, 0].set_ylabel("|beta| (log)")
        ax[1, 0].legend(fontsize=8, ncol=2)
        files["plot_beta"] = _save(fig, out / "beta.png")
    if len(res.bands) > MAX_BAND_PANELS:  # one panel: the envelope of every band's sqrt(d)
        files["plot_distance"] = _band_envelope(res, t, tag, out)
    elif res.bands or (res.distances is not None and res.distances.size):
        panels = res.bands or [None]
        fig, ax = _figure(len(panels), 1, (8, 3.6 * len(panels)))
        for p, b in enumerate(panels):
            a = ax[p, 0]
            if b is not None:
                with np.errstate(invalid="ignore"):
                    y = np.sqrt(np.maximum(res.band_d[b.name], 0))
                a.plot(t[:cut], y[:cut], label="with constraints" + cut_note)
                valid = cut - 1 if cut < len(t) else cut
                top = [b.upper, np.nanmax(y[:valid]) if valid else 0.0]
                if cut < len(t):
                    a.axvline(t[cut - 1], color="k", ls=":", lw=0.8)
                if compare is not None and b.name in compare.band_d:
                    yc = np.sqrt(np.maximum(compare.band_d[b.name], 0))
                    a.plot(compare.t, yc, ls="--", label="without constraints (tau = 0)")
                    top.append(np.nanmax(yc))
                a.axhline(b.lower, color="r", ls=":", label=f"lower r = {b.lower:g}")
                a.axhline(b.upper, color="r", ls="-.", label=f"upper R = {b.upper:g}")
                a.set_ylim(0, 1.15 * max(v for v in top if np.isfinite(v)))
                a.set_ylabel(f"sqrt(d) of band {b.name!r}")
            else:
                for i, pn in enumerate(res.pair_names):
                    a.plot(t, res.distances[:, i], label=f"|{pn}| with constraints")
                    if compare is not None and compare.distances is not None:
                        a.plot(compare.t, compare.distances[:, i], ls="--", label=f"|{pn}| without constraints")
                a.set_ylabel("inter-robot distance")
            a.legend(fontsize=8)
        ax[0, 0].set_title(f"distance against the band: {tag}", fontsize=9)
        ax[-1, 0].set_xlabel("t [s]")
        files["plot_distance"] = _save(fig, out / "distance.png")
    if res.alpha_hat.shape[1]:
        fig, ax = _figure(1, 1, (8, 3.6))
        for i in range(res.alpha_hat.shape[1]):
            ax[0, 0].plot(t, res.alpha_hat[:, i], label=f"alpha_hat[{i}]")
        ax[0, 0].set_xlabel("t [s]")
        ax[0, 0].set_ylabel("alpha_hat")
        ax[0, 0].set_title(f"adaptive parameter: {tag}", fontsize=9)
        ax[0, 0].legend(fontsize=8)
        files["plot_alpha_hat"] = _save(fig, out / "alpha_hat.png")
    if res.dim and len(t) and "plot_paths" not in files:
        import matplotlib.patches as mpatches

        fig, ax = _figure(1, 1, (7, 6))
        a = ax[0, 0]
        d = res.dim
        many = len(res.robots) > MAX_LINES  # no legend entry per robot: the legend would swallow the axes
        for i, rn in enumerate(res.robots):
            line, = a.plot(res.q[:cut, i * d], res.q[:cut, i * d + 1], lw=0.8 if many else 1.5,
                           label=(f"{len(res.robots)} robots with constraints" if i == 0 else None) if many
                           else f"{rn} with constraints")
            a.plot(res.q[0, i * d], res.q[0, i * d + 1], "o", color=line.get_color(), ms=3 if many else 7)
            a.plot(res.q[cut - 1, i * d], res.q[cut - 1, i * d + 1], "s" if cut == len(t) else "*",
                   color=line.get_color(), ms=(3 if many else 5) if cut == len(t) else 11)
            if compare is not None and len(compare.t):
                a.plot(compare.q[:, i * d], compare.q[:, i * d + 1], ls="--", color="0.6" if many else line.get_color(),
                       alpha=0.6, lw=0.6 if many else 1.5,
                       label=("without constraints (tau = 0)" if i == 0 else None) if many
                       else f"{rn} without constraints")
        for arr in res.arrivals:
            c = res.targets_final[arr.name]
            a.add_patch(mpatches.Circle((c[0], c[1]), arr.radius, fill=False, color="k", ls="-" if arr.active else ":"))
            a.plot(c[0], c[1], "kx")
            if len(res.arrivals) <= MAX_LINES:
                a.annotate(arr.name, (c[0], c[1]), textcoords="offset points", xytext=(6, 6), fontsize=8)
        a.set_aspect("equal", adjustable="datalim")
        a.set_xlabel("x")
        a.set_ylabel("y")
        a.set_title(f"paths of {res.name}: o start, {'square end' if cut == len(t) else 'star: left the domain'}, "
                    f"x target, circle: arrival radius" + (f"\n{cut_note.strip()}" if cut_note else ""), fontsize=9)
        a.legend(fontsize=8)
        files["plot_paths"] = _save(fig, out / "paths.png")
    if res.residuals:
        fig, ax = _figure(1, 1, (8, 3.8))
        with np.errstate(divide="ignore", invalid="ignore"):
            if len(res.residuals) > MAX_LINES:  # the envelope of each kind's errors
                kinds: dict[str, list[np.ndarray]] = {}
                for r in res.residuals.values():
                    kinds.setdefault(r.kind, []).append(np.abs(r.values[:cut]))
                for kind, vals in kinds.items():
                    V = np.where(np.array(vals) > 0, np.array(vals), np.nan)
                    hi = np.nanmax(V, axis=0) if np.isfinite(V).any() else np.full(cut, np.nan)
                    lo = np.nanmin(V, axis=0) if np.isfinite(V).any() else np.full(cut, np.nan)
                    line, = ax[0, 0].semilogy(t[:cut], hi, lw=1.0, label=f"{kind} ({len(vals)} rows): max |error|")
                    ax[0, 0].fill_between(t[:cut], lo, hi, color=line.get_color(), alpha=0.2, lw=0)
            else:
                for name, r in res.residuals.items():
                    v = np.abs(r.values[:cut])  # exact zeros (e - e(0) at t = 0) are left out of the log axis
                    ax[0, 0].semilogy(t[:cut], np.where(v > 0, v, np.nan), label=f"{name}: {r.quantity}")
        ax[0, 0].set_xlabel("t [s]")
        ax[0, 0].set_ylabel("|error from rest value| (log)")
        ax[0, 0].set_title(f"constraint errors from their rest values: {tag}", fontsize=9)
        ax[0, 0].legend(fontsize=7)
        files["plot_errors"] = _save(fig, out / "errors.png")
    fig, ax = _figure(2, 1, (8, 6))
    n = len(res.coordinates)
    many = n > MAX_LINES
    shown = np.unique(np.linspace(0, n - 1, FEW_LINES).astype(int)) if many else range(n)
    for j in shown:
        ax[0, 0].plot(t[:cut], res.q[:cut, j], lw=0.9 if many else 1.5, label=res.coordinates[j])
    if many:  # tau: the envelope over every component and the largest |tau_j|
        with np.errstate(invalid="ignore"):
            ax[1, 0].fill_between(t[:cut], np.nanmin(res.tau[:cut], axis=1), np.nanmax(res.tau[:cut], axis=1),
                                  color="0.75", label=f"min..max over {res.tau.shape[1]} components")
            ax[1, 0].plot(t[:cut], np.nanmax(np.abs(res.tau[:cut]), axis=1), lw=0.8, label="max |tau_j|")
    else:
        for j, c in enumerate(res.coordinates):
            ax[1, 0].plot(t[:cut], res.tau[:cut, j], label=f"tau_{c}")
    if cut < len(t):
        ax[0, 0].axvline(t[cut - 1], color="k", ls=":", lw=0.8)
        ax[1, 0].set_yscale("symlog", linthresh=10.0)
    ax[0, 0].set_ylabel("q" + (f" ({len(shown)} of {n} coordinates)" if many else ""))
    ax[0, 0].legend(fontsize=8, ncol=4)
    ax[1, 0].set_ylabel("tau")
    ax[1, 0].set_xlabel("t [s]")
    ax[1, 0].legend(fontsize=8, ncol=4)
    ax[0, 0].set_title(f"coordinates and control: {tag}{cut_note}", fontsize=9)
    files["plot_states"] = _save(fig, out / "states.png")
    return files
