"""Status flags, rank-loss fallback, reproducible output, stale generated/ and packaging."""
from __future__ import annotations

import subprocess
import sys
import zipfile

import numpy as np
import pytest

import ukgen
from conftest import ROOT, SPECS, spec_ids
from reference_controller import ReferenceController
from ukgen.codegen.build import generate_files
from ukgen.symbolic.casadi_check import relative_error
from ukgen.codegen.runtime import CController, load_numpy_module

PAPER = ROOT / "specs" / "zhu_yang_2022.yaml"


@pytest.fixture(scope="module")
def paper(generated):
    folder = generated(PAPER)
    return (load_numpy_module(folder / "zhu_yang_2022_numpy.py"), CController(folder / "zhu_yang_2022.c"),
            ReferenceController(ukgen.derive_file(PAPER)))


def _both(paper, *args):
    npm, cc, _ = paper
    a = npm.control(*args)
    b = cc.control(*args)
    assert a[3] == b[3]
    return a, b


def test_rank_loss_at_arrival_centre(paper):
    """Robot 1 exactly at its arrival centre: that row of A vanishes; regularised and flagged, finite,
    equal to the pseudo-inverse solution of the row-equilibrated system."""
    npm, _, ref = paper
    p = npm.default_params()
    q = [p["xb1"], p["yb1"], 2.0, 2.5]
    qd = [0.3, -0.2, 0.1, 0.4]
    (tn, bn, an, sn), (tc, *_rest) = _both(paper, 0.3, q, qd, [5.0])
    assert sn == npm.STATUS_RANK_LOSS_AMA | npm.STATUS_RANK_LOSS_AAT | npm.STATUS_ILL_CONDITIONED
    assert np.all(np.isfinite(tn))
    tr, br, ar = ref.control(0.3, q, qd, [5.0])
    assert relative_error(tr, tn) < 1e-8  # Tikhonov mu = DAMPING = 1e-10 in equilibrated units
    assert relative_error(tn, tc) < 1e-12


def test_near_singular_is_bounded(paper):
    """1e-9 from the centre (the row at ~3e-7 of its floor) the exact pinv force explodes; the
    regularised solve stays bounded and says so. Where the equilibrated pivot lies between
    RANK_TOL and COND_TOL the exact force is used, flagged ILL_CONDITIONED only."""
    npm, _, ref = paper
    p = npm.default_params()
    qd = [0.3, -0.2, 0.1, 0.4]
    q = [p["xb1"] + 1e-9, p["yb1"], 2.0, 2.5]
    (tn, _, _, sn), _ = _both(paper, 0.3, q, qd, [5.0])
    tr, _, _ = ref.control(0.3, q, qd, [5.0])
    assert sn & npm.STATUS_RANK_LOSS_AAT and sn & npm.STATUS_RANK_LOSS_AMA
    assert np.linalg.norm(tn) < 1e-3 * np.linalg.norm(tr)
    # the arrival row is 2 (p - centre): its equilibrated diagonal is (2 e / ROW_SCALE)^2
    e = 0.5 * npm.ROW_SCALE[1] * (npm.RANK_TOL * npm.COND_TOL) ** 0.25
    q = [p["xb1"] + e, p["yb1"], 2.0, 2.5]
    (tn, _, _, sn), _ = _both(paper, 0.3, q, qd, [5.0])
    assert sn == npm.STATUS_ILL_CONDITIONED
    assert relative_error(ref.control(0.3, q, qd, [5.0])[0], tn) < 1e-6


def test_outside_band_and_nonfinite(paper):
    npm, _, _ = paper
    (t1, b1, a1, s1), _ = _both(paper, 0.0, [1.0, 1.0, 1.0, 1.0], [0, 0, 0, 0], [5.0])  # robots coincide: d = 0
    assert s1 == npm.STATUS_OUTSIDE_DOMAIN and not t1.any() and not b1.any()
    (t2, _, _, s2), _ = _both(paper, 0.0, [1.0, 5.0, 2.0, float("nan")], [0, 0, 0, 0], [5.0])
    assert s2 == npm.STATUS_NONFINITE_INPUT and not t2.any()
    (t3, _, _, s3), _ = _both(paper, float("inf"), [1.0, 5.0, 2.0, 2.0], [0, 0, 0, 0], [5.0])
    assert s3 == npm.STATUS_NONFINITE_INPUT
    (t4, _, _, s4), _ = _both(paper, 0.0, [1.0, 5.0, 2.0, 2.0], [0, 0, 0, 0], [float("nan")])
    assert s4 == npm.STATUS_NONFINITE_INPUT
    bad_mass = {"m1": -1.0}
    a = npm.control(0.0, [1.0, 5.0, 2.0, 2.0], [0, 0, 0, 0], [5.0], bad_mass)
    b = paper[1].control(0.0, [1.0, 5.0, 2.0, 2.0], [0, 0, 0, 0], [5.0], bad_mass)
    assert a[3] == b[3] == npm.STATUS_MASS_NOT_PD


