"""``ukgen check`` (issue 15): feasibility, conflicts, rank, JSON and exit codes.

Expected values come from hand geometry (stated at each test), never from the checker's own output;
the minimality of every conflict set is checked with the tool itself on the spec without each member.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ukgen
from ukgen.analysis.check.run import check_system
from ukgen.sim.simulation import drop_constraints
from ukgen.system import System

ROOT = Path(__file__).resolve().parent.parent
SPECS = ROOT / "specs"
CHECK = SPECS / "check"
PAPER = SPECS / "zhu_yang_2022.yaml"

#: hand-derived conflict sets of the test specs (see each spec's comment)
INFEASIBLE = {
    "infeasible_arrivals_beyond_band": {"spacing", "arrive_r1", "arrive_r2"},
    "infeasible_arm_out_of_reach": {"ee_x", "ee_y"},
    "infeasible_servo_clash": {"hold_a", "hold_b"},
    "infeasible_velocity_vs_servo": {"hold", "push"},
    "infeasible_beyond_edge_1e4": {"spacing", "arrive_r1", "arrive_r2"},
}
FEASIBLE = ["feasible_edge_arm", "feasible_edge_arrivals", "feasible_edge_arrivals_1e4", "feasible_parallel_servos"]

_cache: dict[tuple, object] = {}


def report(path: Path, **kw):
    key = (str(path), tuple(sorted(kw.items())))
    if key not in _cache:
        _cache[key] = check_system(ukgen.load(path), **kw)
    return _cache[key]


def without(path: Path, name: str) -> System:
    text = path.read_text()
    reduced = drop_constraints(text, [name], str(path))
    assert reduced is not None
    return System.from_text(reduced, f"{path} without {name}")


def test_paper_is_infeasible_with_the_three_rows():
    rep = report(PAPER)
    assert rep.feasible is False and rep.summary == "infeasible"
    assert set(rep.conflicts) == {"spacing", "arrive_r1", "arrive_r2"}
    # hand: d(q0) = |(1, 5) - (2, 2)|^2 = 10, held by the gain-0 band; on the two circles (targets
    # (4, 2), (4, 3), radius 0.5) |p1 - p2| <= 1 + 0.5 + 0.5 = 2, so d <= 4 (and d >= 0)
    assert "spacing holds d = 10 (gain 0" in rep.reason
    assert "arrive_r1 and arrive_r2 allow only d in [0, 4]" in rep.reason
    assert rep.solution is None and rep.least_residual["residual"] > 1e-3
    assert any(f.level == "error" for f in rep.findings)


@pytest.mark.parametrize("stem", sorted(INFEASIBLE))
def test_infeasible_specs_give_their_minimal_conflict(stem):
    path = CHECK / f"{stem}.yaml"
    rep = report(path)
    assert not rep.feasible
    assert set(rep.conflicts) == INFEASIBLE[stem]
    assert rep.reason


@pytest.mark.parametrize("path", [PAPER] + [CHECK / f"{s}.yaml" for s in sorted(INFEASIBLE)], ids=lambda p: p.stem)
def test_conflicts_are_minimal_by_the_tool_itself(path):
    rep = report(path)
    assert rep.conflicts
    for name in rep.conflicts:
        sub = check_system(without(path, name), fast=True)
        assert sub.feasible, f"dropping {name} should leave a feasible set: {sub.summary_line()}"


@pytest.mark.parametrize("path", [p for p in sorted(SPECS.glob("*.yaml")) if p != PAPER], ids=lambda p: p.stem)
def test_every_other_top_level_spec_is_feasible(path):
    rep = report(path)
    assert rep.feasible, rep.summary_line()
    assert rep.solution is not None and rep.solution["residual"] < 1e-6


@pytest.mark.parametrize("stem", FEASIBLE)
def test_feasible_near_the_edge(stem):
    rep = report(CHECK / f"{stem}.yaml")
    assert rep.feasible, rep.summary_line()
    assert not rep.conflicts and rep.reason is None


def test_edge_reason_is_read_off_with_enough_digits():
    # hand: D* = 3.9001 is held, d = 15.21080001; the circles allow |p1 - p2| <= 2.9 + 1 = 3.9, d <= 15.21
    rep = report(CHECK / "infeasible_beyond_edge_1e4.yaml")
    assert "spacing holds d = 15.211 " in rep.reason and "allow only d in [3.61, 15.21]" in rep.reason
    assert rep.least_residual["residual"] < 1e-3  # 1e-4 beyond the edge: a small but decided residual


def test_well_posed_solution_satisfies_the_rows_by_hand():
    # independent of CasADi: |p1 - (5, 5)| = 0.5, |p2 - (5, 2)| = 0.5, |p1 - p2| = D* = 3.5
    rep = report(SPECS / "formation_well_posed.yaml")
    x1, y1, x2, y2 = rep.solution["q"]
    assert math.hypot(x1 - 5, y1 - 5) == pytest.approx(0.5, abs=1e-7)
    assert math.hypot(x2 - 5, y2 - 2) == pytest.approx(0.5, abs=1e-7)
    assert math.hypot(x1 - x2, y1 - y2) == pytest.approx(3.5, abs=1e-7)
    # sigma_min of the row-normalised A from the hand gradients at that point
    d = (x1 - x2) ** 2 + (y1 - y2) ** 2
    dF = (16 + 1 - 2 * d) / ((16 - d) * (d - 1))
    A = np.array([[dF * 2 * (x1 - x2), dF * 2 * (y1 - y2), -dF * 2 * (x1 - x2), -dF * 2 * (y1 - y2)],
                  [2 * (x1 - 5), 2 * (y1 - 5), 0, 0], [0, 0, 2 * (x2 - 5), 2 * (y2 - 2)]])
    A /= np.linalg.norm(A, axis=1)[:, None]
    assert rep.sigma_min == pytest.approx(np.linalg.svd(A, compute_uv=False)[-1], rel=1e-6)


def test_arm_is_infeasible_exactly_where_the_reference_leaves_the_reach():
    # hand: the reference (1.1 + 0.6 cos t, 0.7 + 0.6 sin t) is out of reach where its distance from
    # the shoulder exceeds l1 + l2 = 1.8 (it never comes nearer than |l1 - l2| = 0.2)
    rep = report(CHECK / "infeasible_arm_out_of_reach.yaml")
    times = np.array(rep.times)
    assert len(times) == 21 and times[-1] == pytest.approx(6.283)
    far = np.hypot(1.1 + 0.6 * np.cos(times), 0.7 + 0.6 * np.sin(times)) > 1.8
    assert rep.infeasible_times == [float(t) for t in times[far]]
    assert 0 < far.sum() < len(times)


def test_velocity_row_findings():
    # coupled_carts: settle is s' = -g s; at s = 0 the rest velocity q' = 0 satisfies it
    rep = report(SPECS / "coupled_carts.yaml")
    assert any(f.constraint == "settle" and "q' = 0 satisfies" in f.message for f in rep.findings)
    bad = report(CHECK / "infeasible_velocity_vs_servo.yaml")
    assert "rank A = 1 < rank [A | c] = 2" in bad.reason  # x' = 0 (hold at rest) and x' = 0.5


def test_band_centre_is_reported_as_vanishing_locus():
    rep = report(PAPER)
    rows = {v["constraint"]: v for v in rep.vanishing_rows}
    assert rows["spacing"]["locus"] == "d = 8.5"  # (lower^2 + upper^2) / 2 = (1 + 16) / 2
    at = rows["spacing"]["at"]
    assert (at["x1"] - at["x2"]) ** 2 + (at["y1"] - at["y2"]) ** 2 == pytest.approx(8.5, abs=1e-5)


def test_parallel_rows_are_a_warning():
    rep = report(CHECK / "feasible_parallel_servos.yaml")
    assert rep.summary.startswith("warnings: ") and rep.sigma_min < 1e-6
    assert rep.initial["cond_AAT"] == math.inf


def test_seeded_same_report_twice():
    a = check_system(ukgen.load(PAPER), seed=3).as_dict()
    b = check_system(ukgen.load(PAPER), seed=3).as_dict()
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ukgen", "check", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


def test_cli_json_and_exit_codes(tmp_path):
    r = _cli(str(PAPER), str(SPECS / "formation_well_posed.yaml"), "--format", "json")
    assert r.returncode == 1, r.stderr
    lines = [json.loads(x) for x in r.stdout.splitlines()]
    assert [x["feasible"] for x in lines] == [False, True]
    keys = {"spec", "name", "feasible", "initial", "rest_values", "solution", "conflicts", "reason",
            "vanishing_rows", "sigma_min", "findings"}
    assert all(keys <= set(x) for x in lines)
    assert lines[1]["solution"]["residual"] < 1e-6 and lines[0]["solution"] is None
    assert {f["level"] for x in lines for f in x["findings"]} <= {"error", "warning", "info"}
    ok = _cli(str(SPECS / "formation_well_posed.yaml"))
    assert ok.returncode == 0 and "summary: formation_well_posed: ok" in ok.stdout
    warn = CHECK / "feasible_parallel_servos.yaml"
    assert _cli(str(warn)).returncode == 0
    assert _cli(str(warn), "--strict").returncode == 1
    bad = tmp_path / "bad.yaml"
    bad.write_text(PAPER.read_text().replace("upper: R_max", "upper: Rr"))
    r = _cli(str(bad), str(SPECS / "formation_well_posed.yaml"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "bad.yaml:" in r.stderr and "unknown symbol 'Rr'" in r.stderr
    assert "formation_well_posed: ok" in r.stdout  # the other spec is still checked


# -- the force-growth event of the simulator (ukgen/sim/events.py) ----------------------------------
def test_force_growth_synthetic():
    from ukgen.sim.events import GROWTH, SUSTAIN, force_growth_events

    t = np.arange(1000) * 1e-2
    beta = np.c_[np.exp(-10 * t)]  # settles to 5 % of beta(0) at t = ln(20) / 10 = 0.3
    A = np.array([[1.0, 0.0], [0.0, 1.0]])
    cond = np.ones(len(t))
    valid = np.ones(len(t), dtype=bool)
    flat = np.c_[np.full(len(t), 3.0), np.full(len(t), 4.0)]  # ||tau|| = 5 all the time
    assert force_growth_events(t, flat, beta, valid, cond, lambda i: A, ["a", "b"], 10.0) == []
    grow = flat.copy()
    grow[700:, 0] = 3.0 * 1000  # ||tau|| ~ 3000 = 600 x the median 5 from sample 700 on, on row a only
    ev = force_growth_events(t, grow, beta, valid, cond, lambda i: A, ["a", "b"], 10.0)
    assert len(ev) == 1 and ev[0]["t"] == pytest.approx(t[700]) and ev[0]["constraints"] == ["a"]
    short = flat.copy()
    short[700:700 + SUSTAIN - 1, 0] = 3.0 * GROWTH * 10  # a spike shorter than SUSTAIN samples
    assert force_growth_events(t, short, beta, valid, cond, lambda i: A, ["a", "b"], 10.0) == []
    ev = force_growth_events(t, flat, beta, valid, cond, lambda i: A, ["a", "b"], 10.0, tau_limit=3.5)
    assert len(ev) == 1 and ev[0]["t"] == 0.0 and "tau_limit = 3.5" in ev[0]["detail"]  # |tau_2| = 4 > 3.5
    near = np.array([[1.0, 0.0, 0.0], [1.0, 1e-4, 0.0], [0.0, 0.0, 1.0]])  # rows a, b nearly parallel
    ill = np.where(t >= 5.0, 1e9, 1.0)
    ev = force_growth_events(t, np.zeros((len(t), 3)), np.c_[np.zeros(len(t))] @ np.ones((1, 3)), valid, ill,
                             lambda i: near, ["a", "b", "c"], 10.0)
    assert len(ev) == 1 and ev[0]["t"] == pytest.approx(5.0) and ev[0]["constraints"] == ["a", "b"]


def test_paper_run_raises_force_growth_before_the_blow_up():
    res = ukgen.load(PAPER).simulate(controller="c", t_final=5.0)
    growth = [e for e in res.events if e["kind"] == "force_growth"]
    assert growth and growth[0]["t"] < 4.9
    assert "rows spacing, arrive_r1, arrive_r2" in growth[0]["detail"]
    others = [e["t"] for e in res.events if e["kind"] in ("left_band", "outside_domain", "nonfinite_state")]
    assert others and growth[0]["t"] < min(others)


def test_feasible_runs_raise_no_force_growth():
    res = ukgen.load(SPECS / "formation_well_posed.yaml").simulate(controller="c", t_final=10.0, dt=2e-3)
    assert not [e for e in res.events if e["kind"] == "force_growth"]


def test_readme_report_is_a_real_run():
    text = (ROOT / "README.md").read_text().split("## Checking a spec", 1)[1]
    pasted = text.split("pasted from a run):\n\n```\n", 1)[1].split("```", 1)[0]
    r = _cli("specs/zhu_yang_2022.yaml")
    assert r.returncode == 1 and r.stdout == pasted


def test_tau_limit_from_the_spec():
    from ukgen.core.errors import SpecError

    text = PAPER.read_text().replace("  dt: 0.001", "  dt: 0.001\n  tau_limit: 200")
    system = System.from_text(text, "paper_with_limit.yaml")
    assert system.spec.simulation.tau_limit == 200
    res = system.simulate(controller="c", t_final=0.05)
    tau_max = float(np.max(np.abs(res.tau)))
    ev = [e for e in res.events if e["kind"] == "force_growth"]
    assert tau_max > 200 and ev and "above simulation.tau_limit = 200" in ev[0]["detail"]
    first = int(np.flatnonzero(np.max(np.abs(res.tau), axis=1) > 200)[0])
    assert ev[0]["t"] == pytest.approx(res.t[first])
    with pytest.raises(SpecError) as err:
        System.from_text(PAPER.read_text().replace("  dt: 0.001", "  dt: 0.001\n  tau_limit: -1"), "neg.yaml")
    assert "simulation.tau_limit" in str(err.value) and "neg.yaml:" in str(err.value)
