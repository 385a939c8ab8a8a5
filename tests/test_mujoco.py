"""MuJoCo as an independent plant (issue 18): the MJCF arm against the spec's hand-written dynamics,
the closed loop with the generated C on MuJoCo, the coordinate/force map and its errors.

The MJCF files in specs/mujoco/ were written from the arm's physical description (masses, lengths,
uniform-rod inertias), not from the spec's M(q), C(q, q'), G(q): MuJoCo's mass matrix and bias
forces are an independent computation of the same physics.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from conftest import ROOT

try:
    import mujoco
except ImportError as _exc:  # only when the wheel truly is unavailable (the test extra installs it)
    pytest.skip(f"the 'mujoco' wheel is not importable here ({_exc}); pip install -e '.[test]' installs it",
                allow_module_level=True)

import ukgen
from ukgen.core.errors import SpecError, UkgenError
from ukgen.sim.mujoco_map import MapError, build_map
from ukgen.sim.mujoco_plant import MujocoPlant, load_model, substeps
from ukgen.spec.mujoco_section import MapEntry

ARM_SPEC = ROOT / "specs" / "two_link_arm_circle.yaml"
ARM_XML = ROOT / "specs" / "mujoco" / "two_link_arm.xml"
REAL_XML = ROOT / "specs" / "mujoco" / "two_link_arm_real.xml"
REAL_MAP = {"q1": MapEntry("joint:shoulder"), "q2": MapEntry("joint:elbow")}


def full_mass(m, d) -> np.ndarray:
    """mj_fullM across MuJoCo versions (4.x: (m, d, dst); 3.x: (m, dst, d.qM))."""
    M = np.zeros((m.nv, m.nv))
    try:
        mujoco.mj_fullM(m, d, M)
    except TypeError:
        mujoco.mj_fullM(m, M, d.qM)
    return M


@pytest.fixture(scope="module")
def arm():
    return ukgen.load(ARM_SPEC)


def spec_dynamics(derivation, true_plant: bool = False):
    """The spec's M(q) and C(q, q') q' + G(q) (with ``true_plant``: (M + dM), (C + dC) q' + G + dG, and df)
    at nominal parameter values, as NumPy functions of (t, q, q')."""
    d = derivation
    subs = {d.params[k]: v for k, v in d.model.parameters.items()}
    M = d.M + (d.dM if true_plant else sp.zeros(*d.M.shape))
    C = d.C + (d.dC if true_plant else sp.zeros(*d.C.shape))
    G = d.G + (d.dG if true_plant else sp.zeros(*d.G.shape))
    args = [d.t, *d.q, *d.qd]
    fM = sp.lambdify(args, M.subs(subs), "numpy")
    fb = sp.lambdify(args, (C * sp.Matrix(d.qd) + G).subs(subs), "numpy")
    ff = sp.lambdify(args, d.df.subs(subs), "numpy")
    n = len(d.q)
    return (lambda t, q, qd: np.asarray(fM(t, *q, *qd), dtype=float).reshape(n, n),
            lambda t, q, qd: np.asarray(fb(t, *q, *qd), dtype=float).reshape(n),
            lambda t, q, qd: np.asarray(ff(t, *q, *qd), dtype=float).reshape(n))


def worst_disagreement(derivation, xml: Path, states=None, true_plant: bool = False, samples: int = 100):
    """Largest relative differences of MuJoCo's M and qfrc_bias (and qfrc_passive against -df at t = 0)
    from the spec's, over random states set through the map."""
    fM, fb, ff = spec_dynamics(derivation, true_plant)
    m = load_model(xml)
    d = mujoco.MjData(m)
    cmap = build_map(m, derivation.model.coordinates, states)
    rng = np.random.default_rng(18)
    worst = {"M": 0.0, "bias": 0.0, "passive": 0.0}
    for _ in range(samples):
        q = rng.uniform(-math.pi, math.pi, 2)
        qd = rng.normal(0.0, 3.0, 2)
        cmap.place(m, d, q, qd)  # calls mj_forward
        M_mj, b_mj = full_mass(m, d), d.qfrc_bias.copy()
        M_s, b_s = fM(0.0, q, qd), fb(0.0, q, qd)
        worst["M"] = max(worst["M"], np.linalg.norm(M_mj - M_s) / np.linalg.norm(M_s))
        worst["bias"] = max(worst["bias"], np.linalg.norm(b_mj - b_s) / np.linalg.norm(b_s))
        if true_plant:  # MuJoCo's joint damping against the spec's friction df (its 0.2 sin(5t) is 0 at t = 0)
            f_s = ff(0.0, q, qd)
            worst["passive"] = max(worst["passive"], np.linalg.norm(d.qfrc_passive + f_s) / np.linalg.norm(f_s))
    return worst


# ---------------------------------------------------------------------------
# The independent check of the arm's hand-written dynamics
# ---------------------------------------------------------------------------
def test_arm_mass_matrix_and_bias_agree_with_the_spec(arm):
    worst = worst_disagreement(arm.derive(), ARM_XML)
    print(f"\nMuJoCo {mujoco.__version__} vs the spec, 100 random states: max relative |M| difference "
          f"{worst['M']:.2e}, |C q' + G| difference {worst['bias']:.2e}")
    assert worst["M"] <= 1e-9 and worst["bias"] <= 1e-9


def test_real_arm_is_the_spec_true_plant(arm):
    """The 15 % heavier arm with joint friction reproduces (M + dM), (C + dC) q' + G + dG and df."""
    worst = worst_disagreement(arm.derive(), REAL_XML, REAL_MAP, true_plant=True)
    assert worst["M"] <= 1e-9 and worst["bias"] <= 1e-9 and worst["passive"] <= 1e-12, worst


def test_the_check_catches_a_sign_slip_in_C(arm):
    """The comparison can fail: the same spec with the sign of C[0][0] flipped disagrees with MuJoCo."""
    text = arm.spec.text
    slip = text.replace("- [-m2*l1*l2*sin(q2)/2*q2_dot,", "- [m2*l1*l2*sin(q2)/2*q2_dot,", 1)
    assert slip != text
    worst = worst_disagreement(ukgen.System.from_text(slip, "slip.yaml").derive(), ARM_XML)
    assert worst["M"] <= 1e-9 and worst["bias"] > 1e-2


# ---------------------------------------------------------------------------
# The closed loop: the generated C driving MuJoCo along the circle
# ---------------------------------------------------------------------------
T_LOOP = 3.0  # s: post-transient from 0.75 s


def test_closed_loop_on_mujoco_follows_the_circle(arm):
    """The generated C drives MuJoCo's arm along the circle: on the spec's true arm (15 % heavier, joint
    friction) post-transient ||beta|| is within 2x of the built-in plant's; on the nominal arm (the
    controller's own model) only the sampling is left."""
    builtin = arm.simulate(controller="c", t_final=T_LOOP)
    real = arm.simulate(controller="c", t_final=T_LOOP,
                        plant=MujocoPlant(REAL_XML, arm.spec.coordinates, REAL_MAP))
    nominal = arm.simulate(controller="c", t_final=T_LOOP, plant=MujocoPlant(ARM_XML, arm.spec.coordinates))
    b0 = builtin.summary["beta_norm_max_after_transient"]
    b_real = real.summary["beta_norm_max_after_transient"]
    b_nom = nominal.summary["beta_norm_max_after_transient"]
    print(f"\npost-transient max ||beta||: built-in plant {b0:.3g}, MuJoCo real arm {b_real:.3g}, "
          f"MuJoCo nominal arm {b_nom:.3g}")
    for r in (real, nominal):
        assert r.completed and not r.events and r.summary["plant"] == "mujoco"
        assert r.summary["mujoco"]["substeps"] == 2 and r.summary["mujoco"]["note"] is None
    assert b0 / 2 <= b_real <= 2 * b0
    assert b_nom < b0 / 10
    # the end effector reaches the circle: |h| from 0.3 m at the start to below 1 cm (real) / 1 mm
    for r, tol in ((real, 1e-2), (nominal, 1e-3)):
        err = np.hypot(r.residuals["ee_x"].values, r.residuals["ee_y"].values)
        assert err[0] > 0.05 and err[-1] < tol, err[-1]


def test_actuator_ctrl_equals_qfrc_applied_and_the_files(arm, tmp_path):
    """Forces through unit-gear motors (ctrl) give the same motion as qfrc_applied on the joints; the
    run writes the built-in plant's files, with the plant named."""
    from ukgen.sim.report import write_outputs

    by_joint = arm.simulate(controller="c", t_final=0.3, plant=MujocoPlant(REAL_XML, arm.spec.coordinates, REAL_MAP))
    forces = {"q1": MapEntry("actuator:shoulder_motor"), "q2": MapEntry("actuator:elbow_motor")}
    by_motor = arm.simulate(controller="c", t_final=0.3,
                            plant=MujocoPlant(REAL_XML, arm.spec.coordinates, REAL_MAP, forces))
    assert by_motor.summary["mujoco"]["map"]["forces"]["q1"] == "actuator:shoulder_motor"
    assert np.max(np.abs(by_motor.q - by_joint.q)) < 1e-12
    assert np.max(np.abs(by_motor.q[-1] - by_motor.q[0])) > 1e-2  # it moved

    files = write_outputs(by_joint, tmp_path, plots=True)
    assert {p.name for p in files.values()} >= {"trajectory.csv", "summary.json", "beta.png", "states.png"}
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["plant"] == "mujoco" and s["integrator"] == "mujoco RK4"
    assert s["mujoco"]["map"] == {"coordinates": {"q1": "joint:shoulder", "q2": "joint:elbow"},
                                  "forces": {"q1": "joint:shoulder", "q2": "joint:elbow"}}
    header = (tmp_path / "trajectory.csv").read_text().splitlines()[0]
    assert header.startswith("t,q1,q2,q1_dot,q2_dot,tau_q1,tau_q2,beta_ee_x,beta_ee_y")


def test_substeps_and_the_note_when_they_do_not_divide(arm, tmp_path):
    assert substeps(2e-4, 1e-4) == (2, 1e-4, None)
    assert substeps(1e-3, 1e-3) == (1, 1e-3, None)
    k, ts, note = substeps(1e-3, 3e-4)
    assert (k, note is not None) == (4, True) and ts == pytest.approx(2.5e-4, rel=1e-15)
    k, ts, note = substeps(1e-4, 3e-4)  # MuJoCo's step larger than the control period: never coarser
    assert (k, ts) == (1, 1e-4) and "not a whole number" in note
    xml = tmp_path / "arm_3e-4.xml"
    xml.write_text(ARM_XML.read_text().replace('timestep="0.0001"', 'timestep="0.00015"'))
    r = arm.simulate(controller="c", t_final=0.01, plant=MujocoPlant(xml, arm.spec.coordinates))
    mj = r.summary["mujoco"]
    assert mj["timestep_model"] == 1.5e-4 and mj["substeps"] == 2 and mj["timestep"] == pytest.approx(1e-4)
    assert "not a whole number" in mj["note"] and "2 MuJoCo step(s) of 0.0001 s" in r.summary["sampling"]


def test_mujoco_plant_refuses_rk45(arm):
    with pytest.raises(UkgenError, match="own integrator"):
        arm.simulate(t_final=0.01, integrator="rk45", plant=MujocoPlant(ARM_XML, arm.spec.coordinates))


def test_unstable_mujoco_run_stops_with_an_event(arm, tmp_path, monkeypatch):
    """MuJoCo resets the state when it finds a bad acceleration; the run stops at the last good sample."""
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning to MUJOCO_LOG.TXT in the working folder
    xml = tmp_path / "stiff.xml"
    xml.write_text(ARM_XML.read_text().replace('<joint name="q2" type="hinge" axis="0 0 1" pos="0 0 0"/>',
                                               '<joint name="q2" type="hinge" axis="0 0 1" pos="0 0 0" '
                                               'stiffness="1e12"/>'))
    r = arm.simulate(controller="c", t_final=0.1, plant=MujocoPlant(xml, arm.spec.coordinates))
    assert not r.completed and r.summary["mujoco"]["mujoco_warnings"] == {"mjWARN_BADQACC": 1}
    assert [e["kind"] for e in r.events] == ["nonfinite_state"] and "MuJoCo warned" in r.stop_reason
    assert len(r.t) == 1 and r.q[0].tolist() == [0.2, 1.0]  # the initial sample, not MuJoCo's reset state


# ---------------------------------------------------------------------------
# The map: body coordinates, defaults, errors
# ---------------------------------------------------------------------------
FREE_XML = """<mujoco><option gravity="0 0 0" timestep="0.001" integrator="RK4"/><worldbody>
  <body name="puck" pos="0.3 -0.2 0.1"><freejoint name="free"/>
    <inertial pos="{com}" mass="2" diaginertia="0.1 0.1 0.2"/></body>
  <body name="base"><joint name="ball" type="ball"/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body>
</worldbody><actuator><motor name="fx" joint="free" gear="1 0 0 0 0 0"/>
  <motor name="fy" joint="free" gear="0 1 0 0 0 0"/><motor name="tz" joint="free" gear="0 0 0 0 0 1"/>
</actuator></mujoco>"""
PLANAR_XML = """<mujoco><option gravity="0 0 0" timestep="0.001" integrator="RK4"/><worldbody>
  <body name="cart" pos="0.3 -0.2 0">
    <joint name="sx" type="slide" axis="1 0 0"/><joint name="sy" type="slide" axis="0 -1 0"/>
    <joint name="rz" type="hinge" axis="0 0 1"/>
    <inertial pos="{com}" mass="2" diaginertia="0.1 0.1 0.2"/></body>
</worldbody></mujoco>"""
BODY = {"puck": (FREE_XML, {"x": "actuator:fx", "y": "actuator:fy", "th": "actuator:tz"}),
        "cart": (PLANAR_XML, {"x": "joint:sx", "y": "joint:sy", "th": "joint:rz"})}


def _entries(table: dict[str, str]) -> dict[str, MapEntry]:
    return {k: MapEntry(v) for k, v in table.items()}


def _body(body: str, com: str):
    """A model with one free (puck) or planar (cart) body, and its map x, y, th -> body:NAME:x|y|yaw."""
    xml, forces = BODY[body]
    m = mujoco.MjModel.from_xml_string(xml.format(com=com))
    states = {"x": f"body:{body}:x", "y": f"body:{body}:y", "th": f"body:{body}:yaw"}
    return m, build_map(m, ["x", "y", "th"], _entries(states), _entries(forces))


@pytest.mark.parametrize("body", ["puck", "cart"])
def test_body_coordinates_free_flight(body):
    """Placed at (x, y, yaw) with velocities, a body with its centre of mass at the origin and no forces
    moves exactly at constant velocity; the yaw is unwrapped past pi."""
    m, cmap = _body(body, "0 0 0")
    d = mujoco.MjData(m)
    q0, qd0 = np.array([1.0, -0.5, 3.0]), np.array([0.4, 0.3, 2.0])
    cmap.place(m, d, q0, qd0)
    for _ in range(1000):  # 1 s
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    q, qd = cmap.read(m, d)
    assert np.allclose(q, q0 + 1.0 * qd0, rtol=0, atol=1e-9), q  # yaw 5.0: past pi, unwrapped
    assert np.allclose(qd, qd0, rtol=0, atol=1e-9)


@pytest.mark.parametrize("body", ["puck", "cart"])
def test_body_forces_push_along_the_coordinates(body):
    """A unit force on x (y, th) from rest accelerates that coordinate only, by 1/mass (1/inertia); a joint
    force acts along the joint's own axis (the cart's y slide points along -y)."""
    m, cmap = _body(body, "0 0 0")
    sign = (1.0, -1.0 if body == "cart" else 1.0, 1.0)
    d = mujoco.MjData(m)
    for j, inertia in enumerate((2.0, 2.0, 0.2)):
        cmap.place(m, d, np.array([1.0, -0.5, 0.7]), np.zeros(3))
        tau = np.zeros(3)
        tau[j] = 1.0
        cmap.apply(d, tau)
        for _ in range(100):  # 0.1 s
            mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)
        _, qd = cmap.read(m, d)
        want = np.zeros(3)
        want[j] = sign[j] * 0.1 / inertia
        assert np.allclose(qd, want, rtol=0, atol=1e-9), (j, qd)


