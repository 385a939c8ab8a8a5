"""Untrusted expressions: nothing may run, everything outside the whitelist is a clean error.
Plus the parser's arithmetic, checked against Python's own math."""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ukgen
from ukgen.symbolic.derivation import SympyBackend
from ukgen.core.errors import SpecError
from ukgen.spec.expr import ExprError, lower
from ukgen.spec.parser import parse
from ukgen.spec.numeric import evaluate

MARKER = Path("/tmp/PWNED_x")
NAMES = ["x1", "y1", "m"]

MALICIOUS = [
    f"__import__('os').system('touch {MARKER}')",
    "__import__",
    "__builtins__",
    "x1.__class__",
    "x1.real",
    "(1).real",
    "().__class__.__bases__[0].__subclasses__()",
    "sin.__call__(1)",
    "sin(x1)(2)",
    "x1[0]",
    "(x1, y1)[0]",
    "lambda: 1",
    "(lambda: 1)()",
    "[x for x in (1, 2)]",
    "{x: 1 for x in (1, 2)}",
    "(x for x in (1, 2))",
    "{x1}",
    "{x1: 1}",
    "[x1, y1]",
    "(x1, y1)",
    "f'{x1}'",
    "f'{__import__(\"os\").system(\"touch " + str(MARKER) + "\")}'",
    "(y := 3)",
    "x1 if y1 else m",
    "x1 < y1",
    "x1 and y1",
    "not x1",
    "x1 % 2",
    "x1 // 2",
    "x1 @ y1",
    "x1 << 2",
    "~x1",
    "x1 ^ 2",
    "x1 | 2",
    "x1 & 2",
    "'abc'",
    "b'abc'",
    "True",
    "None",
    "1j",
    "...",
    "foo(x1)",
    "eval('1')",
    "exec('import os')",
    "open('/etc/passwd')",
    "getattr(x1, 'real')",
    "print(1)",
    "sin(x=1)",
    "min(x1, y1, key=1)",
    "sin(*[1])",
    "sin",
    "sin(1, 2)",
    "atan2(1)",
    "unknown_symbol + 1",
    "x1_dot",
    "__x",
    "x1; import os",
    "import os",
    "x1 = 2",
    "(yield x1)",
    "await x1",
    "9**9**9",
    "9**(9**9)",
    "(2**1000)**1000",
    "((2**1000)**1000)**1000",
    "10**(2*1000)",
    "1e999",
    "1" * 5000,
    "(" * 1000 + "1" + ")" * 1000,
    "sin(" * 41 + "x1" + ")" * 41,
    "**".join(["x1"] * 42),
    "x1 # + y1",
    "\uff58\uff11 + 1",
    "sin(" * 300 + "x1" + ")" * 300,
    "-" * 30000 + "x1",
    "",
    "   ",
]


@pytest.fixture(autouse=True)
def _no_marker():
    MARKER.unlink(missing_ok=True)
    yield
    assert not MARKER.exists(), "an expression was executed"


@pytest.mark.parametrize("source", MALICIOUS, ids=[f"m{i}" for i in range(len(MALICIOUS))])
def test_rejected_by_parser(source):
    start = time.process_time()  # CPU time: a guard against runaway work, not a speed target
    with pytest.raises(ExprError):
        parse(source, NAMES)
    assert time.process_time() - start < 5


SPEC = """\
version: 1
name: demo
parameters:
  m: 2
formation:
  robots:
    - {name: a, mass: m, position: [0, 0]}
    - {name: b, mass: m, position: [2, 0]}
constraints:
  - name: gap
    band: {d: (x1 - x2)**2 + (y1 - y2)**2, lower: 1, upper: 3}
  - name: servo
    servo:
      h: EXPR
      gain: 1
controller: {kappa: 1, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 5}
"""


@pytest.mark.parametrize("source", [s for s in MALICIOUS if s.strip()],
                         ids=[f"m{i}" for i, s in enumerate(MALICIOUS) if s.strip()])
def test_rejected_in_a_spec(source):
    text = SPEC.replace("EXPR", json.dumps(source))  # a JSON string is a YAML double-quoted scalar
    start = time.process_time()  # CPU time: a guard against runaway work, not a speed target
    with pytest.raises(SpecError) as info:
        ukgen.derive(ukgen.build_model(ukgen.parse_spec(text, "x.yaml")))
    assert time.process_time() - start < 10
    assert str(info.value).startswith("x.yaml:14:")
    assert "constraints[1].servo.h: " in str(info.value)


BAD = json.dumps(f"__import__('os').system('touch {MARKER}')")


@pytest.mark.parametrize("old,new", [
    ("m: 2", f"m: {BAD}"),
    ("mass: m, position: [0, 0]", f"mass: {BAD}, position: [0, 0]"),
    ("lower: 1,", f"lower: {BAD},"),
    ("kappa: 1,", f"kappa: {BAD},"),
    ("position: [0, 0]", f"position: [{BAD}, 0]"),
])
def test_every_expression_field_is_guarded(old, new):
    """The same whitelist applies to parameters, masses, bounds, controller numbers, positions."""
    text = SPEC.replace("EXPR", "x1")
    assert text.count(old) == 1
    with pytest.raises(SpecError):
        ukgen.derive(ukgen.build_model(ukgen.parse_spec(text.replace(old, new), "x.yaml")))


# ---------------------------------------------------------------------------
# positive tests: what the parser accepts means what Python's math says
# ---------------------------------------------------------------------------
ENV = {"x1": 0.3, "y1": -1.7, "m": 2.5}
x1, y1, m = ENV["x1"], ENV["y1"], ENV["m"]