def test_step_advances_alpha(paper):
    npm, cc, _ = paper
    q, qd = [1.0, 5.0, 2.0, 2.0], [1.0, 1.0, 0.5, 1.0]
    tau, beta, ahd, st = npm.control(0.0, q, qd, [5.0])
    tau2, beta2, alpha2, st2 = cc.step(0.0, 1e-3, q, qd, [5.0])
    assert st == st2 == 0
    np.testing.assert_allclose(alpha2, 5.0 + 1e-3 * ahd, rtol=1e-14)
    np.testing.assert_allclose(tau2, tau, rtol=1e-12)


@pytest.mark.parametrize("spec", SPECS, ids=spec_ids())
def test_output_is_deterministic(spec):
    a = generate_files(spec, precision="double")
    b = generate_files(spec, precision="double")
    assert a == b
    for name, text in a.items():
        assert "ukgen " + ukgen.__version__ in text
        assert ukgen.load_spec(spec).sha256 in text


def test_generated_folder_is_up_to_date():
    """generated/ is committed; this fails when a spec or the generator changed without `ukgen build`."""
    res = subprocess.run([sys.executable, "-m", "ukgen", "build", "--check", *map(str, SPECS)],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    for spec in SPECS:
        assert (ROOT / "generated" / ukgen.load_spec(spec).name).is_dir()


def test_check_detects_stale(tmp_path):
    from ukgen.codegen.build import build

    folder, _ = build(PAPER, tmp_path)
    c_file = folder / "zhu_yang_2022.c"
    c_file.write_text(c_file.read_text() + "/* edited */\n")
    res = subprocess.run([sys.executable, "-m", "ukgen", "build", "--check", "-o", str(tmp_path), str(PAPER)],
                         capture_output=True, text=True)
    assert res.returncode == 1
    assert "stale" in res.stderr and "edited" in res.stderr


def test_wheel_ships_templates(tmp_path):
    """A non-editable install has the templates: build the wheel, install it elsewhere, generate code."""
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                          "-w", str(tmp_path / "w"), str(ROOT)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    wheel = next((tmp_path / "w").glob("ukgen-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for t in ("c/NAME.c.jinja", "c/NAME.h.jinja", "numpy/NAME_numpy.py.jinja", "casadi/NAME_casadi.c.jinja"):
        assert f"ukgen/templates/{t}" in names
    target = tmp_path / "site"
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    code = ("import ukgen, ukgen.codegen.build; assert ukgen.__file__.startswith(%r); "
            "print(sorted(ukgen.codegen.build.generate_files(%r)))") % (str(target), str(PAPER))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                         env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"})
    assert res.returncode == 0, res.stderr
    assert "zhu_yang_2022.c" in res.stdout


def test_cli_bad_spec_exits_cleanly(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(PAPER.read_text().replace("upper: R_max", "upper: Rr"))
    res = subprocess.run([sys.executable, "-m", "ukgen", "build", "-o", str(tmp_path), str(bad)],
                         capture_output=True, text=True)
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert f"{bad}:" in res.stderr and "constraints[0].band.upper: unknown symbol 'Rr'" in res.stderr


def test_readme_quick_start_matches_ci():
    """The README opens with two commands; CI runs the same pytest command."""
    import re

    text = (ROOT / "README.md").read_text()
    m = re.search(r"## Quick start\s+```bash\n(.*?)```", text, re.S)
    assert m, "README has no Quick start bash block"
    commands = [line for line in m.group(1).splitlines() if line.strip()]
    assert len(commands) == 2
    assert "ukgen build specs/zhu_yang_2022.yaml" in commands[0]
    test_cmd = commands[1].split("&&")[-1].strip()
    assert "pytest" in test_cmd
    ci = (ROOT / ".ci" / "run").read_text()
    assert test_cmd in ci


def test_nonsmooth_functions(tmp_path):
    """abs, sign, min, max in constraints: derivatives exist almost everywhere, code compiles,
    SymPy agrees with CasADi (fabs/fmin/fmax there) and C agrees with NumPy."""
    from ukgen.codegen.build import build
    from ukgen.symbolic.casadi_check import check_against_casadi, valid_states

    text = (ROOT / "specs" / "coupled_carts.yaml").read_text().replace(
        "h: x - a*sin(w*t)", "h: 'max(x, 0.1*x) + 0.01*sign(s) + 0.1*abs(s) - min(a, 2*a)*sin(w*t)'")
    spec = tmp_path / "nonsmooth.yaml"
    spec.write_text(text)
    d = ukgen.derive_file(spec)
    assert check_against_casadi(d, 200).worst <= 1e-10
    folder, _ = build(spec, tmp_path)
    npm = load_numpy_module(folder / "coupled_carts_numpy.py")
    cc = CController(folder / "coupled_carts.c")
    assert not hasattr(npm, "_control_floats")  # Python's min/max/sign treat NaN differently
    for t, q, qd in valid_states(d, 100, 3):
        a = npm.control(t, q, qd, [1.0, 1.0])
        b = cc.control(t, q, qd, [1.0, 1.0])
        assert a[3] == b[3]
        assert relative_error(a[0], b[0]) <= 1e-12


def test_symbolic_mass_inverse_checks_definiteness(generated):
    """coupled_carts: constant coupled Mb inverted symbolically; with m2 < 0 it is indefinite
    (det = m1 m2 < 0) and both backends say MASS_NOT_PD instead of returning a force."""
    spec = ROOT / "specs" / "coupled_carts.yaml"
    folder = generated(spec)
    npm = load_numpy_module(folder / "coupled_carts_numpy.py")
    cc = CController(folder / "coupled_carts.c")
    from ukgen.codegen.build import plan_for

    assert plan_for(spec).mass_mode == "symbolic"
    args = (0.3, [0.2, 0.1], [0.0, 0.0], [1.0, 1.0], {"m2": -0.5})
    assert npm.control(*args)[3] == cc.control(*args)[3] == npm.STATUS_MASS_NOT_PD
    assert npm.control(*args[:4])[3] == 0


def test_huge_finite_inputs_are_not_called_nonfinite(paper, generated):
    """The C tests the sum of the state first; a sum that overflows although every value is finite
    must not be reported as a non-finite input (each value is then tested on its own)."""
    import re

    from test_printers import _evaluate

    npm, _, _ = paper
    q, qd = [1.7e308, 5.0, 2.0, 2.0], [1.7e308, 0.0, 0.0, 0.0]
    in_sum = re.findall(r"_real sum = (.*);", (generated(PAPER) / "zhu_yang_2022.c").read_text())[0]
    names = {"t": 0.0, "alpha_hat_0": 5.0} | {f"q_{j}": x for j, x in enumerate(q)} | {f"qd_{j}": x for j, x in enumerate(qd)}
    assert _evaluate(re.sub(r"(\w+)\[(\d+)\]", r"\1_\2", in_sum), names) == float("inf")  # the fast test fires
    (t, _, _, s), _ = _both(paper, 0.0, q, qd, [5.0])
    assert not s & npm.STATUS_NONFINITE_INPUT and s & npm.STATUS_OUTSIDE_DOMAIN and not t.any()


def test_huge_finite_outputs_are_stored(paper, generated):
    """Outputs near the largest double whose sum, as the emitted C adds them, overflows: finite, so
    stored and not flagged, in C as in NumPy (the C then tests each value on its own)."""
    import re

    from test_printers import _evaluate

    npm, cc, _ = paper
    source = (generated(PAPER) / "zhu_yang_2022.c").read_text()
    out_sum = re.findall(r"_real sum = (.*);", source)[-1]  # the output test (the last one)
    assert "tau_0" in out_sum
    rng = np.random.default_rng(3)
    big = float(np.finfo(float).max)
    for _ in range(2000):
        q = [float(x) for x in np.array([1.0, 5.0, 2.0, 2.0]) + rng.uniform(-0.3, 0.3, 4)]
        qd = [float(x) for x in rng.uniform(-1, 1, 4)]
        t0, t1 = (np.array(npm.control(0.0, q, qd, [5.0], {"kappa": kap})[0]) for kap in (0.0, 1.0))
        v = t0 - t1  # tau = p1 - (kappa + robust) v
        kappa, k2 = rng.uniform(0.5, 0.99) * big / np.abs(v).max(), rng.choice([-1, 1]) * rng.uniform(0.5, 0.99) * big / 5
        expect = t0 - kappa * v
        (tn, bn, an, sn) = npm.control(0.0, q, qd, [5.0], {"kappa": kappa, "k2": k2})
        values = {f"tau_{j}": float(x) for j, x in enumerate(expect)} | {"alpha_hat_dot_0": float(an[0])}
        if sn == 0 and np.all(np.isfinite(expect)) and not np.isfinite(_evaluate(out_sum, values)):
            break
    else:
        pytest.fail("no case where the output sum overflows")
    tc, bc, ac, sc = cc.control(0.0, q, qd, [5.0], {"kappa": kappa, "k2": k2})
    assert sc == 0
    assert relative_error(expect, tc) < 1e-12 and relative_error(tn, tc) < 1e-12
    assert relative_error(an, ac) < 1e-12 and relative_error(bn, bc) < 1e-12
