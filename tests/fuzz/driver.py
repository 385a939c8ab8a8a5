"""Build and run the libFuzzer harness (tests/fuzz/harness.c) against a spec's generated C.

Used by tests/test_fuzz.py; also runnable by hand for a longer campaign:

    .venv/bin/python tests/fuzz/driver.py specs/zhu_yang_2022.yaml --precision float --seconds 600

Seeds (written fresh into the corpus folder on every run) encode, as raw records: valid states
(``ukgen.symbolic.casadi_check.valid_states``), states a few ulps on both sides of a band edge (bisection
between a valid state and one the NumPy module reports OUTSIDE_DOMAIN) and states near rank loss of
``A`` (a Nelder-Mead search for the smallest singular value ratio, then bisection to the edge of the
RANK_LOSS bits). libFuzzer mutates them; the harness's own selectors add the dictionary values.
"""
from __future__ import annotations

import argparse
import functools
import os
import re
import shutil
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
HARNESS = HERE / "harness.c"
CRASHES = HERE / "crashes"
CFLAGS = ["-g", "-O1", "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all",
          "-ffp-contract=off", "-Wall", "-Wextra", "-Werror"]
SETUP_HINT = "install clang and libFuzzer: apt-get install clang libclang-rt-dev"
OUTSIDE_DOMAIN, RANK_LOSS = 16, 1 | 2
RECORD_RAW = 1  # selector of a raw record (see harness.c)


class FuzzSetupError(RuntimeError):
    """clang or libFuzzer is missing, or the harness does not build."""


def sources(spec: Path, precision: str, workdir: Path) -> tuple[Path, str]:
    """Folder holding ``NAME.c``/``NAME.h`` and NAME: the committed C for double, a fresh build for float."""
    name = spec.stem
    if precision == "double":
        return ROOT / "generated" / name, name
    from ukgen.cli.main import main

    out = workdir / f"gen-{precision}"
    rc = main(["build", str(spec), "--precision", precision, "--target", "c", "-o", str(out)])
    if rc != 0:
        raise FuzzSetupError(f"ukgen build {spec} --precision {precision} failed (exit {rc})")
    return out / name, name


def header_constants(folder: Path, name: str) -> tuple[dict[str, int], list[str]]:
    """The header's status bits {NAME_STATUS_X: value} and its tolerance literals (NAME_*_TOL, NAME_DAMPING)."""
    text = (folder / f"{name}.h").read_text(encoding="utf-8")
    up = re.escape(name.upper())
    bits = {m[1]: int(m[2]) for m in re.finditer(rf"^#define ({up}_STATUS_\w+) (\d+)\b", text, re.M)}
    tols = re.findall(rf"^#define {up}_(?:\w+_TOL|DAMPING) ([0-9.eE+-]+)[fF]?\s", text, re.M)
    return bits, tols


def build(folder: Path, name: str, precision: str, exe: Path) -> Path:
    """Compile the harness with the generated C into a libFuzzer executable."""
    clang = shutil.which("clang")
    if clang is None:
        raise FuzzSetupError(f"clang not found: {SETUP_HINT}")
    bits, tols = header_constants(folder, name)
    if not bits or not tols:
        raise FuzzSetupError(f"no status bits or tolerances found in {folder / (name + '.h')}")
    mask = 0
    for v in bits.values():
        mask |= v
    cmd = [clang, *CFLAGS, f"-DFUZZ_NAME={name}", f"-DFUZZ_UPPER={name.upper()}",
           f'-DFUZZ_HEADER="{name}.h"', *(["-DFUZZ_FLOAT"] if precision == "float" else []),
           f"-DFUZZ_STATUS_BITS={mask}", f"-DFUZZ_TOLS={','.join(tols)}",
           "-I", str(folder), str(HARNESS), str(folder / f"{name}.c"), "-lm", "-o", str(exe)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if res.returncode != 0:
        raise FuzzSetupError(f"harness build failed ({SETUP_HINT} if libclang_rt.fuzzer is missing):\n"
                             f"{' '.join(cmd)}\n{res.stderr[-4000:]}")
    return exe


def encode(values: list[float], precision: str) -> bytes:
    """Raw records (selector 1, the value's bits, zero padding to 8 payload bytes)."""
    fmt = "<d" if precision == "double" else "<f"
    out = bytearray()
    for v in values:
        payload = struct.pack(fmt, v)
        out += bytes([RECORD_RAW]) + payload + bytes(8 - len(payload))
    return bytes(out)


class _Model:
    """The spec's NumPy module at nominal parameters: status of a state and A's conditioning."""

    def __init__(self, spec: Path) -> None:
        from ukgen.codegen.runtime import load_numpy_module

        self.mod = load_numpy_module(ROOT / "generated" / spec.stem / f"{spec.stem}_numpy.py")
        self.alpha = np.asarray(self.mod.default_alpha(), dtype=float)
        self.params = self.mod.default_params()

    def status(self, t: float, q: np.ndarray, qd: np.ndarray) -> int:
        return int(self.mod.control(t, q, qd, self.alpha)[3])

    def cond(self, t: float, q: np.ndarray, qd: np.ndarray) -> float:
        """sigma_min / sigma_max of A (1 for a well-conditioned A, 0 at rank loss)."""
        with np.errstate(all="ignore"):
            A = np.asarray(self.mod.constraints(t, q, qd)[0], dtype=float)
            if not np.all(np.isfinite(A)):
                return 1.0
            s = np.linalg.svd(A, compute_uv=False)
        return float(s[-1] / s[0]) if s[0] > 0 else 0.0

    def values(self, t: float, q: np.ndarray, qd: np.ndarray) -> list[float]:
        """t, dt, q, qd, alpha_hat, then the parameter struct's fields (spec parameters, gains)."""
        p = [float(v) for v in self.params.values()]
        return [t, 1e-3, *map(float, q), *map(float, qd), *map(float, self.alpha), *p]


def _bisect(m: _Model, t: float, qd: np.ndarray, q_in: np.ndarray, q_out: np.ndarray, bad: int,
            ) -> list[np.ndarray]:
    """States just inside and just outside the boundary where status bits ``bad`` appear."""
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if m.status(t, q_in + mid * (q_out - q_in), qd) & bad:
            hi = mid
        else:
            lo = mid
    return [q_in + lo * (q_out - q_in), q_in + hi * (q_out - q_in)]


def seed_values(spec: Path, count: int = 8, seed: int = 1) -> list[list[float]]:
    """Seed values (t, dt, q, qd, alpha_hat, params): valid states, band and rank-loss edges."""
    from scipy.optimize import minimize

    from ukgen import derive_file
    from ukgen.symbolic.casadi_check import valid_states

    m = _Model(spec)
    rng = np.random.default_rng(seed)
    states = valid_states(derive_file(spec), count, seed=seed)
    out = [m.values(t, q, qd) for t, q, qd in states]
    for t, q, qd in states:
        q = np.asarray(q, dtype=float)
        if m.status(t, q, qd) & (OUTSIDE_DOMAIN | RANK_LOSS):
            continue
        # band edge: walk away from the valid state until the barrier is undefined
        direction = rng.normal(size=q.shape)
        for scale in (0.25, 1.0, 4.0):
            far = q + scale * direction
            if m.status(t, far, qd) & OUTSIDE_DOMAIN:
                out += [m.values(t, e, qd) for e in _bisect(m, t, qd, q, far, OUTSIDE_DOMAIN)]
                break
        # rank loss: the nearest (local) minimum of A's conditioning, then the flag's edge
        res = minimize(lambda x: m.cond(t, x, qd), q, method="Nelder-Mead",
                       options={"xatol": 1e-14, "fatol": 1e-16, "maxiter": 300})
        qs = np.asarray(res.x, dtype=float)
        out.append(m.values(t, qs, qd))
        if m.status(t, qs, qd) & RANK_LOSS:
            out += [m.values(t, e, qd) for e in _bisect(m, t, qd, q, qs, RANK_LOSS)]
    return out


@functools.lru_cache(maxsize=None)
def _cached_seed_values(spec: Path) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(v) for v in seed_values(spec))