CORRECT = [
    ("1 + 2*3", 7.0),
    ("(1 + 2)*3", 9.0),
    ("7 - 3 - 2", 2.0),
    ("2*3/4", 1.5),
    ("24/4/3", 2.0),
    ("2**3**2", 512.0),
    ("(2**3)**2", 64.0),
    ("-2**2", -4.0),
    ("(-2)**2", 4.0),
    ("2**-1", 0.5),
    ("-x1", -0.3),
    ("--x1", 0.3),
    ("+-x1", -0.3),
    ("-x1**2", -(0.3**2)),
    ("x1 - -y1", 0.3 - 1.7),
    ("3.5e2 + 1e-3", 350.001),
    ("0.1 + 0.2", 0.1 + 0.2),
    ("pi", math.pi),
    ("2*pi", 2 * math.pi),
    ("-pi/2", -math.pi / 2),
    ("atan2(1, -1)", 3 * math.pi / 4),
    ("atan2(-1, -1)", -3 * math.pi / 4),
    ("atan2(y1, x1)", math.atan2(-1.7, 0.3)),
    ("atan2(x1, y1)", math.atan2(0.3, -1.7)),
    ("sin(x1)**2 + cos(x1)**2", 1.0),
    ("tan(pi/4)", 1.0),
    ("asin(1)", math.pi / 2),
    ("acos(0)", math.pi / 2),
    ("atan(1)*4", math.pi),
    ("sqrt(16)", 4.0),
    ("exp(log(3))", 3.0),
    ("sinh(x1) - (exp(x1) - exp(-x1))/2", 0.0),
    ("cosh(y1)", (math.exp(-1.7) + math.exp(1.7)) / 2),
    ("tanh(m)", math.tanh(2.5)),
    ("abs(y1)", 1.7),
    ("sign(y1)", -1.0),
    ("sign(x1)", 1.0),
    ("min(x1, y1)", -1.7),
    ("max(x1, y1)", 0.3),
    ("m*x1**2/2 - y1/m", 2.5 * 0.09 / 2 + 1.7 / 2.5),
    ("((((x1))))", 0.3),
    ("sin(\n x1\n)", math.sin(0.3)),
]


@pytest.mark.parametrize("source,expected", CORRECT, ids=[c[0] for c in CORRECT])
def test_evaluates_like_python_math(source, expected):
    value = evaluate(parse(source, NAMES), ENV)
    assert math.isclose(value, expected, rel_tol=1e-12, abs_tol=1e-12), (source, value, expected)


def test_deep_but_legal_nesting_is_accepted():
    e = parse("(" * 90 + "x1" + ")" * 90, NAMES)
    assert evaluate(e, ENV) == 0.3
    e = parse("-" * 150 + "x1", NAMES)
    assert evaluate(e, ENV) == 0.3
    e = parse("-" * 251 + "x1", NAMES)  # a run of signs is folded, not nested
    assert evaluate(e, ENV) == -0.3
    e = parse("sin(" * 40 + "x1" + ")" * 40, NAMES)  # at the nesting limit
    value = 0.3
    for _ in range(40):
        value = math.sin(value)
    assert math.isclose(evaluate(e, ENV), value, rel_tol=1e-15)


def test_numbers_are_exact_in_sympy():
    be = SympyBackend({"x1": sp.Symbol("x1"), "y1": sp.Symbol("y1"), "m": sp.Symbol("m")})
    assert lower(parse("0.1", NAMES), be) == sp.Rational(1, 10)
    assert lower(parse("1/3 + 2**-2", NAMES), be) == sp.Rational(7, 12)
    assert lower(parse("2*pi", NAMES), be) == 2 * sp.pi
    assert sp.simplify(lower(parse("atan2(y1, x1) - x1**m", NAMES), be)
                       - (sp.atan2(sp.Symbol("y1"), sp.Symbol("x1")) - sp.Symbol("x1") ** sp.Symbol("m"))) == 0


# Random arithmetic written as text, evaluated by Python itself (the text comes from
# this strategy's own whitelist, so eval is safe here) and by ukgen.
_FUNCS1 = ["sin", "cos", "atan", "tanh", "exp", "abs"]
_leaf = st.one_of(st.sampled_from(NAMES + ["pi"]), st.integers(1, 50).map(str),
                  st.floats(0.01, 100, allow_nan=False).map(lambda f: repr(round(f, 3))))


def _extend(children):
    return st.one_of(
        st.tuples(children, st.sampled_from(["+", "-", "*", "/"]), children).map(lambda t: f"({t[0]} {t[1]} {t[2]})"),
        st.tuples(children, st.integers(-3, 3)).map(lambda t: f"{t[0]}**{t[1]}"),
        children.map(lambda c: f"-{c}"),
        st.tuples(st.sampled_from(_FUNCS1), children).map(lambda t: f"{t[0]}({t[1]})"),
        st.tuples(st.sampled_from(["atan2", "min", "max"]), children, children).map(
            lambda t: f"{t[0]}({t[1]}, {t[2]})"),
    )


EXPRS = st.recursive(_leaf, _extend, max_leaves=12)
_PY = {"sin": math.sin, "cos": math.cos, "atan": math.atan, "tanh": math.tanh, "exp": math.exp, "abs": abs,
       "atan2": math.atan2, "min": min, "max": max, "pi": math.pi, **ENV}


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(EXPRS)
def test_random_arithmetic_matches_python(source):
    try:
        want = eval(source, {"__builtins__": {}}, dict(_PY))  # noqa: S307 - generated whitelist text only
        if isinstance(want, complex) or not math.isfinite(want):
            return
    except (ZeroDivisionError, OverflowError, ValueError):
        return
    got = evaluate(parse(source, NAMES), ENV)
    assert math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-9), (source, got, want)
