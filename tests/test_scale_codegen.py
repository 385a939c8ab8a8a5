"""Issue 19, the generated code at formation scale: the looped routine of the k x k solves is a
sparse L D L^T over build-time index tables (no k x k arrays), its memory is a workspace of
UP_WORK_SIZE reals (NAME_control puts it on the stack, NAME_control_ws takes the caller's).

The routine runs alone when the straight-line factorisation is too large (``MAX_STATEMENTS``,
lowered here so that small specs take that path) and is checked against the NumPy module and
against independent references: the pinv controller of tests/reference_controller.py and a
dense numpy.linalg solve of the equilibrated A A^T system."""
from __future__ import annotations

import random
import subprocess

import numpy as np
import pytest

import ukgen
import ukgen.synthesis.linalg as linalg
from reference_controller import ReferenceController
from ukgen.codegen.build import build
from ukgen.codegen.runtime import CController, load_numpy_module
from ukgen.spec.scaffold import scaffold_formation
from ukgen.symbolic.casadi_check import relative_error, valid_states


def _dense_pattern(S: dict, k: int) -> np.ndarray:
    """The textbook symbolic elimination: L[i, j] is structurally non-zero if S[i, j] is or some
    m < j has L[i, m] and L[j, m]."""
    M = np.zeros((k, k), bool)
    for i, j in S:
        M[i, j] = M[j, i] = True
    L = np.zeros((k, k), bool)
    for j in range(k):
        for i in range(j + 1, k):
            L[i, j] = M[i, j] or bool(np.any(L[i, :j] & L[j, :j]))
    return L


@pytest.mark.parametrize("seed", range(3))
def test_sparse_pattern_is_the_elimination_fill(seed):
    rng = random.Random(seed)
    for _ in range(40):
        k, p = rng.randint(1, 30), rng.choice([0.03, 0.1, 0.3, 0.7])
        S = {(i, i): 1 for i in range(k)}
        S.update({(i, j): 1 for i in range(k) for j in range(i) if rng.random() < p})
        pat = linalg.sparse_pattern(S, k)
        got = np.zeros((k, k), bool)
        for (i, j) in pat.position():
            got[i, j] = True
        assert (got == _dense_pattern(S, k)).all()
        for j in range(k):  # the row lists name the same entries, columns ascending
            cols = [pat.rowcol[r] for r in range(pat.rowptr[j], pat.rowptr[j + 1])]
            assert cols == sorted(cols) == [m for m in range(j) if got[j, m]]
            for r in range(pat.rowptr[j], pat.rowptr[j + 1]):
                assert pat.rowidx[pat.rowpos[r]] == j


def _routine_only(tmp_path, monkeypatch, N: int, topology: str):
    spec = tmp_path / f"{topology}{N}.yaml"
    spec.write_text(scaffold_formation(N, topology, 2, f"{topology}{N}"))
    monkeypatch.setattr(linalg, "MAX_STATEMENTS", 0)
    d = ukgen.derive_file(spec)
    folder, _ = build(spec, tmp_path / "gen")
    return d, folder, next(folder.glob("*.c"))


@pytest.mark.parametrize("N,topology", [(8, "ring"), (9, "grid")])
def test_sparse_routine_agrees_with_references(N, topology, tmp_path, monkeypatch):
    """Routine only (no straight-line solve): C = NumPy (1e-12), both = the pinv reference, and the
    equilibrated A A^T solve inside equals numpy.linalg.solve (through p2 = -kappa Mb A^T y at
    alpha_hat = 0, lambda large: tau = p1 + p2 exactly as the reference computes it)."""
    d, folder, c_file = _routine_only(tmp_path, monkeypatch, N, topology)
    text = c_file.read_text()
    assert "f1_" not in text and "f2_" not in text
    up = c_file.stem.upper()
    assert f"{up}_NC * {up}_NC" not in text  # no k x k array anywhere
    cc = CController(c_file)
    npm = load_numpy_module(next(folder.glob("*_numpy.py")))
    ref = ReferenceController(d)
    rng = np.random.default_rng(2)
    states = valid_states(d, 40, 5)
    for t, q, qd in states:
        a = list(rng.uniform(0.5, 5, d.phi_hat.shape[0]))
        tn, bn, an, sn = npm.control(t, q, qd, a)
        tc, bc, ac, sc = cc.control(t, q, qd, a)
        assert sn == sc
        assert relative_error(tn, tc) <= 1e-12
        if not sc:
            A = np.asarray(cc.constraints(t, q, qd)[0])
            assert relative_error(ref.control(t, q, qd, a)[0], tc) <= max(1e-11, 1e-15 * np.linalg.cond(A @ A.T))
    # the batch path of the NumPy module runs the same routine on every column
    Q = np.array([s[1] for s in states]).T
    QD = np.array([s[2] for s in states]).T
    T = np.array([s[0] for s in states])
    a = np.full(d.phi_hat.shape[0], 2.0)
    tb, _, _, sb = npm.control(T, Q, QD, a)
    for col, (t, q, qd) in enumerate(states):
        tc, _, _, sc = cc.control(t, q, qd, a)
        assert sb[col] == sc and relative_error(tb[:, col], tc) <= 1e-12


