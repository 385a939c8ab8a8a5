"""Review findings F10 and F13 (2026-12-15), each fixed and pinned here; every test fails on the code before its fix.

F10: a float build printed a parameter of 1e-50 as ``0.0F`` (and 1e-40 as a subnormal) without a word, and
refused 1e40 without saying where it was written. Now every number the float C prints from the spec (parameters,
gains, alpha0, constants in expressions: masses, targets, limits...) must be 0 or a normal float (magnitude
FLT_MIN = 1.1754944e-38 .. FLT_MAX = 3.4028235e38): otherwise exit 2 with ``file:line:col: key.path:``.
F13: a duplicate YAML key had no key path; path arguments that are a directory, missing, empty or unreadable
gave errno texts, "no such file" for a directory, or (``--out ''``) silently wrote into ``./`` or ``out/``.
"""
from __future__ import annotations

import pathlib
import re
from pathlib import Path

import pytest

from ukgen.cli.main import main
from ukgen.codegen.printers import PrintError, c_literal

ROOT = Path(__file__).resolve().parents[1]

SYSTEM = """version: 1
name: f10
parameters:
  m: 1.0
  w: {w}
system:
  coordinates: [x, y]
  M: {{diag: [m, m]}}
  G:
    - {G0}
    - 0
constraints:
  - name: s
    servo:
      h: x - 1
      gain: {gain}
actuators:
  B: [[1, 0], [0, 1]]
  limits:
    - {limit}
    - 10
controller:
  kappa: {kappa}
  lambda: 0.1
  k1: 1
  k2: 0.3
  alpha0:
    - {alpha0}
simulation: {{t_final: 1, dt: 0.001, initial: {{q: [0, 0], qd: [0, 0]}}}}
"""
SYSTEM_OK = dict(w="2.0", G0="0", gain="1", limit="10", kappa="1", alpha0="1")

FORMATION = """version: 1
name: f10f
parameters:
  m1: 20
formation:
  robots:
    - {{name: r1, mass: m1, position: [0, 0]}}
    - {{name: r2, mass: {mass2}, position: [3, 0]}}
constraints:
  - name: arrive
    arrival:
      robot: r1
      target:
        - {tx}
        - 5
      radius: 0.5
      gain: 1
controller: {{kappa: 5, lambda: 0.1, k1: 1, k2: 0.3, alpha0: 1}}
"""
FORMATION_OK = dict(mass2="20", tx="5")


def _run(args: list[str], capsys) -> tuple[int, str]:
    """Exit status and stderr of ``ukgen ARGS`` (argparse's SystemExit too)."""
    try:
        rc = main(args)
    except SystemExit as exc:
        rc = exc.code
    return rc, capsys.readouterr().err


def _where(text: str, key: str, value: str) -> tuple[int, int]:
    """1-based line and column of ``value`` on the (first) line of ``text`` holding ``key`` and ``value``."""
    for i, line in enumerate(text.splitlines(), start=1):
        if key in line and value in line:
            return i, line.index(value, line.index(key) + len(key)) + 1
    raise AssertionError(f"{key} {value} not in the spec")


def _write(tmp_path: Path, template: str, fields: dict[str, str], name: str = "spec.yaml") -> tuple[Path, str]:
    text = template.format(**fields)
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path, text


# --------------------------------------------------------------------------- F10
@pytest.mark.parametrize("value, expect", [
    (1e-50, "below the range of float"), (-1e-50, "below the range of float"),
    (1e-40, "subnormal"), (1e-45, "subnormal"), (-1.1e-38, "subnormal"),
])
def test_c_literal_refuses_what_float_cannot_hold(value, expect):
    """c_literal printed 1e-50 as 0.0F and 1e-40 as a subnormal; both are errors now (as 1e40 already was)."""
    with pytest.raises(PrintError, match=expect):
        c_literal(value, "float", "the nominal value of 'w'")
    assert c_literal(value, "double") == repr(value)