@pytest.mark.parametrize("body", ["puck", "cart"])
def test_body_velocities_are_the_rates_of_the_coordinates(body):
    """With the centre of mass off the origin (the origin then moves on a curve), the velocities read
    are the derivatives of the coordinates read (central differences, to O(h^2))."""
    m, cmap = _body(body, "0.2 0.1 0")
    d = mujoco.MjData(m)
    cmap.place(m, d, np.array([1.0, -0.5, 0.3]), np.array([0.4, 0.3, 2.0]))
    h = m.opt.timestep
    samples = []
    for _ in range(300):
        mujoco.mj_forward(m, d)
        samples.append(cmap.read(m, d))
        mujoco.mj_step(m, d)
    Q = np.array([s[0] for s in samples])
    QD = np.array([s[1] for s in samples])
    fd = (Q[2:] - Q[:-2]) / (2 * h)
    assert np.max(np.abs(fd - QD[1:-1])) < 1e-5
    assert np.ptp(QD[:, 0]) > 0.1  # the origin's velocity really changed direction


def test_free_body_forces_need_a_map():
    m = mujoco.MjModel.from_xml_string(FREE_XML.format(com="0 0 0"))
    with pytest.raises(MapError, match="force of 'x' is not mapped: a body:puck:x coordinate has no joint"):
        build_map(m, ["x"], {"x": MapEntry("body:puck:x")})


