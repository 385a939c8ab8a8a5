"""Differential-drive robots on MuJoCo (issue 18, with the wheeled-robot specs of issue 17): the MJCF
robots of specs/mujoco/ (chassis on a free joint, wheel motors, casters, contact with a plane) driven
by the generated controllers of specs/wheeled/; wheel slip, wheel inertia and caster friction are the
model error the robust terms must absorb, the slip is measured in MuJoCo."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import ROOT

try:
    import mujoco
except ImportError as _exc:  # only when the wheel truly is unavailable (the test extra installs it)
    pytest.skip(f"the 'mujoco' wheel is not importable here ({_exc}); pip install -e '.[test]' installs it",
                allow_module_level=True)

import ukgen
from ukgen.sim.mujoco_map import MapError
from ukgen.sim.mujoco_plant import MujocoPlant, load_model


def full_mass(m, d) -> np.ndarray:
    """mj_fullM across MuJoCo versions (4.x: (m, d, dst); 3.x: (m, dst, d.qM))."""
    M = np.zeros((m.nv, m.nv))
    try:
        mujoco.mj_fullM(m, d, M)
    except TypeError:
        mujoco.mj_fullM(m, M, d.qM)
    return M


WHEELED = ROOT / "specs" / "wheeled"
DD_XML = ROOT / "specs" / "mujoco" / "diff_drive.xml"
DD_TRIANGLE_XML = ROOT / "specs" / "mujoco" / "diff_drive_triangle.xml"


def test_diff_drive_model_is_the_robot_described():
    """The MJCF robot has the spec's mass, yaw inertia about the axle centre, wheel radius and half
    axle (measured in MuJoCo: subtree mass, the yaw entry of the mass matrix, contact geometry)."""
    spec = ukgen.load(WHEELED / "unicycle_circle.yaml").spec
    m = load_model(DD_XML)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    r1 = m.body("r1").id
    assert m.body_subtreemass[r1] == pytest.approx(4.0, rel=1e-12)
    M = full_mass(m, d)
    yaw = m.jnt_dofadr[m.joint("r1_free").id] + 5  # the free joint's z rotation (body axes = world at rest)
    assert M[yaw, yaw] == pytest.approx(0.06, rel=1e-9)
    wheel = m.body("r1_wheel_R").id
    assert m.body_pos[wheel][1] == pytest.approx(-0.12) and m.geom("r1_tyre_R").size[0] == pytest.approx(0.05)
    assert [a for a in spec.actuators.names] == [m.actuator(i).name for i in range(m.nu)]


def test_diff_drive_follows_the_moving_circle():
    """The unicycle spec's controller (wheel torques) drives the MuJoCo robot along the moving circle:
    default map (body r1, motors r1_tau_R / r1_tau_L), ||beta|| and the lateral slip stay bounded."""
    system = ukgen.load(WHEELED / "unicycle_circle.yaml")
    plant = MujocoPlant.from_spec(system.spec, DD_XML)
    r = system.simulate(controller="c", t_final=10.0, plant=plant)
    s = r.summary
    mj = s["mujoco"]
    print(f"\ndiff-drive on MuJoCo, 10 s: post-transient ||beta|| {s['beta_norm_max_after_transient']:.3g}, "
          f"lateral slip max {mj['lateral_speed_max']['r1']:.3g} m/s "
          f"({mj['lateral_speed_max_after_transient']['r1']:.3g} after the transient)")
    assert r.completed and not r.events
    assert mj["map"]["coordinates"] == {"x1": "body:r1:x", "y1": "body:r1:y", "th1": "body:r1:yaw"}
    assert mj["map"]["forces"] == {"r1_tau_R": "actuator:r1_tau_R", "r1_tau_L": "actuator:r1_tau_L"}
    assert s["beta_norm_initial"] > 1.0 and s["beta_norm_max_after_transient"] < 0.1  # measured 0.052
    assert mj["lateral_speed_max_after_transient"]["r1"] < 0.02  # m/s, measured 0.0085
    assert mj["lateral_speed_max"]["r1"] > 1e-4  # the wheels do slip in MuJoCo (the built-in plant: 0)
    # the spec's no-slip row along MuJoCo's trajectory is the same sideways speed
    assert s["plant_constraint_residual_max"] == pytest.approx(mj["lateral_speed_max"]["r1"], rel=1e-9)
    # the reference point ends near the circle (servo error, gain 1.5)
    assert abs(r.residuals["track_x"].values[-1]) < 0.05 and abs(r.residuals["track_y"].values[-1]) < 0.05
    assert np.all(np.abs(r.u) <= 0.8 + 1e-12)


def test_three_diff_drive_robots_keep_the_triangle():
    system = ukgen.load(WHEELED / "unicycle_triangle.yaml")
    r = system.simulate(controller="c", t_final=10.0, plant=MujocoPlant.from_spec(system.spec, DD_TRIANGLE_XML))
    s = r.summary
    lat = s["mujoco"]["lateral_speed_max_after_transient"]
    print(f"\ntriangle on MuJoCo, 10 s: post-transient ||beta|| {s['beta_norm_max_after_transient']:.3g}, "
          f"lateral slip after the transient {lat}")
    assert r.completed and not r.events
    assert all(b["inside_all_the_time"] for b in s["bands"].values())
    assert s["beta_norm_max_after_transient"] < 0.05  # measured 0.019
    assert max(lat.values()) < 0.01  # m/s, measured 0.0031
    assert np.all(np.abs(r.u) <= 0.1 + 1e-12)


def test_robot_bodies_default_map_and_its_error(tmp_path):
    spec = ukgen.load(WHEELED / "unicycle_circle.yaml").spec
    xml = tmp_path / "renamed.xml"
    xml.write_text(DD_XML.read_text().replace('body name="r1"', 'body name="robot1"'))
    with pytest.raises(MapError, match="coordinate 'x1' is not mapped: .* has no joint of that name nor a body "
                                       "'r1' \\(the coordinate's robot\\)"):
        MujocoPlant.from_spec(spec, xml)