def test_c_literal_keeps_zero_and_the_normal_edges():
    """0, -0 and the normal numbers next to FLT_MIN and FLT_MAX still print; one step below FLT_MIN does not."""
    assert c_literal(0.0, "float") == "0.0F" and c_literal(-0.0, "float") == "-0.0F"
    assert c_literal(1.2e-38, "float") == "1.2e-38F" and c_literal(3.4e38, "float") == "3.4e+38F"
    with pytest.raises(PrintError, match="subnormal"):
        c_literal(1.1e-38, "float")


@pytest.mark.parametrize("field, value, key, path", [
    ("w", "1e-50", "w:", "parameters.w"),
    ("w", "-1e-50", "w:", "parameters.w"),
    ("w", "1e-40", "w:", "parameters.w"),
    ("w", "1e40", "w:", "parameters.w"),
    ("w", "10**(-45)", "w:", "parameters.w"),
    ("kappa", "1e-45", "kappa:", "controller.kappa"),
    ("alpha0", "1e-39", "- ", "controller.alpha0[0]"),
    ("G0", "1e-50*y", "- ", "system.G[0]"),
    ("G0", "10**(-50)*y", "- ", "system.G[0]"),
    ("G0", "1e-20*y*1e-20", "- ", "system.G[0]"),
    ("G0", "exp(-100)*y", "- ", "system.G[0]"),
    ("G0", "1e39*y", "- ", "system.G[0]"),
    ("gain", "1e-40", "gain:", "constraints[0].servo.gain"),
    ("limit", "1e39", "- ", "actuators.limits[0]"),
])
def test_float_build_names_the_value_outside_float(tmp_path, capsys, field, value, key, path):
    """``build --precision float``: exit 2 with file:line:col of the value and its key path, nothing written."""
    spec, text = _write(tmp_path, SYSTEM, {**SYSTEM_OK, field: value})
    line, col = _where(text, key, value)
    rc, err = _run(["build", str(spec), "--precision", "float", "--target", "c", "-o", str(tmp_path / "out")], capsys)
    assert rc == 2, err
    assert err.startswith(f"ukgen: error: {spec}:{line}:{col}: {path}: "), err
    assert "range of float" in err and "--precision double" in err and err.count("\n") == 1, err
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "f10").exists()


@pytest.mark.parametrize("field, value, key, path", [
    ("tx", "1e-50", "- ", "constraints[0].arrival.target[0]"),
    ("mass2", "1e-41", "mass: ", "formation.robots[1].mass"),
])
def test_float_build_names_formation_values(tmp_path, capsys, field, value, key, path):
    spec, text = _write(tmp_path, FORMATION, {**FORMATION_OK, field: value})
    line, col = _where(text, key, value)
    rc, err = _run(["build", str(spec), "--precision", "float", "--target", "c", "-o", str(tmp_path / "out")], capsys)
    assert rc == 2, err
    assert err.startswith(f"ukgen: error: {spec}:{line}:{col}: {path}: "), err


def test_float_range_is_a_float_only_limit(tmp_path, capsys):
    """The same tiny values build in double (the old float build also 'succeeded', with 0.0F for each); float
    accepts the normal edges 1.2e-38 and 3.4e38."""
    bad = dict(w="1e-50", G0="1e-40*y", gain="1e-40", limit="1e-39", kappa="1e-45", alpha0="1e-39")
    spec, _ = _write(tmp_path, SYSTEM, bad, "bad.yaml")
    rc, err = _run(["build", str(spec), "--target", "c", "-o", str(tmp_path / "d")], capsys)
    assert rc == 0, err
    rc, err = _run(["build", str(spec), "--precision", "float", "--target", "c", "-o", str(tmp_path / "f")], capsys)
    assert rc == 2 and "range of float" in err, err
    edges = dict(w="1.2e-38", G0="3.4e38*y", gain="1", limit="10", kappa="1", alpha0="1")
    spec, _ = _write(tmp_path, SYSTEM, edges, "edges.yaml")
    rc, err = _run(["build", str(spec), "--precision", "float", "--target", "c", "-o", str(tmp_path / "e")], capsys)
    assert rc == 0, err
    c = (tmp_path / "e" / "f10" / "f10.c").read_text(encoding="utf-8")
    assert "1.2e-38F" in c and "3.4e+38F" in c


