"""Generate (and parse the output of) a C test program for a generated controller.

The program evaluates ``NAME_constraints``, ``NAME_control`` and ``NAME_step`` at a
fixed table of states.  Inputs are embedded as IEEE-754 bit patterns (so the target
sees exactly the values the host chose) and every output is printed as the hex bit
pattern of the value, so nothing is lost in decimal conversion and no ``printf`` float
support is needed (newlib-nano lacks it).  Output lines are

    <kind> <state index> <hex> <hex> ...

with kinds ``alpha`` (alpha_hat used), ``con_status``, ``A``, ``b``, ``c``, ``ctl_status``,
``tau``, ``beta``, ``ahd`` (alpha_hat_dot), ``step_status``, ``step_tau``, ``step_beta``,
``step_alpha``; for a spec with ``actuators`` (``NAME_NU`` inputs: ``NAME_control(..., u, tau,
beta, alpha_hat_dot)``, ``NAME_step(..., u, tau, beta)``) also ``u`` and ``step_u``; for a controller with a workspace (``NAME_WORK_SIZE``,
``NAME_control_ws`` and ``NAME_step_ws``, called with a static buffer filled with NaN bytes) also
``ws_status``, ``ws_tau``, ``ws_beta``, ``ws_ahd``, ``step_ws_status``, ``step_ws_tau``,
``step_ws_beta``, ``step_ws_alpha`` (and ``ws_u``, ``step_ws_u`` with actuators); on the target also ``stack <entry point> <bytes>`` (the deepest stack use
measured by painting the stack before each call) and finally ``done <count>``.

Built with ``-DUKGEN_HOST`` it prints with ``fputs`` instead of semihosting (used for the
sanitizer build on the host).
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

#: dt used for the NAME_step call of the test program
STEP_DT = 1e-3

KINDS = ("alpha", "con_status", "A", "b", "c", "ctl_status", "tau", "beta", "ahd",
         "step_status", "step_tau", "step_beta", "step_alpha")
#: printed only for a controller with actuators (nu > 0): the inputs of NAME_control and NAME_step
ACTUATOR_KINDS = ("u", "step_u")
#: printed only for a controller with the caller-workspace variants NAME_control_ws / NAME_step_ws
WORKSPACE_KINDS = ("ws_status", "ws_tau", "ws_beta", "ws_ahd", "step_ws_status", "step_ws_tau", "step_ws_beta",
                   "step_ws_alpha")
WORKSPACE_ACTUATOR_KINDS = ("ws_u", "step_ws_u")
#: groups of kinds that are printed all or none
OPTIONAL_KINDS = (ACTUATOR_KINDS, WORKSPACE_KINDS, WORKSPACE_ACTUATOR_KINDS)
ENTRY_POINTS = ("constraints", "control", "step")
WORKSPACE_ENTRY_POINTS = ("control_ws", "step_ws")


def _bits(x: float, precision: str) -> str:
    x = float(x)
    if precision == "float":
        return "0x%08XU" % struct.unpack("<I", struct.pack("<f", x))[0]
    return "0x%016XULL" % struct.unpack("<Q", struct.pack("<d", x))[0]


def rounded(x: float, precision: str) -> float:
    """``x`` as the target sees it (rounded to float32 for float builds)."""
    if precision == "float":
        return struct.unpack("<f", struct.pack("<f", float(x)))[0]
    return float(x)


def _state_parts(state) -> tuple[float, list[float], list[float], list[float] | None]:
    if len(state) == 3:
        t, q, qd = state
        alpha = None
    elif len(state) == 4:
        t, q, qd, alpha = state
        alpha = None if alpha is None else [float(a) for a in np.ravel(alpha)]
    else:
        raise ValueError("a state is (t, q, qd) or (t, q, qd, alpha_hat)")
    return float(t), [float(v) for v in np.ravel(q)], [float(v) for v in np.ravel(qd)], alpha


def generate_test_program(name: str, precision: str, states: Sequence, nq: int, nalpha: int,
                          measure_stack: bool = True, nu: int = 0, workspace: bool = False) -> str:
    """C source of the test program for controller ``name`` (header ``name.h``).

    ``states`` are ``(t, q, qd)`` (alpha_hat from ``NAME_default_alpha``) or
    ``(t, q, qd, alpha_hat)``. ``nu``: the controller's ``NAME_NU`` (a spec with ``actuators``;
    its control and step functions take ``u[]`` before ``tau[]``), 0 for the four-output form
    (the program then fails to compile if the header defines ``NAME_NU``). ``workspace``: the header
    has ``NAME_WORK_SIZE``, ``NAME_control_ws`` and ``NAME_step_ws``; they are called too (after
    control and step, at the same inputs) and their stack measured.
    """
    if precision not in ("float", "double"):
        raise ValueError(f"precision must be 'float' or 'double', not {precision!r}")
    if not states:
        raise ValueError("the test program needs at least one state")
    if nu < 0:
        raise ValueError(f"nu must be >= 0, not {nu}")
    NAME = name.upper()
    # the actuator form: u[] before tau[] in control and step (a header without NAME_NU has neither)
    if nu:
        nu_check = f"typedef char ukgen_check_nu[({NAME}_NU == {nu}) ? 1 : -1];"
        u_decl = f"\n        real_t u[{NAME}_NU], u2[{NAME}_NU];"
        u_arg, u2_arg = "u, ", "u2, "
        u_put = f'\n        put_reals("u", s, u, {NAME}_NU);'
        u2_put = f'\n        put_reals("step_u", s, u2, {NAME}_NU);'
    else:
        nu_check = (f"#ifdef {NAME}_NU\n#error \"{name}.h has actuators ({NAME}_NU): generate the program with nu\"\n"
                    "#endif")
        u_decl = u_arg = u2_arg = u_put = u2_put = ""
    entries = ENTRY_POINTS + (WORKSPACE_ENTRY_POINTS if workspace else ())
    ws_block = ""
    if workspace:
        ua = "u3, " if nu else ""
        ub = "u4, " if nu else ""
        ws_block = f"""
        memset(work, 0xFF, sizeof work); /* NaN bytes: the result must not depend on the contents */
        MEASURE_BEGIN();
        st = {name}_control_ws(t, q, qd, alpha, &p, {ua}tau3, beta3, ahd3, work);
        MEASURE_END(3);
        put_status("ws_status", s, st);{f'{chr(10)}        put_reals("ws_u", s, u3, {NAME}_NU);' if nu else ""}
        put_reals("ws_tau", s, tau3, {NAME}_NQ);
        put_reals("ws_beta", s, beta3, {NAME}_NC);
        put_reals("ws_ahd", s, ahd3, {NAME}_NALPHA);

        memcpy(alpha_step, alpha, sizeof alpha);
        memset(work, 0xFF, sizeof work);
        MEASURE_BEGIN();
        st = {name}_step_ws(t, dt, q, qd, alpha_step, &p, {ub}tau4, beta4, work);
        MEASURE_END(4);
        put_status("step_ws_status", s, st);{f'{chr(10)}        put_reals("step_ws_u", s, u4, {NAME}_NU);' if nu else ""}
        put_reals("step_ws_tau", s, tau4, {NAME}_NQ);
        put_reals("step_ws_beta", s, beta4, {NAME}_NC);
        put_reals("step_ws_alpha", s, alpha_step, {NAME}_NALPHA);"""
    ws_decl = ""
    if workspace:
        ws_decl = (f"\n        real_t tau3[{NAME}_NQ], beta3[{NAME}_NC], ahd3[{NAME}_NALPHA], tau4[{NAME}_NQ], "
                   f"beta4[{NAME}_NC];" + (f"\n        real_t u3[{NAME}_NU], u4[{NAME}_NU];" if nu else ""))
    ws_static = f"static real_t work[{NAME}_WORK_SIZE];\n" if workspace else ""
    nentry = len(entries)
    entry_names = ", ".join(f'"{e}"' for e in entries)
    zeros = ", ".join("0" for _ in entries)
    width = 1 + 2 * nq + nalpha
    utype = "uint32_t" if precision == "float" else "uint64_t"
    rows, have_alpha = [], []
    for s in states:
        t, q, qd, alpha = _state_parts(s)
        if len(q) != nq or len(qd) != nq:
            raise ValueError(f"state has {len(q)}/{len(qd)} coordinates/velocities, the controller has {nq}")
        if alpha is not None and len(alpha) != nalpha:
            raise ValueError(f"state has {len(alpha)} adaptive parameters, the controller has {nalpha}")
        vals = [t] + q + qd + (alpha if alpha is not None else [0.0] * nalpha)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError("states must be finite")
        rows.append("    {" + ", ".join(_bits(v, precision) for v in vals) + "}")
        have_alpha.append("1" if alpha is not None else "0")
    hexdigits = 8 if precision == "float" else 16
    n = len(states)
    return f"""\
