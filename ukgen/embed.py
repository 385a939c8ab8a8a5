"""Embedded readiness: cross-compile the generated C for a Cortex-M4F and prove its footprint.

``ukgen embed-check SPEC [--precision float|double] [--json]`` generates the C for a spec,
compiles it with ``arm-none-eabi-gcc`` for a Cortex-M4F (hard float, single-precision FPU,
``-O2 -Werror -Wdouble-promotion``), links it into a small image for QEMU's ``mps2-an386``
board together with the start-up code and a test program from :mod:`ukgen.embed_support`,
runs the image on QEMU and reports

* flash (``.text + .rodata``) and RAM (``.data + .bss``) per function and in total, split
  into the generated code, the library code it pulls in (libm, libc, libgcc) and the test
  harness (not counted in the controller's footprint).  Totals come from the linker map
  (every input section, so unnamed literals are included), the per-function rows from
  ``arm-none-eabi-nm -S``;
* the worst-case stack of each entry point (``NAME_control``, ``NAME_step``,
  ``NAME_constraints``): frames from the ``-fstack-usage`` ``.su`` files for compiled code
  and from the prologues (``push``/``vpush``/``sub sp``) in the disassembly for library
  code; the call graph from ``-fcallgraph-info=su`` ``.ci`` files (including libcalls),
  united with the ``bl``/tail-call ``b`` targets of the disassembly.  Tail calls are counted
  like calls (conservative).  Recursion, indirect calls, dynamic frames and callees without
  a frame are flagged and make the check fail.  The stack depth actually reached on QEMU
  (stack painting around each call) is shown next to it;
* the op count of the generated C: a static count of the ``+ - * /`` operators (compound
  assignments included, unary minus counted as ``-``, ``++``/``--`` not counted) and of the
  function calls in the bodies of the functions of ``NAME.c``; loops are not unrolled.  If
  the generated file states the generator's own count (SymPy ``count_ops`` of the emitted
  expressions) it is shown too;
* that a float image contains no double-precision helpers (``__aeabi_d*``, ``__aeabi_*2d``,
  libgcc ``*df*`` routines); if it does the offenders and their callers are an error.

:func:`run_on_qemu` builds the same image for a given table of states and returns the
parsed outputs (used by the tests to compare against the host's double-precision build).
"""
from __future__ import annotations

import argparse
import bisect
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

