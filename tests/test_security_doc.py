"""docs/security.md stays true: every test it names exists, its limits table is the code's, and the
claims that no other test shows (YAML tags, located UTF-8 errors, the coordinate limit) hold."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

import ukgen
from ukgen.core import limits
from ukgen.core.errors import SpecError

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "security.md"
MARKER = Path("/tmp/ukgen_PWNED_yaml_tag")

SYSTEM = """\
version: 1
name: arm
parameters:
  m: 1
system:
  coordinates: [q1, q2]
  M: [[m, 0], [0, m]]
constraints:
  - name: s
    servo: {h: q1 - sin(t), gain: 1}
controller: {kappa: 1, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 5}
simulation:
  initial: {q: [0, 0]}
"""


def _references(text: str) -> list[tuple[str, str]]:
    """(file, test) for every `tests/FILE.py::TEST` and every `::TEST` (which means the file named last)."""
    refs, current = [], None
    for m in re.finditer(r"`(tests/[\w/]+\.py)?::(\w+)`|`(tests/[\w/]+\.py)`", text):
        if m.group(3):
            current = m.group(3)
            continue
        current = m.group(1) or current
        assert current, f"::{m.group(2)} has no file before it"
        refs.append((current, m.group(2)))
    return refs


def test_every_named_test_exists():
    refs = _references(DOC.read_text(encoding="utf-8"))
    assert len(refs) > 60
    missing = [f"{f}::{t}" for f, t in refs
               if not re.search(rf"^def {t}\(", (ROOT / f).read_text(encoding="utf-8"), re.M)]
    assert not missing, f"docs/security.md names tests that do not exist: {missing}"


def test_every_named_case_exists():
    """`case NAME` / `cases NAME, NAME` refer to ids of the parametrized CASES of the files named."""
    text = DOC.read_text(encoding="utf-8")
    ids = set()
    for f in ("tests/test_spec_semantics.py", "tests/test_spec_errors.py"):
        ids |= set(re.findall(r'^    \("([\w-]+)",', (ROOT / f).read_text(encoding="utf-8"), re.M))
    named = set()
    for m in re.finditer(r"\bcases?\s+((?:`[\w-]+`(?:,\s*|\s+and\s+)?)+)", text):
        named |= set(re.findall(r"`([\w-]+)`", m.group(1)))
    assert len(named) > 20
    assert named <= ids, f"unknown case ids in docs/security.md: {sorted(named - ids)}"


def test_limits_table_matches_the_code():
    rows = re.findall(r"^\| `(MAX_\w+)` \| ([0-9e.]+) \|", DOC.read_text(encoding="utf-8"), re.M)
    table = {name: float(value) for name, value in rows}
    code = {name: float(getattr(limits, name)) for name in dir(limits) if name.startswith("MAX_")}
    assert table == code


@pytest.mark.parametrize("old,new", [
    ("name: arm", 'name: !!python/object/apply:os.system ["touch {m}"]'),
    ("  m: 1\n", '  m: !!python/object/apply:os.system ["touch {m}"]\n'),
    ("  m: 1\n", "  m: !!python/object/apply:os.system\n    args: [\"touch {m}\"]\n"),
    ("  initial: {q: [0, 0]}", '  initial: {q: !!python/object/apply:os.system ["touch {m}"]}'),
    ("  M: [[m, 0], [0, m]]", '  M: !!python/object/new:os.system ["touch {m}"]'),
])
def test_python_yaml_tags_never_run(old, new):
    """A Python tag anywhere is read as plain YAML (and then refused): nothing is constructed or run."""
    MARKER.unlink(missing_ok=True)
    text = SYSTEM.replace(old, new.replace("{m}", str(MARKER)), 1)
    assert text != SYSTEM
    with pytest.raises(SpecError) as info:
        ukgen.derive(ukgen.build_model(ukgen.parse_spec(text, "x.yaml")))
    assert str(info.value).startswith("x.yaml:")
    assert not MARKER.exists(), "a YAML tag ran a command"


def test_whole_document_python_tag_never_runs():
    MARKER.unlink(missing_ok=True)
    with pytest.raises(SpecError):
        ukgen.parse_spec(f'!!python/object/apply:os.system ["touch {MARKER}"]\n', "x.yaml")
    assert not MARKER.exists()


@pytest.mark.parametrize("tag,outcome", [
    ("!!python/name:os.system", "YAML tag 'tag:yaml.org,2002:python/name:os.system' is not supported"),
    ("!!python/int 2", "is not supported"),
    ("!foo 2", "YAML tag '!foo' is not supported"),
    ("!!binary aGk=", "expected a number, got bytes"),
    ("!!timestamp 2001-12-14", "expected a number, got date"),
    ("!!str 2", None),
    ("!!int 2", None),
])
def test_scalar_tags(tag, outcome):
    """Tags outside YAML's standard set are refused at their position; standard ones are type-checked."""
    text = SYSTEM.replace("  m: 1\n", f"  m: {tag}\n")
    if outcome is None:
        assert ukgen.parse_spec(text, "x.yaml").parameters["m"] == 2.0
        return
    with pytest.raises(SpecError) as info:
        ukgen.parse_spec(text, "x.yaml")
    assert str(info.value).startswith("x.yaml:4:6: parameters.m: ") and outcome in str(info.value), str(info.value)


def test_invalid_utf8_is_located(tmp_path):
    bad = tmp_path / "x.yaml"
    bad.write_bytes(SYSTEM.encode().replace(b"  m: 1\n", b"  m: 1\n  caf\xe9: 2\n"))
    with pytest.raises(SpecError) as info:
        ukgen.load_spec(bad)
    assert str(info.value).startswith(f"{bad}:5:6: "), str(info.value)
    assert "not UTF-8" in str(info.value)


def test_too_many_coordinates():
    coords = ", ".join(f"c{i}" for i in range(limits.MAX_COORDINATES + 1))
    text = SYSTEM.replace("[q1, q2]", f"[{coords}]")
    with pytest.raises(SpecError) as info:
        ukgen.parse_spec(text, "x.yaml")
    assert str(info.value).startswith("x.yaml:6:")
    assert f"at most {limits.MAX_COORDINATES}" in str(info.value)


@pytest.mark.parametrize("name", ["../evil", "/tmp/evil", "a/b", "evil.", "."])
def test_spec_name_cannot_leave_the_output_folder(name):
    """The spec name names the output folder and files: anything but an identifier is refused at its line."""
    with pytest.raises(SpecError) as info:
        ukgen.parse_spec(SYSTEM.replace("name: arm", f"name: '{name}'"), "x.yaml")
    assert str(info.value).startswith("x.yaml:2:") and ": name: " in str(info.value), str(info.value)
