"""What `ukgen simulate` reports (issue 13): per-band distances, errors from rest values, wall time.

One CLI run of a 3-robot spec written here (two bands on different robot pairs, one of them
not a plain distance, an arrival, a time-varying servo and a velocity row). Every figure is
checked against the run's own trajectory.csv with formulas written out in this file from the
spec text below (NumPy on the CSV columns), never with ukgen's code.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

SPEC = """\
version: 1
name: tri_report
description: three robots, two bands on different pairs (one a distance, one weighted), arrival, servo, velocity row
parameters: {m: 2, c_d: 0.5}
formation:
  robots:
    - {name: r1, mass: m, damping: c_d, position: [0, 0], velocity: [0, 0]}
    - {name: r2, mass: m, damping: c_d, position: [3, 0], velocity: [0, 0]}
    - {name: r3, mass: m, damping: c_d, position: [1.5, 1], velocity: [0, 0]}
constraints:
  - name: band12
    band: {d: (x1 - x2)**2 + (y1 - y2)**2, lower: 1, upper: 4, gain: 1, target: log((16 - 3.2**2)*(3.2**2 - 1))}
  - name: band13
    band: {d: (x1 - x3)**2 + 2*(y1 - y3)**2, lower: 1, upper: 3}
  - name: arrive3
    arrival: {robot: r3, target: [1.5, 3], radius: 0.5, gain: 1}
  - name: lift2
    servo: {h: y2 - 0.1 - 0.2*t, gain: 2}
  - name: hold_x2
    velocity: {A: {x2: 1}, c: -0.5*(x2 - 3.2)}
