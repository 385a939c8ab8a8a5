"""The machine, tools and tree a benchmark run measured (the report's header and ``environment`` in JSON)."""
from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path
from typing import Any

from bench import cbench
from bench.common import ROOT


def git_commit() -> str:
    """Short HEAD of the ukgen tree, marked when tracked files have uncommitted changes."""
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()
        return head + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def environment(quick: bool, rounds: int, target_ms: float) -> dict[str, Any]:
    import casadi
    import numpy as np
    import sympy

    import ukgen

    return {"python": platform.python_version(), "numpy": np.__version__, "sympy": sympy.__version__,
            "casadi": casadi.__version__, "ukgen": ukgen.__version__, "cc": cbench.compiler_version(),
            "cflags": " ".join(cbench.CFLAGS), "machine": f"{platform.machine()} {cpu_name()}",
            "cpus": os.cpu_count() or 1, "mode": "quick" if quick else "full", "rounds": rounds,
            "target_ms": target_ms, "commit": git_commit()}


def header(env: dict[str, Any]) -> list[str]:
    """The report's first lines (title, machine and versions, tree, how C is timed), then a blank line."""
    quick = env["mode"] == "quick"
    return ["# ukgen benchmark" + (" (quick mode: indicative numbers only)" if quick else ""), "",
            f"{env['machine']}, {env['cpus']} CPUs; {env['cc']}, flags {env['cflags']}; Python {env['python']}, "
            f"NumPy {env['numpy']}, SymPy {env['sympy']}, CasADi {env['casadi']}, ukgen {env['ukgen']}.",
            f"ukgen tree: {env['commit']}.",
            f"C: {env['rounds']} interleaved rounds of ~{env['target_ms']:g} ms per implementation, median per call; "
            f"{cbench.NS} different valid states cycled per implementation.", ""]
