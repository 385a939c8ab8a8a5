"""The generated C and NumPy controllers against each other and against independent references.

References: SymPy's own A, b, c, M, ... evaluated directly with a pinv-based
implementation of eqs. 16-23 (tests/reference_controller.py), and the same
controller built in CasADi and emitted by CasADi's code generator.
"""
from __future__ import annotations

import subprocess

import numpy as np
import pytest

import ukgen
from conftest import ROOT, SPECS, have, spec_ids
from reference_controller import ReferenceController
from ukgen.symbolic.casadi_check import relative_error, valid_states
from ukgen.codegen.runtime import CController, load_numpy_module

WARN = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror"]


def _states(d, regular: int, singularish: int, seed: int = 7):
    """Regular random valid states plus the worst-conditioned (A A^T) ones out of a larger draw."""
    base = valid_states(d, regular, seed)
    pool = valid_states(d, 20 * singularish, seed + 1)
    A_of = ukgen_constraints(d)
    conds = [np.linalg.cond(A_of(t, q, qd) @ A_of(t, q, qd).T) for t, q, qd in pool]
    order = np.argsort(conds)[::-1][:singularish]
    return base, [pool[i] for i in order], [conds[i] for i in order]


def ukgen_constraints(d):
    import sympy as sp

    pv = [d.model.parameters[k] for k in d.model.parameters]
    f = sp.lambdify([d.t, d.q, d.qd, [d.params[k] for k in d.model.parameters]], d.A, "numpy")
    return lambda t, q, qd: np.array(f(t, list(q), list(qd), pv), dtype=float)


def _alpha(d, rng):
    return np.array(d.model.spec.controller.alpha0) * rng.uniform(0.2, 3.0, len(d.model.spec.controller.alpha0))