/* Test program generated by ukgen.embedded.support.testprog: evaluates {name}_constraints,
 * {name}_control and {name}_step at {n} fixed states and prints every output as the hex
 * bit pattern of the value. Build with -DUKGEN_HOST for a hosted (stdio) build. */
#include <stdint.h>
#include <string.h>
#include "{name}.h"

#ifdef UKGEN_HOST
#include <stdio.h>
static void out_write(const char *s) {{ fputs(s, stdout); }}
#else
#include "semihost.h"
static void out_write(const char *s) {{ semihost_write0(s); }}
#endif

typedef {name}_real real_t;
typedef {utype} bits_t;

/* compile-time checks that the table matches the header */
typedef char ukgen_check_nq[({NAME}_NQ == {nq}) ? 1 : -1];
typedef char ukgen_check_nalpha[({NAME}_NALPHA == {nalpha}) ? 1 : -1];
typedef char ukgen_check_real[(sizeof(real_t) == sizeof(bits_t)) ? 1 : -1];
{nu_check}

#define NSTATES {n}
#define WIDTH {width} /* t, q[NQ], qd[NQ], alpha_hat[NALPHA] */
static const bits_t inputs[NSTATES][WIDTH] = {{
{(","+chr(10)).join(rows)}
}};
static const unsigned char have_alpha[NSTATES] = {{{", ".join(have_alpha)}}};

