"""The plots of a sweep (matplotlib's object API on the Agg canvas): ``envelope.png`` (||beta||(t) on a log
axis: median, 5-95 % band, max), ``beta_max_hist.png`` (the post-transient maximum) and ``scatter.png``
(that maximum against each random variable)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ukgen.analysis.sweep.run import SweepResult

_FLOOR = 1e-16


def _figure(rows: int = 1, cols: int = 1, size=(8.0, 4.5)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False)


def plot_all(res: SweepResult, table: np.ndarray, out: Path) -> dict[str, Path]:
    files = {}
    s = res.summary
    tol = s["beta_tol"]
    fig, ax = _figure()
    a = ax[0, 0]
    t = table[:, 0]
    a.fill_between(t, np.maximum(table[:, 2], _FLOOR), np.maximum(table[:, 3], _FLOOR), color="tab:blue",
                   alpha=0.3, label="5 % - 95 %")
    a.semilogy(t, np.maximum(table[:, 1], _FLOOR), color="tab:blue", label="median")
    a.semilogy(t, np.maximum(table[:, 4], _FLOOR), color="k", lw=0.8, label="max")
    a.axhline(tol, color="tab:red", ls="--", lw=0.8, label=f"beta tol {tol:g}")
    a.axvline(s["transient_end"], color="gray", ls=":", label="end of transient")
    a.set_xlabel("t [s]")
    a.set_ylabel("||beta||")
    a.set_title(f"{res.spec.name}: {s['samples_done']} plants, {s['within_tol']} within tol after the transient")
    a.legend(loc="upper right", fontsize=8)
    files["envelope_png"] = out / "envelope.png"
    fig.savefig(files["envelope_png"], dpi=110)

    bmax = res.columns["beta_norm_max_after_transient"]
    ok = np.isfinite(bmax) & (bmax > 0)
    fig, ax = _figure()
    a = ax[0, 0]
    if ok.any():
        lo, hi = np.log10(bmax[ok].min()), np.log10(bmax[ok].max())
        bins = np.logspace(lo - 0.05, hi + 0.05, 40)
        a.hist(bmax[ok], bins=bins, color="tab:blue")
        a.set_xscale("log")
    a.axvline(tol, color="tab:red", ls="--", lw=0.8, label=f"beta tol {tol:g}")
    a.set_xlabel("max ||beta|| after the transient")
    a.set_ylabel("plants")
    a.set_title(f"{int(np.count_nonzero(~ok))} plant(s) undefined or blown up (not shown)")
    a.legend(fontsize=8)
    files["hist_png"] = out / "beta_max_hist.png"
    fig.savefig(files["hist_png"], dpi=110)

    names = res.random_names
    if names:
        cols = min(3, len(names))
        rows = -(-len(names) // cols)
        fig, ax = _figure(rows, cols, size=(4.0 * cols, 3.2 * rows))
        y = np.where(ok, bmax, np.nan)
        for i, nm in enumerate(names):
            a = ax[i // cols, i % cols]
            x = res.columns["values"][:, i]
            a.scatter(x[ok], y[ok], s=4, c=np.where(res.passed[ok], "tab:blue", "tab:red"))
            a.set_yscale("log")
            a.axhline(tol, color="tab:red", ls="--", lw=0.8)
            a.set_xlabel(nm)
            a.set_ylabel("max ||beta|| after transient")
        for i in range(len(names), rows * cols):
            ax[i // cols, i % cols].set_visible(False)
        files["scatter_png"] = out / "scatter.png"
        fig.savefig(files["scatter_png"], dpi=110)
    return files
