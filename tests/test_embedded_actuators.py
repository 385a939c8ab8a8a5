"""Embedded readiness of specs with ``actuators`` (issue 17): the six-argument control signature
``NAME_control(..., u[], tau[], beta[], alpha_hat_dot[])`` on a Cortex-M4F (QEMU mps2-an386), the
embed-check report, the host sanitizer build, cppcheck, and the ctypes runtime's batch path.

References: the host NumPy module (double; a separate emitter), the host C build, and for
``unicycle_circle`` the input matrix B written here from the robot's geometry (not from ukgen).
Tests skip only when a tool is absent (the reason names the tool and its Debian package).
"""
from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import ukgen
from ukgen.embedded.support.testprog import generate_test_program, parse_output, rounded
from ukgen.symbolic.casadi_check import valid_states

from test_embedded import ARM, need, rel

ROOT = Path(__file__).resolve().parent.parent
WHEELED = ROOT / "specs" / "wheeled"
SPECS = ("unicycle_circle", "unicycle_triangle", "diffdrive_mixed")
#: QEMU vs the host C of the same precision (same source, other compiler and libm)
TOL_HOST = {"float": 1e-4, "double": 1e-12}
#: QEMU vs the host NumPy module (double) at the same (rounded) inputs
TOL_NUMPY = {"float": 1e-3, "double": 1e-9}
SATURATED, UNREALISABLE = 64, 128
ZEROING = 4 | 8 | 16 | 32
NSTATES = 6  # random valid states per spec, plus 3 near the initial state


@pytest.fixture(scope="module")
def system():
    cache: dict[str, ukgen.System] = {}

    def get(name: str) -> ukgen.System:
        if name not in cache:
            cache[name] = ukgen.load(WHEELED / f"{name}.yaml")
        return cache[name]

    return get


@pytest.fixture(scope="module")
def sources(system, tmp_path_factory):
    """(spec, precision) -> folder with NAME.c, NAME.h and NAME_numpy.py."""
    cache: dict[tuple[str, str], Path] = {}

    def get(name: str, precision: str) -> Path:
        if (name, precision) not in cache:
            d = tmp_path_factory.mktemp(f"act-{name}-{precision}")
            for fn, text in system(name).generate(precision=precision).items():
                (d / fn).write_text(text, encoding="utf-8")
            cache[name, precision] = d
        return cache[name, precision]

    return get


def c_files(folder: Path) -> dict[str, str]:
    return {p.name: p.read_text(encoding="utf-8") for p in folder.iterdir() if p.suffix in (".c", ".h")}


@pytest.fixture(scope="module")
def states(system):
    """Random valid states (mostly SATURATED for the low-limit formations) and three near the
    spec's initial state (unsaturated for unicycle_circle)."""
    cache: dict[str, list] = {}

    def get(name: str) -> list:
        if name not in cache:
            s = system(name)
            st = valid_states(s.derive(), NSTATES)
            sim = s.model().spec.simulation
            q0 = np.array(sim.q0, dtype=float)
            qd0 = np.array(sim.qd0, dtype=float) if sim.qd0 is not None else np.zeros_like(q0)
            rng = np.random.default_rng(17)
            st += [(0.1 * k, q0 + 0.01 * rng.normal(size=q0.size), qd0 + 0.01 * rng.normal(size=q0.size))
                   for k in range(3)]
            cache[name] = st
        return cache[name]

    return get


@pytest.fixture(scope="module")
def qemu(sources, states):
    """(spec, precision) -> the test program's output on QEMU at the spec's states."""
    cache: dict[tuple[str, str], object] = {}

    def get(name: str, precision: str):
        if (name, precision) not in cache:
            need(*ARM, "qemu-system-arm")
            from ukgen.embedded.build import run_on_qemu

            cache[name, precision] = run_on_qemu(None, precision, states(name), files=c_files(sources(name, precision)))
        return cache[name, precision]

    return get


def host_c(folder: Path, name: str):
    need("gcc")
    from ukgen.codegen.runtime import CController

    return CController(folder / f"{name}.c")


def numpy_module(folder: Path, name: str):
    from ukgen.codegen.runtime import load_numpy_module

    return load_numpy_module(folder / f"{name}_numpy.py")


# --------------------------------------------------------------------------- QEMU vs host NumPy and host C