def test_default_map_by_joint_names():
    m = load_model(ARM_XML)
    cmap = build_map(m, ["q1", "q2"])
    assert cmap.describe() == {"coordinates": {"q1": "joint:q1", "q2": "joint:q2"},
                               "forces": {"q1": "joint:q1", "q2": "joint:q2"}}


@pytest.mark.parametrize("coords, states, forces, message", [
    (["q1", "q2"], None, None, "coordinate 'q1' is not mapped: no map.coordinates entry and .* has no joint of "
                               "that name \\(its joints: shoulder, elbow\\)"),
    (["q1", "q2"], {"q1": "joint:shoulder"}, None, "coordinate 'q2' is not mapped"),
    (["q1", "q2"], {"q1": "joint:shoulder", "q2": "joint:knee"}, None,
     "coordinate q2: the model has no joint 'knee' \\(its joints: shoulder, elbow\\)"),
    (["q1", "q2"], {"q1": "joint:shoulder", "q2": "joint:shoulder"}, None,
     "coordinates q1 and q2 both map to MuJoCo dof 0 \\(joint:shoulder\\)"),
    (["q1", "q2"], {"q1": "body:hand:x", "q2": "joint:elbow"}, None, "the model has no body 'hand'"),
    (["q1", "q2"], {"q1": "joint:shoulder", "q2": "joint:elbow"}, {"q2": "actuator:wrist_motor"},
     "force q2: the model has no actuator 'wrist_motor' \\(its actuators: shoulder_motor, elbow_motor\\)"),
    (["q1", "q2"], {"q1": "joint:shoulder", "q2": "joint:elbow"}, {"q2": "actuator:shoulder_motor",
                                                                  "q1": "actuator:shoulder_motor"},
     "forces of q1 and q2 both go to actuator:shoulder_motor"),
    (["q1", "q2"], {"q1": "joint:shoulder", "q2": "joint:elbow", "q3": "joint:elbow"}, None,
     "map.coordinates: 'q3' is not a coordinate of the spec \\(q1, q2\\)"),
    (["q1", "q2"], {"q1": "body:upper_arm:x", "q2": "joint:elbow"}, None,
     "body 'upper_arm' is neither on a free joint nor on planar joints"),
])
def test_map_errors(coords, states, forces, message):
    m = load_model(REAL_XML)
    wrap = (lambda t: {k: MapEntry(v) for k, v in t.items()} if t else None)
    with pytest.raises(MapError, match=message):
        build_map(m, coords, wrap(states), wrap(forces), "the model")


