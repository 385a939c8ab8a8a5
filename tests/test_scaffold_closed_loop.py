"""Scaffolded formations in closed loop (issue 19 item 5, issue 17): ``ukgen scaffold formation`` writes
specs whose simulation converges and stays in its bands. Properties, not recorded numbers: every run
completes without events, the controller status stays 0 (or SATURATED only, for wheel torques), every
band's distance stays at its initial value to 1e-3 (the scaffold's nominal motion is a translation)
and inside (lower, upper), and every robot's controlled point approaches its target like
``exp(-g_pin t)``. Targets, gains and limits are read from the written spec, positions from the
trajectory; nothing is compared with an earlier ukgen run. Larger formations (N = 16, 64): see
bench/simulate_scale_bench.py."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from ukgen.sim.simulation import simulate
from ukgen.spec.loader import parse_spec
from ukgen.spec.scaffold import scaffold_formation

SATURATED = 64


def _run(tmp_path, n_robots, topology, dim, model, controller, t_final, dt):
    text = scaffold_formation(n_robots, topology, dim, model=model)
    path = tmp_path / "f.yaml"
    path.write_text(text, encoding="utf-8")
    spec = parse_spec(text, str(path))
    return spec, simulate(path, controller=controller, t_final=t_final, dt=dt)


def _targets(spec) -> np.ndarray:
    p, dim = spec.parameters, spec.dim
    return np.array([[p[f"{ax}t{i + 1}" if ax != "z" else "zt"] for ax in "xyz"[:dim]]
                     for i in range(len(spec.robots))])


def _points(spec, res) -> np.ndarray:
    """(samples, robots, dim) controlled points: a point mass's position, a unicycle's reference point
    p = (x + L cos th, y + L sin th), from the trajectory columns."""
    names = res.coordinates
    out = []
    for i, rb in enumerate(spec.robots, start=1):
        x, y = res.q[:, names.index(f"x{i}")], res.q[:, names.index(f"y{i}")]
        if f"th{i}" in names:
            th = res.q[:, names.index(f"th{i}")]
            L = _number(spec, "lookahead")
            x, y = x + L * np.cos(th), y + L * np.sin(th)
        cols = [x, y] + ([res.q[:, names.index(f"z{i}")]] if spec.dim == 3 else [])
        out.append(np.stack(cols, axis=1))
    return np.stack(out, axis=1)


def _check_formation(spec, res, allowed_status: int = 0) -> None:
    s = res.summary
    assert res.completed and s["events"] == [], s["events"]
    assert np.all((res.status & ~allowed_status) == 0)
    P = _points(spec, res)
    lo, hi = spec.parameters["d_min"], spec.parameters["d_max"]
    for c in spec.constraints:
        if c.kind != "band":
            continue
        i, j = (int(x) - 1 for x in c.name.split("_")[1:])
        r = np.linalg.norm(P[:, i] - P[:, j], axis=1)
        assert lo < r.min() and r.max() < hi, c.name
        assert np.max(np.abs(r - r[0])) < 1e-3, (c.name, np.max(np.abs(r - r[0])))  # the formation is held
    T = _targets(spec)
    dist = np.linalg.norm(P - T[None], axis=2)  # (samples, robots)
    g = spec.parameters["g_pin"]
    t = res.t
    # the anchors' offset decays like exp(-g t) and the others follow: every robot within a factor 2 of
    # that envelope after the first second, and far closer at the end than at the start
    env = dist[0][None, :] * np.exp(-g * t)[:, None]
    late = t >= 1.0
    assert np.all(dist[late] <= 2.0 * env[late] + 1e-3), float(np.max(dist[late] / (env[late] + 1e-3)))
    assert np.all(dist[-1] <= 0.1 * dist[0])
    assert s["beta_norm_final"] <= 1e-2 * s["beta_norm_initial"]


POINT = [(4, "chain", 2), (5, "ring", 2), (6, "ring", 2), (7, "grid", 2), (3, "chain", 3)]


@pytest.mark.parametrize("n_robots,topology,dim", POINT, ids=[f"{t}-{n}-{d}d" for n, t, d in POINT])
def test_point_scaffold_converges_in_its_bands(n_robots, topology, dim, tmp_path):
    spec, res = _run(tmp_path, n_robots, topology, dim, "point", "numpy", 10.0, 0.002)
    _check_formation(spec, res)


@pytest.mark.parametrize("n_robots,topology", [(3, "chain")])
def test_unicycle_scaffold_builds_and_converges(n_robots, topology, tmp_path):
    """--model unicycle: wheel torques within their limit, SATURATED only in the first second, the
    no-slip residual below 1e-8, reference points converging in their bands."""
    spec, res = _run(tmp_path, n_robots, topology, 2, "unicycle", "c", 8.0, 0.002)
    assert spec.text.count("model: unicycle") == n_robots and len(spec.plant_constraints) == n_robots
    _check_formation(spec, res, allowed_status=SATURATED)
    s = res.summary
    assert s["plant_constraint_residual_max"] < 1e-8
    limit = _number(spec, "torque_limit")
    assert all(v <= limit for v in s["u_abs_max"].values())
    assert s["saturated_last_t"] is None or s["saturated_last_t"] < 1.0
    # every robot turned toward its target: heading within 0.2 rad of the offset's direction at the end
    names = res.coordinates
    want = math.atan2(*(_targets(spec)[0] - _points(spec, res)[0, 0])[::-1])
    for i in range(1, n_robots + 1):
        assert abs(math.remainder(res.q[-1, names.index(f"th{i}")] - want, 2 * math.pi)) < 0.2


def _number(spec, key: str) -> float:
    """A robot property as the scaffold wrote it (the same for every robot)."""
    values = set(re.findall(rf"\b{key}: ([0-9.]+)", spec.text))
    assert len(values) == 1, values
    return float(values.pop())