@pytest.mark.parametrize("precision", ["float", "double"])
@pytest.mark.parametrize("name", SPECS)
def test_qemu_actuators_agree_with_host(name, precision, sources, states, qemu):
    """u and tau on the Cortex-M4F against the host NumPy module (double) and the host C build of the
    same precision, at the inputs as the target sees them (float32-rounded for float); the status
    bits agree with the host C at every state; NAME_step returns the same u as NAME_control; the
    limits hold exactly and a SATURATED state has an input at its limit (within a rounding)."""
    d = sources(name, precision)
    npm = numpy_module(d, name)  # the NumPy module is double whatever the C precision
    hc = host_c(d, name)
    st = states(name)
    out = qemu(name, precision)
    assert out.states == len(st) and out.u is not None and out.u.shape == (len(st), npm.NU)
    np.testing.assert_array_equal(out.values["step_u"], out.u)  # NAME_step = NAME_control + the alpha update
    from ukgen.embedded.check import _workspace_mismatches

    assert "ws_u" in out.values and _workspace_mismatches(out) == []  # NAME_control_ws / NAME_step_ws agree
    limits = np.array([rounded(v, precision) for v in npm.LIMITS])
    compared = 0
    for i, (t, q, qd) in enumerate(st):
        r = np.array([rounded(v, precision) for v in (t, *q, *qd)])
        tq, qq, qdq = r[0], r[1:1 + npm.NQ], r[1 + npm.NQ:]
        alpha = out.values["alpha"][i]
        s_t = int(out.control_status[i])
        u_h, tau_h, _, _, s_h = hc.control(tq, qq, qdq, alpha)
        assert s_h == s_t, f"state {i}: status {s_t} on the target, {s_h} on the host C"
        assert np.all(np.abs(out.u[i]) <= limits), f"state {i}: |u| {np.abs(out.u[i])} above {limits}"
        if s_t & ZEROING:
            assert not out.u[i].any() and not out.tau[i].any()
            continue
        if precision == "double" or s_t & ~SATURATED == 0:  # float and ill-conditioned: libm rounding amplified
            assert rel(out.u[i], u_h) <= TOL_HOST[precision] and rel(out.tau[i], tau_h) <= TOL_HOST[precision], \
                f"state {i} (status {s_t}): target vs host C ({precision}) differ"
        if s_t & SATURATED:  # s u_j for the input that set s = u_max_j / |u_j|: the limit within a rounding
            eps = float(np.finfo(np.float32 if precision == "float" else np.float64).eps)
            assert np.max(np.abs(out.u[i]) / limits) >= 1 - 4 * eps, f"state {i}: SATURATED but no input at its limit"
        u_n, tau_n, _, _, s_n = npm.control(tq, qq, qdq, alpha)
        if s_n != s_t:
            assert precision == "float", f"state {i}: status {s_t} on the target, {s_n} in NumPy"
            continue  # float rank loss / ill-conditioning: not comparable with the double result
        if precision == "float" and s_t & ~SATURATED:
            continue  # ILL_CONDITIONED / RANK_LOSS / UNREALISABLE in float: no accuracy promise
        compared += 1
        assert rel(out.tau[i], tau_n) <= TOL_NUMPY[precision], f"state {i}: tau {rel(out.tau[i], tau_n):.2e}"
        assert rel(out.u[i], u_n) <= TOL_NUMPY[precision], f"state {i}: u {rel(out.u[i], u_n):.2e}"
    assert compared >= len(st) // 2, f"only {compared} of {len(st)} states comparable"


@pytest.mark.parametrize("precision", ["float", "double"])
def test_qemu_allocation_against_hand_B(precision, states, qemu):
    """unicycle_circle on the target: B u + A_n^T lambda = tau at the unsaturated states, with B from
    the robot's geometry written here (wheel radius 0.05, half axle 0.12) and A_n the target's own
    no-slip row; lambda by least squares on the one column A_n^T."""
    name, rw, b = "unicycle_circle", 0.05, 0.12
    st = states(name)
    out = qemu(name, precision)
    tol = {"float": 1e-4, "double": 1e-11}[precision]
    unsaturated = 0
    for i, (_, q, _) in enumerate(st):
        if int(out.control_status[i]) != 0:
            continue
        unsaturated += 1
        th = rounded(q[2], precision)
        B = np.array([[np.cos(th) / rw, np.cos(th) / rw], [np.sin(th) / rw, np.sin(th) / rw], [b / rw, -b / rw]])
        An = out.values["A"][i].reshape(3, 3)[0]
        np.testing.assert_allclose(An, [np.sin(th), -np.cos(th), 0.0], atol=1e-6 if precision == "float" else 1e-15)
        r = out.tau[i] - B @ out.u[i]
        lam = float(An @ r / (An @ An))
        assert np.linalg.norm(r - lam * An) <= tol * np.linalg.norm(out.tau[i]), f"state {i}"
    assert unsaturated >= 3