def seeds(spec: Path, precision: str) -> list[bytes]:
    """Seed inputs of the harness (see the module docstring); the states are computed once per spec."""
    return [encode(list(v), precision) for v in _cached_seed_values(Path(spec).resolve())]


def crash_inputs(name: str, precision: str) -> list[Path]:
    """The regression corpus of this spec and precision (tests/fuzz/crashes/NAME-PRECISION/)."""
    d = CRASHES / f"{name}-{precision}"
    return sorted(p for p in d.iterdir() if p.is_file()) if d.is_dir() else []


def run(exe: Path, seconds: int, corpus: Path, artifacts: Path, seed_inputs: list[bytes],
        ) -> subprocess.CompletedProcess:
    """Fuzz for ``seconds``; returns the finished process (non-zero exit on a crash)."""
    corpus.mkdir(parents=True, exist_ok=True)
    artifacts.mkdir(parents=True, exist_ok=True)
    for i, data in enumerate(seed_inputs):
        (corpus / f"seed-{i:03d}").write_bytes(data)
    cmd = [str(exe), f"-max_total_time={seconds}", "-timeout=10", "-rss_limit_mb=2048",
           "-print_final_stats=1", "-seed=1", f"-artifact_prefix={artifacts}/", str(corpus)]
    env = dict(os.environ, UKGEN_FUZZ_REPORT="1")
    return subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 120, env=env)


def statuses_seen(stderr: str) -> dict[str, tuple[int, bool]]:
    """{function: (union of the status bits it returned, whether it returned 0)} from a run's report."""
    m = re.search(r"ukgen-fuzz statuses: constraints=(\d+)/(\d+) control=(\d+)/(\d+) step=(\d+)/(\d+)", stderr)
    if not m:
        return {}
    v = [int(x) for x in m.groups()]
    return {"constraints": (v[0], bool(v[1])), "control": (v[2], bool(v[3])), "step": (v[4], bool(v[5]))}


def replay(exe: Path, inputs: list[Path]) -> subprocess.CompletedProcess:
    """Run each input once (libFuzzer runs the files given as arguments)."""
    return subprocess.run([str(exe), *map(str, inputs)], capture_output=True, text=True, timeout=120)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", type=Path)
    ap.add_argument("--precision", choices=["double", "float"], default="double")
    ap.add_argument("--seconds", type=int, default=60)
    ap.add_argument("--work", type=Path, help="folder for the build, corpus and crash files (default: temporary)")
    a = ap.parse_args(argv)
    work = a.work or Path(tempfile.mkdtemp(prefix="ukgen-fuzz-"))
    work.mkdir(parents=True, exist_ok=True)
    folder, name = sources(a.spec.resolve(), a.precision, work)
    exe = build(folder, name, a.precision, work / f"fuzz-{name}-{a.precision}")
    res = run(exe, a.seconds, work / "corpus", work / "artifacts", seeds(a.spec.resolve(), a.precision))
    sys.stderr.write(res.stderr[-6000:])
    print(f"exit {res.returncode}; corpus and crash files in {work}")
    return res.returncode


if __name__ == "__main__":
    sys.exit(main())
