"""Embedded readiness: cross-compile the generated C for a Cortex-M4F and prove its footprint.

``ukgen embed-check SPEC [--precision float|double] [--json]`` generates the C for a spec,
compiles it with ``arm-none-eabi-gcc`` for a Cortex-M4F (hard float, single-precision FPU,
``-O2 -Werror -Wdouble-promotion``), links it into a small image for QEMU's ``mps2-an386``
board together with the start-up code and a test program from :mod:`ukgen.embedded.support`,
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

Building and running live in :mod:`ukgen.embedded.build`, the analysis in :mod:`ukgen.embedded.analysis`
and :mod:`ukgen.embedded.opcount`.
:func:`ukgen.embedded.build.run_on_qemu` builds the same image for a given table of states and returns the
parsed outputs (used by the tests to compare against the host's double-precision build).
"""
from __future__ import annotations

import re
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ukgen.embedded.analysis import CallGraph, StackResult, SymbolRow, Totals, _union_length, size_report, stack_analysis
from ukgen.embedded.opcount import OpCount, count_ops, generator_op_count
from ukgen.embedded.build import (_DOUBLE_HELPER, CFLAGS, Image, actuator_inputs, build_image, generate_files,
                                   has_workspace, require_tools, run_image, work_size)
from ukgen.embedded.support.testprog import ENTRY_POINTS, WORKSPACE_ENTRY_POINTS, parse_output
from ukgen.core.errors import ToolchainError, UkgenError
from ukgen.core.fsutil import check_output_dir, staged_folder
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
    #: host build of the same C at the same states: did every status agree with the target's?
    host_status_agrees: bool | None = None
    #: float image: worst relative tau error against the double C at the same (float-rounded)
    #: inputs, over the states where the target returned status 0
    float_error_worst: float | None = None
    #: NAME_NU of a spec with ``actuators`` (0: the four-output form)
    inputs: int = 0
    #: float image, spec with actuators: worst relative u error against the double C (same states)
    float_u_error_worst: float | None = None
    #: states compared with the host NumPy module, and the worst relative tau (u) error there
    numpy_states: int | None = None
    numpy_error_worst: float | None = None
    numpy_u_error_worst: float | None = None
    #: NAME_WORK_SIZE (reals) of a controller with NAME_control_ws / NAME_step_ws, and its bytes
    work_size: int | None = None
    work_bytes: int | None = None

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
            "host_status_agrees": self.host_status_agrees, "float_error_worst": self.float_error_worst,
            "inputs": self.inputs, "float_u_error_worst": self.float_u_error_worst,
            "numpy_states": self.numpy_states, "numpy_error_worst": self.numpy_error_worst,
            "numpy_u_error_worst": self.numpy_u_error_worst,
            "work_size": self.work_size, "work_bytes": self.work_bytes,
            "ok": not self.errors,
        }


def embed_check(spec_path: str | None, precision: str = "float", files: dict[str, str] | None = None,
                states: Sequence | None = None, nstates: int = 32, run_qemu: bool = True,
                workdir: str | Path | None = None) -> EmbedReport:
    """Build, analyse and (optionally) run the image; returns the report (``.errors`` empty = pass)."""
    if precision not in ("float", "double"):
        raise UkgenError(f"precision must be float or double, not {precision!r}")
    tools = require_tools(qemu=run_qemu)
    if files is None:
        files = generate_files(spec_path, precision)
    if states is None:
        states = _default_states(spec_path, nstates)
    if workdir is not None:  # kept: built in a private folder, then published into workdir as one set
        check_output_dir(workdir, "--keep folder")
        with staged_folder(workdir) as stage:
            rep, res = _analyse(build_image(files, precision, states, stage), tools, run_qemu)
    else:
        with tempfile.TemporaryDirectory(prefix="ukgen-embed-") as tmp:
            rep, res = _analyse(build_image(files, precision, states, tmp), tools, run_qemu)
    if res is not None:
        _compare_with_host(rep, res, files, states, spec_path)
    return rep