def test_map_errors_on_joint_kinds():
    m = mujoco.MjModel.from_xml_string(FREE_XML.format(com="0 0 0"))
    with pytest.raises(MapError, match="joint 'ball' is a ball joint; joint:NAME takes a hinge or slide"):
        build_map(m, ["a"], {"a": MapEntry("joint:ball")})
    with pytest.raises(MapError, match="coordinate 'free' is not mapped: .* has a free joint of that name"):
        build_map(m, ["free"])
    with pytest.raises(MapError, match="coordinates x and x2 both map to MuJoCo dof 0"):
        build_map(m, ["x", "x2"], {"x": MapEntry("body:puck:x"), "x2": MapEntry("body:puck:x")})
    with pytest.raises(MapError, match="the world body cannot move"):
        build_map(m, ["x"], {"x": MapEntry("body:world:x")})


def test_map_error_from_a_spec_names_the_line():
    from ukgen.core.errors import Location

    m = load_model(REAL_XML)
    entry = MapEntry("joint:knee", Location("arm.yaml", 12, 9), "simulation.mujoco.map.coordinates.q2")
    with pytest.raises(SpecError) as exc:
        build_map(m, ["q1", "q2"], {"q1": MapEntry("joint:shoulder"), "q2": entry})
    assert str(exc.value).startswith("arm.yaml:12:9: simulation.mujoco.map.coordinates.q2: coordinate q2: "
                                     "the model has no joint 'knee'")


