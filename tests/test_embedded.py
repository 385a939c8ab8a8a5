"""Embedded readiness of the generated C: Cortex-M4F build on QEMU, footprint, static checks, sanitizers.

Tests skip only when a tool is absent (the reason names the tool and its Debian package).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import ukgen
from ukgen.symbolic.casadi_check import valid_states
from ukgen.embedded.support.testprog import parse_output, rounded, generate_test_program

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "specs" / "zhu_yang_2022.yaml"
NAME = "zhu_yang_2022"
NSTATES = 20
TOL = {"float": 1e-4, "double": 1e-12}
RANK_LOSS = 1 | 2  # NAME_STATUS_RANK_LOSS_AMA | NAME_STATUS_RANK_LOSS_AAT

PACKAGES = {
    "arm-none-eabi-gcc": "gcc-arm-none-eabi",
    "arm-none-eabi-nm": "binutils-arm-none-eabi (pulled in by gcc-arm-none-eabi)",
    "arm-none-eabi-objdump": "binutils-arm-none-eabi (pulled in by gcc-arm-none-eabi)",
    "qemu-system-arm": "qemu-system-arm",
    "cppcheck": "cppcheck",
    "gcc": "gcc",
}


def need(*tools: str) -> None:
    for tool in tools:
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} not found: install the Debian package {PACKAGES[tool]}")
    if "arm-none-eabi-gcc" in tools:
        from ukgen.embedded.build import CPU_FLAGS

        libm = subprocess.run(["arm-none-eabi-gcc", *CPU_FLAGS, "-print-file-name=libm.a"],
                              capture_output=True, text=True).stdout.strip()
        if not os.path.isabs(libm):
            pytest.skip("newlib for arm-none-eabi not found: install the Debian package libnewlib-arm-none-eabi")


ARM = ("arm-none-eabi-gcc", "arm-none-eabi-nm", "arm-none-eabi-objdump")


@pytest.fixture(scope="module")
def states():
    st = valid_states(ukgen.derive_file(str(SPEC)), NSTATES)
    assert len(st) == NSTATES
    return st


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    """precision -> folder with the generated NAME.c / NAME.h."""
    from ukgen.codegen.build import generate_files

    cache: dict[str, Path] = {}

    def get(precision: str) -> Path:
        if precision not in cache:
            d = tmp_path_factory.mktemp(f"embed-src-{precision}")
            for fn, text in generate_files(str(SPEC), precision=precision).items():
                (d / fn).write_text(text, encoding="utf-8")
            cache[precision] = d
        return cache[precision]

    return get


def files_of(folder: Path) -> dict[str, str]:
    return {p.name: p.read_text(encoding="utf-8") for p in folder.iterdir() if p.suffix in (".c", ".h")}


@pytest.fixture(scope="module")
def host(sources):
    """precision -> the generated C compiled on the host (ctypes)."""
    from ukgen.codegen.runtime import CController

    cache: dict[str, CController] = {}

    def get(precision: str):
        if precision not in cache:
            need("gcc")
            cache[precision] = CController(sources(precision) / f"{NAME}.c")
        return cache[precision]

    return get


def rel(x: np.ndarray, ref: np.ndarray) -> float:
    return float(np.linalg.norm(x - ref) / max(np.linalg.norm(ref), 1e-300))


# --------------------------------------------------------------------------- (1) QEMU vs host double


@pytest.mark.parametrize("precision", ["float", "double"])
def test_qemu_agrees_with_host_double(precision, states, sources, host):
    """tau on the Cortex-M4F (QEMU) vs the host double build, norm-wise relative error.

    The float run's inputs are float32; the host double reference gets the same rounded inputs,
    so the error measured is the float arithmetic's.  A state at which the float build itself
    reports rank loss (S = A Mb^-1 A^T too ill-conditioned for float, damped fallback used) is not
    compared with the undamped double result; there the target must agree with the host *float*
    build (same flag, same tau), which shows the difference is float precision, not the target.
    """
    need(*ARM, "qemu-system-arm")
    from ukgen.embedded.build import run_on_qemu

    out = run_on_qemu(None, precision, states, files=files_of(sources(precision)))
    assert out.states == len(states)
    ref = host("double")
    errors, flagged = [], []
    for i, (t, q, qd) in enumerate(states):
        r = np.array([rounded(v, precision) for v in (t, *q, *qd)])
        tq, qq, qdq = r[0], r[1:5], r[5:9]
        alpha = out.values["alpha"][i]
        np.testing.assert_array_equal(alpha, host(precision).default_alpha())
        tau, beta, ahd, status = ref.control(tq, qq, qdq, alpha)
        assert status == 0, f"host double flags state {i}: {status}"
        st = int(out.control_status[i])
        if st == 0:
            err = rel(out.tau[i], tau)
            errors.append(err)
            assert err <= TOL[precision], f"state {i}: relative error {err:.3e} > {TOL[precision]:g}"
            assert rel(out.beta[i], beta) <= TOL[precision] * 10 or np.linalg.norm(beta) < 1e-6
        else:
            assert precision == "float" and st & ~RANK_LOSS == 0, f"state {i}: status {st} on the target"
            tau_f, _, _, st_f = host("float").control(tq, qq, qdq, alpha)
            assert st == st_f, f"state {i}: target status {st}, host float status {st_f}"
            assert rel(out.tau[i], tau_f) <= TOL["float"], f"state {i}: target vs host float build differ"
            flagged.append(i)
    assert len(errors) >= NSTATES - 2, f"too many float rank-loss states: {flagged}"
    print(f"\n{precision}: QEMU vs host double at {len(errors)} states: max relative error {max(errors):.3e}"
          + (f"; rank-loss flagged (float precision) at states {flagged}" if flagged else ""))


# --------------------------------------------------------------------------- (2) no double helpers


def test_float_image_has_no_double_helpers(states, sources, tmp_path):
    need(*ARM)
    from ukgen.embedded.check import embed_check
    from ukgen.embedded.build import build_image

    image = build_image(files_of(sources("float")), "float", states[:2], tmp_path / "img")
    syms = subprocess.run(["arm-none-eabi-nm", str(image.elf)], capture_output=True, text=True, check=True).stdout
    offenders = sorted({ln.split()[-1] for ln in syms.splitlines() if ln.split()[-1].startswith("__aeabi_d")})
    assert offenders == [], f"double-precision helpers in the float image: {offenders}"
    rep = embed_check(None, "float", files=files_of(sources("float")), states=states[:2], run_qemu=False)
    assert rep.double_helpers == [] and not rep.errors, rep.errors
    # and the check does see them where they are expected
    rep_d = embed_check(None, "double", files=files_of(sources("double")), states=states[:2], run_qemu=False)
    assert any("__aeabi_dmul" in h for h in rep_d.double_helpers)


# --------------------------------------------------------------------------- (3) cppcheck


@pytest.mark.parametrize("precision", ["double", "float"])
def test_cppcheck_clean(precision, sources):
    need("cppcheck")
    d = sources(precision)
    cmd = ["cppcheck", "--enable=warning,style,performance,portability", "--error-exitcode=1", "--std=c99",
           "--quiet", f"{NAME}.c", f"{NAME}.h"]
    res = subprocess.run(cmd, cwd=d, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and not res.stderr.strip(), f"cppcheck ({precision}):\n{res.stderr}{res.stdout}"


# --------------------------------------------------------------------------- (4) sanitizers


@pytest.mark.parametrize("precision", ["double", "float"])
def test_sanitizers_clean(precision, states, sources, host, tmp_path):
    need("gcc")
    d = sources(precision)
    (tmp_path / "driver.c").write_text(generate_test_program(NAME, precision, states, 4, 1), encoding="utf-8")
    exe = tmp_path / "driver"
    cmd = ["gcc", "-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-fno-omit-frame-pointer",
           "-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-DUKGEN_HOST", "-I", str(d),
           str(tmp_path / "driver.c"), str(d / f"{NAME}.c"), "-lm", "-o", str(exe)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0",
                              "UBSAN_OPTIONS": "print_stacktrace=1"})
    assert run.returncode == 0 and "runtime error" not in run.stderr and "Sanitizer" not in run.stderr, run.stderr
    out = parse_output(run.stdout, precision)
    assert out.states == len(states)
    # the instrumented build computes what the plain host build computes
    ctl = host(precision)
    for i, (t, q, qd) in enumerate(states):
        tau, _, _, st = ctl.control(t, q, qd, out.values["alpha"][i])
        assert st == out.control_status[i]
        assert rel(out.tau[i], tau) <= TOL[precision]


# --------------------------------------------------------------------------- (5) embed-check CLI


def test_embed_check_cli_table(capsys):
    need(*ARM, "qemu-system-arm")
    from ukgen.cli.main import main

    rc = main(["embed-check", str(SPEC), "--states", "4"])
    out = capsys.readouterr().out
    assert rc == 0, out
    for text in ("Flash (.text + .rodata) and RAM (.data + .bss)", f"{NAME}_control", "CONTROLLER TOTAL",
                 "Worst-case stack per entry point", f"{NAME}_step", f"{NAME}_constraints",
                 "Operations in the generated C", "Double-precision helpers: none", "embed-check: OK"):
        assert text in out, f"missing {text!r} in:\n{out}"


def test_embed_check_cli_json_double(capsys):
    need(*ARM, "qemu-system-arm")
    from ukgen.cli.main import main

    rc = main(["embed-check", str(SPEC), "--precision", "double", "--json", "--states", "4"])
    rep = json.loads(capsys.readouterr().out)
    assert rc == 0 and rep["ok"], rep["errors"]
    stack = {s["entry"]: s for s in rep["stack"]}
    for e in ("control", "step", "constraints"):
        s = stack[f"{NAME}_{e}"]
        assert s["bytes"] and not s["problems"]
        assert 0 < s["measured"] <= s["bytes"]  # measured on QEMU never exceeds the static bound
    assert stack[f"{NAME}_step"]["bytes"] > stack[f"{NAME}_control"]["bytes"]
    assert rep["totals"]["generated"]["flash"] > 0 and rep["ops_total"] > 0


def test_missing_toolchain_is_a_clear_error(monkeypatch, capsys):
    import ukgen.embedded.build as embed_build
    from ukgen.cli.main import main

    real_which = shutil.which
    monkeypatch.setattr(embed_build.shutil, "which",
                        lambda t, *a, **k: None if t.startswith("arm-none-eabi") else real_which(t))
    rc = main(["embed-check", str(SPEC)])
    err = capsys.readouterr().err
    assert rc != 0
    assert "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm" in err
    assert "Traceback" not in err


# --------------------------------------------------------------------------- analysis helpers


def test_disassembly_call_graph_and_frames():
    from ukgen.embedded.analysis import _worst, parse_disassembly

    listing = """