controller: {kappa: 5, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 1}
simulation: {t_final: 1, dt: 0.01}
"""
TARGET12 = np.log((16 - 3.2 ** 2) * (3.2 ** 2 - 1))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """(summary.json, trajectory columns, printed output, seconds the command took seen from outside)."""
    import contextlib
    import io

    from ukgen.cli.main import build_parser, main

    build_parser()  # imports the commands' modules: wall_time_total_s counts from the command's start, after imports
    tmp = tmp_path_factory.mktemp("report")
    spec = tmp / "tri.yaml"
    spec.write_text(SPEC, encoding="utf-8")
    out = tmp / "out"
    buf = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        rc = main(["simulate", str(spec), "--out", str(out)])
    outside = time.perf_counter() - t0
    assert rc == 0, buf.getvalue()
    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    T = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    return s, T, buf.getvalue(), outside, out


def _d(T, a: str, b: str, wy: float = 1.0) -> np.ndarray:
    return (T[f"x{a}"] - T[f"x{b}"]) ** 2 + wy * (T[f"y{a}"] - T[f"y{b}"]) ** 2


def test_the_run_is_clean(run):
    s, T, *_ = run
    assert s["completed"] and s["events"] == [] and len(T) == 101


def test_per_band_range_matches_the_trajectory(run):
    s, T, *_ = run
    b12, b13 = s["bands"]["band12"], s["bands"]["band13"]
    # band12's d is exactly |p1 - p2|^2: it is reported as that pair's distance
    assert b12["robots"] == ["r1", "r2"] and b12["pair"] == "r1_r2"
    assert b12["limited_distance"] == "sqrt(d) = |p_r1 - p_r2|"
    # band13 is weighted: not a distance, reported as sqrt(d) with its d
    assert b13["robots"] == ["r1", "r3"] and b13["pair"] is None and b13["limited_distance"] == "sqrt(d)"
    assert b13["d"].replace(" ", "") == "(x1-x3)**2+2*(y1-y3)**2"
    for b, d, lo, hi in ((b12, _d(T, "1", "2"), 1, 4), (b13, _d(T, "1", "3", 2.0), 1, 3)):
        r = np.sqrt(d)
        assert b["sqrt_d_min"] == pytest.approx(r.min(), rel=1e-9)
        assert b["sqrt_d_max"] == pytest.approx(r.max(), rel=1e-9)
        assert b["d_min"] == pytest.approx(d.min(), rel=1e-9) and b["d_max"] == pytest.approx(d.max(), rel=1e-9)
        assert b["d_min_t"] == pytest.approx(T["t"][np.argmin(d)]) and b["d_max_t"] == pytest.approx(T["t"][np.argmax(d)])
        assert b["sqrt_d_initial"] == pytest.approx(r[0], rel=1e-9) and b["sqrt_d_final"] == pytest.approx(r[-1], rel=1e-9)
        assert (b["lower"], b["upper"]) == (lo, hi)
        assert np.all((r > lo) & (r < hi)) and b["inside_all_the_time"] is True
    # the two bands' ranges are different figures (the old summary mixed them into one min/max)
    assert b12["sqrt_d_min"] > 2.9 and b13["sqrt_d_max"] < 2.5


def test_all_pairs_distance_is_labelled_with_its_pair(run):
    s, T, *_ = run
    dp = s["distance_all_pairs"]
    D = {p: np.sqrt(_d(T, p[1], p[4])) for p in ("r1_r2", "r1_r3", "r2_r3")}
    assert dp["pairs"] == 3 and "every robot pair" in dp["note"]
    lo = min(D, key=lambda p: D[p].min())
    hi = max(D, key=lambda p: D[p].max())
    assert dp["min_pair"] == lo and dp["min"] == pytest.approx(D[lo].min(), rel=1e-9)
    assert dp["max_pair"] == hi and dp["max"] == pytest.approx(D[hi].max(), rel=1e-9)
    assert dp["min_t"] == pytest.approx(T["t"][np.argmin(D[lo])])
    # the CSV's distance columns are the same numbers
    for p, v in D.items():
        assert np.allclose(T[f"dist_{p}"], v, rtol=1e-9)
        assert s["distance_range"][p] == pytest.approx([v.min(), v.max()], rel=1e-9)


def test_final_errors_are_distances_to_the_rest_values(run):
    s, T, *_ = run
    end, start = T[-1], T[0]
    t = end["t"]

    def barrier(d, lo, hi):
        return np.log((hi ** 2 - d) * (d - lo ** 2))

    d12 = (end["x1"] - end["x2"]) ** 2 + (end["y1"] - end["y2"]) ** 2
    d13 = (end["x1"] - end["x3"]) ** 2 + 2 * (end["y1"] - end["y3"]) ** 2
    d13_0 = (start["x1"] - start["x3"]) ** 2 + 2 * (start["y1"] - start["y3"]) ** 2
    expected = {
        "band12": barrier(d12, 1, 4) - TARGET12,  # gain 1: distance to the target
        "band13": barrier(d13, 1, 3) - barrier(d13_0, 1, 3),  # gain 0: the row only holds e at e(q0)
        "arrive3": (end["x3"] - 1.5) ** 2 + (end["y3"] - 3) ** 2 - 0.25,
        "lift2": end["y2"] - 0.1 - 0.2 * t,
        "hold_x2": end["x2_dot"] + 0.5 * (end["x2"] - 3.2),  # beta = A q' - c
    }
    errs = s["constraint_errors"]
    assert set(errs) == set(expected) == set(s["constraint_error_final"])
    for name, v in expected.items():
        assert errs[name]["final"] == pytest.approx(v, rel=1e-7, abs=1e-9), name
        assert s["constraint_error_final"][name] == errs[name]["final"]
    assert errs["band12"]["rest_value"] == pytest.approx(TARGET12, rel=1e-12)
    assert errs["band13"]["rest_value"] == pytest.approx(barrier(d13_0, 1, 3), rel=1e-9)
    assert errs["band13"]["initial"] == 0.0 and "gain 0" in errs["band13"]["quantity"]
    # the barrier value itself is still there, named as such
    assert s["bands"]["band12"]["barrier_e_final"] == pytest.approx(barrier(d12, 1, 4), rel=1e-7)
    # the velocity row's error from the state is the controller's beta at the last sample
    assert errs["hold_x2"]["final"] == pytest.approx(s["beta_final"]["hold_x2"], rel=1e-7, abs=1e-9)
    # arrival_error_final is the distance to the circle
    dist = np.hypot(end["x3"] - 1.5, end["y3"] - 3)
    assert s["arrival_error_final"]["arrive3"] == pytest.approx(dist - 0.5, rel=1e-7)


def test_tau_figures(run):
    s, T, *_ = run
    tau = np.stack([T[f"tau_{c}"] for c in ("x1", "y1", "x2", "y2", "x3", "y3")], axis=1)
    assert s["tau_abs_max"] == pytest.approx(np.abs(tau).max(), rel=1e-9)
    assert s["tau_norm_max"] == pytest.approx(np.linalg.norm(tau, axis=1).max(), rel=1e-9)


def test_wall_time_covers_the_whole_command(run):
    s, _, _, outside, _ = run
    total, loop = s["wall_time_total_s"], s["wall_time_integration_s"]
    assert "code generation" in s["wall_time_total_covers"]
    # everything but the final print and the JSON write is inside; the command generates code and
    # runs twice, so it is far longer than the integration loops
    assert total <= outside + 1e-3
    assert outside - total < 0.25 + 0.05 * outside
    assert total > loop + s["without_constraints"]["wall_time_integration_s"]
    assert "runtime_s" not in s


def test_printed_summary(run):
    s, _, printed, *_ = run
    assert f"wall time {s['wall_time_total_s']:.1f} s whole command" in printed
    assert "band band12: sqrt(d) = |p_r1 - p_r2| from 3 to" in printed
    assert "band band13: sqrt(d), d = (x1 - x3)**2 + 2*(y1 - y3)**2 from" in printed
    assert "distance over all 3 robot pair(s), banded or not" in printed
    assert "inter-robot distance: min" not in printed
    assert "arrival arrive3: final error" in printed and "|p - target| - radius =" in printed


def test_summary_files_are_consistent(run):
    s, *_, out = run
    assert Path(out / "errors.png").stat().st_size > 0
    assert set(s["without_constraints"]["bands"]) == {"band12", "band13"}
