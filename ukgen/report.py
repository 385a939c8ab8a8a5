"""Stage 6b: what a simulation run reports: summary.json, trajectory.csv and the PNG plots."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .simulation import ERROR_BITS, TRANSIENT_FRACTION, SimulationResult

# ---------------------------------------------------------------------------
# Summary and output files
# ---------------------------------------------------------------------------
def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def summarize(res: SimulationResult) -> dict[str, Any]:
    t = res.t
    t_tr = TRANSIENT_FRACTION * res.t_final
    bn = res.beta_norm
    after = t >= t_tr - 1e-12
    s: dict[str, Any] = {
        "name": res.name, "spec": res.spec_file, "controller": res.controller, "integrator": res.integrator,
        "sampling": ("zero-order hold: tau and alpha_hat_dot computed at the start of each step, held over one "
                     "RK4 step" if res.integrator == "rk4" else "controller evaluated inside the RK45 right-hand side"),
        "dt": res.dt, "t_final": res.t_final, "t_end": _f(t[-1]) if len(t) else 0.0, "steps": max(len(t) - 1, 0),
        "completed": bool(res.completed), "stop_reason": res.stop_reason, "runtime_s": round(res.runtime_s, 3),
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
            s["beta_abs_max_after_transient"] = (
                dict(zip(res.constraints, map(_f, np.nanmax(np.abs(res.beta[after & defined]), axis=0))))
                if (after & defined).any() else None)
            if defined.any():
                imax = int(np.nanargmax(bn))
                s["beta_norm_max"] = _f(bn[imax])
                s["beta_norm_max_t"] = _f(t[imax])
            s["beta_undefined_samples"] = int(np.count_nonzero(~defined))
            s["beta_undefined_first_t"] = _f(t[np.flatnonzero(~defined)[0]]) if (~defined).any() else None
            valid = np.isfinite(res.cond_AAT)
            s["cond_AAT_max"] = _f(np.max(res.cond_AAT[valid])) if valid.any() else None
            s["cond_AAT_max_t"] = _f(t[valid][np.argmax(res.cond_AAT[valid])]) if valid.any() else None
            s["cond_AAT_final"] = _f(res.cond_AAT[-1])
        s["status_nonzero_steps"] = int(np.count_nonzero(res.status))
    else:
        s.update(beta_final={}, beta_norm_initial=None, beta_norm_final=None, beta_norm_max_after_transient=None)
    if len(t):
        s["alpha_hat_initial"] = [_f(x) for x in res.alpha_hat[0]]
        s["alpha_hat_final"] = [_f(x) for x in res.alpha_hat[-1]]
        s["alpha_hat_max"] = [_f(x) for x in res.alpha_hat.max(axis=0)]
        s["alpha_hat_min"] = [_f(x) for x in res.alpha_hat.min(axis=0)]
        s["q_final"] = dict(zip(res.coordinates, map(_f, res.q[-1])))
        s["qd_final"] = dict(zip(res.coordinates, map(_f, res.qd[-1])))
        s["tau_abs_max"] = _f(np.abs(res.tau).max())
    if res.distances is not None and res.distances.size:
        s["distance_min"] = _f(res.distances.min())
        s["distance_max"] = _f(res.distances.max())
        s["distance_initial"] = dict(zip(res.pair_names, map(_f, res.distances[0])))
        s["distance_final"] = dict(zip(res.pair_names, map(_f, res.distances[-1])))
        s["distance_range"] = {p: [_f(res.distances[:, i].min()), _f(res.distances[:, i].max())]
                               for i, p in enumerate(res.pair_names)}
    s["bands"] = {}
    for b in res.bands:
        dv = res.band_d[b.name]
        inside = (dv > b.lower ** 2) & (dv < b.upper ** 2)
        s["bands"][b.name] = {
            "active": b.active, "lower": b.lower, "upper": b.upper,
            "sqrt_d_min": _f(np.sqrt(max(np.nanmin(dv), 0.0))) if len(dv) else None,
            "sqrt_d_max": _f(np.sqrt(np.nanmax(dv))) if len(dv) else None,
            "inside_all_the_time": bool(np.all(inside)),
            "first_exit_t": _f(t[np.flatnonzero(~inside)[0]]) if (~inside).any() else None,
        }
    if res.errors and len(t):
        s["constraint_error_initial"] = {k: _f(v[0]) for k, v in res.errors.items()}
        s["constraint_error_final"] = {k: _f(v[-1]) for k, v in res.errors.items()}
    s["arrival_error_final"] = {}
    s["arrival_reached"] = {}
    s["arrival_tol"] = res.arrival_tol
    if res.dim and len(t):
        for a in res.arrivals:
            p = res.q[-1, a.robot * res.dim:(a.robot + 1) * res.dim]
            err = float(np.linalg.norm(p - np.array(res.targets_final[a.name])) - a.radius)
            s["arrival_error_final"][a.name] = _f(err)
            s["arrival_reached"][a.name] = bool(err <= res.arrival_tol)
    return s


def write_csv(res: SimulationResult, path: str | Path) -> None:
    cols = ["t"] + res.coordinates + [f"{c}_dot" for c in res.coordinates] + [f"tau_{c}" for c in res.coordinates]
    cols += [f"beta_{c}" for c in res.constraints] + [f"alpha_hat_{i}" for i in range(res.alpha_hat.shape[1])]
    cols += ["status", "cond_AAT"]
    parts = [res.t[:, None], res.q, res.qd, res.tau, res.beta, res.alpha_hat, res.status[:, None].astype(float),
             res.cond_AAT[:, None]]
    if res.distances is not None:
        cols += [f"dist_{p}" for p in res.pair_names]
        parts.append(res.distances)
    data = np.hstack([np.asarray(p, dtype=float).reshape(len(res.t), -1) for p in parts])
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(",".join(cols) + "\n")
        st = len(cols) - (len(res.pair_names) if res.distances is not None else 0) - 2  # index of status
        for row in data:
            fh.write(",".join(str(int(v)) if j == st else f"{v:.12g}" for j, v in enumerate(row)) + "\n")


def write_outputs(res: SimulationResult, out_dir: str | Path, compare: SimulationResult | None = None,
                  plots: bool = True) -> dict[str, Path]:
    """trajectory.csv, summary.json and PNG plots into ``out_dir``; ``compare`` is the run without constraints."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"trajectory": out / "trajectory.csv", "summary": out / "summary.json"}
    write_csv(res, files["trajectory"])
    summary = dict(res.summary)
    if compare is not None:
        cs = compare.summary
        summary["without_constraints"] = {
            k: cs.get(k) for k in ("t_end", "completed", "distance_min", "distance_max", "distance_final",
                                   "bands", "events", "q_final")
        }
        write_csv(compare, out / "trajectory_without_constraints.csv")
        files["trajectory_without_constraints"] = out / "trajectory_without_constraints.csv"
    files["summary"].write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    if plots:
        files.update(plot_all(res, out, compare))
    return files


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
        band_d={k: v[idx] for k, v in res.band_d.items()}, errors={k: v[idx] for k, v in res.errors.items()})


