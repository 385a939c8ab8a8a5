"""Fuzzing the loader: whatever the input, ukgen either succeeds or raises its own UkgenError.

Any other exception (KeyError, TypeError, RecursionError, ...) is a bug in ukgen.
"""
from __future__ import annotations

import copy
import io
import json
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ruamel.yaml import YAML

import ukgen
from ukgen.core.errors import UkgenError

ROOT = Path(__file__).resolve().parents[1]
PAPER = (ROOT / "specs" / "zhu_yang_2022.yaml").read_text()
FUZZ = settings(max_examples=150, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
#: tests whose inputs often survive to the (slower) SymPy derivation
FUZZ_SLOW = settings(FUZZ, max_examples=70)


def pipeline(text: str) -> None:
    """Load, model and derive; only UkgenError may escape."""
    try:
        ukgen.derive(ukgen.build_model(ukgen.parse_spec(text, "fuzz.yaml")))
    except UkgenError as exc:
        msg = str(exc)
        assert msg and "Traceback" not in msg
        assert msg.startswith("fuzz.yaml"), msg


def to_yaml(data) -> str:
    yaml = YAML(typ="safe")
    yaml.default_flow_style = None
    out = io.StringIO()
    yaml.dump(data, out)
    return out.getvalue()


# ---------------------------------------------------------------------------
# (a) arbitrary text
# ---------------------------------------------------------------------------
YAMLISH = st.text(alphabet=st.sampled_from(list("abcxyt12 :-[]{},'\"\n\t#&*!|>%@`?_.()+/=") + ["\u00e9", "\x00", "\ufeff"]),
                  max_size=200)


@FUZZ
@given(st.one_of(st.text(max_size=300), YAMLISH))
def test_arbitrary_text(text):
    pipeline(text)


@FUZZ_SLOW
@given(st.sampled_from(PAPER.splitlines(keepends=True)), st.integers(0, 80), YAMLISH)
def test_paper_spec_with_garbage_spliced_in(line, cut, junk):
    i = PAPER.index(line)
    pos = i + min(cut, len(line))
    pipeline(PAPER[:pos] + junk + PAPER[pos:])


# ---------------------------------------------------------------------------
# (b) random YAML documents
# ---------------------------------------------------------------------------
KEYS = ["version", "name", "parameters", "formation", "system", "robots", "dim", "mass", "damping", "position",
        "velocity", "constraints", "band", "servo", "arrival", "d", "lower", "upper", "gain", "target", "h",
        "A", "c", "robot", "radius", "controller", "kappa", "lambda", "k1", "k2", "alpha0", "phi_hat",
        "simulation", "initial", "q", "qd", "t_final", "dt", "coordinates", "M", "C", "G", "f", "diag",
        "uncertainty", "dM", "dC", "dG", "df", "x1", "m1", "junk"]
EXPR_TEXT = st.one_of(
    st.sampled_from(["x1", "x1 - x2", "(x1 - x2)**2 + (y1 - y2)**2", "t", "sin(t)", "1/0", "0**-1", "9**9**9",
                     "__import__('os')", "r_min", "xb1 +", "log(-1)", "sqrt(x1)", "sqrt(-1)", "x1_dot", "",
                     "abs(x1 - x2)", "max(x1, 1)", "sign(y1)", "atan2(y1, x1)", "m1", "exp(1000)", "1e308*10",
                     "(-1)**0.5", "sin((x1 - 5)**0.5)", "min(x1, (x1 - 9)**0.5)", "x1**1000", "pi", "-x2",
                     "acos(5)", "log(0)", "x1/(x1 - x1)", "2**(1/2)", "th1", "q", "t**t"]),
    st.text(alphabet=st.sampled_from(list("xy12t+-*/() .e0pisnq_")), max_size=25),
)
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.integers(), st.floats(),
                    st.text(max_size=20), EXPR_TEXT)


def documents():
    return st.recursive(SCALARS, lambda children: st.one_of(
        st.lists(children, max_size=5),
        st.dictionaries(st.one_of(st.sampled_from(KEYS), st.text(max_size=8)), children, max_size=6)),
        max_leaves=25)


@FUZZ
@given(st.dictionaries(st.sampled_from(KEYS), documents(), max_size=8))
def test_random_documents(doc):
    pipeline(to_yaml(doc))


@FUZZ
@given(documents())
def test_random_json_documents(doc):
    try:
        text = json.dumps(doc, allow_nan=True)
    except (ValueError, TypeError):
        return
    pipeline(text)


# ---------------------------------------------------------------------------
# mutations of the paper's spec
# ---------------------------------------------------------------------------
BASE_DOC = YAML(typ="safe").load(PAPER)


def _paths(obj, prefix=()):
    """All paths (tuples of keys / indices) into a nested structure, the root excluded."""
    out = []
    if isinstance(obj, dict):
        items = obj.items()
    elif isinstance(obj, list):
        items = enumerate(obj)
    else:
        return out
    for k, v in items:
        out.append(prefix + (k,))
        out.extend(_paths(v, prefix + (k,)))
    return out


def _parent(doc, path):
    node = doc
    for k in path[:-1]:
        node = node[k]
    return node


@st.composite
def mutated(draw):
    doc = copy.deepcopy(BASE_DOC)
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = _parent(doc, path)
        kind = draw(st.sampled_from(["delete", "replace", "replace_expr", "junk_key", "wrap", "duplicate"]))
        if kind == "delete":
            del parent[path[-1]]
        elif kind == "replace":
            parent[path[-1]] = draw(SCALARS)
        elif kind == "replace_expr":
            parent[path[-1]] = draw(EXPR_TEXT)
        elif kind == "junk_key":
            target = parent[path[-1]] if isinstance(parent[path[-1]], dict) else parent
            if isinstance(target, dict):
                target[draw(st.one_of(st.sampled_from(KEYS), st.text(min_size=1, max_size=8)))] = draw(SCALARS)
        elif kind == "wrap":
            parent[path[-1]] = [parent[path[-1]]]
        elif kind == "duplicate" and isinstance(parent, list):
            parent.insert(path[-1], copy.deepcopy(parent[path[-1]]))
    return doc


@FUZZ_SLOW
@given(mutated())
def test_mutated_paper_spec(doc):
    pipeline(to_yaml(doc))


LEAVES = [p for p in _paths(BASE_DOC) if not isinstance(_parent(BASE_DOC, p)[p[-1]], (dict, list))]


@FUZZ_SLOW
@given(st.lists(st.tuples(st.sampled_from(LEAVES), EXPR_TEXT), min_size=1, max_size=2))
def test_paper_spec_with_expressions_replaced(changes):
    """Every scalar of the spec (parameters, masses, positions, bounds, gains, ...) replaced by expression text."""
    doc = copy.deepcopy(BASE_DOC)
    for path, text in changes:
        _parent(doc, path)[path[-1]] = text
    pipeline(to_yaml(doc))


def test_unmutated_paper_spec_is_valid():
    d = ukgen.derive(ukgen.build_model(ukgen.parse_spec(to_yaml(BASE_DOC), "fuzz.yaml")))
    assert d.A.shape == (3, 4)
