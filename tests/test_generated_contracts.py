"""Contracts of the generated code over generated specs (issue 12 items 9-12).

Item 9: the C is -Werror clean (gcc and clang, double and float) for every kind of mass matrix
crossed with every kind of constraint row and the coordinates the rows touch: a diagonal Mb with
one servo on q1 used to leave ``unused variable 'gm_1'``.
"""
from __future__ import annotations

import itertools
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from conftest import have

WARN = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wshadow", "-Wunused", "-fsyntax-only"]
FLOAT = ["-Wdouble-promotion", "-Wfloat-conversion"]

#: mass matrices of 4 coordinates: how ukgen builds Mb^-1 (diag / symbolic block / run-time Cholesky)
M_KINDS = {
    "diag_const": "{diag: [m1, m2, m3, m4]}",
    "diag_q": "{diag: [m1 + m2*cos(q2)**2, m2, m3, m4]}",
    "diag_t": "{diag: [m1*(2 + sin(t)), m2, m1, m4]}",
    "full_const": "[[m1 + m2, m2, 0, 0], [m2, m2, 0, 0], [0, 0, m3, 0], [0, 0, 0, m4]]",
    "full_q": "[[m1 + m2*cos(q2), m2, 0, 0], [m2, m2, 0, 0], [0, 0, m3, 0], [0, 0, 0, m4*(2 + sin(t))]]",
    # m1 I + m2 v v^T with v = (1, cos q1, 1, sin q2): one 4 x 4 q-dependent block -> run-time Cholesky
    "runtime": "[[m1 + m2, m2*cos(q1), m2, m2*sin(q2)], [m2*cos(q1), m1 + m2*cos(q1)**2, m2*cos(q1), "
               "m2*cos(q1)*sin(q2)], [m2, m2*cos(q1), m1 + m2, m2*sin(q2)], [m2*sin(q2), m2*cos(q1)*sin(q2), "
               "m2*sin(q2), m1 + m2*sin(q2)**2]]",
}
SERVO_Q1 = "  - name: s1\n    servo: {h: q1 - a*sin(t), gain: 2}\n"
SERVO_Q12 = "  - name: s12\n    servo: {h: q1 + q2 - a, gain: 2}\n"
SERVO_Q4 = "  - name: s4\n    servo: {h: q4 - a*sin(2*t), gain: 1}\n"
VEL_Q23 = "  - name: v23\n    velocity: {A: {q2: 1, q3: 2}, c: -q2}\n"
VEL_Q2 = "  - name: v2\n    velocity: {A: {q2: 1}, c: -a*q2}\n"
BAND_Q13 = "  - name: b13\n    band: {d: (q1 - q3)**2, lower: 0.5, upper: 3, gain: 1, target: 0.5}\n"
BAND_Q34 = "  - name: b34\n    band: {d: (q3 - q4)**2 + q3**2, lower: 0.1, upper: 4}\n"
#: row sets: which kinds of rows and which coordinates they touch (some coordinates untouched)
ROWS = {
    "servo_q1": SERVO_Q1,
    "servo_q12": SERVO_Q12,
    "velocity_q23": VEL_Q23,
    "band_q13_servo_q4": BAND_Q13 + SERVO_Q4,
    "all_kinds": SERVO_Q1 + VEL_Q2 + BAND_Q34,
}


def mechanical_spec(name: str, mass: str, rows: str) -> str:
    return f"""version: 1
name: {name}
parameters: {{m1: 2.0, m2: 0.5, m3: 1.5, m4: 0.7, a: 0.3}}
system:
  coordinates: [q1, q2, q3, q4]
  M: {mass}
  C: {{diag: [0.1, 0.1, 0.1, 0.1]}}
  G: [0, sin(q2), 0, q4]
constraints:
{rows}controller: {{kappa: 5, lambda: 0.05, k1: 1, k2: 0.5, alpha0: 1, phi_hat: [1, q1_dot**2]}}
simulation:
  initial: {{q: [0.1, 0.2, 1.2, 0.3], qd: [0, 0, 0, 0]}}
"""


FORMATIONS = {
    # robot r2 is touched by no row; equal masses share one group
    "arrival_r1_only": ("m1", "m1", "  - name: go\n    arrival: {robot: r1, target: [3, 1], radius: 0.5, gain: 1}\n"),
    "band_arrival": ("2*m1", "m2",
                            "  - name: gap\n    band: {d: (x1 - x2)**2 + (y1 - y2)**2, lower: 0.5, upper: 5, gain: 1,"
                            " target: 1}\n  - name: go\n    arrival: {robot: r2, target: [3, 1], radius: 0.5, gain: 1}\n"),
}


def formation_spec(name: str, mass1: str, mass2: str, rows: str) -> str:
    return f"""version: 1
name: {name}
parameters: {{m1: 2.0, m2: 3.0}}
formation:
  dim: 2
  robots:
    - {{name: r1, mass: {mass1}, damping: 0.5, position: [0, 0]}}
    - {{name: r2, mass: {mass2}, damping: 0.5, position: [1.5, 0.5]}}
constraints:
{rows}controller: {{kappa: 5, lambda: 0.05, k1: 1, k2: 0.5, alpha0: 1}}
"""


CASES = [(f"{m}__{r}", mechanical_spec("g", M_KINDS[m], ROWS[r])) for m, r in itertools.product(M_KINDS, ROWS)]
CASES += [(f"formation__{f}", formation_spec("g", *FORMATIONS[f])) for f in FORMATIONS]


def _compile_all(c_files: list[tuple[Path, str]]) -> list[str]:
    jobs = [(cc, c, prec) for c, prec in c_files for cc in ("gcc", "clang") if have(cc)]

    def run(job: tuple[str, Path, str]) -> str:
        cc, c, prec = job
        res = subprocess.run([cc, *WARN, *(FLOAT if prec == "float" else []), str(c)], capture_output=True, text=True)
        return "" if res.returncode == 0 and not res.stderr else f"{cc} {prec}: {res.stderr}"

    with ThreadPoolExecutor(2) as pool:
        return [e for e in pool.map(run, jobs) if e]


@pytest.mark.parametrize("case", [c[0] for c in CASES])
def test_werror_clean_over_generated_specs(case, tmp_path):
    """Every (M kind, rows) case builds and its C compiles with -Werror -Wextra -Wpedantic -Wshadow,
    gcc and clang, double and float (-Wdouble-promotion -Wfloat-conversion); the NumPy module
    compiles as Python."""
    from ukgen.build import plan_for
    from ukgen.emitters.c import emit_c
    from ukgen.emitters.numpy_emitter import emit_numpy

    text = dict(CASES)[case]
    spec = tmp_path / "g.yaml"
    spec.write_text(text)
    plan = plan_for(spec)
    files = []
    for prec in ("double", "float"):
        out = tmp_path / prec
        out.mkdir()
        for fname, code in emit_c(plan, prec).items():
            (out / fname).write_text(code)
        files.append((out / "g.c", prec))
    compile(emit_numpy(plan)["g_numpy.py"], "g_numpy.py", "exec")
    errors = _compile_all(files)
    assert not errors, "\n".join(errors)
