"""One C benchmark program for many controller implementations.

Every implementation gets an *adapter* translation unit holding its input states
(non-const globals, so nothing is constant-folded), its parameter struct and a timing
loop ``KEY_time(iters)`` that calls the implementation's ``*_control`` (defined in
another translation unit, so it is never inlined into the loop) with the state
``i % NS`` and stores an output into a ``volatile`` sink every call. ``main`` calibrates
an iteration count per implementation, then runs ``rounds`` rounds; in every round
each implementation is timed once, in a rotated order (interleaved), and the median
over rounds is reported. All files are compiled with the same compiler and flags.
"""
from __future__ import annotations

import os
import re
import shutil
import statistics
import subprocess
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

CFLAGS = ("-std=c99", "-O2", "-D_POSIX_C_SOURCE=200809L")
NS = 64  # states per implementation (a power of two)


@dataclass
class CImpl:
    key: str                      # C identifier used for the adapter's functions
    label: str                    # human-readable name
    group: str                    # implementations in a group are compared with the group's first one
    real: str                     # 'double' or 'float'
    func: str                     # the control function (ukgen's NAME_control signature)
    header: str                   # header declaring func and params_type
    params_type: str
    params: dict[str, float]      # struct field -> value
    nq: int
    nc: int
    na: int
    states: list[Any]             # [(t, q, qd, alpha_hat)] of length NS
    files: dict[str, str] = field(default_factory=dict)  # sources and headers of this implementation


def compiler() -> str:
    for cand in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cand and shutil.which(cand):
            return cand
    raise RuntimeError("no C compiler found (set CC)")


def compiler_version() -> str:
    out = subprocess.run([compiler(), "--version"], capture_output=True, text=True).stdout
    return out.splitlines()[0] if out else compiler()


def _lit(x: float, real: str) -> str:
    s = repr(float(x))
    return s + ("f" if real == "float" and ("." in s or "e" in s) else "")


def _array(name: str, real: str, values: list[float]) -> str:
    body = ", ".join(_lit(v, real) for v in values)
    return f"static {real} {name}[{max(len(values), 1)}] = {{{body if values else '0'}}};"


def adapter_source(im: CImpl) -> str:
    assert len(im.states) == NS
    r, k = im.real, im.key
    ts = [s[0] for s in im.states]
    qs = [x for s in im.states for x in s[1]]
    qds = [x for s in im.states for x in s[2]]
    als = [x for s in im.states for x in s[3]]
    lines = [
        f"/* benchmark adapter for {im.label} */",
        "#include <stdio.h>", "#include <time.h>", f'#include "{im.header}"', "",
        "extern volatile double bench_sink;",
        _array(f"{k}_t", r, ts), _array(f"{k}_q", r, qs), _array(f"{k}_qd", r, qds), _array(f"{k}_a", r, als),
        f"static {im.params_type} {k}_p;", "",
        f"void {k}_init(void)", "{",
        *[f"    {k}_p.{nm} = {_lit(v, r)};" for nm, v in im.params.items()],
        "}", "",
        f"double {k}_time(long iters)", "{",
        f"    {r} tau[{im.nq}], beta[{max(im.nc, 1)}], ahd[{max(im.na, 1)}];",
        "    struct timespec a, b;", "    long i;", "    int st = 0;",
        "    clock_gettime(CLOCK_MONOTONIC, &a);",
        "    for (i = 0; i < iters; ++i) {",
        f"        const long s = i & {NS - 1};",
        f"        st |= {im.func}({k}_t[s], {k}_q + s * {im.nq}, {k}_qd + s * {im.nq}, {k}_a + s * {im.na}, &{k}_p,"
        " tau, beta, ahd);",
        "        bench_sink = tau[0];",
        "    }",
        "    clock_gettime(CLOCK_MONOTONIC, &b);",
        "    bench_sink = st;",
        "    return ((double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec)) / (double)iters;",
        "}", "",
        f"double {k}_latency(long iters)", "{",
        "    /* each call's q[0] depends on the previous call's tau[0] (0 * tau[0] is not foldable under IEEE),",
        "       so calls cannot overlap: the time of one call on the critical path */",
        f"    {r} tau[{im.nq}], beta[{max(im.nc, 1)}], ahd[{max(im.na, 1)}], qb[{im.nq}];",
        f"    {r} prev = 0;",
        "    struct timespec a, b;", "    long i;", "    int j, st = 0;",
        "    clock_gettime(CLOCK_MONOTONIC, &a);",
        "    for (i = 0; i < iters; ++i) {",
        f"        const long s = i & {NS - 1};",
        f"        for (j = 0; j < {im.nq}; ++j) qb[j] = {k}_q[s * {im.nq} + j];",
        "        qb[0] += 0 * prev;",
        f"        st |= {im.func}({k}_t[s], qb, {k}_qd + s * {im.nq}, {k}_a + s * {im.na}, &{k}_p, tau, beta, ahd);",
        "        prev = tau[0];",
        "    }",
        "    clock_gettime(CLOCK_MONOTONIC, &b);",
        "    bench_sink = st + prev;",
        "    return ((double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec)) / (double)iters;",
        "}", "",
        f"void {k}_check(void)", "{",
        f"    {r} tau[{im.nq}], beta[{max(im.nc, 1)}], ahd[{max(im.na, 1)}];",
        "    int s, j, st;",
        f"    for (s = 0; s < {NS}; ++s) {{",
        f"        st = {im.func}({k}_t[s], {k}_q + s * {im.nq}, {k}_qd + s * {im.nq}, {k}_a + s * {im.na}, &{k}_p,"
        " tau, beta, ahd);",
        f'        printf("CHECK {k} %d %d", s, st);',
        f'        for (j = 0; j < {im.nq}; ++j) printf(" %.17g", (double)tau[j]);',
        f'        for (j = 0; j < {im.nc}; ++j) printf(" %.17g", (double)beta[j]);',
        f'        for (j = 0; j < {im.na}; ++j) printf(" %.17g", (double)ahd[j]);',
        '        printf("\\n");',
        "    }",
        "}", "",
    ]
    return "\n".join(lines)