def test_embed_check_names_the_value_outside_float(tmp_path, capsys):
    """embed-check builds float by default: the same located error, before any cross-build."""
    spec, text = _write(tmp_path, SYSTEM, {**SYSTEM_OK, "w": "1e-50"})
    line, col = _where(text, "w:", "1e-50")
    rc, err = _run(["embed-check", str(spec), "--no-qemu"], capsys)
    assert rc == 2, err
    assert err.startswith(f"ukgen: error: {spec}:{line}:{col}: parameters.w: "), err


# --------------------------------------------------------------------------- F13a
@pytest.mark.parametrize("template, fields, old, new, path", [
    (SYSTEM, SYSTEM_OK, "  m: 1.0\n", "  m: 1.0\n  m: 2.0\n", "parameters.m"),
    (SYSTEM, SYSTEM_OK, "  kappa: 1\n", "  kappa: 1\n  kappa: 2\n", "controller.kappa"),
    (SYSTEM, SYSTEM_OK, "      gain: 1\n", "      gain: 1\n      gain: 3\n", "constraints[0].servo.gain"),
    (SYSTEM, SYSTEM_OK, "version: 1\n", "version: 1\nversion: 1\n", "version"),
    (FORMATION, FORMATION_OK, "mass: 20,", "mass: 20, mass: 21,", "formation.robots[1].mass"),
])
def test_duplicate_key_names_its_key_path(tmp_path, capsys, template, fields, old, new, path):
    text = template.format(**fields).replace(old, new, 1)
    assert text != template.format(**fields)
    spec = tmp_path / "dup.yaml"
    spec.write_text(text, encoding="utf-8")
    key = path.rsplit(".", 1)[-1]
    lines = text.splitlines()
    second = [i for i, ln in enumerate(lines, start=1) if re.search(rf"\b{key}:", ln)]
    line = second[1] if len(second) > 1 else second[0]
    col = [m.start() for m in re.finditer(rf"\b{key}:", lines[line - 1])][-1] + 1
    rc, err = _run(["derive", str(spec)], capsys)
    assert rc == 2
    assert err.startswith(f"ukgen: error: {spec}:{line}:{col}: {path}: duplicate key '{key}'"), err
    assert err.count("\n") == 1


def test_duplicate_non_scalar_key_names_its_mapping(tmp_path, capsys):
    """A list written twice as a key (``? [a]``): the mapping's path, not a made-up key."""
    text = SYSTEM.format(**SYSTEM_OK).replace("  m: 1.0\n", "  ? [a]\n  : 1\n  ? [a]\n  : 2\n  m: 1.0\n", 1)
    spec = tmp_path / "dup.yaml"
    spec.write_text(text, encoding="utf-8")
    rc, err = _run(["derive", str(spec)], capsys)
    assert rc == 2 and err.startswith(f"ukgen: error: {spec}:6:5: parameters: duplicate key <a sequence as a key> "
                                      "(first written at line 4)"), err


# --------------------------------------------------------------------------- F13b: input paths
SPEC_COMMANDS = [["derive"], ["build", "--target", "numpy"], ["check"], ["simulate", "--no-plots"],
                 ["sweep", "--samples", "1"], ["embed-check", "--no-qemu"]]


