"""Cross-compiling the generated C for a Cortex-M4F and running it on QEMU (``mps2-an386``)."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from ukgen.core.errors import ToolchainError, UkgenError
from ukgen.embedded.support import copy_support
from ukgen.embedded.support.testprog import ProgramOutput, generate_test_program, parse_output

DEBIAN_PACKAGES = "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm"

CPU_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
CFLAGS = CPU_FLAGS + ["-O2", "-ffunction-sections", "-fdata-sections", "-fstack-usage", "-std=c99",
                      "-Wall", "-Wextra", "-Wdouble-promotion", "-Werror"]
CALLGRAPH_FLAG = "-fcallgraph-info=su"
LDFLAGS = CPU_FLAGS + ["-nostartfiles", "--specs=nano.specs", "-Wl,--gc-sections"]
QEMU_ARGS = ["-M", "mps2-an386", "-cpu", "cortex-m4", "-nographic",
             "-semihosting-config", "enable=on,target=native"]

GCC = "arm-none-eabi-gcc"
BINUTILS = ("arm-none-eabi-nm", "arm-none-eabi-objdump")
QEMU = "qemu-system-arm"

HARNESS_OBJECTS = ("main.o", "semihost.o", "startup.o")
GENERATED_OBJECT = "gen.o"

#: names of double-precision soft-float helpers (EABI and libgcc spellings)
_DOUBLE_HELPER = re.compile(r"^(__aeabi_d\w*|__aeabi_\w+2d|__aeabi_\w*d2\w+|__\w*df\d?)$")


# --------------------------------------------------------------------------- generation


def generate_files(spec_path: str, precision: str) -> dict[str, str]:
    """The generated sources for ``spec_path`` (the single place that calls the generator)."""
    try:
        from ukgen.codegen.build import generate_files as _generate
    except ImportError as exc:  # pragma: no cover - only before the C emitter is merged
        raise UkgenError(f"the C generator is not available (ukgen.codegen.build.generate_files: {exc})") from exc
    return _generate(spec_path, precision=precision)


def _c_files(files: dict[str, str]) -> tuple[str, str, str]:
    """(name, header text, source text) of the generated C among ``files``."""
    headers = [fn for fn in files if fn.endswith(".h")]
    if len(headers) != 1:
        raise UkgenError(f"expected one generated header, got {sorted(files)}")
    name = headers[0][:-2]
    if f"{name}.c" not in files:
        raise UkgenError(f"the generator produced {headers[0]} but no {name}.c")
    return name, files[headers[0]], files[f"{name}.c"]


# --------------------------------------------------------------------------- toolchain


def _missing(tool: str) -> ToolchainError:
    return ToolchainError(
        f"{tool} not found on PATH; embed-check needs the Arm cross toolchain, newlib and QEMU: "
        f"install the Debian packages {DEBIAN_PACKAGES} (apt-get install {DEBIAN_PACKAGES})")


def require_tools(qemu: bool = True) -> dict[str, str]:
    """Paths of the tools, or a ToolchainError naming the Debian packages to install."""
    tools = {}
    for tool in (GCC, *BINUTILS) + ((QEMU,) if qemu else ()):
        path = shutil.which(tool)
        if path is None:
            raise _missing(tool)
        tools[tool] = path
    libm = _run([tools[GCC], *CPU_FLAGS, "-print-file-name=libm.a"], check=False).stdout.strip()
    if not os.path.isabs(libm):
        raise ToolchainError(
            "arm-none-eabi-gcc has no newlib C library for the Cortex-M4F (libm.a not found); "
            f"install the Debian packages {DEBIAN_PACKAGES}")
    return tools


def _run(cmd: Sequence[str], cwd: Path | None = None, check: bool = True, timeout: float = 300,
         what: str = "") -> subprocess.CompletedProcess:
    try:
        proc = subprocess.run(list(cmd), cwd=cwd, capture_output=True, text=True, timeout=timeout,
                              stdin=subprocess.DEVNULL)
    except FileNotFoundError as exc:
        raise _missing(cmd[0]) from exc
    except subprocess.TimeoutExpired as exc:
        raise ToolchainError(f"{what or cmd[0]} timed out after {timeout:g} s: {' '.join(cmd)}") from exc
    if check and proc.returncode != 0:
        out = (proc.stderr + proc.stdout).strip()
        raise ToolchainError(f"{what or os.path.basename(cmd[0])} failed (exit {proc.returncode}):\n"
                             f"$ {' '.join(cmd)}\n{out}")
    return proc


# --------------------------------------------------------------------------- building


@dataclass
class Image:
    """A linked Cortex-M4F image and the by-products needed to analyse it."""

    name: str
    precision: str
    workdir: Path
    elf: Path
    map: Path
    su: list[Path]
    ci: list[Path]
    source: str  # generated NAME.c
    header: str  # generated NAME.h
    callgraph_info: bool  # .ci files were produced
    compiler: str


def build_image(files: dict[str, str], precision: str, states: Sequence, workdir: str | Path,
                measure_stack: bool = True) -> Image:
    """Cross-compile the generated C, the support code and a test program for ``states``; link."""
    tools = require_tools(qemu=False)
    gcc = tools[GCC]
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    name, header, source = _c_files(files)
    for fn, text in files.items():
        if fn.endswith((".c", ".h")):
            (work / fn).write_text(text, encoding="utf-8")
    support = copy_support(work)
    nq = _macro(header, f"{name.upper()}_NQ")
    nalpha = _macro(header, f"{name.upper()}_NALPHA")
    nu = actuator_inputs(header, name)
    (work / "main.c").write_text(generate_test_program(name, precision, states, nq, nalpha, measure_stack, nu=nu,
                                                       workspace=has_workspace(header, name)), encoding="utf-8")

    use_ci = _supports_callgraph_info(gcc, work)
    extra = [CALLGRAPH_FLAG] if use_ci else []
    what = f"arm-none-eabi-gcc ({precision} build of {name}.c)"
    _run([gcc, *CFLAGS, *extra, "-c", f"{name}.c", "-o", GENERATED_OBJECT], cwd=work, what=what)
    for src, obj in (("main.c", "main.o"), ("semihost.c", "semihost.o")):
        _run([gcc, *CFLAGS, *extra, "-c", src, "-o", obj], cwd=work, what=f"arm-none-eabi-gcc ({src})")
    _run([gcc, *CPU_FLAGS, "-c", "startup.S", "-o", "startup.o"], cwd=work, what="arm-none-eabi-gcc (startup.S)")
    _run([gcc, *LDFLAGS, "-T", str(support["mps2_an386.ld"].name), "-Wl,-Map=image.map",
          GENERATED_OBJECT, *HARNESS_OBJECTS, "-lm", "-o", "image.elf"], cwd=work,
         what="arm-none-eabi-gcc (link)")
    version = _run([gcc, "-dumpversion"], check=False).stdout.strip()
    return Image(name=name, precision=precision, workdir=work, elf=work / "image.elf", map=work / "image.map",
                 su=sorted(work.glob("*.su")), ci=sorted(work.glob("*.ci")), source=source, header=header,
                 callgraph_info=use_ci, compiler=f"arm-none-eabi-gcc {version}")


def _macro(header: str, macro: str) -> int:
    m = re.search(rf"^\s*#\s*define\s+{re.escape(macro)}\s+\(?(\d+)\)?", header, re.M)
    if m is None:
        raise UkgenError(f"the generated header does not define {macro}")
    return int(m.group(1))


def actuator_inputs(header: str, name: str) -> int:
    """``NAME_NU`` of a spec with ``actuators`` (control and step then take ``u[]`` before ``tau[]``),
    0 for a header without it (the four-output form)."""
    if re.search(rf"^\s*#\s*define\s+{re.escape(name.upper())}_NU\b", header, re.M) is None:
        return 0
    return _macro(header, f"{name.upper()}_NU")


def work_size(header: str, name: str) -> int | None:
    """``NAME_WORK_SIZE`` (reals of the caller workspace of NAME_control_ws / NAME_step_ws), or None."""
    if re.search(rf"^\s*#\s*define\s+{re.escape(name.upper())}_WORK_SIZE\b", header, re.M) is None:
        return None
    return _macro(header, f"{name.upper()}_WORK_SIZE")


def has_workspace(header: str, name: str) -> bool:
    """The header declares NAME_WORK_SIZE and both caller-workspace entry points."""
    return work_size(header, name) is not None and all(
        re.search(rf"\bint\s+{re.escape(name)}_{e}\s*\(", header) for e in ("control_ws", "step_ws"))


_CI_SUPPORT: dict[str, bool] = {}


def _supports_callgraph_info(gcc: str, work: Path) -> bool:
    if gcc not in _CI_SUPPORT:
        probe = work / "_ci_probe.c"
        probe.write_text("int ukgen_probe(void) { return 0; }\n", encoding="utf-8")
        proc = _run([gcc, *CPU_FLAGS, CALLGRAPH_FLAG, "-c", probe.name, "-o", "_ci_probe.o"], cwd=work, check=False)
        _CI_SUPPORT[gcc] = proc.returncode == 0
        for p in work.glob("_ci_probe.*"):
            p.unlink()
    return _CI_SUPPORT[gcc]


def run_image(elf: str | Path, timeout: float = 60) -> str:
    """Run an image on QEMU (mps2-an386); returns its semihosting output (and any QEMU messages)."""
    qemu = shutil.which(QEMU)
    if qemu is None:
        raise _missing(QEMU)
    cmd = [qemu, *QEMU_ARGS, "-kernel", str(elf)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout.decode(errors="replace") if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        raise ToolchainError(f"QEMU did not finish within {timeout:g} s (the image hangs?); "
                             f"output so far:\n{out[-2000:]}") from exc
    if proc.returncode != 0:
        raise ToolchainError(f"QEMU exited with status {proc.returncode}:\n$ {' '.join(cmd)}\n"
                             f"{(proc.stdout + proc.stderr)[-4000:]}")
    # QEMU writes semihosting console output to its stderr (target=native, no chardev)
    return proc.stderr + proc.stdout


def run_on_qemu(spec_path: str | None, precision: str, states: Sequence, files: dict[str, str] | None = None,
                timeout: float = 60, workdir: str | Path | None = None) -> ProgramOutput:
    """Evaluate the generated entry points on QEMU at ``states``.

    ``states`` are ``(t, q, qd)`` (alpha_hat = the spec's default) or ``(t, q, qd, alpha_hat)``.
    Returns the parsed outputs (``.u`` for a spec with ``actuators``, else None; ``.tau``, ``.beta``, ``.alpha_hat_dot``, ``.control_status``,
    ``.values[kind]``, ``.status[kind]``, ``.stack``), values as float64 arrays of shape
    (states, size). ``files`` skips the generation step (already generated sources).
    """
    require_tools(qemu=True)
    if files is None:
        if spec_path is None:
            raise ValueError("run_on_qemu needs a spec path or generated files")
        files = generate_files(spec_path, precision)
    if workdir is not None:  # kept: built in a private folder, then published into workdir as one set
        from ukgen.core.fsutil import staged_folder

        with staged_folder(workdir) as stage:
            image = build_image(files, precision, states, stage)
            text = run_image(image.elf, timeout=timeout)
    else:
        with tempfile.TemporaryDirectory(prefix="ukgen-qemu-") as tmp:
            image = build_image(files, precision, states, tmp)
            text = run_image(image.elf, timeout=timeout)
    try:
        return parse_output(text, precision)
    except ValueError as exc:
        raise ToolchainError(f"QEMU run of {image.name} ({precision}): {exc}") from exc