#: float status 0 promises a relative tau error within this of the double result (README "Numerics");
#: for a spec with ``actuators`` the same bound is checked on ``u`` (docs/wheeled.md "Embedded")
FLOAT_TAU_BOUND = 1e-3
#: the double image against the host NumPy module (a separate emitter, double precision, other
#: evaluation order) at the same inputs: relative error of tau (and u) at states where both report
#: the same status and it is 0 or SATURATED (rank loss, ill-conditioning and UNREALISABLE promise
#: no accuracy; the zeroing bits leave nothing to compare)
NUMPY_DOUBLE_BOUND = 1e-9
#: warning bits of a spec with actuators that leave tau and u exact (SATURATED: u scaled by one
#: factor, tau untouched): states with only these are compared like status 0
SATURATED = 64


def _outputs(ctrl, t, q, qd, a) -> tuple[np.ndarray | None, np.ndarray, int]:
    """(u or None, tau, status) of a CController or a generated NumPy module at one state."""
    out = ctrl.control(t, q, qd, a)
    if len(out) == 5:  # a spec with actuators: (u, tau, beta, alpha_hat_dot, status)
        return np.asarray(out[0], dtype=float), np.asarray(out[1], dtype=float), int(out[4])
    return None, np.asarray(out[0], dtype=float), int(out[3])


def _rel(x: np.ndarray, ref: np.ndarray) -> float:
    return float(np.linalg.norm(x - ref) / max(float(np.linalg.norm(ref)), 1e-300))