def plot_all(res: SimulationResult, out: Path, compare: SimulationResult | None = None) -> dict[str, Path]:
    """beta (Fig. 2), distances against the bands (Fig. 3), alpha_hat (Fig. 4), paths, errors, states."""
    files: dict[str, Path] = {}
    res = _decimate(res)
    compare = _decimate(compare) if compare is not None else None
    t = res.t
    tag = f"{res.name} ({res.controller}, {res.integrator}, dt={res.dt:g})"
    bad = np.flatnonzero((res.status & ERROR_BITS) != 0)
    cut = int(bad[0]) + 1 if bad.size else len(t)  # plot states up to the first sample outside the domain
    cut_note = (f" (shown until the controller left its domain at t = {t[cut - 1]:.4g} s)" if cut < len(t) else "")
    if res.beta.shape[1]:
        fig, ax = _figure(2, 1, (8, 6.5))
        for i, c in enumerate(res.constraints):
            ax[0, 0].plot(t, res.beta[:, i], label=f"beta[{i}] {c}")
        ax[0, 0].set_ylabel("beta")
        ax[0, 0].legend(fontsize=8)
        ax[0, 0].set_title(f"constraint-following error beta: {tag}", fontsize=9)
        with np.errstate(divide="ignore"):
            ax[1, 0].semilogy(t, np.maximum(res.beta_norm, 1e-16), color="k", label="||beta||")
            for i, c in enumerate(res.constraints):
                ax[1, 0].semilogy(t, np.maximum(np.abs(res.beta[:, i]), 1e-16), lw=0.6, alpha=0.7, label=f"|beta[{i}]|")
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
    if res.bands or (res.distances is not None and res.distances.size):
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
    if res.dim and len(t):
        import matplotlib.patches as mpatches

        fig, ax = _figure(1, 1, (7, 6))
        a = ax[0, 0]
        d = res.dim
        for i, rn in enumerate(res.robots):
            line, = a.plot(res.q[:cut, i * d], res.q[:cut, i * d + 1], label=f"{rn} with constraints")
            a.plot(res.q[0, i * d], res.q[0, i * d + 1], "o", color=line.get_color(), ms=7)
            a.plot(res.q[cut - 1, i * d], res.q[cut - 1, i * d + 1], "s" if cut == len(t) else "*",
                   color=line.get_color(), ms=5 if cut == len(t) else 11)
            if compare is not None and len(compare.t):
                a.plot(compare.q[:, i * d], compare.q[:, i * d + 1], ls="--", color=line.get_color(), alpha=0.6,
                       label=f"{rn} without constraints")
        for arr in res.arrivals:
            c = res.targets_final[arr.name]
            a.add_patch(mpatches.Circle((c[0], c[1]), arr.radius, fill=False, color="k", ls="-" if arr.active else ":"))
            a.plot(c[0], c[1], "kx")
            a.annotate(arr.name, (c[0], c[1]), textcoords="offset points", xytext=(6, 6), fontsize=8)
        a.set_aspect("equal", adjustable="datalim")
        a.set_xlabel("x")
        a.set_ylabel("y")
        a.set_title(f"paths of {res.name}: o start, {'square end' if cut == len(t) else 'star: left the domain'}, "
                    f"x target, circle: arrival radius" + (f"\n{cut_note.strip()}" if cut_note else ""), fontsize=9)
        a.legend(fontsize=8)
        files["plot_paths"] = _save(fig, out / "paths.png")
    if res.errors:
        fig, ax = _figure(1, 1, (8, 3.8))
        with np.errstate(divide="ignore", invalid="ignore"):
            for name, e in res.errors.items():
                ax[0, 0].semilogy(t[:cut], np.maximum(np.abs(e[:cut]), 1e-16), label=f"|e| {name}")
        ax[0, 0].set_xlabel("t [s]")
        ax[0, 0].set_ylabel("|e(q, t)| (log)")
        note = " (band: barrier ln[(R^2-d)(d-r^2)])" if res.bands else ""
        ax[0, 0].set_title(f"constraint error functions e{note}: {tag}", fontsize=9)
        ax[0, 0].legend(fontsize=8)
        files["plot_errors"] = _save(fig, out / "errors.png")
    fig, ax = _figure(2, 1, (8, 6))
    for j, c in enumerate(res.coordinates):
        ax[0, 0].plot(t[:cut], res.q[:cut, j], label=c)
        ax[1, 0].plot(t[:cut], res.tau[:cut, j], label=f"tau_{c}")
    if cut < len(t):
        ax[0, 0].axvline(t[cut - 1], color="k", ls=":", lw=0.8)
        ax[1, 0].set_yscale("symlog", linthresh=10.0)
    ax[0, 0].set_ylabel("q")
    ax[0, 0].legend(fontsize=8, ncol=4)
    ax[1, 0].set_ylabel("tau")
    ax[1, 0].set_xlabel("t [s]")
    ax[1, 0].legend(fontsize=8, ncol=4)
    ax[0, 0].set_title(f"coordinates and control: {tag}{cut_note}", fontsize=9)
    files["plot_states"] = _save(fig, out / "states.png")
    return files