# --------------------------------------------------------------------------- embed-check


def test_embed_check_cli_actuators_json(capsys):
    """The CLI on an actuator spec (float): OK, u compared with the double C and the NumPy module,
    every entry point's stack bounded and the measured depth within the bound."""
    need(*ARM, "qemu-system-arm")
    from ukgen.cli.main import main

    rc = main(["embed-check", str(WHEELED / "unicycle_circle.yaml"), "--json", "--states", "4"])
    rep = json.loads(capsys.readouterr().out)
    assert rc == 0 and rep["ok"], rep["errors"]
    assert rep["inputs"] == 2 and rep["qemu_states"] == 4 and rep["host_status_agrees"]
    assert 0 <= rep["float_u_error_worst"] <= 1e-3 and 0 <= rep["float_error_worst"] <= 1e-3
    assert rep["numpy_states"] >= 1 and rep["numpy_u_error_worst"] <= 1e-3
    assert rep["work_size"] > 0 and rep["work_bytes"] == 4 * rep["work_size"]
    entries = {s["entry"] for s in rep["stack"]}
    assert {f"unicycle_circle_{e}" for e in ("control", "step", "constraints", "control_ws", "step_ws")} == entries
    for s in rep["stack"]:
        assert s["bytes"] and not s["problems"] and 0 < s["measured"] <= s["bytes"], s


def test_embed_check_double_actuators_table(sources, states):
    """The double image (larger than 16 kB: objdump labels addresses inside libgcc with the linker's
    STACK_SIZE symbol, which the call graph once took for a callee) has bounded stacks, and the
    table reports the comparison of u with the NumPy module."""
    need(*ARM, "qemu-system-arm")
    from ukgen.embedded.check import embed_check, format_report

    name = "unicycle_circle"
    d = sources(name, "double")
    files = {**c_files(d), f"{name}_numpy.py": (d / f"{name}_numpy.py").read_text(encoding="utf-8")}
    rep = embed_check(None, "double", files=files, states=states(name)[:3])
    text = format_report(rep)
    assert not rep.errors, text
    assert all(s.bytes and s.measured and s.measured <= s.bytes for s in rep.stack), text
    assert rep.inputs == 2 and rep.numpy_states == 3 and rep.numpy_u_error_worst <= 1e-9
    assert "Host NumPy module (double) at the same inputs, 3 states" in text and ", u " in text
    assert f"Workspace {name.upper()}_WORK_SIZE = {rep.work_size} reals ({8 * rep.work_size} bytes)" in text
    assert "embed-check: OK" in text


def test_workspace_mismatch_is_reported(qemu):
    """The comparison of the _ws variants with control/step finds a changed value or status."""
    import copy

    from ukgen.embedded.check import _workspace_mismatches

    out = copy.deepcopy(qemu("unicycle_circle", "double"))
    out.values["ws_u"][1, 0] = np.nextafter(out.values["ws_u"][1, 0], np.inf)
    out.status["step_ws_status"][0] ^= 2
    found = _workspace_mismatches(out)
    assert any(m.startswith("ws_u differs from u") and "[1]" in m for m in found), found
    assert any(m.startswith("step_ws_status differs from step_status") and "[0]" in m for m in found), found


def test_branch_target_resolved_by_address():
    """A branch inside a function that objdump labels with an absolute symbol (STACK_SIZE = 0x4000)
    is not a call; a bl to another function still is."""
    from ukgen.embedded.analysis import parse_disassembly

    listing = """
00003f00 <__adddf3>:
    3f00:	push	{r4, r5, lr}
    3f02:	blt.w	4114 <STACK_SIZE+0x114>
    3f06:	cbz	r3, 4120 <STACK_SIZE+0x120>
    3f08:	bl	4200 <g>
    4114:	pop	{r4, r5, pc}

00004200 <g>:
    4200:	bx	lr
"""
    g = parse_disassembly(listing)
    assert g.calls["__adddf3"] == {"g"}
    assert "STACK_SIZE" not in g.frames and not any("STACK_SIZE" in c for c in g.calls.values())


# --------------------------------------------------------------------------- the test program