def _compare_with_host(rep: EmbedReport, res, files: dict[str, str], states: Sequence, spec_path: str | None) -> None:
    """The same C compiled for the host must give the target's status bits at every state; a float
    image's status-0 results must be within FLOAT_TAU_BOUND of the double C at the same inputs; and
    both images' results are compared with the host NumPy module (double) at the same inputs.

    For a spec with ``actuators`` the comparison covers ``u`` as well as ``tau``, and states whose
    only bit is SATURATED count like status 0 (saturation scales ``u`` by one factor and leaves
    ``tau`` alone); a state is compared with a reference only where the reference reports the same
    status (float and double may disagree on a state at the saturation boundary)."""
    from ukgen.codegen.runtime import CController, load_numpy_module

    with tempfile.TemporaryDirectory(prefix="ukgen-embed-host-") as tmp:
        for fname, text in files.items():
            (Path(tmp) / fname).write_text(text, encoding="utf-8")
        host = CController(Path(tmp) / f"{rep.name}.c")
        double = None
        numpy_file = f"{rep.name}_numpy.py"
        numpy_text = files.get(numpy_file)
        if rep.precision == "float" and spec_path is not None:
            dfiles = generate_files(spec_path, "double")
            ddir = Path(tmp) / "double"
            ddir.mkdir()
            for fname, text in dfiles.items():
                (ddir / fname).write_text(text, encoding="utf-8")
            double = CController(ddir / f"{rep.name}.c")
            numpy_text = numpy_text or dfiles.get(numpy_file)
        npmod = None
        if numpy_text is not None:
            (Path(tmp) / "np").mkdir()
            (Path(tmp) / "np" / numpy_file).write_text(numpy_text, encoding="utf-8")
            npmod = load_numpy_module(Path(tmp) / "np" / numpy_file)
        alpha = host.default_alpha()
        agree, worst, worst_u = True, 0.0, 0.0
        np_worst, np_worst_u, np_compared = 0.0, 0.0, 0
        np_bound = FLOAT_TAU_BOUND if rep.precision == "float" else NUMPY_DOUBLE_BOUND
        res_u = res.u
        for i, st in enumerate(states):
            t, q, qd = st[0], st[1], st[2]
            a = st[3] if len(st) > 3 else alpha
            if rep.precision == "float":
                t, q, qd, a = (np.asarray(v, dtype=np.float32).astype(float) for v in (t, q, qd, a))
                t = float(t)
            s_h = _outputs(host, t, q, qd, a)[2]
            s_t = int(res.control_status[i])
            u_t = None if res_u is None else res_u[i]
            if s_h != s_t:
                agree = False
                rep.errors.append(f"state {i}: status {s_t} on the target but {s_h} on the host")
            comparable = s_t & ~SATURATED == 0 if res_u is not None else s_t == 0
            if double is not None and comparable:
                u_d, tau_d, s_d = _outputs(double, t, q, qd, a)
                err = _rel(res.tau[i], tau_d)
                worst = max(worst, err)
                if err > FLOAT_TAU_BOUND:
                    rep.errors.append(f"state {i}: float tau with status {s_t} is {err:.2e} (relative) from the "
                                      f"double result, more than the promised {FLOAT_TAU_BOUND:g}")
                if u_t is not None and s_d == s_t:
                    err_u = _rel(u_t, u_d)
                    worst_u = max(worst_u, err_u)
                    if err_u > FLOAT_TAU_BOUND:
                        rep.errors.append(f"state {i}: float u with status {s_t} is {err_u:.2e} (relative) from "
                                          f"the double result, more than {FLOAT_TAU_BOUND:g}")
            if npmod is not None and s_t & ~SATURATED == 0:
                u_n, tau_n, s_n = _outputs(npmod, t, q, qd, a)
                if s_n != s_t:
                    continue  # float rank loss / ill-conditioning, or a status at a boundary: not comparable
                np_compared += 1
                err = _rel(res.tau[i], tau_n)
                np_worst = max(np_worst, err)
                if err > np_bound:
                    rep.errors.append(f"state {i}: tau on the target is {err:.2e} (relative) from the host NumPy "
                                      f"module, more than {np_bound:g}")
                if u_t is not None:
                    err_u = _rel(u_t, u_n)
                    np_worst_u = max(np_worst_u, err_u)
                    if err_u > np_bound:
                        rep.errors.append(f"state {i}: u on the target is {err_u:.2e} (relative) from the host "
                                          f"NumPy module, more than {np_bound:g}")
        rep.host_status_agrees = agree
        rep.float_error_worst = worst if double is not None else None
        rep.float_u_error_worst = worst_u if double is not None and res_u is not None else None
        if npmod is not None:
            rep.numpy_states = np_compared
            rep.numpy_error_worst = np_worst
            rep.numpy_u_error_worst = np_worst_u if res_u is not None else None


def _default_states(spec_path: str | None, count: int) -> list:
    if spec_path is None:
        raise UkgenError("embed-check needs a spec (for its states) or explicit states")
    from ukgen.symbolic.derivation import derive_file
    from ukgen.symbolic.casadi_check import valid_states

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


def _analyse(image: Image, tools: dict[str, str], run_qemu: bool) -> tuple[EmbedReport, object]:
    name = image.name
    rows, totals = size_report(image, tools["arm-none-eabi-nm"])
    workspace = has_workspace(image.header, name)
    entries = [f"{name}_{e}" for e in ("control", "step", "constraints")]
    if workspace:
        entries += [f"{name}_{e}" for e in WORKSPACE_ENTRY_POINTS]
    stack, graph = stack_analysis(image, tools["arm-none-eabi-objdump"], tools["arm-none-eabi-nm"], entries)
    errors: list[str] = []
    for s in stack:
        if s.bytes is None or s.problems:
            errors.append(f"stack of {s.entry} is not provably bounded: {'; '.join(s.problems) or 'unknown'}")
    helpers, callers, helper_flash = double_helpers(graph, rows)
    if image.precision == "float" and helpers:
        errors.append("the float image contains double-precision helpers: " +
                      "; ".join(f"{h} (called from {', '.join(callers[h]) or '?'})" for h in helpers))
    qemu_states = qemu_status = res = None
    if run_qemu:
        out = run_image(image.elf)
        try:
            res = parse_output(out, image.precision)
        except ValueError as exc:
            raise ToolchainError(f"QEMU run of {name} ({image.precision}): {exc}") from exc
        qemu_states = res.states
        qemu_status = [int(x) for x in res.control_status]
        by_entry = {f"{name}_{e}": res.stack.get(e) for e in ENTRY_POINTS + WORKSPACE_ENTRY_POINTS}
        if workspace:
            errors += _workspace_mismatches(res)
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
        qemu_status=qemu_status, errors=errors, inputs=actuator_inputs(image.header, name),
        work_size=work_size(image.header, name) if workspace else None,
        work_bytes=work_size(image.header, name) * (4 if image.precision == "float" else 8) if workspace else None,
        status_names={int(v): k for k, v in re.findall(rf"#define {name.upper()}_STATUS_(\w+)\s+(\d+)", image.header)}), res