def test_bad_model_file(tmp_path):
    with pytest.raises(UkgenError, match="no such file"):
        load_model(tmp_path / "nope.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><joint name='q1'/></body></worldbody>")
    with pytest.raises(UkgenError, match=f"MuJoCo model {bad}: .*XML"):
        load_model(bad)


def test_map_of_actuator_inputs():
    """A spec with actuators: the forces are its inputs u, by default the actuators of the same names."""
    m = load_model(REAL_XML)
    cmap = build_map(m, ["q1", "q2"], _entries({"q1": "joint:shoulder", "q2": "joint:elbow"}),
                     _entries({"u_s": "actuator:shoulder_motor"}), inputs=["u_s", "elbow_motor"])
    assert cmap.describe()["forces"] == {"u_s": "actuator:shoulder_motor", "elbow_motor": "actuator:elbow_motor"}
    states = _entries({"q1": "joint:shoulder", "q2": "joint:elbow"})
    with pytest.raises(MapError, match="input 'u_e' is not mapped: no map.forces entry and .* has no actuator of "
                                       "that name \\(its actuators: shoulder_motor, elbow_motor\\)"):
        build_map(m, ["q1", "q2"], states, _entries({"u_s": "actuator:shoulder_motor"}), inputs=["u_s", "u_e"])
    with pytest.raises(MapError, match="map.forces: 'q1' is not an actuator input of the spec \\(u_s\\)"):
        build_map(m, ["q1", "q2"], states, _entries({"q1": "actuator:shoulder_motor"}), inputs=["u_s"])


