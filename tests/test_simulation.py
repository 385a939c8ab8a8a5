"""Closed-loop simulation (ukgen.sim.simulation, `ukgen simulate`): properties, not timings.

Short horizons and coarse steps keep the whole file well under a minute; the C
controller is used where speed matters (it is bit-for-bit the NumPy one, see
test_c_and_numpy_trajectories_agree).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from ukgen.core.errors import ToolchainError, UkgenError
from ukgen.sim.simulation import ZeroController, drop_constraints, simulate

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "specs" / "zhu_yang_2022.yaml"
WELL = ROOT / "specs" / "formation_well_posed.yaml"
ARM = ROOT / "specs" / "two_link_arm_circle.yaml"

SINGULAR = """\
version: 1
name: singular_pair
description: two arrival constraints on robot r1 around the same target, so the two rows of A are parallel
parameters: {m: 10, c_d: 1}
formation:
  robots:
    - {name: r1, mass: m, damping: c_d, position: [0, 0], velocity: [0, 0]}
    - {name: r2, mass: m, damping: c_d, position: [3, 0], velocity: [0, 0]}
constraints:
  - name: near
    arrival: {robot: r1, target: [2, 1], radius: 0.5, gain: 1}
  - name: far
    arrival: {robot: r1, target: [2, 1], radius: 1.0, gain: 1}
controller: {kappa: 10, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 1}
simulation: {t_final: 0.5, dt: 0.01}
"""

BLOWUP = """\
version: 1
name: blowup
description: the real plant has a destabilising force -50 x1^5 the controller does not know about
parameters: {m: 1, c_d: 0}
formation:
  robots:
    - {name: r1, mass: m, damping: c_d, position: [1, 0], velocity: [1, 0]}
uncertainty:
  df: [-50*x1**5, 0]
constraints:
  - name: arrive
    arrival: {robot: r1, target: [0, 0], radius: 0.5, gain: 0.1}
