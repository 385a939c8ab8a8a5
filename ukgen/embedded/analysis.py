"""Footprint analysis of a linked Cortex-M4F image: sizes from the map and nm, and the worst-case
stack from .su/.ci files and the disassembly (op counts of the C: :mod:`ukgen.embedded.opcount`)."""
from __future__ import annotations

import bisect
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable


from ukgen.embedded.build import GENERATED_OBJECT, HARNESS_OBJECTS, Image, _run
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

    A branch target is the function whose code contains the target *address* (the last function
    header at or below it), not objdump's ``<label+offset>``: objdump labels an address with the
    nearest symbol below it, which can be an absolute linker symbol (the image is larger than 16 kB,
    so ``STACK_SIZE = 0x4000`` names addresses inside a libgcc routine) rather than the function.
    """
    import bisect

    g = CallGraph()
    starts: list[tuple[int, str]] = sorted((int(m.group(1), 16), m.group(2)) for m in
                                           (_FUNC_HDR.match(ln) for ln in text.splitlines()) if m)
    addrs = [a for a, _ in starts]

    def target(ops: str) -> str | None:
        t = _TARGET.search(ops)
        if t is None:
            return None
        a = re.match(r"(?:[^,]*,\s*)?([0-9a-f]+)\s+<", ops)  # "4114 <f+0x14>" or "r3, 4114 <f+0x14>" (cbz)
        if a is not None:
            i = bisect.bisect_right(addrs, int(a.group(1), 16)) - 1
            if i >= 0:
                return starts[i][1]
        return t.group(1)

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
            t = target(ops)
            if t and t != cur:
                g.add_call(cur, t)
        elif base == "blx" or (base == "bx" and not ops.startswith("lr")) or \
                (base in ("mov", "ldr") and ops.startswith("pc") and "[sp]" not in ops):
            g.indirect.add(cur)
        elif re.fullmatch(r"(b|cbz|cbnz)(eq|ne|cs|hs|cc|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le|al)?", base) and "<" in ops:
            t = target(ops)
            if t and t != cur:
                g.add_call(cur, t)  # tail call or jump into another function's code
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
