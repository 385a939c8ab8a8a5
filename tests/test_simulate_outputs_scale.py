"""ukgen simulate's outputs at formation scale (issue 19 item 6): trajectory.csv written in chunks is the
same text as one line per sample formatted value by value, and the plots of a 64-robot formation
have small legends and make matplotlib warn about nothing (a 128-entry legend collapsed the axes).
The result is made up here (no simulation): 64 robots in 2-D, 63 bands, 128 rows."""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from ukgen.sim import report
from ukgen.sim.quantities import Residual
from ukgen.sim.result import Band, SimulationResult


def _result(robots: int = 64, samples: int = 501, seed: int = 0) -> SimulationResult:
    rng = np.random.default_rng(seed)
    dim, n = 2, 2 * robots
    t = np.linspace(0.0, 5.0, samples)
    base = np.array([[2.0 * i, 0.3 * (i % 2)] for i in range(robots)]).ravel()
    q = base[None, :] + np.outer(1 - np.exp(-0.5 * t), np.tile([6.0, 4.0], robots)) + 1e-3 * rng.normal(size=(samples, n))
    names = [f"band_{i + 1}_{i + 2}" for i in range(robots - 1)] + [f"pin_x_r{i + 1}" for i in range(robots + 1)]
    k = len(names)
    bands = [Band(f"band_{i + 1}_{i + 2}", 1.0, 4.0, (lambda i: lambda tt, *Q: (Q[2 * i] - Q[2 * i + 2]) ** 2 +
                                                       (Q[2 * i + 1] - Q[2 * i + 3]) ** 2)(i), True,
                  "d", [f"r{i + 1}", f"r{i + 2}"], True) for i in range(robots - 1)]
    beta = np.exp(-t)[:, None] * rng.normal(size=(1, k))
    res = SimulationResult(
        name="big", spec_file="big.yaml", controller="c", integrator="rk4", dt=t[1] - t[0], t_final=5.0,
        coordinates=[f"{a}{i + 1}" for i in range(robots) for a in "xy"], constraints=names, dropped=[], t=t, q=q,
        qd=np.gradient(q, t, axis=0), tau=rng.normal(size=(samples, n)), beta=beta, alpha_hat=np.ones((samples, 1)),
        status=np.where(rng.random(samples) < 0.01, 256, 0), cond_AAT=np.where(np.arange(samples) % 3, np.nan, 10.0),
        completed=True, stop_reason=None, events=[], runtime_s=1.0, robots=[f"r{i + 1}" for i in range(robots)],
        dim=dim, bands=bands)
    res.band_d = {b.name: np.asarray(b.d(t, *q.T), dtype=float) for b in bands}
    res.pair_names = [f"r{i + 1}_r{i + 2}" for i in range(robots - 1)]
    res.distances = np.sqrt(np.array([res.band_d[b.name] for b in bands]).T)
    res.residuals = {nm: Residual(nm, "band" if nm.startswith("band") else "servo", True, "e", 0.0, 1.0,
                                  beta[:, j] * 0.1, beta[:, j]) for j, nm in enumerate(names)}
    res.summary = report.summarize(res)
    return res


def _by_value(res: SimulationResult) -> str:
    """trajectory.csv formatted value by value (the writer's documented format)."""
    cols, parts = report.csv_columns(res)
    data = np.hstack([np.asarray(p, dtype=float) for p in parts])
    st = cols.index("status")
    lines = [",".join(cols)]
    for row in data:
        lines.append(",".join(str(int(v)) if j == st else f"{v:.12g}" for j, v in enumerate(row)))
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("chunk", [1, 7, 10_000])
def test_csv_in_chunks_is_the_same_text(tmp_path, chunk):
    res = _result(robots=9, samples=40)
    res.q[3, 2] = np.nan
    res.tau[5, 0] = np.inf
    res.q[4, 1] = -0.0
    report.write_csv(res, tmp_path / "t.csv", chunk_rows=chunk)
    text = (tmp_path / "t.csv").read_text(encoding="utf-8")
    assert text == _by_value(res)
    header = text.splitlines()[0].split(",")
    assert header[:3] == ["t", "x1", "y1"] and "status" in header and "dist_r1_r2" in header


def test_plots_of_64_robots_are_readable(tmp_path, monkeypatch):
    """Every figure's legends together have at most 12 entries, no matplotlib warning, every PNG written."""
    res = _result()
    legends: dict[str, int] = {}
    save = report._save

    def counting(fig, path):
        legends[path.name] = sum(len(a.get_legend().get_texts()) for a in fig.axes if a.get_legend() is not None)
        return save(fig, path)

    monkeypatch.setattr(report, "_save", counting)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a collapsed-axes UserWarning fails the test
        files = report.write_outputs(res, tmp_path, compare=res, plots=True)
    for key in ("plot_beta", "plot_distance", "plot_paths", "plot_errors", "plot_states"):
        assert files[key].stat().st_size > 10_000, key
    assert legends and max(legends.values()) <= 12, legends
    s = json.loads((tmp_path / "summary.json").read_text())
    assert set(s["wall_time_phases_s"]) >= {"csv", "plots", "run_without_constraints"}
