"""Semantic checks at load (issue 12 items 4, 7, 8 and the smaller list): a spec whose own initial
state makes an expression non-finite, a negative gain, names that break the C, look-alike
characters, comments inside expressions... each is a SpecError at its line with its key path,
and through the CLI exit code 2 (never 3, "internal error")."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import ukgen
from ukgen.spec.reserved import reserved_c_names
from ukgen.core.errors import SpecError

SYSTEM = """\
version: 1
name: arm
parameters:
  m: 1
  m1: 1000000
system:
  coordinates: [q1, q2]
  M: MMM
constraints:
  - name: s
    servo:
      h: HHH
      gain: GGG
controller: {kappa: 1, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 5}
simulation:
  initial: {q: [0, 0]}
"""

FORMATION = """\
version: 1
name: demo
parameters:
  r: 1
formation:
  robots:
    - {name: a, mass: 1, position: [0, 0]}
    - {name: b, mass: 1, position: [2, 0]}
constraints:
  - name: arr
    arrival: {robot: a, target: [1, 1], radius: RADIUS, gain: 1}
  - name: gap
    band: {d: (x1 - x2)**2 + (y1 - y2)**2, lower: r, upper: 3, gain: BANDGAIN}
controller: {kappa: 1, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 5}
"""


def system(h: str = "q1 - sin(t)", M: str = "[[m, 0], [0, m]]", gain: str = "1") -> str:
    return SYSTEM.replace("HHH", h).replace("MMM", M).replace("GGG", gain)


def formation(radius: str = "0.5", band_gain: str = "1") -> str:
    return FORMATION.replace("RADIUS", radius).replace("BANDGAIN", band_gain)


def derive(text: str):
    return ukgen.derive(ukgen.build_model(ukgen.parse_spec(text, "x.yaml")))


def where(text: str, needle: str, offset: int | None = 0) -> str:
    """``x.yaml:LINE:COL: `` of ``needle`` plus ``offset`` columns (``offset=None``: ``x.yaml:LINE:`` only)."""
    pos = text.index(needle) + (offset or 0)
    line = text.count("\n", 0, pos) + 1
    if offset is None:
        return f"x.yaml:{line}:"
    return f"x.yaml:{line}:{pos - (text.rfind(chr(10), 0, pos) + 1) + 1}: "


# (id, text, needle of the position (+ column offset), key path, message part)
CASES = [
    # item 4: no internal errors
    ("zero-division-in-M", system(M="[[1/q1, 0], [0, m]]"), ("1/q1", 0), "system.M[0][0]",
     "M[0][0] divides by zero at the initial state"),
    ("sin-150-deep", system(h="'" + "sin(" * 150 + "q1" + ")" * 150 + "'"), ("'sin(", 1 + 4 * 41),
     "constraints[0].servo.h", "nested too deeply"),
    ("power-tower-100", system(h="'" + "**".join(["q1"] * 100) + "'"), ("'q1", None), "constraints[0].servo.h",
     "nested too deeply"),
    ("integer-beyond-4300-digits", system(h="'q1*" + "*".join(["10**300"] * 17) + "'"), ("h: ", 0),
     "constraints[0].servo", "more than about 1200 digits"),
    ("constant-beyond-double", system(h="'q1*" + "*".join(["10**300"] * 2) + "'"), ("h: ", 0),
     "constraints[0].servo", "magnitude about 1e+600"),
    # item 8: the spec's own initial state
    ("h-divides-by-zero", system(h="1/q1"), ("1/q1", 0), "constraints[0].servo.h", "divides by zero at the initial"),
    ("h-log-of-zero", system(h="log(q1)"), ("log(q1)", 0), "constraints[0].servo.h", "outside its domain"),
    ("h-sqrt-negative", system(h="sqrt(q1 - 1)"), ("sqrt", 0), "constraints[0].servo.h", "outside its domain"),
    ("row-infinite", system(h="sqrt(q1)"), ("h: ", 0), "constraints[0].servo",
     "is not finite at the initial state"),
    ("phi-hat-infinite", system().replace("alpha0: 5}", "alpha0: 5, phi_hat: [1/q2]}"), ("1/q2", 0),
     "controller.phi_hat[0]", "divides by zero"),
    ("G-outside-domain", system().replace("  M: [[m, 0], [0, m]]\n", "  M: [[m, 0], [0, m]]\n  G: [log(q1), 0]\n"),
     ("log(q1)", 0), "system.G[0]", "outside its domain"),
    ("negative-servo-gain", system(gain="-1"), ("-1", 0), "constraints[0].servo.gain", "unstable"),
    ("negative-servo-gain-parameter", system(gain="-m"), ("-m", 0), "constraints[0].servo.gain", "gain -1 < 0"),
    ("negative-band-gain", formation(band_gain="-0.5"), ("-0.5", 0), "constraints[1].band.gain", "unstable"),
    ("negative-radius", formation(radius="-r"), ("-r", 0), "constraints[0].arrival.radius", "radius -1 < 0"),
    ("servo-gain-uses-t", system(gain="t"), ("t\n", 0), "constraints[0].servo.gain",
     "must be constant (numbers and parameters), but uses 't'"),
    ("band-lower-uses-x1", formation().replace("lower: r", "lower: x1"), ("x1, upper", 0),
     "constraints[1].band.lower", "must be constant"),
    # item 7: names that break the C
    ("parameter-NAN", system().replace("  m: 1\n", "  m: 1\n  NAN: 2\n"), ("NAN", 0), "parameters.NAN",
     "macro of <math.h>"),
    ("parameter-M_PI", system().replace("  m: 1\n", "  m: 1\n  M_PI: 2\n"), ("M_PI", 0), "parameters.M_PI",
     "macro of <math.h>"),
    ("parameter-own-macro", system().replace("  m: 1\n", "  m: 1\n  ARM_NQ: 2\n"), ("ARM_NQ", 0),
     "parameters.ARM_NQ", "macro of the generated C"),
    ("parameter-own-errors", system().replace("  m: 1\n", "  m: 1\n  ARM_ERRORS: 2\n"), ("ARM_ERRORS", 0),
     "parameters.ARM_ERRORS", "generated C"),
    ("coordinate-INFINITY", system(h="INFINITY").replace("[q1, q2]", "[INFINITY, q2]"), ("INFINITY, q2", 0),
     "system.coordinates[0]", "macro of <math.h>"),
    ("constraint-name-HUGE_VAL", system().replace("name: s\n", "name: HUGE_VAL\n"), ("HUGE_VAL", 0),
     "constraints[0].name", "macro of <math.h>"),
    ("spec-named-underscore", system().replace("name: arm", "name: _"), ("_\n", 0), "name", "starts with '_'"),
    # smaller list
    ("fullwidth-lookalike", system(h="q1 + \uff4d1"), ("\uff4d1", 0), "constraints[0].servo.h",
     "non-ASCII character"),
    ("non-ascii-parameter-name", system().replace("  m: 1\n", "  m: 1\n  \uff4d2: 2\n"), ("\uff4d2", 0),
     "parameters.\uff4d2", "non-ASCII character"),
    ("hash-in-quoted-expression", system(h="'q1 # + q2'"), ("# +", 0), "constraints[0].servo.h",
     "'#' is not allowed"),
    ("yaml-comment-eats-expression", system(h="q1 # + q2"), ("q1 #", 0), "constraints[0].servo.h",
     "is a YAML comment"),
    ("flow-style-comma", system().replace("    servo:\n      h: HHH\n      gain: GGG\n".replace("HHH", "q1 - sin(t)")
                                          .replace("GGG", "1"), "    servo: {h: atan2(q2, q1) - 1, gain: 1}\n"),
     ("q1) - 1", 0), "constraints[0].servo.q1) - 1", "quote the expression or use block style"),
    ("flow-style-comma-in-list", system().replace("alpha0: 5}", "alpha0: [5, 5], phi_hat: [max(q1, 1), 1]}"),
     ("max(q1", None), "controller.phi_hat[0]", "quote the expression or use block style"),
    ("nul-byte", system().replace("  m: 1\n", "  m: 1\x00\n"), ("\x00", 0), None, "control character U+0000"),
    ("5000-digit-integer", system().replace("  m: 1\n", "  m: " + "1" * 5000 + "\n"), ("1111", 0), None,
     "5000 digits"),
    ("unknown-yaml-tag", system().replace("  m: 1\n", "  m: !foo 2\n"), ("!foo", 0), "parameters.m",
     "YAML tag '!foo' is not supported"),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_rejected_at_its_line(case):
    _id, text, (needle, offset), path, part = case
    with pytest.raises(SpecError) as info:
        derive(text)
    msg = str(info.value)
    head = where(text, needle, offset)
    assert msg.startswith(head), (msg, head)
    if path:
        assert f": {path}: " in msg, msg
    assert part in msg, msg


def test_error_columns_count_characters_not_bytes():
    text = system(h="'q1 + zz'").replace("name: arm", "name: arm\ndescription: \u00e9\u00e9\u00e9 \u00e9")
    with pytest.raises(SpecError) as info:
        derive(text.replace("h: 'q1 + zz'", "h: '\u00e9\u00e9' "))
    assert str(info.value).startswith(where(text.replace("h: 'q1 + zz'", "h: '\u00e9\u00e9' "), "\u00e9\u00e9'"))
    # a multi-byte character earlier on the same line does not shift the column of a later error
    line = "      h: 'q1 + zz'  # \u00e9\u00e9"
    bad = text.replace("      h: 'q1 + zz'", line)
    with pytest.raises(SpecError) as info:
        derive(bad)
    assert str(info.value).startswith(where(bad, "zz'")), str(info.value)


def test_accepted_inputs_that_used_to_fail():
    # the random-state row check evaluates in NumPy floats: (q1+10)**300 overflows to inf, no exception
    d = derive(system(h="'q1 + 1e-300*(q1 + 10)**300'"))
    assert d.A.shape == (1, 2)
    d = derive(system(h="q1**m1").replace("q: [0, 0]", "q: [0.5, 0]"))  # 3**1e6 at random states
    assert d.A.shape == (1, 2)
    # `!!str 2` is the string '2', read as the number it spells
    spec = ukgen.parse_spec(system().replace("  m: 1\n", "  m: !!str 2\n"), "x.yaml")
    assert spec.parameters["m"] == 2.0
    # a plain YAML comment after an expression is still fine
    assert derive(system(h="q1 - sin(t)  # follow a sine")).A.shape == (1, 2)


def test_every_reserved_name_is_rejected_as_a_parameter():
    """The whole reserved list of the generated code (ukgen/spec/reserved.py) is refused."""
    base = system()
    refused = 0
    for name in sorted(reserved_c_names("arm")):
        if not name.isidentifier() or not name.isascii() or name.lower() in ("true", "false", "none", "null"):
            continue  # (YAML reads True/False/None keys as booleans/null: refused as non-string keys)
        with pytest.raises(SpecError) as info:
            ukgen.parse_spec(base.replace("  m: 1\n", f"  m: 1\n  {name}: 2\n"), "x.yaml")
        assert f"parameters.{name}: " in str(info.value) or "not a valid identifier" in str(info.value), name
        refused += 1
    assert refused > 300


def test_raw_bytes_are_hashed(tmp_path):
    import hashlib

    text = system()
    lf = tmp_path / "lf.yaml"
    lf.write_bytes(text.encode())
    crlf = tmp_path / "crlf.yaml"
    crlf.write_bytes(text.replace("\n", "\r\n").encode())
    assert ukgen.load_spec(lf).sha256 == hashlib.sha256(lf.read_bytes()).hexdigest()
    assert ukgen.load_spec(crlf).sha256 == hashlib.sha256(crlf.read_bytes()).hexdigest()
    assert ukgen.load_spec(crlf).sha256 != ukgen.load_spec(lf).sha256


def test_warning_for_unreachable_band_target(capsys):
    text = formation().replace("gain: 1}\ncontroller", "gain: 1, target: 5}\ncontroller")
    derive(text)
    err = capsys.readouterr().err
    assert err.startswith("ukgen: warning: " + where(text, "5}")), err
    assert "never reach" in err


#: item 4 through the command line: exit 2, located message, no "internal error"
CLI = ["zero-division-in-M", "sin-150-deep", "power-tower-100", "integer-beyond-4300-digits", "h-divides-by-zero",
       "parameter-NAN", "nul-byte"]


def test_cli_exit_code_2(tmp_path):
    by_id = {c[0]: c for c in CASES}
    procs = []
    for cid in CLI:
        folder = tmp_path / cid
        folder.mkdir()
        (folder / "x.yaml").write_bytes(by_id[cid][1].encode())
        procs.append((cid, subprocess.Popen([sys.executable, "-m", "ukgen", "derive", "x.yaml"], cwd=folder,
                                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))
    for cid, proc in procs:
        out, err = proc.communicate(timeout=300)
        _id, text, (needle, offset), path, part = by_id[cid]
        assert proc.returncode == 2, (cid, err)
        assert "internal error" not in err and "Traceback" not in err, (cid, err)
        assert err.startswith("ukgen: error: " + where(text, needle, offset)), err
        assert not path or f": {path}: " in err, err
        assert part in err, err
        assert out == ""


def test_paper_spec_untouched():
    root = Path(__file__).resolve().parents[1]
    for path in sorted((root / "specs").glob("*.yaml")):
        ukgen.derive_file(path)


def test_row_evaluator_matches_lambdify():
    """The load-time checks' NumPy-float64 evaluator agrees with SymPy's lambdify on every example."""
    import random

    import numpy as np
    import sympy as sp

    from ukgen.symbolic.checks import _Evaluator
    from ukgen.symbolic.checks import sample_state

    root = Path(__file__).resolve().parents[1]
    for path in sorted((root / "specs").glob("*.yaml")):
        d = ukgen.derive_file(path)
        syms = [d.t, *d.q, *d.qd, *d.params.values()]
        exprs = [*d.A, *d.b, *d.c, *d.phi_hat]
        f = sp.lambdify(syms, exprs, "numpy")
        rng = random.Random(7)
        for _ in range(3):
            pt = sample_state(d, rng)
            ev = _Evaluator(pt)
            ours = np.array([float(ev(e)) for e in exprs])
            with np.errstate(all="ignore"):  # random states may lie outside a band: nan in both
                ref = np.array(f(*[pt[s] for s in syms]), dtype=float)
            ok = np.isfinite(ref)
            assert np.array_equal(ok, np.isfinite(ours)), path
            assert np.allclose(ours[ok], ref[ok], rtol=1e-12, atol=1e-12), path