@pytest.mark.parametrize("spec", SPECS, ids=spec_ids())
@pytest.mark.parametrize("cc", ["gcc", "clang"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_c_compiles_without_warnings(spec, cc, precision, generated, tmp_path):
    if not have(cc):
        pytest.skip(f"{cc} not installed (Debian package {cc})")
    folder = generated(spec, precision)
    flags = WARN + (["-Wdouble-promotion", "-Wfloat-conversion"] if precision == "float" else [])
    c_file = folder / f"{folder.name}.c"
    res = subprocess.run([cc, *flags, "-O2", "-c", str(c_file), "-o", str(tmp_path / "x.o")],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""


@pytest.mark.parametrize("spec", SPECS, ids=spec_ids())
def test_c_numpy_sympy_agree(spec, generated):
    """>= 1000 states plus the 100 worst-conditioned of a larger draw.

    C == NumPy to 1e-12 at unflagged states (same algorithm, different compilers), 1e-8 where the
    conditioning bits say rounding is amplified. Against the SymPy/pinv
    reference the bound is 1e-12 where cond(A A^T) <= 1e3, and cond * 1e-15 beyond: an
    ill-conditioned solve loses digits in any implementation, the reference's included.
    """
    d = ukgen.derive_file(spec)
    folder = generated(spec)
    npm = load_numpy_module(folder / f"{folder.name}_numpy.py")
    cc = CController(folder / f"{folder.name}.c")
    ref = ReferenceController(d)
    A_of = ukgen_constraints(d)
    regular, hard, _ = _states(d, 1000, 100)
    rng = np.random.default_rng(0)
    worst_c_np = 0.0
    worst_ratio = 0.0  # error / allowed error against the reference
    well = 0
    for t, q, qd in regular + hard:
        a = _alpha(d, rng)
        tn, bn, an, sn = npm.control(t, q, qd, a)
        tc, bc, ac, sc = cc.control(t, q, qd, a)
        assert sn == sc
        err_c_np = max(relative_error(tn, tc), relative_error(bn, bc), relative_error(an, ac))
        if sn & (3 | 256):  # regularised or ill conditioned: rounding amplified by up to 1/RANK_TOL
            assert err_c_np <= 1e-8, (sn, err_c_np)
        else:
            worst_c_np = max(worst_c_np, err_c_np)
        if sn & 3:  # the regularisation changes the solution by design; checked separately
            continue
        A = A_of(t, q, qd)
        cond = float(np.linalg.cond(A @ A.T))
        well += cond <= 1e3
        tr, br, ar = ref.control(t, q, qd, a)
        err = max(relative_error(tr, tn), relative_error(br, bn), relative_error(ar, an))
        worst_ratio = max(worst_ratio, err / max(1e-12, 1e-15 * cond))
    assert len(regular) >= 1000 and len(hard) >= 100
    assert well >= 500
    assert worst_c_np <= 1e-12, worst_c_np
    assert worst_ratio <= 1.0, worst_ratio


@pytest.mark.parametrize("spec", SPECS, ids=spec_ids())
def test_float_c_matches_double(spec, generated):
    d = ukgen.derive_file(spec)
    npm = load_numpy_module(generated(spec) / f"{generated(spec).name}_numpy.py")
    folder = generated(spec, "float")
    cf = CController(folder / f"{folder.name}.c")
    assert cf.precision == "float"
    rng = np.random.default_rng(1)
    worst = 0.0
    A_of = ukgen_constraints(d)
    n = 0
    for t, q, qd in valid_states(d, 1000, 11):
        A = A_of(t, q, qd)
        A = A / np.linalg.norm(A, axis=1, keepdims=True)  # the rank tests and LDL are row-scale invariant
        if np.linalg.cond(A) > 10:  # float loses ~cond^2 * 6e-8 in the k x k solves
            continue
        a = _alpha(d, rng)
        t32, q32, qd32, a32 = (np.asarray(x, np.float32).astype(float) for x in (t, q, qd, a))
        tn, bn, an, sn = npm.control(t32, q32, qd32, a32)
        tf, bf, af, sf = cf.control(t32, q32, qd32, a32)
        if sn != 0 or sf != 0:
            continue
        worst = max(worst, relative_error(tn, tf), relative_error(bn, bf))
        n += 1
    assert n >= 300
    assert worst <= 1e-4, worst


@pytest.mark.parametrize("spec", SPECS, ids=spec_ids())
def test_numpy_batch_equals_loop(spec, generated):
    d = ukgen.derive_file(spec)
    folder = generated(spec)
    npm = load_numpy_module(folder / f"{folder.name}_numpy.py")
    states = valid_states(d, 64, 3)
    T = np.array([s[0] for s in states])
    Q = np.array([s[1] for s in states]).T
    QD = np.array([s[2] for s in states]).T
    rng = np.random.default_rng(2)
    AL = np.array([_alpha(d, rng) for _ in states]).T
    tau, beta, ahd, st = npm.control(T, Q, QD, AL)
    A, b, c, cst = npm.constraints(T, Q, QD)
    assert tau.shape == (npm.NQ, len(states)) and st.shape == (len(states),)
    for i, (t, q, qd) in enumerate(states):
        t1, b1, a1, s1 = npm.control(t, q, qd, AL[:, i])
        assert s1 == st[i]
        np.testing.assert_allclose(tau[:, i], t1, rtol=1e-13, atol=1e-13 * np.abs(t1).max())
        np.testing.assert_allclose(beta[:, i], b1, rtol=1e-13, atol=1e-14)
        A1, bb1, c1, cs1 = npm.constraints(t, q, qd)
        np.testing.assert_allclose(A[:, :, i], A1, rtol=1e-13, atol=1e-14)
        assert cs1 == cst[i]


@pytest.mark.parametrize("spec", SPECS, ids=spec_ids())
def test_numpy_plain_float_path(spec, generated):
    """A single state runs in plain Python floats (``_control_floats``) when nothing unusual
    happens: it is taken at valid states and equals the batched code and the C there; at a
    non-finite input it declines and control() reports what the C does."""
    d = ukgen.derive_file(spec)
    folder = generated(spec)
    npm = load_numpy_module(folder / f"{folder.name}_numpy.py")
    cc = CController(folder / f"{folder.name}.c")
    rng = np.random.default_rng(4)
    taken = 0
    states = valid_states(d, 100, 5)
    for t, q, qd in states:
        a = _alpha(d, rng)
        fast = npm._control_floats(t, q, qd, a, None)
        tb, bb, ab, sb = npm.control(t, np.asarray(q)[:, None], np.asarray(qd)[:, None], np.asarray(a)[:, None])
        tc, bc, ac, sc = cc.control(t, q, qd, a)
        if fast is None:
            assert sb[0] != 0 or sc != 0
            continue
        taken += 1
        assert sb[0] == sc == fast[3] == 0
        for x, y in zip(fast[:3], (tb[:, 0], bb[:, 0], ab[:, 0])):
            np.testing.assert_allclose(x, y, rtol=1e-13, atol=1e-13 * max(np.abs(y).max(), 1e-300))
        assert relative_error(fast[0], tc) <= 1e-12
    assert taken >= 0.9 * len(states)
    t, q, qd = states[0]
    a = _alpha(d, rng)
    nan_q = np.where(np.arange(len(q)) == 0, np.nan, q)
    inf_qd = np.where(np.arange(len(q)) == len(q) - 1, np.inf, qd)
    for bq, bqd in ((nan_q, qd), (q, inf_qd)):
        assert npm._control_floats(t, bq, bqd, a, None) is None
        assert npm.control(t, bq, bqd, a)[3] == cc.control(t, bq, bqd, a)[3] == npm.STATUS_NONFINITE_INPUT


def test_numpy_plain_float_path_powers(tmp_path):
    """Fractional, symbolic and reciprocal-root powers, asin (whose derivative is a power -1/2),
    pi, a constant 2**(1/3), a 17-digit coefficient and 1e-20 (whose rational becomes huge
    integers): the C compiles with -Werror in double and float (no M_PI, no integer constants
    beyond 2^24, constants as correctly rounded literals); the plain-float path prints powers as
    the C does (pow with the exponent p/q, cbrt, sqrt), so it is bit-identical to the C; the
    batched NumPy code agrees to rounding."""
    from ukgen.codegen.build import build

    text = (ROOT / "specs" / "coupled_carts.yaml").read_text().replace(
        "h: x - a*sin(w*t)",
        "h: '(1 + x**2 + s**2)**(16/9) + 2**x + (1 + s**2)**a + asin(0.2*sin(x)) + (2 + sin(x))**(1/3)"
        " + 1e-20*s + 2**(1/3)*s + 0.10189544801599963*x - a*sin(w*t + pi/4)'")
    spec = tmp_path / "powers.yaml"
    spec.write_text(text)
    d = ukgen.derive_file(spec)
    folder, _ = build(spec, tmp_path)
    npm = load_numpy_module(folder / "coupled_carts_numpy.py")
    cc = CController(folder / "coupled_carts.c")
    ffolder, _ = build(spec, tmp_path / "f", targets=("c",), precision="float")
    for c_file in (folder / "coupled_carts.c", ffolder / "coupled_carts.c"):
        subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Wdouble-promotion", "-Werror", "-c",
                        str(c_file), "-o", str(tmp_path / "x.o")], check=True)
    taken = identical = 0
    for t, q, qd in valid_states(d, 300, 8):
        fast = npm._control_floats(t, q, qd, [1.0, 1.0], None)
        tc, bc, ac, sc = cc.control(t, q, qd, [1.0, 1.0])
        tb = npm.control(t, np.asarray(q)[:, None], np.asarray(qd)[:, None], np.ones((2, 1)))[0][:, 0]
        assert relative_error(tb, tc) <= 1e-12
        if fast is not None:
            taken += 1
            identical += bool(np.array_equal(fast[0], tc) and np.array_equal(fast[1], bc))
    assert taken >= 270 and identical == taken


def test_complex_constant_is_a_clear_error(tmp_path):
    """sqrt(-4) parses and differentiates, but no C or NumPy code can hold it: in a constraint a
    spec error at its line, elsewhere an error naming the spec file and the constant, never C
    that does not compile."""
    from ukgen.codegen.build import build
    from ukgen.core.errors import SpecError, UkgenError

    base = (ROOT / "specs" / "coupled_carts.yaml").read_text()
    spec = tmp_path / "complex.yaml"
    spec.write_text(base.replace("h: x - a*sin(w*t)", "h: x - a*sin(w*t) + sqrt(-4)*s"))
    with pytest.raises(SpecError, match="complex constant") as exc:
        build(spec, tmp_path)
    assert "complex.yaml:" in str(exc.value) and "constraints[0].servo" in str(exc.value)
    spec.write_text(base.replace("G: [0, ks*s]", "G: [0, ks*s + sqrt(-1)]"))
    # since the load-time initial-state checks (tests/test_spec_semantics.py) this is caught at its line
    with pytest.raises(UkgenError, match=r"complex.yaml(: the constant I is not a finite real number|"
                                         r":\d+:\d+: system\.G\[1\]: .*outside its domain)"):
        build(spec, tmp_path)


def test_numpy_parameter_zero_is_a_status_not_an_exception(generated):
    """m1 = 0 makes 1/m1 a division by zero of two Python floats: control() reports what the C
    reports (MASS_NOT_PD) instead of raising, on both NumPy paths."""
    spec = [s for s in SPECS if s.stem == "zhu_yang_2022"][0]
    folder = generated(spec)
    npm = load_numpy_module(folder / "zhu_yang_2022_numpy.py")
    cc = CController(folder / "zhu_yang_2022.c")
    q, qd = [3.0, 2.0, 4.5, 2.5], [0.1, 0.2, 0.3, 0.4]
    for params in ({"m1": 0.0}, {"m1": 5e-324}, {"lambda": 0.0}):
        sc = cc.control(0.0, q, qd, [5.0], params)[3]
        assert npm.control(0.0, q, qd, [5.0], params)[3] == sc
        assert npm.control(0.0, np.array(q)[:, None], np.array(qd)[:, None], np.array([[5.0]]), params)[3][0] == sc


def test_numpy_plain_float_path_declines_on_division_by_zero(generated):
    """Paper's spec with |p1 - p2| = r_min exactly: 1/(d - r_min^2) divides by zero, which raises
    in Python floats; the batched code then reports OUTSIDE_DOMAIN as the C does."""
    spec = [s for s in SPECS if s.stem == "zhu_yang_2022"][0]
    folder = generated(spec)
    npm = load_numpy_module(folder / "zhu_yang_2022_numpy.py")
    cc = CController(folder / "zhu_yang_2022.c")
    q, qd = [3.0, 2.0, 4.0, 2.0], [0.1, 0.2, 0.3, 0.4]
    assert npm._control_floats(0.0, q, qd, [5.0], None) is None
    assert npm.control(0.0, q, qd, [5.0])[3] == cc.control(0.0, q, qd, [5.0])[3] == npm.STATUS_OUTSIDE_DOMAIN


@pytest.mark.parametrize("spec", SPECS, ids=spec_ids())
def test_constraints_function_matches_sympy(spec, generated):
    from ukgen.symbolic.casadi_check import sympy_abc_function

    d = ukgen.derive_file(spec)
    folder = generated(spec)
    npm = load_numpy_module(folder / f"{folder.name}_numpy.py")
    cc = CController(folder / f"{folder.name}.c")
    sy = sympy_abc_function(d)
    p = np.array(list(d.model.parameters.values()))
    for t, q, qd in valid_states(d, 200, 5):
        A0, b0, c0 = sy(t, q, qd, p)
        for A, b, c, st in (npm.constraints(t, q, qd), cc.constraints(t, q, qd)):
            assert st == 0
            assert relative_error(A, A0) <= 1e-12
            assert relative_error(b, b0) <= 1e-12
            assert relative_error(c, c0) <= 1e-12


@pytest.mark.parametrize("spec", SPECS, ids=spec_ids())
def test_casadi_backend_agrees(spec, generated):
    d = ukgen.derive_file(spec)
    ours = generated(spec)
    npm = load_numpy_module(ours / f"{ours.name}_numpy.py")
    folder = generated(spec, "double", "casadi")
    ca_c = CController(folder / f"{d.model.name}_casadi.c", defaults=npm.default_params())
    rng = np.random.default_rng(4)
    worst = 0.0
    for t, q, qd in valid_states(d, 300, 9):
        a = _alpha(d, rng)
        tn, bn, an, sn = npm.control(t, q, qd, a)
        if sn:
            continue
        tc, bc, ac, _ = ca_c.control(t, q, qd, a)
        worst = max(worst, relative_error(tn, tc), relative_error(bn, bc), relative_error(an, ac))
    assert worst <= 1e-10, worst


@pytest.mark.parametrize("robots,topology", [(3, "ring"), (5, "chain")])
def test_large_k_ldl_path(robots, topology, tmp_path):
    """Larger formations (k > 3, fill-reducing order with real pivots to reduce): C == NumPy == pinv reference."""
    from ukgen.codegen.build import build
    from ukgen.spec.scaffold import scaffold_formation

    spec = tmp_path / "s.yaml"
    spec.write_text(scaffold_formation(robots, topology, 2, "big"))
    d = ukgen.derive_file(spec)
    assert d.model.k > 3
    folder, _ = build(spec, tmp_path)
    npm = load_numpy_module(folder / "big_numpy.py")
    cc = CController(folder / "big.c")
    ref = ReferenceController(d)
    A_of = ukgen_constraints(d)
    rng = np.random.default_rng(5)
    fast = 0
    for t, q, qd in valid_states(d, 300, 13):
        a = _alpha(d, rng)
        tn, bn, an, sn = npm.control(t, q, qd, a)
        tc, bc, ac, sc = cc.control(t, q, qd, a)
        assert sn == sc
        # ill-conditioned states (bit 256): the same algorithm, NumPy's and the C's rounding
        # amplified by the conditioning
        assert max(relative_error(tn, tc), relative_error(bn, bc)) <= (1e-12 if not sn else 1e-6)
        if sn:
            continue
        fast += 1
        A = A_of(t, q, qd)
        cond = float(np.linalg.cond(A @ A.T))
        tr, br, ar = ref.control(t, q, qd, a)
        assert relative_error(tr, tn) <= max(1e-12, 1e-15 * cond)
    assert fast >= 200


RUNTIME_MASS_SPEC = """
version: 1
name: coupled4
description: four coordinates, M(q) = m I + e v v^T with v = [cos a, sin b, cos c, 1] (full, q-dependent)
parameters: {m: 2.0, e: 0.3, g: 1.5}
system:
  coordinates: [a, b, c, d]
  M:
    - [m + e*cos(a)**2, e*cos(a)*sin(b), e*cos(a)*cos(c), e*cos(a)]
    - [e*cos(a)*sin(b), m + e*sin(b)**2, e*sin(b)*cos(c), e*sin(b)]
    - [e*cos(a)*cos(c), e*sin(b)*cos(c), m + e*cos(c)**2, e*cos(c)]
    - [e*cos(a), e*sin(b), e*cos(c), m + e]
  C: {diag: [0.1, 0.1, 0.1, 0.1]}
  G: [0, 0, g*sin(c), 0]
constraints:
  - {name: s1, servo: {h: a + b - sin(t), gain: 2}}
  - {name: s2, servo: {h: c*d - 0.5, gain: 1}}
  - {name: v1, velocity: {A: [0, 1, 0, 1], c: -0.5*b}}
controller: {kappa: 5, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 1}
simulation: {initial: {q: [0.1, 0.2, 0.7, 0.9], qd: [0, 0, 0, 0]}}
"""


def test_runtime_mass_path(tmp_path):
    """A 4 x 4 configuration-dependent Mb is factored at run time: C == NumPy == pinv reference."""
    from ukgen.codegen.build import build, plan_for

    spec = tmp_path / "coupled4.yaml"
    spec.write_text(RUNTIME_MASS_SPEC)
    assert plan_for(spec).mass_mode == "runtime"
    d = ukgen.derive_file(spec)
    folder, _ = build(spec, tmp_path)
    npm = load_numpy_module(folder / "coupled4_numpy.py")
    cc = CController(folder / "coupled4.c")
    ref = ReferenceController(d)
    rng = np.random.default_rng(6)
    n_ok = 0
    for t, q, qd in valid_states(d, 300, 17):
        a = _alpha(d, rng)
        tn, bn, an, sn = npm.control(t, q, qd, a)
        tc, bc, ac, sc = cc.control(t, q, qd, a)
        assert sn == sc
        assert max(relative_error(tn, tc), relative_error(bn, bc)) <= 1e-12
        if sn == 0:
            n_ok += 1
            tr, _, _ = ref.control(t, q, qd, a)
            assert relative_error(tr, tn) <= 1e-10
    assert n_ok >= 250
    bad = npm.control(0.0, [0.1, 0.2, 0.7, 0.9], [0, 0, 0, 0], [1.0], {"m": -5.0})
    assert bad[3] == npm.STATUS_MASS_NOT_PD == cc.control(0.0, [0.1, 0.2, 0.7, 0.9], [0, 0, 0, 0], [1.0], {"m": -5.0})[3]


UNTOUCHED_SPEC = """
version: 1
name: drones3
description: 3-D formation; robot c's x and y appear in no constraint (their w_j, 1/m_j are not needed)
parameters: {m: 1.5, cd: 0.4, s: 0.3, l: 1.0}
formation:
  dim: 3
  robots:
    - {name: a, mass: m, damping: cd, position: [0, 0, 1], velocity: [0, 0, 0]}
    - {name: b, mass: m, damping: cd, position: [2, 0, 1]}
    - {name: c, mass: 1.2*m, damping: cd, position: [1, 1.5, 1]}
constraints:
  - {name: ab, band: {d: (x1-x2)**2+(y1-y2)**2+(z1-z2)**2, lower: 1, upper: 3}}
  - {name: goal_a, arrival: {robot: a, target: [3, 3, 2], radius: s, gain: l}}
  - {name: goal_b, arrival: {robot: b, target: [5, 3, 2], radius: s, gain: l}}
  - {name: sync_z, velocity: {A: {z3: 1, z1: -1}, c: -(z3 - z1)}}
controller: {kappa: 20, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 2}
"""


@pytest.mark.parametrize("precision", ["double", "float"])
def test_coordinates_without_constraints(precision, tmp_path):
    """Coordinates no constraint touches leave no unused locals (-Werror) and get no force."""
    from ukgen.codegen.build import build

    spec = tmp_path / "drones3.yaml"
    spec.write_text(UNTOUCHED_SPEC)
    folder, _ = build(spec, tmp_path / precision, precision=precision)
    flags = WARN + (["-Wdouble-promotion"] if precision == "float" else [])
    for cc in ("gcc", "clang"):
        if have(cc):
            res = subprocess.run([cc, *flags, "-O2", "-c", str(folder / "drones3.c"), "-o", str(tmp_path / "x.o")],
                                 capture_output=True, text=True)
            assert res.returncode == 0, res.stderr
    if precision == "double":
        d = ukgen.derive_file(spec)
        npm = load_numpy_module(folder / "drones3_numpy.py")
        c_ctrl = CController(folder / "drones3.c")
        ref = ReferenceController(d)
        for t, q, qd in valid_states(d, 100, 21):
            tn, bn, an, sn = npm.control(t, q, qd, [2.0])
            tc, *_ , sc = c_ctrl.control(t, q, qd, [2.0])
            assert sn == sc and relative_error(tn, tc) <= 1e-12
            if sn == 0:
                assert relative_error(ref.control(t, q, qd, [2.0])[0], tn) <= 1e-10
                assert tn[6] == 0.0 and tn[7] == 0.0  # x3, y3: in no row of A