@pytest.mark.parametrize("cmd", SPEC_COMMANDS, ids=lambda c: c[0])
def test_spec_path_problems_are_one_clear_line(tmp_path, capsys, monkeypatch, cmd):
    """A folder, a missing file, an empty path, a non-UTF-8 file: one 'ukgen: error:' line, exit 2, no errno
    noise ('[Errno 21] Is a directory: ...') and no '.' for an empty path."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "folder.yaml").mkdir()
    (tmp_path / "latin1.yaml").write_bytes(b"version: 1\nname: caf\xe9\n")
    cases = [("folder.yaml", "folder.yaml: cannot read spec: is a directory, not a file"),
             ("missing.yaml", "missing.yaml: cannot read spec: no such file"),
             ("", "'': cannot read spec: the path is empty"),
             ("latin1.yaml", "latin1.yaml:2:10: cannot read spec: not UTF-8 (byte 0xe9)")]
    for arg, message in cases:
        rc, err = _run([cmd[0], arg, *cmd[1:]], capsys)
        assert rc == 2, (arg, err)
        assert err == f"ukgen: error: {message}\n", (arg, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder.yaml", "latin1.yaml"]


def test_unreadable_spec_says_permission_denied(tmp_path, capsys, monkeypatch):
    """(Tests run as root, where chmod 000 still reads: the open is made to fail as it would for a user.)"""
    spec, _ = _write(tmp_path, SYSTEM, SYSTEM_OK)
    real_open = pathlib.Path.open

    def fake_open(self, *args, **kwargs):
        if self == spec:
            raise PermissionError(13, "Permission denied", str(self))
        return real_open(self, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "open", fake_open)
    rc, err = _run(["derive", str(spec)], capsys)
    assert rc == 2 and err == f"ukgen: error: {spec}: cannot read spec: permission denied\n", err


def test_mjcf_directory_is_not_no_such_file(tmp_path, capsys):
    """``simulate --mjcf DIR`` said 'no such file'; an empty --mjcf became '.'."""
    pytest.importorskip("mujoco")
    spec = ROOT / "specs" / "coupled_carts.yaml"
    (tmp_path / "model").mkdir()
    out = ["--out", str(tmp_path / "o"), "--no-plots"]
    rc, err = _run(["simulate", str(spec), "--mjcf", str(tmp_path / "model"), *out], capsys)
    assert rc == 2 and f"{tmp_path / 'model'}: is a directory, not a file" in err, err
    rc, err = _run(["simulate", str(spec), "--mjcf", str(tmp_path / "nope.xml"), *out], capsys)
    assert rc == 2 and "nope.xml: no such file" in err, err
    rc, err = _run(["simulate", str(spec), "--mjcf", "", *out], capsys)
    assert rc == 2 and "--mjcf: an empty path" in err, err


def test_spec_mujoco_model_directory_is_located(tmp_path, capsys):
    """``simulation.mujoco.model`` naming a directory (or a missing file) gave 'MuJoCo model PATH: no such file'
    without the spec line; now the line, column and key path of the value."""
    pytest.importorskip("mujoco")
    (tmp_path / "model_dir").mkdir()
    text = SYSTEM.format(**SYSTEM_OK).replace(
        "simulation: {t_final: 1, dt: 0.001, initial: {q: [0, 0], qd: [0, 0]}}\n",
        "simulation:\n  t_final: 1\n  dt: 0.001\n  initial: {q: [0, 0], qd: [0, 0]}\n  mujoco:\n    model: model_dir\n")
    spec = tmp_path / "mj.yaml"
    spec.write_text(text, encoding="utf-8")
    line, col = _where(text, "model:", "model_dir")
    rc, err = _run(["simulate", str(spec), "--plant", "mujoco", "--no-plots", "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and err == (f"ukgen: error: {spec}:{line}:{col}: simulation.mujoco.model: MuJoCo model "
                               f"{tmp_path / 'model_dir'}: is a directory, not a file\n"), err


def test_check_input_file_says_why(tmp_path, monkeypatch):
    """The check behind ``--mjcf``: each reason in words; a FIFO without a writer does not hang it."""
    import os

    from ukgen.core.errors import UkgenError
    from ukgen.core.fsutil import check_input_file

    (tmp_path / "d").mkdir()
    (tmp_path / "f").write_text("x", encoding="utf-8")
    (tmp_path / "link").symlink_to(tmp_path / "gone")
    for path, why in ((tmp_path / "d", "is a directory, not a file"), (tmp_path / "nope", "no such file"),
                      (tmp_path / "f" / "x", "no such file (a part of its path is a file, not a folder)"),
                      (tmp_path / "link", "no such file (a symbolic link to a missing file)"), ("", "the path is empty")):
        with pytest.raises(UkgenError) as info:
            check_input_file(path, "MuJoCo model")
        assert str(info.value) == f"MuJoCo model {str(path) or repr('')}: {why}"
    assert check_input_file(tmp_path / "f") == tmp_path / "f"
    os.mkfifo(tmp_path / "fifo")
    assert check_input_file(tmp_path / "fifo") == tmp_path / "fifo"
    real_open = os.open

    def refuse(path, *args, **kwargs):
        if str(path) == str(tmp_path / "f"):
            raise PermissionError(13, "Permission denied", str(path))
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(os, "open", refuse)
    with pytest.raises(UkgenError, match=r"MuJoCo model .*/f: permission denied$"):
        check_input_file(tmp_path / "f", "MuJoCo model")


# --------------------------------------------------------------------------- F13c: output paths
OUTPUT_CASES = {
    "build": (["build", "{spec}", "--target", "numpy", "-o"], "-o/--out",
              "{file}", "output folder {file}: {file} is a file, not a folder"),
    "simulate": (["simulate", "{spec}", "--t-final", "0.01", "--no-plots", "--out"], "--out",
                 "{file}/sub", "output folder {file}/sub: {file} is a file, not a folder"),
    "sweep": (["sweep", "{random}", "--samples", "1", "--t-final", "0.01", "--no-plots", "--out"], "--out",
              "{file}", "output folder {file}: {file} is a file, not a folder"),
    "scaffold": (["scaffold", "formation", "--robots", "3", "-o"], "-o/--out", "{dir}", "output file {dir}: is a folder"),
    "embed-check": (["embed-check", "{spec}", "--no-qemu", "--keep"], "--keep",
                    "{file}", "--keep folder {file}: {file} is a file, not a folder"),
}


@pytest.mark.parametrize("command", list(OUTPUT_CASES))
def test_output_path_empty_or_of_the_wrong_kind(tmp_path, capsys, monkeypatch, command):
    """``--out ''`` wrote into ./NAME (build), out/NAME (simulate, sweep), standard output (scaffold) or, for
    embed-check --keep '', dumped the image and objects into the current folder: now exit 2 and nothing written.
    A file where a folder is expected (a folder for scaffold's file) was, and stays, exit 2 before any work."""
    monkeypatch.chdir(tmp_path)
    args, option, wrong, message = OUTPUT_CASES[command]
    spec, _ = _write(tmp_path, SYSTEM, SYSTEM_OK)
    (tmp_path / "afile").write_text("x", encoding="utf-8")
    (tmp_path / "adir").mkdir()
    subst = {"spec": str(spec), "random": str(ROOT / "specs" / "formation_random.yaml"),
             "file": str(tmp_path / "afile"), "dir": str(tmp_path / "adir")}
    argv = [a.format(**subst) for a in args]
    rc, err = _run([*argv, ""], capsys)
    assert rc == 2, err
    assert f"argument {option}: an empty path" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir", "afile", "spec.yaml"]
    rc, err = _run([*argv, wrong.format(**subst)], capsys)
    assert rc == 2 and message.format(**subst) in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir", "afile", "spec.yaml"]


# --------------------------------------------------------------------------- same class, found while testing
def test_empty_name_and_scheduler_are_errors(tmp_path, capsys):
    """``scaffold --name ''`` silently used the default name; ``sweep --scheduler ''`` reached dask, which said
    'missing port number in address'. Both are argument errors now (exit 2)."""
    rc, err = _run(["scaffold", "formation", "--robots", "3", "--name", "", "-o", str(tmp_path / "s.yaml")], capsys)
    assert rc == 2 and "spec name '' is not an identifier" in err, err
    assert not (tmp_path / "s.yaml").exists()
    rc, err = _run(["sweep", str(ROOT / "specs" / "formation_random.yaml"), "--samples", "1", "--engine", "dask",
                    "--scheduler", "", "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and "argument --scheduler: an empty address" in err, err


@pytest.mark.parametrize("old, new, message", [
    ("simulation: {", "---\na: 1\n...\nsimulation: {",
     ":{doc}:1: invalid YAML: a spec is a single YAML document, but a second one starts here"),
    ("  m: 1.0\n  w: 2.0\n", "  m: 2001-12-14\n  w: 2.0\n",
     ":4:6: parameters.m: expected a number, got date 2001-12-14 (YAML reads an unquoted yyyy-mm-dd as a date)"),
    ("  m: 1.0\n  w: 2.0\n", "  m: !!binary aGVsbG8=\n  w: 2.0\n", ":4:6: parameters.m: expected a number, got bytes (!!binary data)"),
    ("parameters:\n  m: 1.0\n  w: 2.0\n", "parameters: !!set {m, w}\n", ":3:13: parameters: expected a mapping, got a set"),
])
def test_yaml_oddities_are_named_in_words(tmp_path, capsys, old, new, message):
    """A second YAML document was 'but found another document'; a date, binary data or a set were named by their
    Python type alone ('got date', 'got bytes', 'got CommentedSet')."""
    text = SYSTEM.format(**SYSTEM_OK)
    assert old in text
    spec = tmp_path / "odd.yaml"
    text = text.replace(old, new, 1)
    spec.write_text(text, encoding="utf-8")
    rc, err = _run(["derive", str(spec)], capsys)
    doc = text.splitlines().index("---") + 1 if "---" in text else 0
    assert rc == 2 and err.startswith(f"ukgen: error: {spec}{message.format(doc=doc)}"), err


@pytest.mark.parametrize("option, value", [("--tau-limit", "1e-320"), ("--dt", "5e-324"), ("--t-final", "1e301")])
def test_command_line_numbers_obey_the_spec_range(tmp_path, capsys, option, value):
    """``--tau-limit 1e-320`` was accepted (an event at every step), ``--dt 5e-324`` gave 't_final / dt = ... = inf
    steps': a number on the command line now has the spec's range, 1e-300 .. 1e300 (argument error, exit 2)."""
    spec = ROOT / "specs" / "coupled_carts.yaml"
    rc, err = _run(["simulate", str(spec), "--no-plots", "--out", str(tmp_path / "o"), option, value], capsys)
    assert rc == 2 and f"argument {option}: expected a positive number within 1e-300 .. 1e300, got '{value}'" in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("old, new, path, message", [
    ("  w: 2.0\n", "  w: 1e-400\n", "parameters.w", "the number 1e-400 is below the double range"),
    ("  w: 2.0\n", "  w: " + "9" * 401 + "\n", "parameters.w", "a number with 401 digits (at most 400"),
    ("initial: {q: [0, 0]", "initial: {q: [0, 2.5e-310]", "simulation.initial.q[1]", "the number 2.5e-310 is below"),
])
def test_refused_yaml_numbers_name_their_key_path(tmp_path, capsys, old, new, path, message):
    """A YAML number below the double range or with too many digits was 'invalid YAML: ...' without a key path."""
    text = SYSTEM.format(**SYSTEM_OK)
    assert old in text
    text = text.replace(old, new, 1)
    spec = tmp_path / "num.yaml"
    spec.write_text(text, encoding="utf-8")
    value = new.strip().split()[-1].strip("[]")
    line, col = _where(text, path.split(".")[-1].split("[")[0] + ":", value)
    rc, err = _run(["derive", str(spec)], capsys)
    assert rc == 2 and err.startswith(f"ukgen: error: {spec}:{line}:{col}: {path}: {message}"), err


@pytest.mark.parametrize("template, fields, old, new, path", [
    (SYSTEM, SYSTEM_OK, "parameters:\n  m: 1.0\n", "parameters: &p\n  m: 1.0\n  n: *p\n", "parameters.n"),
    (FORMATION, FORMATION_OK, "version: 1\n", "&root\nversion: 1\nsimulation: *root\n", "simulation"),
])
def test_recursive_alias_is_refused(tmp_path, capsys, template, fields, old, new, path):
    """ruamel loads an alias inside its own anchored node as null ('parameters.n: expected a number, got nothing
    (null)') or as the recursive mapping itself ('simulation.version: unknown key'); now one message naming it."""
    text = template.format(**fields).replace(old, new, 1)
    spec = tmp_path / "rec.yaml"
    spec.write_text(text, encoding="utf-8")
    rc, err = _run(["derive", str(spec)], capsys)
    assert rc == 2 and f": {path}: a recursive YAML alias" in err and err.count("\n") == 1, err
