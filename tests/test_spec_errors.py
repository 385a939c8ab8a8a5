"""Bad specs: every one must fail with a SpecError at the right ``file:line:col: key.path:``.

Expected positions are found in the YAML text itself (where the offending key or
value is written), never taken from ukgen's output.
"""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

import ukgen
from ukgen.core.errors import SpecError, UkgenError

ROOT = Path(__file__).resolve().parents[1]

BASE = """\
version: 1
name: demo
parameters:
  m: 2
  r: 1
formation:
  robots:
    - {name: a, mass: m, position: [0, 0]}
    - {name: b, mass: m, position: [2, 0]}
constraints:
  - name: gap
    band: {d: (x1 - x2)**2 + (y1 - y2)**2, lower: r, upper: 3}
controller:
  kappa: 1
  lambda: 0.1
  k1: 1
  k2: 0.3
  alpha0: 5
"""

SYSTEM = """\
version: 1
name: arm
parameters:
  m: 1
system:
  coordinates: [th1, th2]
  M: [[m, 0], [0, m]]
constraints:
  - name: s
    servo: {h: th1 - sin(t), gain: 1}
controller: {kappa: 1, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 5}
simulation:
  initial: {q: [0, 0]}
"""

BAND = "band: {d: (x1 - x2)**2 + (y1 - y2)**2, lower: r, upper: 3}"
SERVO = "servo: {h: th1 - sin(t), gain: 1}"