{ws_static}static char line[1024];
static unsigned line_len;

static void flush_line(void)
{{
    line[line_len] = '\\0';
    out_write(line);
    line_len = 0;
}}

static void put_char(char ch)
{{
    if (line_len + 2 >= sizeof line) {{
        flush_line();
    }}
    line[line_len++] = ch;
}}

static void put_str(const char *s)
{{
    while (*s != '\\0') {{
        put_char(*s++);
    }}
}}

static void put_uint(unsigned long v)
{{
    char tmp[24];
    int k = 0;
    do {{
        tmp[k++] = (char)('0' + (int)(v % 10UL));
        v /= 10UL;
    }} while (v != 0UL && k < (int)sizeof tmp);
    while (k > 0) {{
        put_char(tmp[--k]);
    }}
}}

static void put_hex(bits_t v)
{{
    static const char digits[] = "0123456789abcdef";
    int sh;
    put_char(' ');
    for (sh = {hexdigits - 1} * 4; sh >= 0; sh -= 4) {{
        put_char(digits[(unsigned)((v >> sh) & 0xFU)]);
    }}
}}

static void put_reals(const char *kind, unsigned idx, const real_t *x, unsigned count)
{{
    unsigned i;
    put_str(kind);
    put_char(' ');
    put_uint(idx);
    for (i = 0; i < count; ++i) {{
        bits_t b;
        memcpy(&b, &x[i], sizeof b);
        put_hex(b);
    }}
    put_char('\\n');
    flush_line();
}}