def test_test_program_refuses_a_mismatched_header(sources, states, tmp_path):
    """Generated without nu for a header with NAME_NU, the program does not compile (an #error that
    says why), instead of calling control with the four-output signature."""
    need("gcc")
    name = "unicycle_circle"
    d = sources(name, "double")
    (tmp_path / "main.c").write_text(generate_test_program(name, "double", states(name)[:1], 3, 1), encoding="utf-8")
    res = subprocess.run(["gcc", "-std=c99", "-DUKGEN_HOST", "-I", str(d), "-c", str(tmp_path / "main.c"),
                          "-o", str(tmp_path / "main.o")], capture_output=True, text=True, timeout=60)
    assert res.returncode != 0 and "has actuators (UNICYCLE_CIRCLE_NU)" in res.stderr, res.stderr
    wrong = generate_test_program(name, "double", states(name)[:1], 3, 1, nu=3)
    (tmp_path / "main.c").write_text(wrong, encoding="utf-8")
    res = subprocess.run(["gcc", "-std=c99", "-DUKGEN_HOST", "-I", str(d), "-c", str(tmp_path / "main.c"),
                          "-o", str(tmp_path / "main.o")], capture_output=True, text=True, timeout=60)
    assert res.returncode != 0 and "ukgen_check_nu" in res.stderr


@pytest.mark.parametrize("precision", ["double", "float"])
def test_sanitizers_clean_actuators(precision, sources, states, tmp_path):
    """The actuator program under ASan/UBSan on the host: clean, and the same u as the host C."""
    need("gcc")
    name = "unicycle_circle"
    d = sources(name, precision)
    st = states(name)
    hc = host_c(d, name)
    (tmp_path / "driver.c").write_text(generate_test_program(name, precision, st, hc.NQ, hc.NALPHA, nu=hc.NU,
                                                             workspace=True), encoding="utf-8")
    exe = tmp_path / "driver"
    cmd = ["gcc", "-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-Werror", "-fno-omit-frame-pointer",
           "-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-DUKGEN_HOST", "-I", str(d),
           str(tmp_path / "driver.c"), str(d / f"{name}.c"), "-lm", "-o", str(exe)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0"})
    assert run.returncode == 0 and "runtime error" not in run.stderr and "Sanitizer" not in run.stderr, run.stderr
    out = parse_output(run.stdout, precision)
    np.testing.assert_array_equal(out.values["ws_u"], out.u)  # NAME_control_ws with a NaN-filled buffer
    for i, (t, q, qd) in enumerate(st):
        r = np.array([rounded(v, precision) for v in (t, *q, *qd)])
        u, tau, _, _, s = hc.control(r[0], r[1:1 + hc.NQ], r[1 + hc.NQ:], out.values["alpha"][i])
        assert s == out.control_status[i]
        assert rel(out.u[i], u) <= TOL_HOST[precision] and rel(out.tau[i], tau) <= TOL_HOST[precision]


# --------------------------------------------------------------------------- runtime: C batch path


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("name", ["unicycle_circle", "diffdrive_mixed"])
def test_c_controller_batch_actuators(name, precision, sources, system):
    """CController.control on a batch (trailing axis) of an actuator spec: (u, tau, beta, ahd, status)
    equal to the single-state C calls element by element, and to the NumPy module's batch (double:
    1e-12 relative; float: the NumPy double result within 1e-3 where the statuses agree)."""
    need("gcc")
    d = sources(name, precision)
    hc = host_c(d, name)
    npm = numpy_module(d, name)
    st = valid_states(system(name).derive(), 12)
    t = np.array([s[0] for s in st])
    q = np.stack([s[1] for s in st], axis=1)
    qd = np.stack([s[2] for s in st], axis=1)
    if precision == "float":
        t, q, qd = (x.astype(np.float32).astype(float) for x in (t, q, qd))
    alpha = hc.default_alpha()
    u, tau, beta, ahd, status = hc.control(t, q, qd, alpha)
    assert u.shape == (hc.NU, len(st)) and tau.shape == (hc.NQ, len(st)) and status.shape == (len(st),)
    for j in range(len(st)):
        one = hc.control(t[j], q[:, j], qd[:, j], alpha)
        for a, b in zip(one[:4], (u, tau, beta, ahd)):
            np.testing.assert_array_equal(a, b[:, j])
        assert one[4] == status[j]
    un, taun, _, _, sn = npm.control(t, q, qd, alpha)
    same = (sn == status) & (status & ~SATURATED == 0)
    assert same.sum() >= len(st) // 2
    tol = 1e-12 if precision == "double" else 1e-3
    for j in np.flatnonzero(same):
        assert rel(u[:, j], un[:, j]) <= tol and rel(tau[:, j], taun[:, j]) <= tol, j
    if precision == "double":
        assert (sn == status).all()
