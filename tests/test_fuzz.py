"""libFuzzer + ASan + UBSan on the generated C of two specs (diagonal and q-dependent full M), double and float.

The harness (tests/fuzz/harness.c) aborts on any violation of the C contract: a sanitizer report, a
non-finite output of NAME_constraints/NAME_control/NAME_step, an undocumented status bit, a non-zero
output with a zeroing bit (4, 8, 16, 32), a missed NONFINITE_INPUT, a non-positive or non-finite dt
accepted by NAME_step, or an alpha_hat that NAME_step changes on a zeroing bit or makes non-finite.
Each case first replays its regression corpus (tests/fuzz/crashes/NAME-PRECISION/), then fuzzes for
UKGEN_FUZZ_SECONDS (default 15) seconds and checks that the run reached status 0 and every status bit
the spec can produce. Missing clang or libFuzzer is a failure, never a skip.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "fuzz"))
import driver  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SPECS = {"zhu_yang_2022": "diagonal M (formation)", "two_link_arm_circle": "full q-dependent M"}
#: Status bits a run must reach (control and step; constraints: only 8, 16, 32 exist there): every bit,
#: except OUTSIDE_DOMAIN (16) for the arm, which has no band (no state is outside a domain).
REACH = {"zhu_yang_2022": 1 | 2 | 4 | 8 | 16 | 32 | 256, "two_link_arm_circle": 1 | 2 | 4 | 8 | 32 | 256}
CASES = [(name, precision) for name in SPECS for precision in ("double", "float")]
SECONDS = int(os.environ.get("UKGEN_FUZZ_SECONDS", "15"))
MIN_RUNS = 1000  # a run that executes fewer inputs than this did not really fuzz


def _excerpt(text: str) -> str:
    """The harness's or a sanitizer's report, without libFuzzer's stack noise."""
    keep = [ln for ln in text.splitlines()
            if re.search(r"INVARIANT|runtime error|Sanitizer|ERROR|^\s+\[\d+\]|Test unit written", ln)]
    return "\n".join(keep[:60]) or text[-3000:]


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    """``harness(name, precision) -> executable`` built once per module."""
    built: dict[tuple[str, str], Path] = {}

    def make(name: str, precision: str) -> Path:
        if (name, precision) not in built:
            work = tmp_path_factory.mktemp(f"fuzz-{name}-{precision}")
            folder, _ = driver.sources(ROOT / "specs" / f"{name}.yaml", precision, work)
            built[name, precision] = driver.build(folder, name, precision, work / "fuzz")
        return built[name, precision]

    return make


def test_libfuzzer_available(tmp_path):
    """clang with -fsanitize=fuzzer works here (CI installs clang and libclang-rt-dev)."""
    assert shutil.which("clang"), f"clang not found: {driver.SETUP_HINT}"
    src = tmp_path / "t.c"
    src.write_text("#include <stddef.h>\n#include <stdint.h>\n"
                   "int LLVMFuzzerTestOneInput(const uint8_t *d, size_t n) { (void)d; (void)n; return 0; }\n")
    res = subprocess.run(["clang", *driver.CFLAGS, str(src), "-o", str(tmp_path / "t")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, f"{driver.SETUP_HINT}\n{res.stderr}"
    run = subprocess.run([str(tmp_path / "t"), "-runs=10"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and "Done 10 runs" in run.stderr, run.stderr


@pytest.mark.parametrize("name,precision", CASES)
def test_fuzz_generated_c(name, precision, harness, tmp_path):
    """Replay the regression corpus, then fuzz: any crash or invariant violation fails."""
    exe = harness(name, precision)
    crashes = driver.crash_inputs(name, precision)
    if crashes:
        res = driver.replay(exe, crashes)
        assert res.returncode == 0, (f"a saved crash input of {name} ({precision}) fails again:\n"
                                     f"{_excerpt(res.stderr)}")
    spec = ROOT / "specs" / f"{name}.yaml"
    res = driver.run(exe, SECONDS, tmp_path / "corpus", tmp_path / "artifacts", driver.seeds(spec, precision))
    found = sorted((tmp_path / "artifacts").iterdir())
    assert res.returncode == 0 and not found, (
        f"libFuzzer found a failing input for {name} ({precision}); keep it as a regression input: "
        f"cp {found[0] if found else '<artifact>'} {driver.CRASHES / f'{name}-{precision}'}/\n"
        f"{_excerpt(res.stderr)}")
    runs = re.search(r"Done (\d+) runs", res.stderr)
    assert runs and int(runs.group(1)) >= MIN_RUNS, res.stderr[-3000:]
    # the run reached every branch of the contract, not one path: status 0 and each bit
    seen = driver.statuses_seen(res.stderr)
    assert seen, res.stderr[-3000:]
    wants = {"control": REACH[name], "step": REACH[name], "constraints": REACH[name] & (8 | 16 | 32)}
    for function, want in wants.items():
        bits, zero = seen[function]
        assert zero and bits & want == want, f"{function}: reached bits {bits} (status 0: {zero}), want {want}"


def test_harness_catches_outputs_left_on_a_zeroing_bit(tmp_path):
    """The harness is not vacuous: C whose zeroing leaves tau[0] at 1 fails on a NaN input."""
    folder = ROOT / "generated" / "zhu_yang_2022"
    broken = tmp_path / "zhu_yang_2022"
    broken.mkdir()
    shutil.copy(folder / "zhu_yang_2022.h", broken)
    text = (folder / "zhu_yang_2022.c").read_text(encoding="utf-8")
    zero = re.search(r"static void zhu_yang_2022_zero\([^)]*\)\n\{.*?\n\}\n", text, re.S)
    assert zero, "zeroing helper not found in the generated C"
    body = zero.group(0).replace("tau[i] = 0;", "tau[i] = (i == 0);")
    assert body != zero.group(0)
    (broken / "zhu_yang_2022.c").write_text(text.replace(zero.group(0), body), encoding="utf-8")
    exe = driver.build(broken, "zhu_yang_2022", "double", tmp_path / "fuzz")
    values = driver.seed_values(ROOT / "specs" / "zhu_yang_2022.yaml", count=1)[0]
    (tmp_path / "ok").write_bytes(driver.encode(values, "double"))
    values[2] = float("nan")  # q[0]
    (tmp_path / "nan").write_bytes(driver.encode(values, "double"))
    assert driver.replay(exe, [tmp_path / "ok"]).returncode == 0
    res = driver.replay(exe, [tmp_path / "nan"])
    assert res.returncode != 0
    assert "INVARIANT VIOLATED in control: a zeroing status bit is set but an output is not zero (status 8)" \
        in res.stderr, res.stderr[-3000:]


@pytest.mark.parametrize("name", SPECS)
def test_status_bits_are_documented(name):
    """The harness accepts the header's NAME_STATUS_* bits: each must be in the README's status table."""
    bits, _ = driver.header_constants(ROOT / "generated" / name, name)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert {"RANK_LOSS_AMA", "RANK_LOSS_AAT", "MASS_NOT_PD", "NONFINITE_INPUT", "OUTSIDE_DOMAIN",
            "NONFINITE_OUTPUT"} <= {b.split("_STATUS_", 1)[1] for b in bits}
    for macro, value in bits.items():
        row = f"| {value} | `NAME_STATUS_{macro.split('_STATUS_', 1)[1]}` |"
        assert row in readme, f"{macro} = {value} is not in the README's status table (expected a row {row!r})"