static void put_status(const char *kind, unsigned idx, int status)
{{
    put_str(kind);
    put_char(' ');
    put_uint(idx);
    put_hex((bits_t)(unsigned)status);
    put_char('\\n');
    flush_line();
}}

static real_t from_bits(bits_t b)
{{
    real_t x;
    memcpy(&x, &b, sizeof x);
    return x;
}}

#if !defined(UKGEN_HOST) && {1 if measure_stack else 0}
/* Stack measurement: paint the free stack below the caller's sp, call, then find the
 * deepest word that changed.  stack_paint is a leaf without a frame at -O2, so its sp
 * equals the caller's sp at the call. */
#define STACK_PAINT 0xC5A5C5A5U
extern uint32_t __stack_limit[];

static __attribute__((noinline)) void stack_paint(void)
{{
    uint32_t *p = __stack_limit;
    uint32_t *sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    while (p < sp) {{
        *p++ = STACK_PAINT;
    }}
}}

static __attribute__((noinline)) uintptr_t stack_low_water(void)
{{
    const volatile uint32_t *p = __stack_limit;
    while (*p == STACK_PAINT) {{
        ++p;
    }}
    return (uintptr_t)p;
}}

static uintptr_t current_sp(void)
{{
    uintptr_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    return sp;
}}

#define MEASURE_BEGIN() do {{ stack_paint(); sp0 = current_sp(); }} while (0)
#define MEASURE_END(slot) do {{ uintptr_t used_ = sp0 - stack_low_water(); \\
    if (used_ > stack_max[slot]) {{ stack_max[slot] = used_; }} }} while (0)
#define MEASURING 1
#else
#define MEASURE_BEGIN() do {{ }} while (0)
#define MEASURE_END(slot) do {{ }} while (0)
#define MEASURING 0
#endif