# ---------------------------------------------------------------------------
# simulation.mujoco in a spec, and the command line
# ---------------------------------------------------------------------------
def _spec_with_section(tmp_path: Path, section: str) -> Path:
    """The arm spec with a ``simulation.mujoco`` section, beside a copy of the real arm's MJCF."""
    (tmp_path / "arm_real.xml").write_text(REAL_XML.read_text())
    text = ARM_SPEC.read_text().replace("simulation:\n", "simulation:\n" + section, 1)
    path = tmp_path / "arm.yaml"
    path.write_text(text)
    return path


def _cli(args: list[str], capsys) -> tuple[int, str, str]:
    from ukgen.cli.main import main

    try:
        rc = main(args)
    except SystemExit as exc:
        rc = exc.code
    out = capsys.readouterr()
    assert "Traceback" not in out.err
    return rc, out.out, out.err


SECTION = """  mujoco:
    model: arm_real.xml
    map:
      coordinates: {q1: joint:shoulder, q2: joint:elbow}
      forces: {q1: actuator:shoulder_motor, q2: joint:elbow}
"""


def test_cli_with_the_spec_section(tmp_path, capsys):
    spec = _spec_with_section(tmp_path, SECTION)
    rc, out, err = _cli(["simulate", str(spec), "--plant", "mujoco", "--controller", "c", "--t-final", "0.2",
                         "--no-plots", "--out", str(tmp_path / "out")], capsys)
    assert rc == 0, err
    assert "mujoco RK4" in out and "plant: MuJoCo" in out and "2 step(s) of 0.0001 s" in out
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["plant"] == "mujoco" and s["mujoco"]["model"] == str(tmp_path / "arm_real.xml")
    assert s["mujoco"]["map"]["forces"] == {"q1": "actuator:shoulder_motor", "q2": "joint:elbow"}
    assert s["completed"] and s["steps"] == 1000
    # without --plant the spec's section is only configuration: the built-in plant runs
    rc, out, err = _cli(["simulate", str(spec), "--t-final", "0.01", "--no-plots", "--out", str(tmp_path / "b")],
                        capsys)
    assert rc == 0 and "rk4" in out and "plant: MuJoCo" not in out
    assert "plant" not in json.loads((tmp_path / "b" / "summary.json").read_text())