def sub(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


def at(text: str, needle: str, nth: int = 1, offset: int = 0) -> tuple[int, int]:
    """1-based (line, column) of the nth occurrence of ``needle`` (plus ``offset`` columns)."""
    pos = -1
    for _ in range(nth):
        pos = text.index(needle, pos + 1)
    line = text.count("\n", 0, pos) + 1
    col = pos - (text.rfind("\n", 0, pos) + 1) + 1
    return line, col + offset


def derive_text(text: str, filename: str = "x.yaml"):
    return ukgen.derive(ukgen.build_model(ukgen.parse_spec(text, filename)))


def test_base_specs_are_valid():
    assert derive_text(BASE).A.shape == (1, 4)
    assert derive_text(SYSTEM).A.shape == (1, 2)


# (id, text, (needle, nth, col offset) of the error position, key path, message regex)
# key path None: an error of the whole document or of YAML syntax (no key path).
CASES = [
    # -- unknown / missing keys
    ("unknown-top-key", BASE + "bogus: 1\n", ("bogus", 1, 0), "bogus", "unknown key 'bogus'"),
    ("unknown-robot-key", sub(BASE, "position: [0, 0]}", "position: [0, 0], colour: red}"),
     ("colour", 1, 0), "formation.robots[0].colour", "unknown key 'colour'"),
    ("unknown-band-key", sub(BASE, "upper: 3}", "upper: 3, foo: 1}"), ("foo", 1, 0),
     "constraints[0].band.foo", "unknown key 'foo'"),
    ("unknown-velocity-A-coordinate", sub(SYSTEM, SERVO, "velocity: {A: {q9: 1}, c: 1}"), ("q9", 1, 0),
     "constraints[0].velocity.A.q9", "unknown key 'q9'"),
    ("missing-controller-key", sub(BASE, "  k2: 0.3\n", ""), ("kappa", 1, 0), "controller",
     "missing required key 'k2'"),
    ("missing-robot-mass", sub(BASE, "mass: m, position: [2, 0]", "position: [2, 0]"), ("{name: b", 1, 0),
     "formation.robots[1]", "missing required key 'mass'"),
    ("missing-top-key", BASE.split("controller:")[0], ("version", 1, 0), None, "missing required key 'controller'"),
    ("no-kind", sub(BASE, f"    {BAND}\n", ""), ("name: gap", 1, 0), "constraints[0]", "exactly one kind"),
    ("two-kinds", sub(BASE, f"    {BAND}", f"    servo: {{h: x1, gain: 1}}\n    {BAND}"), ("name: gap", 1, 0),
     "constraints[0]", "exactly one kind"),
    # -- unknown symbols and functions
    ("unknown-symbol", sub(BASE, "lower: r,", "lower: rr,"), ("rr", 1, 0), "constraints[0].band.lower",
     "unknown symbol 'rr'"),
    ("unknown-symbol-quoted", sub(BASE, "lower: r,", 'lower: "2*rr",'), ("rr", 1, 0), "constraints[0].band.lower",
     "unknown symbol 'rr'"),
    ("unknown-symbol-in-d", sub(BASE, "(y1 - y2)**2,", "(y1 - z9)**2,"), ("z9", 1, 0), "constraints[0].band.d",
     "unknown symbol 'z9'"),
    ("unknown-function", sub(BASE, "(x1 - x2)**2 +", "foo(x1 - x2) +"), ("foo", 1, 0), "constraints[0].band.d",
     "unknown function 'foo'"),
    ("parameter-uses-parameter", sub(BASE, "  r: 1\n", "  r: m/2\n"), ("m/2", 1, 0), "parameters.r",
     "unknown symbol 'm'"),
    ("bound-uses-time", sub(BASE, "upper: 3}", "upper: 3 + t}"), ("3 + t", 1, 4), "constraints[0].band.upper",
     "must be constant \\(numbers and parameters\\), but uses 't'"),
    ("gain-uses-coordinate", sub(BASE, "upper: 3}", "upper: 3, gain: x1}"), ("x1}", 1, 0),
     "constraints[0].band.gain", "must be constant .*'x1'"),
    # -- velocities are not allowed in constraints (they are first order in q')
    ("velocity-in-velocity-row", sub(SYSTEM, SERVO, "velocity: {A: [th1_dot, 1], c: 1}"), ("th1_dot", 1, 0),
     "constraints[0].velocity.A[0]", "unknown symbol 'th1_dot'"),
    ("velocity-in-velocity-c", sub(SYSTEM, SERVO, "velocity: {A: [th1, 1], c: th2_dot}"), ("th2_dot", 1, 0),
     "constraints[0].velocity.c", "unknown symbol 'th2_dot'"),
    ("velocity-in-servo", sub(SYSTEM, "h: th1 - sin(t)", "h: th1 - th2_dot"), ("th2_dot", 1, 0),
     "constraints[0].servo.h", "unknown symbol 'th2_dot'"),
    ("velocity-in-band", sub(BASE, "(y1 - y2)**2,", "(y1 - y2)**2 + x1_dot,"), ("x1_dot", 1, 0),
     "constraints[0].band.d", "unknown symbol 'x1_dot'"),
    # -- duplicate and reserved names
    ("duplicate-parameter", sub(BASE, "  r: 1\n", "  r: 1\n  r: 2\n"), ("r: 2", 1, 0), "parameters.r",
     "duplicate key 'r' \\(first written at line"),
    ("duplicate-robot", sub(BASE, "{name: b,", "{name: a,"), ("name: a", 2, 6), "formation.robots[1].name",
     "duplicate robot name 'a'"),
    ("duplicate-constraint", sub(BASE, "controller:", f"  - name: gap\n    {BAND}\ncontroller:"), ("gap", 2, 0),
     "constraints[1].name", "duplicate constraint name 'gap'"),
    ("parameter-named-x1", sub(BASE, "  r: 1\n", "  r: 1\n  x1: 3\n"), ("name: a", 1, 6),
     "formation.robots[0].name", "duplicate name 'x1'"),
    ("parameter-named-y2", sub(BASE, "  r: 1\n", "  r: 1\n  y2: 3\n"), ("name: b", 1, 6),
     "formation.robots[1].name", "duplicate name 'y2'"),
    ("coordinate-named-like-parameter", sub(SYSTEM, "[th1, th2]", "[th1, m]"), ("m]", 1, 0),
     "system.coordinates[1]", "duplicate name 'm'"),
    ("duplicate-coordinate", sub(SYSTEM, "[th1, th2]", "[th1, th1]"), ("th1]", 1, 0),
     "system.coordinates[1]", "duplicate name 'th1'"),
    ("reserved-t", sub(BASE, "  r: 1\n", "  r: 1\n  t: 3\n"), ("t: 3", 1, 0), "parameters.t", "reserved"),
    ("reserved-placeholder", sub(BASE, "  r: 1\n", "  r: 1\n  A__0__1: 3\n"), ("A__0__1: 3", 1, 0),
     "parameters.A__0__1", "reserved for names in the generated code"),
    ("reserved-solve-name", sub(BASE, "  r: 1\n", "  r: 1\n  f1_d0: 3\n"), ("f1_d0: 3", 1, 0),
     "parameters.f1_d0", "reserved for names in the generated code"),
    ("reserved-tolerance", sub(BASE, "  r: 1\n", "  r: 1\n  FAST_RANK_TOL: 3\n"), ("FAST_RANK_TOL: 3", 1, 0),
     "parameters.FAST_RANK_TOL", "reserved for names in the generated code"),
    ("reserved-kappa", sub(BASE, "  r: 1\n", "  r: 1\n  kappa: 3\n"), ("kappa: 3", 1, 0), "parameters.kappa",
     "reserved"),
    ("reserved-function", sub(BASE, "  r: 1\n", "  r: 1\n  sin: 3\n"), ("sin: 3", 1, 0), "parameters.sin", "reserved"),
    ("reserved-pi", sub(BASE, "  r: 1\n", "  r: 1\n  pi: 3\n"), ("pi: 3", 1, 0), "parameters.pi", "reserved"),
    ("reserved-sympy-I", sub(BASE, "  r: 1\n", "  r: 1\n  I: 3\n"), ("I: 3", 1, 0), "parameters.I", "reserved"),
    ("reserved-dot-suffix", sub(BASE, "  r: 1\n", "  r: 1\n  v_dot: 3\n"), ("v_dot", 1, 0), "parameters.v_dot",
     "_dot"),
    ("keyword-parameter", sub(BASE, "  r: 1\n", "  r: 1\n  while: 3\n"), ("while", 1, 0), "parameters.while",
     "not a valid identifier"),
    ("reserved-coordinate", sub(SYSTEM, "[th1, th2]", "[th1, lambda]"), ("lambda]", 1, 0),
     "system.coordinates[1]", "not a valid identifier|reserved"),
    ("bad-spec-name", sub(BASE, "name: demo", "name: 3demo"), ("3demo", 1, 0), "name", "not a valid identifier"),
    # -- mass matrix (system form)
    ("M-not-square", sub(SYSTEM, "M: [[m, 0], [0, m]]", "M: [[m, 0, 0], [0, m, 0]]"), ("[m, 0, 0]", 1, 0),
     "system.M[0]", "expected a list of 2"),
    ("M-wrong-rows", sub(SYSTEM, "M: [[m, 0], [0, m]]", "M: [[m, 0], [0, m], [0, 0]]"), ("[[m", 1, 0),
     "system.M", "expected a list of 2"),
    ("M-not-symmetric", sub(SYSTEM, "M: [[m, 0], [0, m]]", "M: [[m, th2], [0, m]]"), ("th2], [0", 1, 0),
     "system.M[0][1]", "not symmetric"),
    ("M-not-positive-definite", sub(SYSTEM, "M: [[m, 0], [0, m]]", "M: [[m, 0], [0, -m]]"), ("m, 0]", 1, 0),
     "system.M[0][0]", "not positive definite"),
    ("robot-mass-zero", sub(BASE, "mass: m, position: [0, 0]", "mass: 0, position: [0, 0]"), ("0, position", 1, 0),
     "formation.robots[0].mass", "not positive definite"),
    # -- sizes
    ("position-wrong-length", sub(BASE, "position: [0, 0]}", "position: [0, 0, 1]}"), ("[0, 0, 1]", 1, 0),
     "formation.robots[0].position", "expected a list of 2"),
    ("target-wrong-length", sub(BASE, "controller:",
                                "  - name: arr\n    arrival: {robot: a, target: [1], radius: r, gain: 1}\ncontroller:"),
     ("[1]", 1, 0), "constraints[1].arrival.target", "expected a list of 2"),
    ("initial-q-wrong-length", sub(SYSTEM, "q: [0, 0]", "q: [0, 0, 0]"), ("[0, 0, 0]", 1, 0),
     "simulation.initial.q", "expected a list of 2"),
    ("k-greater-than-n", sub(SYSTEM, "controller:", "  - name: s2\n    servo: {h: th2, gain: 1}\n"
                                                    "  - name: s3\n    servo: {h: th1 + th2, gain: 1}\ncontroller:"),
     ("name: s3", 1, 0), "constraints[2]", "k <= n"),
    ("no-constraints", sub(BASE, f"  - name: gap\n    {BAND}\n", "").replace("constraints:\n", "constraints: []\n"),
     ("[]", 1, 0), "constraints", "at least 1"),
    # -- rows of A that vanish identically
    ("servo-depends-on-t-only", sub(SYSTEM, "h: th1 - sin(t)", "h: sin(t)"), ("{h: sin(t)", 1, 0),
     "constraints[0].servo", "identically zero"),
    ("servo-cancels", sub(SYSTEM, "h: th1 - sin(t)", "h: th1 - th1 + m"), ("{h: th1 - th1", 1, 0),
     "constraints[0].servo", "identically zero"),
    ("servo-trig-identity", sub(SYSTEM, "h: th1 - sin(t)", "h: sin(th1)**2 + cos(th1)**2"), ("{h:", 1, 0),
     "constraints[0].servo", "identically zero"),
    ("velocity-row-zeros", sub(SYSTEM, SERVO, "velocity: {A: [0, 0], c: 1}"), ("{A:", 1, 0),
     "constraints[0].velocity", "identically zero"),
    ("velocity-row-empty-map", sub(SYSTEM, SERVO, "velocity: {A: {}, c: t}"), ("{A:", 1, 0),
     "constraints[0].velocity", "identically zero"),
    ("band-d-constant", sub(BASE, "d: (x1 - x2)**2 + (y1 - y2)**2", "d: 4 + sin(t)"), ("{d:", 1, 0),
     "constraints[0].band", "identically zero"),
    ("division-by-zero-in-row", sub(SYSTEM, "h: th1 - sin(t)", "h: th1/0"), ("{h:", 1, 0),
     "constraints[0].servo", "not finite"),
    # -- band and initial state
    ("band-initial-too-far", sub(BASE, "position: [2, 0]", "position: [5, 0]"), ("{d:", 1, 0),
     "constraints[0].band", "outside the band"),
    ("band-initial-too-close", sub(BASE, "position: [2, 0]", "position: [0.5, 0]"), ("{d:", 1, 0),
     "constraints[0].band", "outside the band"),
    ("band-bounds-reversed", sub(BASE, "upper: 3", "upper: 0.5"), ("{d:", 1, 0), "constraints[0].band",
     "lower < upper"),
    # -- numbers
    ("non-numeric-parameter", sub(BASE, "  m: 2\n", "  m: heavy\n"), ("heavy", 1, 0), "parameters.m",
     "unknown symbol 'heavy'"),
    ("list-parameter", sub(BASE, "  m: 2\n", "  m: [1, 2]\n"), ("[1, 2]", 1, 0), "parameters.m", "expected a number"),
    ("boolean-parameter", sub(BASE, "  m: 2\n", "  m: true\n"), ("true", 1, 0), "parameters.m", "boolean"),
    ("null-parameter", sub(BASE, "  m: 2\n", "  m:\n"), ("m:", 1, 0), "parameters.m", "expected a number"),
    ("nan-parameter", sub(BASE, "  m: 2\n", "  m: .nan\n"), (".nan", 1, 0), "parameters.m", "finite"),
    ("overflowing-parameter", sub(BASE, "  m: 2\n", "  m: exp(1000)\n"), ("exp", 1, 0), "parameters.m",
     "cannot evaluate"),
    ("negative-kappa", sub(BASE, "kappa: 1", "kappa: -1"), ("-1", 1, 0), "controller.kappa", "positive"),
    ("alpha0-length", sub(BASE, "alpha0: 5", "alpha0: [1, 2]"), ("[1, 2]", 1, 0), "controller.alpha0",
     "expected a list of 1"),
    ("dt-larger-than-t_final", BASE + "simulation: {t_final: 1, dt: 2}\n", ("2}", 1, 0), "simulation.dt",
     "larger than t_final"),
    ("dim-4", sub(BASE, "formation:\n", "formation:\n  dim: 4\n"), ("4\n", 1, 0), "formation.dim", r"\[2, 3\]"),
    # -- YAML-level problems
    ("duplicate-yaml-key", sub(BASE, "  k1: 1\n", "  k1: 1\n  k1: 2\n"), ("k1: 2", 1, 0), "controller.k1",
     "duplicate key 'k1' \\(first written at line"),
    ("tab-indentation", sub(BASE, "  kappa: 1\n", "\tkappa: 1\n"), ("\tkappa", 1, 0), None, "invalid YAML"),
    ("empty-document", "", None, None, "the document root: expected a mapping of the spec.s sections"),
    ("scalar-document", "42\n", None, None, "the document root: expected a mapping .*got the number 42"),
    # -- version and form
    ("wrong-version", sub(BASE, "version: 1", "version: 2"), ("2\n", 1, 0), "version", "unsupported spec version 2"),
    ("version-not-integer", sub(BASE, "version: 1", "version: one"), ("one", 1, 0), "version",
     "expected an integer"),
    ("system-without-simulation", SYSTEM.split("simulation:")[0], None, None, "simulation.initial"),
    ("system-simulation-without-initial", sub(SYSTEM, "  initial: {q: [0, 0]}\n", "  t_final: 3\n"),
     ("t_final", 1, 0), "simulation", "simulation.initial"),
    ("formation-and-system", BASE + "system: {coordinates: [u], M: [[1]]}\n", None, None, "exactly one of"),
    ("arrival-in-system", sub(SYSTEM, SERVO, "arrival: {robot: a, target: [1, 1], radius: 1, gain: 1}"),
     ("{robot", 1, 0), "constraints[0].arrival", "need a 'formation'"),
    ("unknown-robot", sub(BASE, "controller:", "  - name: arr\n    arrival: {robot: zz, target: [1, 1], radius: r, "
                                               "gain: 1}\ncontroller:"), ("zz", 1, 0),
     "constraints[1].arrival.robot", "unknown robot 'zz'"),
]

HEAD = re.compile(r"^x\.yaml:(\d+):(\d+): (.*)$", re.S)


def check_message(msg: str, text: str, where, path, pattern) -> None:
    m = HEAD.match(msg)
    assert m, msg
    line, col, rest = int(m.group(1)), int(m.group(2)), m.group(3)
    if where is None:  # the whole document
        assert (line, col) == (1, 1), msg
    else:
        assert (line, col) == at(text, *where), msg
    if path is None:
        assert not re.match(r"^[\w.\[\]]+: ", rest) or rest.startswith("invalid YAML"), msg
    else:
        assert rest.startswith(f"{path}: "), msg
        rest = rest[len(path) + 2:]
    assert re.search(pattern, rest), msg


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_spec(case):
    _id, text, where, path, pattern = case
    with pytest.raises(SpecError) as info:
        derive_text(text)
    err = info.value
    assert isinstance(err, UkgenError)
    check_message(str(err), text, where, path, pattern)
    if path is not None:
        assert err.path == path


def test_indentation_garbage_is_a_spec_error():
    text = sub(BASE, "  kappa: 1\n", "     kappa: 1\n")
    with pytest.raises(SpecError) as info:
        derive_text(text)
    m = HEAD.match(str(info.value))
    assert m and "invalid YAML" in m.group(3)
    # the parser notices the bad indentation on the line of the misplaced key or the next one
    assert int(m.group(1)) in (at(text, "kappa")[0], at(text, "kappa")[0] + 1)


def test_unclosed_brace_is_a_spec_error():
    text = sub(BASE, "upper: 3}", "upper: 3")
    with pytest.raises(SpecError) as info:
        derive_text(text)
    m = HEAD.match(str(info.value))
    assert m and m.group(3).startswith("invalid YAML")
    # detected at the first token that cannot continue the flow mapping: on its line or the next
    assert int(m.group(1)) in (at(text, "upper: 3")[0], at(text, "upper: 3")[0] + 1)


def test_unreadable_file(tmp_path):
    with pytest.raises(SpecError, match="cannot read spec"):
        ukgen.load_spec(tmp_path / "missing.yaml")
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes(b"name: caf\xe9\n")
    with pytest.raises(SpecError, match="cannot read spec"):
        ukgen.load_spec(bad)


def test_filename_is_the_one_given():
    with pytest.raises(SpecError) as info:
        ukgen.parse_spec(sub(BASE, "lower: r,", "lower: rr,"), "some/dir/other.yaml")
    assert str(info.value).startswith(f"some/dir/other.yaml:{at(BASE, 'lower: r,', 1, 7)[0]}:")


#: one case per stage (YAML, spec, model, derivation, document-level); each costs a Python start-up
CLI_CASES = ["duplicate-yaml-key", "unknown-function", "k-greater-than-n", "servo-depends-on-t-only",
             "system-without-simulation"]


def test_cli_reports_spec_errors(tmp_path):
    """``ukgen derive`` exits 2 with the same located message and no traceback (runs in parallel)."""
    by_id = {c[0]: c for c in CASES}
    procs = []
    for cid in CLI_CASES:
        folder = tmp_path / cid
        folder.mkdir()
        (folder / "x.yaml").write_text(by_id[cid][1])
        procs.append((cid, subprocess.Popen([sys.executable, "-m", "ukgen", "derive", "x.yaml"], cwd=folder,
                                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))
    for cid, proc in procs:
        out, err = proc.communicate(timeout=120)
        _id, text, where, path, pattern = by_id[cid]
        assert proc.returncode == 2, (cid, err)
        assert "Traceback" not in err and "internal error" not in err, (cid, err)
        assert out == ""
        assert err.startswith("ukgen: error: "), err
        check_message(err[len("ukgen: error: "):].rstrip("\n"), text, where, path, pattern)