int main(void)
{{
    {name}_params p;
    unsigned s;
#if MEASURING
    static const char *const entry[{nentry}] = {{{entry_names}}};
    uintptr_t stack_max[{nentry}] = {{{zeros}}};
    uintptr_t sp0;
    unsigned e;
#endif
    {name}_default_params(&p);
    for (s = 0; s < NSTATES; ++s) {{
        real_t t, q[{NAME}_NQ], qd[{NAME}_NQ], alpha[{NAME}_NALPHA], alpha_step[{NAME}_NALPHA];
        real_t A[{NAME}_NC * {NAME}_NQ], b[{NAME}_NC], c[{NAME}_NC];
        real_t tau[{NAME}_NQ], beta[{NAME}_NC], ahd[{NAME}_NALPHA];
        real_t tau2[{NAME}_NQ], beta2[{NAME}_NC];{u_decl}{ws_decl}
        const real_t dt = ({name}_real){STEP_DT!r};
        int st;
        unsigned i;
        t = from_bits(inputs[s][0]);
        for (i = 0; i < {NAME}_NQ; ++i) {{
            q[i] = from_bits(inputs[s][1 + i]);
            qd[i] = from_bits(inputs[s][1 + {NAME}_NQ + i]);
        }}
        if (have_alpha[s]) {{
            for (i = 0; i < {NAME}_NALPHA; ++i) {{
                alpha[i] = from_bits(inputs[s][1 + 2 * {NAME}_NQ + i]);
            }}
        }} else {{
            {name}_default_alpha(alpha);
        }}
        put_reals("alpha", s, alpha, {NAME}_NALPHA);

        MEASURE_BEGIN();
        st = {name}_constraints(t, q, qd, &p, A, b, c);
        MEASURE_END(0);
        put_status("con_status", s, st);
        put_reals("A", s, A, {NAME}_NC * {NAME}_NQ);
        put_reals("b", s, b, {NAME}_NC);
        put_reals("c", s, c, {NAME}_NC);

        MEASURE_BEGIN();
        st = {name}_control(t, q, qd, alpha, &p, {u_arg}tau, beta, ahd);
        MEASURE_END(1);
        put_status("ctl_status", s, st);{u_put}
        put_reals("tau", s, tau, {NAME}_NQ);
        put_reals("beta", s, beta, {NAME}_NC);
        put_reals("ahd", s, ahd, {NAME}_NALPHA);

        memcpy(alpha_step, alpha, sizeof alpha);
        MEASURE_BEGIN();
        st = {name}_step(t, dt, q, qd, alpha_step, &p, {u2_arg}tau2, beta2);
        MEASURE_END(2);
        put_status("step_status", s, st);{u2_put}
        put_reals("step_tau", s, tau2, {NAME}_NQ);
        put_reals("step_beta", s, beta2, {NAME}_NC);
        put_reals("step_alpha", s, alpha_step, {NAME}_NALPHA);{ws_block}
    }}
#if MEASURING
    for (e = 0; e < {nentry}; ++e) {{
        put_str("stack ");
        put_str(entry[e]);
        put_char(' ');
        put_uint((unsigned long)stack_max[e]);
        put_char('\\n');
        flush_line();
    }}
#endif
    put_str("done ");
    put_uint(NSTATES);
    put_char('\\n');
    flush_line();
    return 0;
}}
"""


@dataclass
class ProgramOutput:
    """Parsed output of the test program: arrays of shape (states, size) per kind."""

    precision: str
    states: int
    values: dict[str, np.ndarray] = field(default_factory=dict)
    status: dict[str, np.ndarray] = field(default_factory=dict)
    stack: dict[str, int] = field(default_factory=dict)

    @property
    def tau(self) -> np.ndarray:
        return self.values["tau"]

    @property
    def beta(self) -> np.ndarray:
        return self.values["beta"]

    @property
    def alpha_hat_dot(self) -> np.ndarray:
        return self.values["ahd"]

    @property
    def u(self) -> np.ndarray | None:
        """The actuator inputs of NAME_control (a spec with ``actuators``), else None."""
        return self.values.get("u")

    @property
    def control_status(self) -> np.ndarray:
        return self.status["ctl_status"]


def _decode(h: str, precision: str) -> float:
    v = int(h, 16)
    if precision == "float":
        return struct.unpack("<f", struct.pack("<I", v))[0]
    return struct.unpack("<d", struct.pack("<Q", v))[0]


def parse_output(text: str, precision: str) -> ProgramOutput:
    """Parse the test program's output; raises ValueError if it is incomplete."""
    rows: dict[str, dict[int, list[str]]] = {k: {} for k in KINDS + sum(OPTIONAL_KINDS, ())}
    stack: dict[str, int] = {}
    done = None
    for raw in text.splitlines():
        parts = raw.split()
        if not parts:
            continue
        kind = parts[0]
        if kind == "done" and len(parts) == 2:
            done = int(parts[1])
        elif kind == "stack" and len(parts) == 3:
            stack[parts[1]] = int(parts[2])
        elif kind in rows and len(parts) >= 2:
            rows[kind][int(parts[1])] = parts[2:]
        elif kind == "FAULT":
            raise ValueError(f"the test program faulted: {raw.strip()}")
    if done is None:
        tail = "\n".join(text.splitlines()[-5:])
        raise ValueError(f"the test program did not finish (no 'done' line); last output:\n{tail}")
    out = ProgramOutput(precision=precision, states=done, stack=stack)
    for group in OPTIONAL_KINDS:  # e.g. a controller without actuators prints no u lines
        if not any(rows[k] for k in group):
            for k in group:
                del rows[k]
    for kind, by_idx in rows.items():
        if sorted(by_idx) != list(range(done)):
            raise ValueError(f"the test program printed {len(by_idx)} '{kind}' lines for {done} states")
        if kind.endswith("status"):
            out.status[kind] = np.array([int(by_idx[i][0], 16) for i in range(done)], dtype=np.int64)
        else:
            out.values[kind] = np.array([[_decode(h, precision) for h in by_idx[i]] for i in range(done)],
                                        dtype=float)
    return out