def main_source(impls: list[CImpl]) -> str:
    n = len(impls)
    lines = ["#include <stdio.h>", "#include <stdlib.h>", "#include <string.h>", "",
             "volatile double bench_sink;", ""]
    for im in impls:
        lines += [f"void {im.key}_init(void);", f"double {im.key}_time(long iters);",
                  f"double {im.key}_latency(long iters);", f"void {im.key}_check(void);"]
    lines += ["", "typedef struct { const char *key; void (*init)(void); double (*time)(long); double (*lat)(long);",
              "                 void (*check)(void); } impl;",
              "static const impl impls[] = {",
              *[f'    {{"{im.key}", {im.key}_init, {im.key}_time, {im.key}_latency, {im.key}_check}},' for im in impls],
              "};",
              f"#define NIMPL {n}", "",
              "int main(int argc, char **argv)", "{",
              "    int r, j, rounds = argc > 2 ? atoi(argv[2]) : 7;",
              "    double target_ns = (argc > 3 ? atof(argv[3]) : 20.0) * 1e6;",
              "    long iters[NIMPL];",
              "    for (j = 0; j < NIMPL; ++j) impls[j].init();",
              "    if (argc > 1 && strcmp(argv[1], \"check\") == 0) {",
              "        for (j = 0; j < NIMPL; ++j) impls[j].check();",
              "        return 0;",
              "    }",
              "    if (argc > 2 && strcmp(argv[1], \"count\") == 0) {  /* one timing loop each, for callgrind */",
              "        for (j = 0; j < NIMPL; ++j) impls[j].time(atol(argv[2]));",
              "        return 0;",
              "    }",
              "    for (j = 0; j < NIMPL; ++j) {  /* calibrate: iterations for ~target_ns per measurement */",
              "        long it = 256;",
              "        double ns = impls[j].time(it);",
              "        while (ns * it < 0.25 * target_ns && it < (1L << 40)) { it *= 2; ns = impls[j].time(it); }",
              "        it = (long)(target_ns / (ns > 0.1 ? ns : 0.1));",
              "        iters[j] = it > 64 ? it : 64;",
              "    }",
              "    for (r = 0; r < rounds; ++r) {",
              "        for (j = 0; j < NIMPL; ++j) {",
              "            int x = (j + r) % NIMPL;  /* rotated order: interleaved */",
              "            double ns = impls[x].time(iters[x]);",
              '            printf("TIME %s %d %ld %.4f\\n", impls[x].key, r, iters[x], ns);',
              "            ns = impls[x].lat(iters[x]);",
              '            printf("LAT %s %d %ld %.4f\\n", impls[x].key, r, iters[x], ns);',
              "        }",
              "    }",
              "    return 0;",
              "}", ""]
    return "\n".join(lines)