def test_equilibrated_solve_equals_numpy_linalg(tmp_path, monkeypatch):
    """The routine's y = (A^ A^T)^-1 beta^ (equilibrated rows), read back from tau with kappa = 1,
    phi = 0 (alpha_hat = 0) and p1 removed (tau(kappa=1) - tau(kappa=0) = -Mb A^T y), against a
    dense numpy.linalg.solve of the same system."""
    d, folder, c_file = _routine_only(tmp_path, monkeypatch, 10, "ring")
    npm = load_numpy_module(next(folder.glob("*_numpy.py")))
    m = d.model
    rs = [float(v) for v in np.asarray(ukgen.synthesis.conditioning.row_scales(d))]
    import sympy as sp

    pv = {d.params[k]: v for k, v in m.parameters.items()}
    fA = sp.lambdify([d.t, d.q], d.A.xreplace(pv), "numpy")
    fc = sp.lambdify([d.t, d.q], d.c.xreplace(pv), "numpy")
    masses = np.diag(np.array(d.M.xreplace(pv), dtype=float))
    for t, q, qd in valid_states(d, 20, 11):
        zero = [0.0] * d.phi_hat.shape[0]
        t1 = npm.control(t, q, qd, zero, {"kappa": 1.0})
        t0 = npm.control(t, q, qd, zero, {"kappa": 0.0})
        if t1[3] or t0[3]:
            continue
        A = np.array(fA(t, q), dtype=float)
        beta = A @ np.asarray(qd) - np.array(fc(t, q), dtype=float).ravel()
        s = np.sqrt(np.maximum(np.sum(A * A, axis=1), np.square(rs)))
        Ae, be = A / s[:, None], beta / s
        y = np.linalg.solve(Ae @ Ae.T, be)
        expect = -masses * (Ae.T @ y)
        assert relative_error(expect, t1[0] - t0[0]) <= 1e-10


HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "NAME.h"
static NAME_real work[UP_WORK_SIZE + 1];
int main(void)
{
    NAME_params p;
    NAME_real q[UP_NQ], qd[UP_NQ], a[UP_NALPHA], a2[UP_NALPHA];
    NAME_real tau[UP_NQ], beta[UP_NC], ad[UP_NALPHA];
    NAME_real tau2[UP_NQ], beta2[UP_NC], ad2[UP_NALPHA];
    int i, s1, s2, s3, s4;
    NAME_default_params(&p);
    NAME_default_alpha(a);
    for (i = 0; i < UP_NQ; ++i) {
        q[i] = Q0[i];
        qd[i] = 0.01 * (i % 7) - 0.03;
    }
    for (i = 0; i <= UP_WORK_SIZE; ++i) {
        work[i] = NAN;  /* the workspace's contents are never read before written */
    }
    s1 = NAME_control(0.5, q, qd, a, &p, tau, beta, ad);
    s2 = NAME_control_ws(0.5, q, qd, a, &p, tau2, beta2, ad2, work);
    if (s1 != s2 || memcmp(tau, tau2, sizeof tau) || memcmp(beta, beta2, sizeof beta) || memcmp(ad, ad2, sizeof ad)) {
        printf("control and control_ws differ\n");
        return 1;
    }
    if (!isnan(work[UP_WORK_SIZE])) {
        printf("wrote past UP_WORK_SIZE\n");
        return 1;
    }
    memcpy(a2, a, sizeof a);
    s3 = NAME_step(0.5, 1e-3, q, qd, a, &p, tau, beta);
    s4 = NAME_step_ws(0.5, 1e-3, q, qd, a2, &p, tau2, beta2, work);
    if (s3 != s4 || memcmp(tau, tau2, sizeof tau) || memcmp(a, a2, sizeof a)) {
        printf("step and step_ws differ\n");
        return 1;
    }
    for (i = 0; i < UP_NQ; ++i) {
        if (!isfinite(tau[i])) {
            return 2;
        }
    }
    printf("status %d tau0 %.17g\n", s1, (double)tau[0]);
    return 0;
}
"""


def compile_harness(c_file, q0, tmp_path, stack_kib: int = 8192) -> str:
    """Compile the generated C with a harness (NAME_control and NAME_control_ws, NAME_step and
    NAME_step_ws at q0 must agree bit for bit; nothing written past UP_WORK_SIZE) and run it
    with a stack limit of stack_kib KiB; returns its output."""
    name = c_file.stem
    src = HARNESS.replace("UP_", name.upper() + "_").replace("NAME", name)
    src = src.replace("Q0[i]", f"{name}_q0[i]")
    table = ", ".join(repr(float(v)) for v in q0)
    src = src.replace("int main(void)", f"static const double {name}_q0[] = {{{table}}};\nint main(void)")
    (tmp_path / "harness.c").write_text(src)
    exe = tmp_path / "harness"
    cc = subprocess.run(["gcc", "-std=c99", "-O1", "-Wall", "-Wextra", "-Werror", "-I", str(c_file.parent),
                         str(tmp_path / "harness.c"), str(c_file), "-lm", "-o", str(exe)], capture_output=True, text=True)
    assert cc.returncode == 0, cc.stderr[-3000:]
    out = subprocess.run(["bash", "-c", f"ulimit -s {stack_kib} && exec {exe}"], capture_output=True, text=True,
                         stdin=subprocess.DEVNULL, timeout=60)
    assert out.returncode == 0, (out.returncode, out.stdout, out.stderr)
    return out.stdout


@pytest.mark.parametrize("routine_only", [False, True])
def test_control_ws_equals_control(routine_only, tmp_path, monkeypatch):
    spec = tmp_path / "chain6.yaml"
    spec.write_text(scaffold_formation(6, "chain", 2, "chain6"))
    if routine_only:
        monkeypatch.setattr(linalg, "MAX_STATEMENTS", 0)
    folder, _ = build(spec, tmp_path / "gen", targets=("c",))
    c_file = next(folder.glob("*.c"))
    header = (folder / "chain6.h").read_text()
    assert "#define CHAIN6_WORK_SIZE" in header and "bytes)" in header
    d = ukgen.derive_file(spec)
    assert compile_harness(c_file, d.model.spec.simulation.q0, tmp_path).startswith("status 0 ")


def test_workspace_is_linear_in_the_formation(tmp_path):
    """The workspace of chains grows like k (2 nnz(L) + 8 k reals), not k^2."""
    from ukgen.codegen.build import plan_for
    from ukgen.codegen.c import work_layout

    sizes = {}
    for N in (8, 16):
        spec = tmp_path / f"c{N}.yaml"
        spec.write_text(scaffold_formation(N, "chain", 2, f"c{N}"))
        plan = plan_for(spec)
        sizes[N] = (plan.k, work_layout(plan)["size"])
        assert all(plan.pattern[S].nnz <= 3 * plan.k for S in ("S1", "S2"))
    (k1, w1), (k2, w2) = sizes[8], sizes[16]
    assert w2 / w1 <= 1.1 * k2 / k1


def test_numpy_batch_of_one_and_chunks(tmp_path):
    """A batch of one state takes the single-state path and returns batch shapes; a batch larger
    than the module's _CHUNK is evaluated in chunks with the same results as in one piece."""
    from conftest import ROOT

    folder, _ = build(ROOT / "specs" / "zhu_yang_2022.yaml", tmp_path / "gen", targets=("numpy",))
    npm = load_numpy_module(next(folder.glob("*_numpy.py")))
    d = ukgen.derive_file(ROOT / "specs" / "zhu_yang_2022.yaml")
    states = valid_states(d, 10, 4)
    a = npm.default_alpha()
    calls = []
    floats = npm._control_floats
    npm._control_floats = lambda *args: calls.append(1) or floats(*args)
    t, q, qd = states[0]
    one = npm.control(np.array([t]), np.asarray(q)[:, None], np.asarray(qd)[:, None], a[:, None])
    single = npm.control(t, q, qd, a)
    assert calls, "the batch of one did not take the single-state path"
    assert [x.shape for x in one[:3]] == [(npm.NQ, 1), (npm.NC, 1), (npm.NALPHA, 1)] and one[3].shape == (1,)
    for x, y in zip(one[:3], single[:3]):
        assert np.array_equal(x[:, 0], y)
    T = np.array([s[0] for s in states])
    Q = np.array([s[1] for s in states]).T
    QD = np.array([s[2] for s in states]).T
    whole = npm.control(T, Q, QD, a)
    npm._CHUNK = 3
    chunked = npm.control(T, Q, QD, a)
    for x, y in zip(whole, chunked):
        assert x.shape == y.shape and np.array_equal(x, y)