00000100 <f>:
 100:	push	{r4, r5, r6, lr}
 102:	vpush	{d8-d9}
 106:	sub	sp, #16
 108:	bl	200 <g>
 10c:	pop	{r4, r5, r6, pc}

00000200 <g>:
 200:	eor.w	r3, r3, #2147483648
00000204 <h>:
 204:	push	{r4, lr}
 206:	sub.w	sp, sp, #1024
 20a:	b.w	300 <k>
 20e:	nop.w

00000300 <k>:
 300:	blx	r3
 302:	bx	lr
"""
    g = parse_disassembly(listing)
    assert g.frames["f"].size == 16 + 16 + 16
    assert g.frames["h"].size == 8 + 1024
    assert g.calls["f"] == {"g"} and g.calls["g"] == {"h"} and g.calls["h"] == {"k"}  # fall-through, tail call
    assert "k" in g.indirect
    res = _worst(g, "f")
    assert res.bytes is None and any("indirect" in p for p in res.problems)
    g.indirect.clear()
    assert _worst(g, "f").bytes == 48 + 0 + 1032 + 0


def test_op_count_of_c_source():
    from ukgen.embedded.opcount import count_ops

    src = """
    #include <math.h>
    static const double K[2] = {1.0, 2.0};
    /* a * comment - with + ops */
    int f(const double *x, double y[], const f_params *p)
    {
        double a = -x[0] * p->k + sqrt(x[1]) / 2.0;
        int i;
        for (i = 0; i < 2; ++i) { y[i] += a * K[i]; }
        return g(a) > 0;
    }
    """
    (oc,) = count_ops(src, ["f_params"])
    assert (oc.add, oc.sub, oc.mul, oc.div, oc.math_calls, oc.other_calls) == (2, 1, 2, 1, 1, 1)