from .cli import command
from .errors import ToolchainError, UkgenError
from .embed_support import copy_support
from .embed_support.testprog import ENTRY_POINTS, ProgramOutput, parse_output, generate_test_program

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
        from .build import generate_files as _generate
    except ImportError as exc:  # pragma: no cover - only before the C emitter is merged
        raise UkgenError(f"the C generator is not available (ukgen.build.generate_files: {exc})") from exc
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
    (work / "main.c").write_text(generate_test_program(name, precision, states, nq, nalpha, measure_stack),
                                 encoding="utf-8")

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
    Returns the parsed outputs (``.tau``, ``.beta``, ``.alpha_hat_dot``, ``.control_status``,
    ``.values[kind]``, ``.status[kind]``, ``.stack``), values as float64 arrays of shape
    (states, size). ``files`` skips the generation step (already generated sources).
    """
    require_tools(qemu=True)
    if files is None:
        if spec_path is None:
            raise ValueError("run_on_qemu needs a spec path or generated files")
        files = generate_files(spec_path, precision)
    with tempfile.TemporaryDirectory(prefix="ukgen-qemu-") as tmp:
        image = build_image(files, precision, states, workdir or tmp)
        text = run_image(image.elf, timeout=timeout)
    try:
        return parse_output(text, precision)
    except ValueError as exc:
        raise ToolchainError(f"QEMU run of {image.name} ({precision}): {exc}") from exc


# --------------------------------------------------------------------------- size analysis


@dataclass
class InputSection:
    section: str
    address: int
    size: int
    origin: str  # object file (or archive(member))


def parse_map(text: str) -> list[InputSection]:
    """Allocated input sections from a GNU ld map file."""
    start = text.find("Linker script and memory map")
    body = text[start:] if start >= 0 else text
    out: list[InputSection] = []
    pending: str | None = None
    full = re.compile(r"^ (\.\S+|COMMON)\s+0x([0-9a-fA-F]+)\s+0x([0-9a-fA-F]+)\s+(\S.*)$")
    cont = re.compile(r"^\s+0x([0-9a-fA-F]+)\s+0x([0-9a-fA-F]+)\s+(\S.*)$")
    alone = re.compile(r"^ (\.\S+|COMMON)\s*$")
    for line in body.splitlines():
        m = full.match(line)
        if m:
            sec, addr, size, origin = m.group(1), int(m.group(2), 16), int(m.group(3), 16), m.group(4)
            pending = None
        elif pending is not None and (m := cont.match(line)):
            sec, addr, size, origin = pending, int(m.group(1), 16), int(m.group(2), 16), m.group(3)
            pending = None
        else:
            m2 = alone.match(line)
            pending = m2.group(1) if m2 else None
            continue
        if size == 0 or _section_class(sec) is None or origin.startswith(("load address", "linker stubs")):
            continue
        out.append(InputSection(sec, addr, size, origin.strip()))
    return out


def _section_class(sec: str) -> str | None:
    if sec.startswith((".text", ".glue_7", ".vfp11_veneer", ".v4_bx", ".isr_vector")):
        return "text"
    if sec.startswith((".rodata", ".ARM.exidx", ".ARM.extab")):
        return "rodata"
    if sec.startswith(".data"):
        return "data"
    if sec.startswith(".bss") or sec == "COMMON" or sec.startswith(".stack"):
        return "bss"
    return None


def _group(origin: str) -> str:
    base = os.path.basename(origin.split("(")[0])
    if base == GENERATED_OBJECT:
        return "generated"
    if base in HARNESS_OBJECTS:
        return "harness"
    return "library"


def _origin_label(origin: str) -> str:
    base = os.path.basename(origin.split("(")[0])
    if "(" in origin:
        member = origin.split("(", 1)[1].rstrip(")")
        return f"{base.replace('.a', '')}:{member.replace('lib_a-', '').replace('libm_a-', '').replace('.o', '')}"
    return base


@dataclass
class SymbolRow:
    name: str
    group: str
    origin: str
    text: int = 0
    rodata: int = 0
    data: int = 0
    bss: int = 0
    address: int = 0

    @property
    def flash(self) -> int:
        return self.text + self.rodata

    @property
    def ram(self) -> int:
        return self.data + self.bss


@dataclass
class Totals:
    text: int = 0
    rodata: int = 0
    data: int = 0
    bss: int = 0

    @property
    def flash(self) -> int:
        return self.text + self.rodata

    @property
    def ram(self) -> int:
        return self.data + self.bss

    def add(self, cls: str, n: int) -> None:
        setattr(self, cls, getattr(self, cls) + n)


_NM_CLASS = {"t": "text", "w": "text", "r": "rodata", "d": "data", "b": "bss", "v": "data"}


def _nm_symbols(nm: str, elf: Path) -> list[tuple[int, int, str, str]]:
    """(address, size, class, name) of sized symbols in ``elf``."""
    out = []
    proc = _run([nm, "--size-sort", "-S", str(elf)], what="arm-none-eabi-nm")
    for line in proc.stdout.splitlines():
        parts = line.split()
        if len(parts) != 4:
            continue
        addr, size, typ, name = parts
        cls = _NM_CLASS.get(typ.lower())
        if cls is None:
            continue
        out.append((int(addr, 16), int(size, 16), cls, name))
    return out


def size_report(image: Image, nm: str) -> tuple[list[SymbolRow], dict[str, Totals]]:
    """Per-symbol rows and per-group totals (generated, library, harness, controller, image)."""
    sections = sorted(parse_map(image.map.read_text(encoding="utf-8", errors="replace")), key=lambda s: s.address)
    totals = {g: Totals() for g in ("generated", "library", "harness")}
    for s in sections:
        if s.section.startswith(".stack"):
            continue
        totals[_group(s.origin)].add(_section_class(s.section) or "text", s.size)
    starts = [s.address for s in sections]
    by_addr: dict[tuple[int, int], tuple[list[str], str, InputSection]] = {}
    for addr, size, cls, name in _nm_symbols(nm, image.elf):
        a = addr & ~1
        i = bisect.bisect_right(starts, a) - 1
        if i < 0 or not (sections[i].address <= a < sections[i].address + sections[i].size):
            continue  # linker-defined symbol outside any input section (e.g. the stack)
        # aliases (same address and size, e.g. __aeabi_dadd and __adddf3) make one row
        by_addr.setdefault((a, size), ([], _section_class(sections[i].section) or cls, sections[i]))[0].append(name)
    rows: list[SymbolRow] = []
    covered: dict[tuple[str, str], list[tuple[int, int]]] = {}
    for (a, size), (names, cls, sec) in by_addr.items():
        names.sort(key=lambda n: (not n.startswith("__aeabi"), n))
        row = SymbolRow("/".join(names), _group(sec.origin), _origin_label(sec.origin), address=a)
        setattr(row, cls, size)
        rows.append(row)
        covered.setdefault((row.group, cls), []).append((a, a + size))
    # bytes not covered by any named symbol (string literals, merged constants, padding)
    for g, tot in totals.items():
        other = SymbolRow("(unnamed: literals, alignment)", g, "")
        for c in ("text", "rodata", "data", "bss"):
            setattr(other, c, max(0, getattr(tot, c) - _union_length(covered.get((g, c), []))))
        if other.flash or other.ram:
            rows.append(other)
    ctrl = Totals()
    image_tot = Totals()
    for g, tot in totals.items():
        for c in ("text", "rodata", "data", "bss"):
            if g != "harness":
                ctrl.add(c, getattr(tot, c))
            image_tot.add(c, getattr(tot, c))
    totals["controller"] = ctrl
    totals["image"] = image_tot
    order = {"generated": 0, "library": 1, "harness": 2}
    rows.sort(key=lambda r: (order[r.group], -r.flash - r.ram, r.name))
    return rows, totals


def _union_length(intervals: list[tuple[int, int]]) -> int:
    total, end = 0, None
    for lo, hi in sorted(intervals):
        if end is None or lo >= end:
            total += hi - lo
            end = hi
        elif hi > end:
            total += hi - end
            end = hi
    return total


# --------------------------------------------------------------------------- stack analysis


@dataclass
class Frame:
    size: int
    source: str  # "su" or "disasm"
    dynamic: bool = False


@dataclass
class CallGraph:
    frames: dict[str, Frame] = field(default_factory=dict)
    calls: dict[str, set[str]] = field(default_factory=dict)
    indirect: set[str] = field(default_factory=set)  # functions making indirect calls
    aliases: dict[str, str] = field(default_factory=dict)  # symbol -> canonical (objdump label) name

    def add_call(self, caller: str, callee: str) -> None:
        self.calls.setdefault(caller, set()).add(callee)


def parse_su(text: str) -> dict[str, Frame]:
    """``file:line:col:function<TAB>bytes<TAB>qualifiers`` lines of a ``.su`` file."""
    out = {}
    for line in text.splitlines():
        parts = line.split("\t")
        if len(parts) < 3:
            continue
        fn = parts[0].rsplit(":", 1)[-1]
        qual = parts[2].strip()
        out[fn] = Frame(int(parts[1]), "su", dynamic=qual.startswith("dynamic") and "bounded" not in qual)
    return out


def _ci_name(title: str) -> str:
    # static functions may be titled "file.c:name"
    return title.rsplit(":", 1)[-1] if ":" in title and not title.startswith("__") else title


def parse_ci(text: str) -> tuple[dict[str, set[str]], set[str]]:
    """Edges and indirect callers from a ``-fcallgraph-info`` VCG file."""
    edges: dict[str, set[str]] = {}
    indirect: set[str] = set()
    for m in re.finditer(r'edge:\s*\{\s*sourcename:\s*"([^"]+)"\s*targetname:\s*"([^"]+)"', text):
        src, dst = _ci_name(m.group(1)), m.group(2)
        if dst == "__indirect_call":
            indirect.add(src)
        else:
            edges.setdefault(src, set()).add(_ci_name(dst))
    return edges, indirect


_FUNC_HDR = re.compile(r"^([0-9a-f]+) <([^>]+)>:$")
_INSN = re.compile(r"^\s+([0-9a-f]+):\s+(\S+)\s*(.*)$")
_TARGET = re.compile(r"<([^>+]+)(\+0x[0-9a-f]+)?>")


def _reglist_bytes(ops: str) -> int:
    m = re.search(r"\{([^}]*)\}", ops)
    if not m:
        return 0
    total = 0
    for item in m.group(1).split(","):
        item = item.strip()
        if not item:
            continue
        width = 8 if item.startswith("d") else 4
        r = re.fullmatch(r"([a-z]+)(\d+)-[a-z]*(\d+)", item)
        total += width * (int(r.group(3)) - int(r.group(2)) + 1) if r else width
    return total


_TERMINATORS = re.compile(r"^(b|b\.n|b\.w|bx|udf|bkpt)$")


def _is_terminator(mnem: str, ops: str) -> bool:
    """An instruction after which control never falls through to the next address."""
    base = mnem.split(".")[0]
    if _TERMINATORS.match(mnem) or base == "b":
        return True
    if base in ("pop", "ldm", "ldmia", "ldmfd") and re.search(r"\bpc\b", ops):
        return True
    if base in ("ldr", "mov") and ops.startswith("pc"):
        return True
    return False


def parse_disassembly(text: str) -> CallGraph:
    """Frames (from prologues) and call edges of every function in an ``objdump -d`` listing.

    Edges: ``bl``/``blx`` to a symbol, any branch into another function (a tail call, or a
    jump into a shared tail such as libgcc's soft-float routines), and falling off the end
    of a function into the next one (hand-written assembly with several entry points).
    Branches are counted like calls, which over-estimates by at most the caller's frame.
    """
    g = CallGraph()
    order: list[str] = []
    last: dict[str, tuple[str, str]] = {}
    cur: str | None = None
    for line in text.splitlines():
        m = _FUNC_HDR.match(line)
        if m:
            cur = m.group(2)
            g.frames[cur] = Frame(0, "disasm")
            order.append(cur)
            continue
        if cur is None:
            continue
        m = _INSN.match(line)
        if not m:
            continue
        mnem, ops = m.group(2), m.group(3).split(";")[0].split("@")[0].strip()
        if mnem.startswith(".") or mnem.split(".")[0] == "nop" or (mnem == "movs" and ops == "r0, r0"):
            continue  # literal pool data, padding (0x0000 halfwords disassemble as movs r0, r0)
        last[cur] = (mnem, ops)
        base = mnem.split(".")[0]
        fr = g.frames[cur]
        if base in ("push", "vpush") or (base in ("stmdb", "stmfd", "vstmdb") and ops.startswith("sp!")):
            fr.size += _reglist_bytes(ops)
        elif base in ("sub", "subw") and re.match(r"sp,\s*(sp,\s*)?#", ops):
            fr.size += int(re.search(r"#(-?\d+)", ops).group(1))
        elif base in ("sub", "subw") and re.match(r"sp,\s*(sp,\s*)?[rl]", ops):
            fr.dynamic = True
        elif base in ("str", "strd", "vstr") and re.search(r"\[sp,\s*#-\d+\]!", ops):
            fr.size += int(re.search(r"#-(\d+)", ops).group(1))
        elif base in ("bl", "blx") and "<" in ops:
            t = _TARGET.search(ops)
            if t and t.group(1) != cur:
                g.add_call(cur, t.group(1))
        elif base == "blx" or (base == "bx" and not ops.startswith("lr")) or \
                (base in ("mov", "ldr") and ops.startswith("pc") and "[sp]" not in ops):
            g.indirect.add(cur)
        elif re.fullmatch(r"(b|cbz|cbnz)(eq|ne|cs|hs|cc|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le|al)?", base) and "<" in ops:
            t = _TARGET.search(ops)
            if t and t.group(1) != cur:
                g.add_call(cur, t.group(1))  # tail call or jump into another function's code
    for fn, nxt in zip(order, order[1:]):
        if fn in last and not _is_terminator(*last[fn]):
            g.add_call(fn, nxt)  # falls through into the next function
    return g


@dataclass
class StackResult:
    entry: str
    bytes: int | None  # None when unbounded/unknown
    path: list[str]
    problems: list[str]
    measured: int | None = None


def stack_analysis(image: Image, objdump: str, nm: str, entries: Iterable[str]) -> tuple[list[StackResult], CallGraph]:
    dis = _run([objdump, "-d", "--no-show-raw-insn", str(image.elf)], what="arm-none-eabi-objdump").stdout
    g = parse_disassembly(dis)
    alias = _aliases(nm, image.elf, dis)
    in_image = set(g.frames)
    for su in image.su:
        for fn, fr in parse_su(su.read_text(encoding="utf-8", errors="replace")).items():
            fn = alias.get(fn, fn)
            if fn in in_image:
                g.frames[fn] = fr
    for ci in image.ci:
        edges, indirect = parse_ci(ci.read_text(encoding="utf-8", errors="replace"))
        for src, dsts in edges.items():
            src = alias.get(src, src)
            if src in in_image:
                for d in dsts:
                    g.add_call(src, alias.get(d, d))
        g.indirect |= {alias.get(s, s) for s in indirect if alias.get(s, s) in in_image}
    g.aliases = alias
    results = [_worst(g, alias.get(e, e)) for e in entries]
    return results, g


def _aliases(nm: str, elf: Path, disassembly: str) -> dict[str, str]:
    """Every text symbol -> the name objdump labels its address with (e.g. __aeabi_dadd -> __adddf3)."""
    label = {int(m.group(1), 16): m.group(2) for m in map(_FUNC_HDR.match, disassembly.splitlines()) if m}
    out = {}
    for line in _run([nm, "-n", "--defined-only", str(elf)], what="arm-none-eabi-nm").stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[1] in "TtWw":
            addr = int(parts[0], 16) & ~1
            if addr in label:
                out[parts[2]] = label[addr]
    return out


def _worst(g: CallGraph, entry: str) -> StackResult:
    problems: list[str] = []
    memo: dict[str, tuple[int | None, list[str]]] = {}

    def visit(fn: str, stack: list[str]) -> tuple[int | None, list[str]]:
        if fn in stack:
            cyc = " -> ".join(stack[stack.index(fn):] + [fn])
            problems.append(f"recursion: {cyc}")
            return None, [fn]
        if fn in memo:
            return memo[fn]
        fr = g.frames.get(fn)
        if fr is None:
            problems.append(f"no frame size for {fn} (called but not in the image)")
            memo[fn] = (None, [fn])
            return memo[fn]
        if fr.dynamic:
            problems.append(f"dynamic stack frame in {fn}")
        if fn in g.indirect:
            problems.append(f"indirect call in {fn}")
        best, best_path, bounded = 0, [], not fr.dynamic and fn not in g.indirect
        for callee in sorted(g.calls.get(fn, ())):
            if callee == fn and fn not in stack:
                problems.append(f"recursion: {fn} -> {fn}")
                bounded = False
                continue
            n, p = visit(callee, stack + [fn])
            if n is None:
                bounded = False
                continue
            if n > best:
                best, best_path = n, p
        res = (fr.size + best if bounded else None, [fn] + best_path)
        memo[fn] = res
        return res

    n, path = visit(entry, [])
    return StackResult(entry, n, path, sorted(set(problems)))


# --------------------------------------------------------------------------- op count


_C_KEYWORDS = {"if", "else", "for", "while", "do", "switch", "case", "default", "return", "break", "continue",
               "goto", "sizeof", "static", "const", "volatile", "extern", "register", "inline", "restrict",
               "struct", "union", "enum", "typedef", "void", "char", "short", "int", "long", "float", "double",
               "signed", "unsigned", "_Bool"}
_TYPE_WORDS = {"void", "char", "short", "int", "long", "float", "double", "signed", "unsigned", "_Bool", "const",
               "volatile", "restrict", "size_t", "struct"}
_TOKEN = re.compile(r"""
    (?P<num>(?:0[xX][0-9a-fA-F]+|(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)[uUlLfF]*)
  | (?P<id>[A-Za-z_]\w*)
  | (?P<op>->|\+\+|--|<<=|>>=|\+=|-=|\*=|/=|%=|&=|\|=|\^=|==|!=|<=|>=|&&|\|\||<<|>>|[-+*/%=<>!&|^~?:;,.(){}\[\]])
  | (?P<ws>\s+)
""", re.X)
MATH_FUNCTIONS = {f + s for f in ("sqrt", "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh",
                                  "tanh", "exp", "log", "pow", "fabs", "fmin", "fmax", "copysign", "hypot", "floor",
                                  "ceil", "fma", "cbrt", "log10", "log2", "exp2", "expm1", "log1p", "isfinite",
                                  "isnan", "isinf") for s in ("", "f")}


@dataclass
class OpCount:
    function: str
    add: int = 0
    sub: int = 0
    mul: int = 0
    div: int = 0
    math_calls: int = 0
    other_calls: int = 0

    @property
    def arith(self) -> int:
        return self.add + self.sub + self.mul + self.div

    @property
    def total(self) -> int:
        return self.arith + self.math_calls + self.other_calls


def _strip_c(src: str) -> str:
    src = re.sub(r"/\*.*?\*/", " ", src, flags=re.S)
    src = re.sub(r"//[^\n]*", " ", src)
    src = re.sub(r'"(\\.|[^"\\])*"', '""', src)
    src = re.sub(r"'(\\.|[^'\\])*'", "0", src)
    return "\n".join("" if ln.lstrip().startswith("#") else ln for ln in src.splitlines())


def _tokens(src: str) -> list[tuple[str, str]]:
    out, pos = [], 0
    while pos < len(src):
        m = _TOKEN.match(src, pos)
        if m is None:
            out.append(("op", src[pos]))
            pos += 1
            continue
        pos = m.end()
        if m.lastgroup != "ws":
            out.append((m.lastgroup, m.group()))
    return out


def count_ops(c_source: str, type_names: Iterable[str] = ()) -> list[OpCount]:
    """Static operator and call counts of every function body in a C source file."""
    toks = _tokens(_strip_c(c_source))
    types = _TYPE_WORDS | set(type_names) | {v for k, v in toks if k == "id" and v.endswith(("_real", "_params", "_t"))}
    counts: list[OpCount] = []
    i, depth = 0, 0
    while i < len(toks):
        kind, v = toks[i]
        if v == "{" and depth == 0 and i > 0 and toks[i - 1][1] == ")":
            # function definition: find the name before the matching "("
            j, par = i - 1, 0
            while j >= 0:
                if toks[j][1] == ")":
                    par += 1
                elif toks[j][1] == "(":
                    par -= 1
                    if par == 0:
                        break
                j -= 1
            fname = toks[j - 1][1] if j > 0 else "?"
            k, d = i + 1, 1
            while k < len(toks) and d:
                d += {"{": 1, "}": -1}.get(toks[k][1], 0)
                k += 1
            counts.append(_count_body(fname, toks[i + 1:k - 1], types))
            i = k
            continue
        if v == "{":
            depth += 1
        elif v == "}":
            depth -= 1
        i += 1
    return counts


def _count_body(fname: str, toks: list[tuple[str, str]], types: set[str]) -> OpCount:
    oc = OpCount(fname)
    for n, (kind, v) in enumerate(toks):
        prev = toks[n - 1] if n else ("op", "{")
        operand_before = (prev[0] == "num" or (prev[0] == "id" and prev[1] not in _C_KEYWORDS
                                               and prev[1] not in types) or prev[1] in (")", "]"))
        if v in ("+", "+="):
            oc.add += 1 if (v == "+=" or operand_before) else 0
        elif v in ("-", "-="):
            oc.sub += 1
        elif v in ("*", "*="):
            oc.mul += 1 if (v == "*=" or operand_before) else 0
        elif v in ("/", "/="):
            oc.div += 1
        elif kind == "id" and n + 1 < len(toks) and toks[n + 1][1] == "(" and v not in _C_KEYWORDS \
                and v not in types:
            if v in MATH_FUNCTIONS:
                oc.math_calls += 1
            else:
                oc.other_calls += 1
    return oc


def generator_op_count(c_source: str) -> int | None:
    """The op count the generator wrote into the file, if it did (e.g. ``op count: 1234``)."""
    m = re.search(r"(?i)\bop(?:eration)?s?[ _-]*count\b\D{0,40}?(\d+)", c_source) or \
        re.search(r"(?i)(\d+)\s+(?:arithmetic\s+)?operations\b", c_source)
    return int(m.group(1)) if m else None


# --------------------------------------------------------------------------- the check


@dataclass
class EmbedReport:
    name: str
    precision: str
    compiler: str
    cflags: list[str]
    rows: list[SymbolRow]
    totals: dict[str, Totals]
    stack: list[StackResult]
    callgraph_source: str
    ops: list[OpCount]
    generator_ops: int | None
    double_helpers: list[str]
    double_helper_callers: dict[str, list[str]]
    double_helper_flash: int
    qemu_states: int | None
    qemu_status: list[int] | None
    errors: list[str]
    status_names: dict[int, str] = field(default_factory=dict)

    def to_json(self) -> dict:
        def rowd(r: SymbolRow) -> dict:
            return dict(asdict(r), flash=r.flash, ram=r.ram)

        return {
            "name": self.name, "precision": self.precision, "compiler": self.compiler, "cflags": self.cflags,
            "functions": [rowd(r) for r in self.rows],
            "totals": {k: dict(asdict(t), flash=t.flash, ram=t.ram) for k, t in self.totals.items()},
            "stack": [asdict(s) for s in self.stack], "callgraph_source": self.callgraph_source,
            "ops": [dict(asdict(o), arith=o.arith, total=o.total) for o in self.ops],
            "ops_total": sum(o.total for o in self.ops), "generator_ops": self.generator_ops,
            "double_helpers": self.double_helpers, "double_helper_callers": self.double_helper_callers,
            "double_helper_flash": self.double_helper_flash,
            "qemu_states": self.qemu_states, "qemu_status": self.qemu_status, "errors": self.errors,
            "ok": not self.errors,
        }


def embed_check(spec_path: str | None, precision: str = "float", files: dict[str, str] | None = None,
                states: Sequence | None = None, nstates: int = 8, run_qemu: bool = True,
                workdir: str | Path | None = None) -> EmbedReport:
    """Build, analyse and (optionally) run the image; returns the report (``.errors`` empty = pass)."""
    if precision not in ("float", "double"):
        raise UkgenError(f"precision must be float or double, not {precision!r}")
    tools = require_tools(qemu=run_qemu)
    if files is None:
        files = generate_files(spec_path, precision)
    if states is None:
        states = _default_states(spec_path, nstates)
    with tempfile.TemporaryDirectory(prefix="ukgen-embed-") as tmp:
        image = build_image(files, precision, states, workdir or tmp)
        return _analyse(image, tools, run_qemu)


def _default_states(spec_path: str | None, count: int) -> list:
    if spec_path is None:
        raise UkgenError("embed-check needs a spec (for its states) or explicit states")
    from . import derive_file
    from .casadi_check import valid_states

    states = valid_states(derive_file(spec_path), count)
    if not states:
        raise UkgenError(f"{spec_path}: found no valid states to run the image on")
    return states


def double_helpers(graph: CallGraph, rows: list[SymbolRow]) -> tuple[list[str], dict[str, list[str]], int]:
    """Double-precision soft-float routines in the image: names (aliases joined by '/'),
    their direct callers outside the helpers themselves, and their total flash."""
    by_canon: dict[str, set[str]] = {}
    for sym, canon in graph.aliases.items():
        if _DOUBLE_HELPER.match(sym) or _DOUBLE_HELPER.match(canon):
            by_canon.setdefault(canon, set()).update({sym, canon})
    label = {c: "/".join(sorted(names, key=lambda n: (not n.startswith("__aeabi"), n)))
             for c, names in by_canon.items()}
    callers: dict[str, list[str]] = {label[c]: [] for c in by_canon}
    for caller, callees in graph.calls.items():
        if caller in by_canon:
            continue
        for c in callees & set(by_canon):
            callers[label[c]].append(caller)
    names = set().union(*by_canon.values()) if by_canon else set()
    flash = _union_length([(r.address, r.address + r.flash) for r in rows if set(r.name.split("/")) & names])
    return sorted(label.values()), {k: sorted(v) for k, v in callers.items()}, flash


def _analyse(image: Image, tools: dict[str, str], run_qemu: bool) -> EmbedReport:
    name = image.name
    rows, totals = size_report(image, tools["arm-none-eabi-nm"])
    entries = [f"{name}_{e}" for e in ("control", "step", "constraints")]
    stack, graph = stack_analysis(image, tools["arm-none-eabi-objdump"], tools["arm-none-eabi-nm"], entries)
    errors: list[str] = []
    for s in stack:
        if s.bytes is None or s.problems:
            errors.append(f"stack of {s.entry} is not provably bounded: {'; '.join(s.problems) or 'unknown'}")
    helpers, callers, helper_flash = double_helpers(graph, rows)
    if image.precision == "float" and helpers:
        errors.append("the float image contains double-precision helpers: " +
                      "; ".join(f"{h} (called from {', '.join(callers[h]) or '?'})" for h in helpers))
    qemu_states = qemu_status = None
    if run_qemu:
        out = run_image(image.elf)
        try:
            res = parse_output(out, image.precision)
        except ValueError as exc:
            raise ToolchainError(f"QEMU run of {name} ({image.precision}): {exc}") from exc
        qemu_states = res.states
        qemu_status = [int(x) for x in res.control_status]
        by_entry = {f"{name}_{e}": res.stack.get(e) for e in ENTRY_POINTS}
        for s in stack:
            s.measured = by_entry.get(s.entry)
            if s.measured is not None and s.bytes is not None and s.measured > s.bytes:
                errors.append(f"{s.entry}: measured stack {s.measured} B exceeds the static bound {s.bytes} B")
    ops = count_ops(image.source, [f"{name}_real", f"{name}_params"])
    return EmbedReport(
        name=name, precision=image.precision, compiler=image.compiler, cflags=CFLAGS, rows=rows, totals=totals,
        stack=stack, callgraph_source=(".ci (-fcallgraph-info=su) + disassembly" if image.callgraph_info
                                       else "disassembly (bl / tail-call b targets)"),
        ops=ops, generator_ops=generator_op_count(image.source), double_helpers=helpers,
        double_helper_callers=callers, double_helper_flash=helper_flash, qemu_states=qemu_states,
        qemu_status=qemu_status, errors=errors,
        status_names={int(v): k for k, v in re.findall(rf"#define {name.upper()}_STATUS_(\w+)\s+(\d+)", image.header)})


def format_report(rep: EmbedReport, max_library_rows: int = 12) -> str:
    """The human-readable table."""
    L: list[str] = []
    L.append(f"{rep.name} ({rep.precision}) on Cortex-M4F: {rep.compiler} {' '.join(CFLAGS)}")
    L.append("")
    L.append("Flash (.text + .rodata) and RAM (.data + .bss) in bytes")
    hdr = f"  {'function / object':<40} {'origin':<18} {'text':>7} {'rodata':>7} {'data':>6} {'bss':>6} " \
          f"{'flash':>7} {'RAM':>6}"
    L.append(hdr)

    def line(label: str, origin: str, t) -> str:
        return f"  {label:<40} {origin:<18} {t.text:>7} {t.rodata:>7} {t.data:>6} {t.bss:>6} {t.flash:>7} {t.ram:>6}"

    for group, title in (("generated", "generated code"), ("library", "library code pulled in")):
        grp = [r for r in rep.rows if r.group == group]
        shown = grp if group == "generated" else grp[:max_library_rows]
        for r in shown:
            L.append(line(r.name[:40], r.origin[:18], r))
        if len(grp) > len(shown):
            rest = Totals()
            for r in grp[len(shown):]:
                for c in ("text", "rodata", "data", "bss"):
                    rest.add(c, getattr(r, c))
            L.append(line(f"({len(grp) - len(shown)} more)", "", rest))
        L.append(line(f"= {title}", "", rep.totals[group]))
        L.append("")
    L.append(line("= CONTROLLER TOTAL (generated + library)", "", rep.totals["controller"]))
    L.append(line("  test harness (not counted)", "startup+test prog", rep.totals["harness"]))
    L.append(line("  whole image", "", rep.totals["image"]))
    L.append("  (totals: every allocated input section in the link map; rows: arm-none-eabi-nm -S symbol sizes, "
             "aliases merged; .data initialisers also occupy flash)")
    L.append("")
    L.append(f"Worst-case stack per entry point in bytes (call graph: {rep.callgraph_source}; frames: .su for "
             "compiled code, prologue disassembly for library code)")
    L.append(f"  {'entry point':<32} {'static bound':>12} {'measured':>9}  deepest path")
    for s in rep.stack:
        b = "UNBOUNDED" if s.bytes is None else str(s.bytes)
        m = "-" if s.measured is None else str(s.measured)
        L.append(f"  {s.entry:<32} {b:>12} {m:>9}  {' -> '.join(s.path)}")
        for p in s.problems:
            L.append(f"      ! {p}")
    L.append("  (measured: deepest stack use on QEMU over the test states, by stack painting; an interrupt "
             "taken during the call adds its own frame plus up to 104 bytes of exception stacking with FP context)")
    L.append("")
    L.append("Operations in the generated C (static count of source operators in the function bodies; "
             "loops not unrolled)")
    L.append("  (math(): sqrt/fabs/isfinite/... invocations, some are macros or single instructions; calls: other "
             "functions)")
    L.append(f"  {'function':<36} {'+':>6} {'-':>6} {'*':>6} {'/':>6} {'math()':>7} {'calls':>6} {'total':>7}")
    tot = OpCount("total")
    for o in rep.ops:
        L.append(f"  {o.function:<36} {o.add:>6} {o.sub:>6} {o.mul:>6} {o.div:>6} {o.math_calls:>7} "
                 f"{o.other_calls:>6} {o.total:>7}")
        for c in ("add", "sub", "mul", "div", "math_calls", "other_calls"):
            setattr(tot, c, getattr(tot, c) + getattr(o, c))
    L.append(f"  {'= all functions':<36} {tot.add:>6} {tot.sub:>6} {tot.mul:>6} {tot.div:>6} {tot.math_calls:>7} "
             f"{tot.other_calls:>6} {tot.total:>7}")
    if rep.generator_ops is not None:
        L.append(f"  generator's own count of the emitted expressions (stated in {rep.name}.c): {rep.generator_ops}")
    L.append("")
    if rep.double_helpers and rep.precision == "float":
        L.append("ERROR: double-precision helpers in the float image (helper <- direct callers):")
        for h in rep.double_helpers:
            L.append(f"  {h} <- {', '.join(rep.double_helper_callers[h]) or '(only other helpers)'}")
    elif rep.double_helpers:
        gen = sorted({c for cs in rep.double_helper_callers.values() for c in cs if c.startswith(rep.name + "_")})
        L.append(f"Double-precision helpers: {len(rep.double_helpers)} soft-float routines, {rep.double_helper_flash} "
                 f"bytes of flash (expected: the Cortex-M4F's FPU is single precision, so every double operation "
                 f"is a libgcc call; called directly from {', '.join(gen) or 'library code only'})")
    else:
        L.append("Double-precision helpers: none (no __aeabi_d* / *df* soft-float routines in the image)")
    if rep.qemu_states is not None:
        st = rep.qemu_status or []
        nonzero = sorted({s for s in st if s})
        line_ = f"QEMU mps2-an386: ran {rep.qemu_states} states; NAME_control status 0 (OK) at " \
                f"{sum(1 for s in st if not s)}"
        for v in nonzero:
            bits = [n for b, n in sorted(rep.status_names.items()) if v & b] or ["?"]
            line_ += f"; {v} ({'|'.join(bits)}) at {sum(1 for s in st if s == v)}"
        L.append(line_.replace("NAME", rep.name))
    L.append("")
    L.append("embed-check: " + ("OK" if not rep.errors else "FAILED"))
    for e in rep.errors:
        L.append(f"  error: {e}")
    return "\n".join(L) + "\n"


# --------------------------------------------------------------------------- CLI


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", help="spec file (YAML)")
    p.add_argument("--precision", choices=["float", "double"], default="float",
                   help="real type of the generated C (default float, the Cortex-M4F's FPU precision)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--states", type=int, default=8, help="valid states the QEMU run evaluates (default 8)")
    p.add_argument("--no-qemu", action="store_true", help="only build and analyse, do not run on QEMU")
    p.add_argument("--keep", metavar="DIR", help="build in DIR and keep the image, map, .su and .ci files")


def run(args: argparse.Namespace) -> int:
    rep = embed_check(args.spec, args.precision, nstates=args.states, run_qemu=not args.no_qemu,
                      workdir=args.keep)
    if args.json:
        json.dump(rep.to_json(), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(format_report(rep))
    return 0 if not rep.errors else 1


command("embed-check", "cross-compile the generated C for a Cortex-M4F, run it on QEMU and report "
        "flash, RAM, worst-case stack and op counts")(add_args)(run)