@pytest.mark.parametrize("N,topology,routine_only", [(6, "chain", False), (4, "grid", False), (5, "ring", True)])
def test_split_body_equals_one_function(N, topology, routine_only, tmp_path, monkeypatch):
    """Large bodies are split into parts of at most PART_STATEMENTS statements (lowered here so a
    small formation splits): the same results bit for bit as the code in one function (control,
    constraints), -Werror clean with gcc and clang in double and float (on the chain: the same
    template code), the workspace harness passes under the default stack, and the parts are
    bounded."""
    import re

    import ukgen.codegen.c as cgen
    from ukgen.codegen.build import plan_for

    spec = tmp_path / f"{topology}{N}.yaml"
    spec.write_text(scaffold_formation(N, topology, 2, f"{topology}{N}"))
    if routine_only:
        monkeypatch.setattr(linalg, "MAX_STATEMENTS", 0)
    plan = plan_for(spec)
    name = plan.name

    def emit(folder, precision="double"):
        folder.mkdir()
        for fn, body in cgen.emit_c(plan, precision).items():
            (folder / fn).write_text(body)
        return folder / f"{name}.c"

    c_one = emit(tmp_path / "one")
    monkeypatch.setattr(cgen, "SPLIT_ABOVE", 0)
    monkeypatch.setattr(cgen, "PART_STATEMENTS", 40)
    c_parts = emit(tmp_path / "parts")
    text = c_parts.read_text()
    assert cgen.emit_c(plan)[c_parts.name] == text  # deterministic
    bodies = re.findall(rf"PART (?:void|int) {name}_(?:part|abc)\d+\([^)]*\)\n{{\n(.*?)\n}}\n", text, re.S)
    assert len(bodies) >= 4 and f"{name}_part0(t, q, qd, alpha_hat, p, v);" in text
    assert f"{name}_abc0(" in text
    assert all(len([ln for ln in b.splitlines() if "(void)" not in ln and "return" not in ln]) <= 40 for b in bodies)
    d = ukgen.derive_file(spec)
    a_one, a_parts = CController(c_one), CController(c_parts)
    rng = np.random.default_rng(5)
    for t, q, qd in valid_states(d, 20, 3):
        a = list(rng.uniform(0.5, 5, d.phi_hat.shape[0]))
        r1, r2 = a_one.control(t, q, qd, a), a_parts.control(t, q, qd, a)
        assert r1[3] == r2[3] and all(np.array_equal(x, y) for x, y in zip(r1[:3], r2[:3]))
        k1, k2 = a_one.constraints(t, q, qd), a_parts.constraints(t, q, qd)
        assert all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(k1, k2))
    for precision in ("double", "float") if topology == "chain" else ():
        c_file = emit(tmp_path / precision, precision)
        for cc in ("gcc", "clang"):
            out = subprocess.run([cc, "-std=c99", "-O1", "-Wall", "-Wextra", "-Wdouble-promotion", "-pedantic", "-Werror",
                                  "-c", str(c_file), "-o", str(c_file.with_suffix(".o"))], capture_output=True, text=True)
            assert out.returncode == 0, (cc, precision, out.stderr[-3000:])
    assert compile_harness(c_parts, d.model.spec.simulation.q0, tmp_path).split()[:2] == ["status", "0"]