def test_cli_mjcf_replaces_the_model_keeps_the_map(tmp_path, capsys):
    spec = _spec_with_section(tmp_path, SECTION.replace("arm_real.xml", "missing.xml"))
    args = ["simulate", str(spec), "--t-final", "0.01", "--no-plots", "--out", str(tmp_path / "out")]
    rc, _, err = _cli(args + ["--plant", "mujoco"], capsys)
    assert rc == 2 and f"MuJoCo model {tmp_path / 'missing.xml'}: no such file" in err
    rc, _, err = _cli(args + ["--mjcf", str(REAL_XML)], capsys)
    assert rc == 0, err
    rc, _, err = _cli(args + ["--mjcf", str(ARM_XML)], capsys)  # joints q1, q2: the spec's map names others
    assert rc == 2 and "simulation.mujoco.map.coordinates.q1: coordinate q1: the model has no joint 'shoulder'" in err


@pytest.mark.parametrize("section, where, message", [
    (SECTION.replace("q2: joint:elbow}", "q2: joint:knee}"), "coordinates.q2",
     "coordinate q2: the model has no joint 'knee' (its joints: shoulder, elbow)"),
    (SECTION.replace("q2: joint:elbow}", "q2: joint:shoulder}"), "coordinates.q2",
     "coordinates q1 and q2 both map to MuJoCo dof 0 (joint:shoulder)"),
    (SECTION.replace("q1: actuator:shoulder_motor", "q1: actuator:hip"), "forces.q1",
     "force q1: the model has no actuator 'hip'"),
    (SECTION.replace("q2: joint:elbow}\n", "q3: joint:elbow}\n", 1), "coordinates.q3",
     "unknown key 'q3' (expected one of: q1, q2)"),
    (SECTION.replace("q1: joint:shoulder", "q1: 'joint shoulder'"), "coordinates.q1",
     "'joint shoulder' is not a MuJoCo state"),
    (SECTION.replace("q1: actuator:shoulder_motor", "q1: body:forearm:x"), "forces.q1",
     "'body:forearm:x' is not a MuJoCo force"),
    (SECTION.replace("forces: {q1:", "forces: {q9:"),
     "forces.q9", "map.forces: 'q9' is not a coordinate of the spec (q1, q2)"),
])
def test_cli_map_errors_name_the_line(tmp_path, capsys, section, where, message):
    spec = _spec_with_section(tmp_path, section)
    rc, _, err = _cli(["simulate", str(spec), "--plant", "mujoco", "--t-final", "0.01", "--no-plots",
                       "--out", str(tmp_path / "out")], capsys)
    lines = spec.read_text().splitlines()
    key = where.rsplit(".", 1)[1]
    line = next(i + 1 for i, t in enumerate(lines) if (("coordinates:" in t) if where.startswith("coord")
                                                        else ("forces:" in t)) and f"{key}:" in t)
    assert rc == 2 and f"{spec}:{line}:" in err and f"simulation.mujoco.map.{where}: " in err, err
    assert message in err, err
    assert not (tmp_path / "out").exists()


def test_derive_and_check_are_unaffected_by_the_section(tmp_path, capsys):
    spec = _spec_with_section(tmp_path, SECTION)
    for verb in (["derive", "--check"], ["check"]):
        rc, out, err = _cli(verb + [str(spec)], capsys)
        assert rc == 0, err
    rc, with_section, _ = _cli(["derive", "--format", "json", str(spec)], capsys)
    rc2, without, _ = _cli(["derive", "--format", "json", str(ARM_SPEC)], capsys)
    assert rc == rc2 == 0 and with_section == without


def test_cli_plant_flags(tmp_path, capsys):
    base = ["simulate", str(ARM_SPEC), "--t-final", "0.01", "--no-plots", "--out", str(tmp_path / "out")]
    rc, _, err = _cli(base + ["--plant", "mujoco"], capsys)
    assert rc == 2 and "needs a model: --mjcf MODEL.xml, or simulation.mujoco.model" in err
    rc, _, err = _cli(base + ["--plant", "builtin", "--mjcf", str(ARM_XML)], capsys)
    assert rc == 2 and "--mjcf is for the MuJoCo plant" in err
    rc, _, err = _cli(base + ["--mjcf", str(ARM_XML), "--integrator", "rk45"], capsys)
    assert rc == 2 and "own integrator" in err
    rc, _, err = _cli(base + ["--mjcf", str(REAL_XML)], capsys)
    assert rc == 2 and "coordinate 'q1' is not mapped" in err and "its joints: shoulder, elbow" in err
