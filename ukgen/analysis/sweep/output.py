"""The files of a sweep: ``samples.csv``, ``envelope.csv``, ``summary.json``, the plots, and the worst
plants re-simulated in full (``worst/RANK_iINDEX/``: ``ukgen simulate``'s trajectory CSV, summary and PNGs)."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ukgen.analysis.sweep.run import SweepResult, sample_header
from ukgen.sim.batch_plant import STOP_KINDS


def _num(x: Any) -> str:
    x = float(x)
    return repr(x) if np.isfinite(x) else ("nan" if math.isnan(x) else ("inf" if x > 0 else "-inf"))


def sample_rows(res: SweepResult) -> tuple[list[str], list[list[str]]]:
    """samples.csv's header and rows (floats as Python repr: bit-exact and deterministic)."""
    spec = res.spec
    c = res.columns
    pert = spec.random_initial
    head = sample_header(spec, res.random_names)
    rows = []
    for j in range(len(c["index"])):
        r = [str(int(c["index"][j])), *map(_num, c["values"][j])]
        if pert is not None and pert.q_std is not None:
            r += list(map(_num, c["dq0"][j]))
        if pert is not None and pert.qd_std is not None:
            r += list(map(_num, c["dqd0"][j]))
        r += ["true" if c["completed"][j] else "false", _num(c["t_end"][j]), STOP_KINDS[int(c["stop"][j])],
              _num(c["beta_norm_final"][j]), _num(c["beta_norm_max_after_transient"][j]), _num(c["tau_max"][j]),
              str(int(c["status_bits"][j])), res.events[j], "true" if res.passed[j] else "false"]
        r += list(map(_num, c["arrival_error"][j])) + list(map(_num, c["band_margin"][j]))
        rows.append(r)
    return head, rows


def envelope_table(res: SweepResult) -> tuple[list[str], np.ndarray]:
    """envelope.csv: per grid time the median, 5 %, 95 % and max of ||beta|| over the plants defined there."""
    E = res.envelope
    G = len(res.t_grid)
    out = np.full((G, 6), np.nan)
    out[:, 0] = res.t_grid
    for g in range(G):
        col = E[:, g] if E.size else np.zeros(0)
        col = col[np.isfinite(col)]
        out[g, 5] = col.size
        if col.size:
            out[g, 1:4] = np.quantile(col, [0.5, 0.05, 0.95])
            out[g, 4] = col.max()
    return ["t", "median", "p05", "p95", "max", "plants"], out


def write_outputs(res: SweepResult, out: Path, plots: bool = True) -> dict[str, Path]:
    """Write the campaign's files into ``out`` (an existing folder); returns them by key."""
    files: dict[str, Path] = {}
    head, rows = sample_rows(res)
    files["samples"] = out / "samples.csv"
    with files["samples"].open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(head)
        w.writerows(rows)
    eh, table = envelope_table(res)
    files["envelope"] = out / "envelope.csv"
    with files["envelope"].open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(eh)
        for r in table:
            w.writerow([_num(x) for x in r[:5]] + [str(int(r[5]))])
    files["summary"] = out / "summary.json"
    files["summary"].write_text(json.dumps(res.summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    if plots and len(res.columns["index"]):
        from ukgen.analysis.sweep.plots import plot_all

        files.update(plot_all(res, table, out))
    return files


def resimulate_worst(res: SweepResult, k: int, out: Path, controller: str = "numpy", plots: bool = True) -> list[Path]:
    """Re-simulate the ``k`` worst plants in full with ``ukgen simulate``'s machinery (their sampled random
    values and initial state), each into ``out/worst/RANK_iINDEX/``."""
    from ukgen.analysis.sweep.chunk import context_for
    from ukgen.analysis.sweep.resim import SampledPlant
    from ukgen.sim.report import write_outputs as write_sim
    from ukgen.sim.simulation import generated_controller, simulate

    ctx = context_for(res.spec.text, res.spec.file)  # the derivation (and controller) the sweep used here
    # one controller for all K runs (it is stateless: alpha_hat is part of the simulated state)
    ctrl = ctx.ctrl if controller == "numpy" and ctx.ctrl is not None else generated_controller(res.spec, controller)
    folders = []
    c = res.columns
    for rank, j in enumerate(res.worst(k), start=1):
        plant = SampledPlant(res.spec, int(c["index"][j]), dict(zip(res.random_names, map(float, c["values"][j]))),
                             c["dq0"][j], c["dqd0"][j], derivation=ctx.d)
        sim = simulate(res.spec, controller=controller, t_final=res.t_final, dt=res.dt, progress=False,
                       derivation=ctx.d, plant=plant, ctrl=ctrl)
        folder = out / "worst" / f"{rank:02d}_i{int(c['index'][j])}"
        folder.mkdir(parents=True, exist_ok=True)
        write_sim(sim, folder, plots=plots)
        folders.append(folder)
    return folders