def _workspace_mismatches(res) -> list[str]:
    """NAME_control_ws / NAME_step_ws (a NaN-filled caller buffer) must return exactly what
    NAME_control / NAME_step return at the same inputs on the target (the same values; NaN == NaN)."""
    import numpy as np

    pairs = [("ws_status", "ctl_status"), ("step_ws_status", "step_status")]
    pairs += [(k, k[3:]) for k in ("ws_tau", "ws_beta", "ws_ahd", "ws_u") if k in res.values]
    pairs += [(k, "step_" + k[8:]) for k in ("step_ws_tau", "step_ws_beta", "step_ws_alpha", "step_ws_u")
              if k in res.values]
    out = []
    for ws, plain in pairs:
        a = res.status[ws] if ws.endswith("status") else res.values[ws]
        b = res.status[plain] if plain.endswith("status") else res.values[plain]
        bad = [i for i in range(res.states) if not np.array_equal(a[i], b[i], equal_nan=not ws.endswith("status"))]
        if bad:
            out.append(f"{ws} differs from {plain} (the _ws variant with the caller's workspace) at states {bad[:5]}")
    return out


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
    if rep.work_size is not None:
        L.append(f"  Workspace {rep.name.upper()}_WORK_SIZE = {rep.work_size} reals ({rep.work_bytes} bytes): on the "
                 f"stack of {rep.name}_control / {rep.name}_step (counted in their rows above); "
                 f"{rep.name}_control_ws / {rep.name}_step_ws take it from the caller instead (their rows exclude it)")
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
    if rep.host_status_agrees is not None:
        L.append("Host build of the same C: " + ("every status bit agrees with the target's" if rep.host_status_agrees
                                                  else "status bits DISAGREE with the target's"))
    over = "status-0 states" if not rep.inputs else "states with status 0 or SATURATED only"
    if rep.float_error_worst is not None:
        L.append(f"Float accuracy: worst relative tau error {rep.float_error_worst:.2e} against the double C at the "
                 f"same inputs, over the {over} (bound {FLOAT_TAU_BOUND:g})")
    if rep.float_u_error_worst is not None:
        L.append(f"Float accuracy of the {rep.inputs} actuator inputs u: worst relative error "
                 f"{rep.float_u_error_worst:.2e} against the double C (same states, same status; bound "
                 f"{FLOAT_TAU_BOUND:g})")
    if rep.numpy_error_worst is not None:
        bound = FLOAT_TAU_BOUND if rep.precision == "float" else NUMPY_DOUBLE_BOUND
        ok_bits = "0 or SATURATED" if rep.inputs else "0"
        L.append(f"Host NumPy module (double) at the same inputs, {rep.numpy_states} states (status {ok_bits} on both): "
                 f"worst relative tau error {rep.numpy_error_worst:.2e}"
                 + (f", u {rep.numpy_u_error_worst:.2e}" if rep.numpy_u_error_worst is not None else "")
                 + f" (bound {bound:g})")
    L.append("")
    L.append("embed-check: " + ("OK" if not rep.errors else "FAILED"))
    for e in rep.errors:
        L.append(f"  error: {e}")
    return "\n".join(L) + "\n"