def build_program(impls: list[CImpl], workdir: Path, name: str = "bench") -> Path:
    """Write every implementation, its adapter and main; compile each file separately, link one program."""
    workdir.mkdir(parents=True, exist_ok=True)
    cc = compiler()
    jobs: list[tuple[Path, Path, Path]] = []  # (source, include dir, object)
    for im in impls:
        d = workdir / im.key
        d.mkdir(exist_ok=True)
        for fname, text in im.files.items():
            (d / fname).write_text(text, encoding="utf-8")
            if fname.endswith(".c"):
                jobs.append((d / fname, d, d / (fname[:-2] + ".o")))
        (d / f"adapter_{im.key}.c").write_text(adapter_source(im), encoding="utf-8")
        jobs.append((d / f"adapter_{im.key}.c", d, d / f"adapter_{im.key}.o"))
    main_c = workdir / f"{name}_main.c"
    main_c.write_text(main_source(impls), encoding="utf-8")
    jobs.append((main_c, workdir, workdir / f"{name}_main.o"))

    def comp(job: tuple[Path, Path, Path]) -> None:
        src, inc, obj = job
        cmd = [cc, *CFLAGS, "-I", str(inc), "-c", str(src), "-o", str(obj)]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"compiling {src} failed:\n{' '.join(cmd)}\n{res.stderr[-4000:]}")

    with ThreadPoolExecutor(max_workers=max(1, os.cpu_count() or 1)) as ex:
        list(ex.map(comp, jobs))
    exe = workdir / name
    cmd = [cc, *CFLAGS, *[str(o) for _, _, o in jobs], "-o", str(exe), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"linking failed:\n{' '.join(cmd)}\n{res.stderr[-4000:]}")
    return exe


def run_check(exe: Path) -> dict[str, list[tuple[int, list[float]]]]:
    """``{key: [(status, outputs)]}`` at every state."""
    out = subprocess.run([str(exe), "check"], capture_output=True, text=True, check=True).stdout
    res: dict[str, list[tuple[int, list[float]]]] = {}
    for line in out.splitlines():
        parts = line.split()
        if parts and parts[0] == "CHECK":
            res.setdefault(parts[1], []).append((int(parts[3]), [float(x) for x in parts[4:]]))
    return res


def run_timing(exe: Path, rounds: int, target_ms: float) -> dict[str, dict[str, float]]:
    """``{key: {'median': ns, 'min': ns, 'max': ns, 'rounds': R, 'iters': I, 'latency': ns, 'latency_min': ns}}``
    per call: back-to-back independent calls (throughput) and dependent calls (latency)."""
    out = subprocess.run([str(exe), "time", str(rounds), str(target_ms)], capture_output=True, text=True,
                         check=True).stdout
    samples: dict[str, list[float]] = {}
    lat: dict[str, list[float]] = {}
    iters: dict[str, int] = {}
    for line in out.splitlines():
        parts = line.split()
        if parts and parts[0] in ("TIME", "LAT"):
            (samples if parts[0] == "TIME" else lat).setdefault(parts[1], []).append(float(parts[4]))
            iters[parts[1]] = int(parts[3])
    return {k: {"median": statistics.median(v), "min": min(v), "max": max(v), "rounds": len(v), "iters": iters[k],
                "latency": statistics.median(lat[k]), "latency_min": min(lat[k]), "samples": v, "lat_samples": lat[k]}
            for k, v in samples.items()}


def run_instructions(exe: Path, keys: list[str], iters: int = 2048) -> dict[str, float] | None:
    """Instructions executed per call of each implementation (callgrind, inclusive of the libm calls
    it makes and of the timing loop's few instructions), or None without valgrind. Unlike a time,
    this does not depend on the machine's load."""
    if not (shutil.which("valgrind") and shutil.which("callgrind_annotate")):
        return None
    out = exe.parent / "callgrind.out"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(exe), "count", str(iters)],
                   capture_output=True, text=True, check=True)
    ann = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(out)],
                         capture_output=True, text=True, check=True).stdout
    res: dict[str, float] = {}
    for key in keys:
        m = re.search(r"^\s*([\d,]+) .*\b" + re.escape(key) + r"_time\b", ann, re.M)
        if m:
            res[key] = int(m.group(1).replace(",", "")) / iters
    return res


def paired_ratio(times: dict[str, Any], a: str, b: str, metric: str = "median") -> tuple[float, float, float]:
    """Median and interquartile range over rounds of time(a) / time(b) measured in the same round."""
    field = "samples" if metric == "median" else "lat_samples"
    r = sorted(x / y for x, y in zip(times[a][field], times[b][field]))
    if len(r) < 4:
        return statistics.median(r), r[0], r[-1]
    q = statistics.quantiles(r, n=4)
    return statistics.median(r), q[0], q[2]