controller: {kappa: 1, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 1}
simulation: {t_final: 5, dt: 0.01}
"""


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def well_posed():
    """The well-posed formation over its full 20 s horizon (dt = 2e-3 to stay quick)."""
    return simulate(WELL, controller="c", dt=2e-3, progress=False)


def test_well_posed_beta_converges(well_posed):
    s = well_posed.summary
    assert s["completed"] and s["t_end"] == pytest.approx(20.0)
    assert s["beta_norm_initial"] > 0.5
    assert s["beta_norm_max_after_transient"] < 1e-3
    assert s["beta_norm_final"] < 1e-3
    assert s["events"] == []


def test_well_posed_band_never_left(well_posed):
    s = well_posed.summary
    band = s["bands"]["spacing"]
    assert band["inside_all_the_time"] and band["first_exit_t"] is None
    assert 1.0 < band["sqrt_d_min"] <= band["sqrt_d_max"] < 4.0
    assert band["pair"] == "r1_r2"
    assert s["distance_range"]["r1_r2"] == pytest.approx([band["sqrt_d_min"], band["sqrt_d_max"]], rel=1e-12)
    # the band's target spacing D* = 3.5 is reached
    assert s["distance_final"]["r1_r2"] == pytest.approx(3.5, abs=1e-3)
    assert s["cond_AAT_max"] < 1e4


def test_well_posed_arrivals_reached(well_posed):
    s = well_posed.summary
    assert set(s["arrival_error_final"]) == {"arrive_r1", "arrive_r2"}
    for name, err in s["arrival_error_final"].items():
        assert abs(err) < 1e-2, name
        assert s["arrival_reached"][name]


def test_well_posed_alpha_hat_stays_positive_and_bounded(well_posed):
    a = well_posed.alpha_hat[:, 0]
    assert np.all(a > 0) and a.max() < 5.01
    assert a[-1] < 0.05  # alpha_hat' = k1 ||beta|| - k2 alpha_hat with ||beta|| small: leakage wins


def test_c_and_numpy_trajectories_agree():
    a = simulate(WELL, controller="numpy", t_final=2.0, dt=1e-3, progress=False)
    b = simulate(WELL, controller="c", t_final=2.0, dt=1e-3, progress=False)
    assert a.controller == "numpy" and b.controller == "c"
    assert len(a.t) == len(b.t) == 2001
    for x, y in ((a.q, b.q), (a.qd, b.qd), (a.alpha_hat, b.alpha_hat), (a.beta, b.beta), (a.tau, b.tau)):
        assert np.max(np.abs(x - y)) <= 1e-9 * max(1.0, np.max(np.abs(x)))
    assert np.array_equal(a.status, b.status)


def test_paper_spec_leaves_band_when_arrivals_become_infeasible():
    """The documented finding: with c = 0 the spacing row freezes |p1 - p2| at sqrt(10) > 2, the largest
    distance two points on the arrival circles can have; the set becomes empty near t = 4.87 s."""
    r = simulate(PAPER, controller="c", t_final=5.2, dt=1e-3, progress=False)
    s = r.summary
    assert s["beta_norm_max_defined_after_transient"] is not None
    frozen = r.distances[(r.t > 0.5) & (r.t < 4.5), 0]
    assert np.ptp(frozen) < 1e-3  # the inter-robot distance is frozen
    kinds = {e["kind"]: e for e in s["events"]}
    assert "left_band" in kinds and 4.8 < kinds["left_band"]["t"] < 5.0
    assert "outside_domain" in kinds
    assert s["beta_norm_final"] is None  # beta is undefined outside the barrier's domain


def test_system_spec_beta_converges():
    r = simulate(ARM, controller="c", t_final=2.0, progress=False)
    s = r.summary
    assert s["completed"] and s["events"] == []
    assert s["beta_norm_initial"] > 0.1
    assert np.max(r.beta_norm[r.t >= 1.0]) < 1e-3
    assert abs(s["constraint_error_final"]["ee_x"]) < 0.01 and abs(s["constraint_error_final"]["ee_y"]) < 0.01


def test_singular_spec_reports_rank_loss_once(tmp_path):
    r = simulate(_write(tmp_path, "singular.yaml", SINGULAR), controller="numpy", progress=False)
    kinds = [e["kind"] for e in r.summary["events"]]
    assert "rank_loss_aat" in kinds and "rank_loss_ama" in kinds and "cond_aat_above_limit" in kinds
    assert len(kinds) == len(set(kinds))  # de-duplicated: one entry per kind ...
    ev = next(e for e in r.summary["events"] if e["kind"] == "rank_loss_aat")
    assert ev["t"] == 0.0 and ev["count"] == len(r.t)  # ... with the first time and a count
    assert np.all(r.status & 2)
    assert r.summary["completed"]  # the damped solve keeps the run going
    assert np.all(np.isfinite(r.tau))


def test_nan_guard_stops_cleanly(tmp_path):
    r = simulate(_write(tmp_path, "blowup.yaml", BLOWUP), controller="numpy", progress=False)
    s = r.summary
    assert not s["completed"]
    assert s["t_end"] < 1.0
    assert s["stop_reason"].startswith("nonfinite_state")
    stop = s["events"][-1]
    assert stop["kind"] == "nonfinite_state" and stop["t"] == pytest.approx(s["t_end"] + r.dt)
    assert np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.qd))  # only good samples are kept
    json.dumps(s, allow_nan=False)


def test_nan_guard_rk45(tmp_path):
    r = simulate(_write(tmp_path, "blowup.yaml", BLOWUP), controller="c", integrator="rk45", progress=False)
    assert not r.summary["completed"] and r.summary["t_end"] < 1.0
    assert r.summary["events"][-1]["kind"] in ("nonfinite_state", "integrator_failed")


def test_rk45_matches_rk4_on_a_smooth_run():
    a = simulate(ARM, controller="c", t_final=0.3, dt=2e-4, progress=False)
    b = simulate(ARM, controller="c", t_final=0.3, dt=2e-3, integrator="rk45", progress=False)
    assert b.summary["completed"]
    ia = np.searchsorted(a.t, b.t[-1] - 1e-12)
    assert np.max(np.abs(a.q[ia] - b.q[-1])) < 1e-3


def test_drop_one_constraint():
    r = simulate(PAPER, controller="numpy", t_final=0.2, dt=1e-2, drop=["spacing"], progress=False)
    assert r.constraints == ["arrive_r1", "arrive_r2"] and r.dropped == ["spacing"]
    assert r.beta.shape == (len(r.t), 2)
    # the dropped band is still watched, and its check is labelled
    assert "spacing" in r.summary["bands"] and not r.summary["bands"]["spacing"]["active"]


def test_drop_all_constraints_is_tau_zero():
    r = simulate(PAPER, t_final=1.0, dt=1e-2, drop=["spacing", "arrive_r1", "arrive_r2"], progress=False)
    assert r.controller == "zero" and r.constraints == []
    assert np.all(r.tau == 0.0)
    # free motion of the true plant: 20 x1'' + 1.1 x1' + 0.2 sin(5 t) = 0, x1'(0) = 1
    from scipy.integrate import solve_ivp

    ref = solve_ivp(lambda t, v: [-(1.1 * v[0] + 0.2 * np.sin(5 * t)) / 20], (0, 1), [1.0], rtol=1e-12, atol=1e-12)
    assert r.qd[-1, 0] == pytest.approx(ref.y[0, -1], rel=1e-9)


def test_drop_unknown_name_lists_valid_ones():
    with pytest.raises(UkgenError, match="valid names: spacing, arrive_r1, arrive_r2"):
        simulate(PAPER, t_final=0.1, drop=["nope"], progress=False)


def test_drop_constraints_keeps_the_rest_of_the_text():
    text = PAPER.read_text(encoding="utf-8")
    out = drop_constraints(text, ["arrive_r2"])
    assert "arrive_r2" not in out and "arrive_r1" in out and "# robot masses" in out
    assert drop_constraints(text, ["spacing", "arrive_r1", "arrive_r2"]) is None


def test_zero_controller_shapes():
    z = ZeroController(4, [5.0])
    tau, beta, ahd, st = z.control(0.0, np.zeros(4), np.zeros(4), z.default_alpha())
    assert tau.shape == (4,) and beta.shape == (0,) and ahd.shape == (1,) and st == 0


def test_cli_writes_files(tmp_path):
    from ukgen.cli.main import main

    out = tmp_path / "out"
    rc = main(["simulate", str(PAPER), "--controller", "c", "--t-final", "0.5", "--dt", "0.01", "--out", str(out)])
    assert rc == 0
    for f in ("trajectory.csv", "summary.json", "beta.png", "distance.png", "alpha_hat.png", "paths.png",
              "trajectory_without_constraints.csv"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    with open(out / "trajectory.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert header[:5] == ["t", "x1", "y1", "x2", "y2"]
    for col in ("x1_dot", "tau_x1", "beta_spacing", "beta_arrive_r2", "alpha_hat_0", "status", "dist_r1_r2"):
        assert col in header
    assert len(rows) == 1 + 51
    s = json.loads((out / "summary.json").read_text())
    for key in ("t_end", "completed", "events", "beta_norm_final", "beta_norm_max_after_transient",
                "distance_all_pairs", "bands", "constraint_errors", "arrival_error_final", "without_constraints",
                "wall_time_integration_s", "wall_time_total_s"):
        assert key in s
    assert s["completed"] and s["events"] == []


def test_cli_strict_fails_on_events(tmp_path, capsys):
    from ukgen.cli.main import main

    spec = _write(tmp_path, "singular.yaml", SINGULAR)
    out = tmp_path / "o"
    assert main(["simulate", str(spec), "--out", str(out), "--no-plots"]) == 0
    assert main(["simulate", str(spec), "--out", str(out), "--no-plots", "--strict"]) == 1
    assert "rank_loss" in capsys.readouterr().out


def test_cli_unknown_drop_is_a_clean_error(tmp_path, capsys):
    from ukgen.cli.main import main

    assert main(["simulate", str(PAPER), "--drop", "bogus", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "ukgen: error" in err and "valid names" in err


def test_missing_compiler_is_a_toolchain_error(monkeypatch):
    import ukgen.codegen.runtime

    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(ukgen.codegen.runtime.shutil, "which", lambda name: None)
    with pytest.raises(ToolchainError, match="no C compiler"):
        simulate(PAPER, controller="c", t_final=0.1, progress=False)
