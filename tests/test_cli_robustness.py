"""The command line on bad paths, bad numbers and Ctrl-C: exit 2 (or 130) with one clear line, never a
traceback; output files written atomically, never through a symlink, as one consistent set."""
from __future__ import annotations

import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ukgen.core import fsutil
from ukgen.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
TINY = """\
version: 1
name: tiny
parameters:
  m: 1.0
  a: {a}
system:
  coordinates: [x]
  M: [[m]]
  G: [0]
constraints:
  - name: follow
    servo: {{h: x - a*sin(t), gain: 1}}
controller: {{kappa: 5, lambda: 0.05, k1: 1, k2: 0.5, alpha0: 1, phi_hat: [1]}}
simulation:
  t_final: 0.05
  dt: 0.01
  initial: {{q: [0.1], qd: [0]}}
"""
NAMES = ("tiny.c", "tiny.h", "tiny_numpy.py")


def _spec(tmp_path: Path, a: str = "0.5", name: str = "tiny.yaml") -> Path:
    p = tmp_path / name
    p.write_text(TINY.format(a=a), encoding="utf-8")
    return p


def _run(args: list[str], capsys) -> tuple[int, str]:
    """main() in-process: (exit code, stderr); argparse usage errors count as their SystemExit code."""
    try:
        rc = main(args)
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    """One real build of the tiny spec (the reference set of files)."""
    d = tmp_path_factory.mktemp("built")
    assert main(["build", str(_spec(d)), "-o", str(d / "gen")]) == 0
    return d / "gen" / "tiny"


# --------------------------------------------------------------------------- paths


def test_build_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    rc, err = _run(["build", str(_spec(tmp_path)), "-o", str(f)], capsys)
    assert rc == 2 and str(f) in err and "not a folder" in err
    assert f.read_text() == "x"


def test_build_out_name_is_a_file(tmp_path, capsys):
    (tmp_path / "gen").mkdir()
    (tmp_path / "gen" / "tiny").write_text("x")
    rc, err = _run(["build", str(_spec(tmp_path)), "-o", str(tmp_path / "gen")], capsys)
    assert rc == 2 and str(tmp_path / "gen" / "tiny") in err and "not a folder" in err


@pytest.mark.parametrize("out", ["afile", "gen"])
def test_check_out_is_a_file(out, tmp_path, capsys):
    """build --check with -o naming a file (or DIR/NAME a file): exit 2, not 'missing' (exit 1)."""
    (tmp_path / "afile").write_text("x")
    (tmp_path / "gen").mkdir()
    (tmp_path / "gen" / "tiny").write_text("x")
    rc, err = _run(["build", "--check", str(_spec(tmp_path)), "-o", str(tmp_path / out)], capsys)
    assert rc == 2 and "is a file, not a folder" in err


@pytest.mark.parametrize("out", ["/proc", "/proc/ukgen-no-such-dir/x"])
def test_build_out_unwritable(out, tmp_path, capsys):
    rc, err = _run(["build", str(_spec(tmp_path)), "-o", out], capsys)
    assert rc == 2 and "/proc" in err and err.startswith("ukgen: error:")


def test_check_non_utf8_and_directory(built, tmp_path, capsys):
    gen = tmp_path / "gen"
    (gen / "tiny").mkdir(parents=True)
    for n in NAMES:
        (gen / "tiny" / n).write_bytes((built / n).read_bytes())
    spec = str(_spec(tmp_path))
    assert _run(["build", "--check", spec, "-o", str(gen)], capsys)[0] == 0  # the copy is up to date
    (gen / "tiny" / "tiny.h").write_bytes(b"\xff\xfe not text")
    rc, err = _run(["build", "--check", spec, "-o", str(gen)], capsys)
    assert rc == 2 and str(gen / "tiny" / "tiny.h") in err and "not UTF-8" in err
    (gen / "tiny" / "tiny.h").unlink()
    (gen / "tiny" / "tiny.h").mkdir()
    rc, err = _run(["build", "--check", spec, "-o", str(gen)], capsys)
    assert rc == 2 and str(gen / "tiny" / "tiny.h") in err and "is a folder" in err


def test_simulate_out_is_a_file(tmp_path, capsys, monkeypatch):
    f = tmp_path / "afile"
    f.write_text("x")
    import ukgen.system

    def no_run(*args, **kwargs):
        raise AssertionError("the simulation ran before the output folder was checked")

    monkeypatch.setattr(ukgen.system.System, "simulate", no_run)  # refused before the run
    rc, err = _run(["simulate", str(_spec(tmp_path)), "--out", str(f), "--no-plots"], capsys)
    assert rc == 2 and str(f) in err and "not a folder" in err


def test_simulate_outputs_published_as_a_set(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    (out / "summary.json").symlink_to(victim)
    assert main(["simulate", str(_spec(tmp_path)), "--out", str(out), "--no-plots"]) == 0
    assert victim.read_text() == "keep" and not (out / "summary.json").is_symlink()
    assert sorted(p.name for p in out.iterdir()) == ["summary.json", "trajectory.csv"]  # no stage left


@pytest.mark.parametrize("out,why", [("/proc/x", "cannot write in /proc"), ("{tmp}", "is a folder"),
                                     ("{tmp}/afile/s.yaml", "afile is a file, not a folder")])
def test_scaffold_out_bad(out, why, tmp_path, capsys):
    out = out.format(tmp=tmp_path)
    (tmp_path / "afile").write_text("x")
    rc, err = _run(["scaffold", "formation", "--robots", "2", "-o", out], capsys)
    assert rc == 2 and f"output file {out}: " in err and why in err


def test_scaffold_out_creates_missing_folders(tmp_path, capsys):
    out = tmp_path / "new" / "dir" / "s.yaml"
    assert _run(["scaffold", "formation", "--robots", "2", "-o", str(out)], capsys)[0] == 0
    assert "robots:" in out.read_text()


def test_scaffold_out_replaces_a_symlink_not_its_target(tmp_path, capsys):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    link = tmp_path / "s.yaml"
    link.symlink_to(victim)
    assert _run(["scaffold", "formation", "--robots", "2", "-o", str(link)], capsys)[0] == 0
    assert victim.read_text() == "keep" and not link.is_symlink()
    assert "name: formation_chain_2_2d" in link.read_text()


@pytest.mark.parametrize("name", ["int", "while", "lambda"])
def test_scaffold_name_keyword(name, tmp_path, capsys):
    out = tmp_path / "s.yaml"
    rc, err = _run(["scaffold", "formation", "--robots", "2", "--name", name, "-o", str(out)], capsys)
    assert rc == 2 and f"--name {name!r}" in err and not out.exists()


# --------------------------------------------------------------------------- arguments


@pytest.mark.parametrize("args", [
    "build {spec} -o {out} --target=",
    "build {spec} -o {out} --target c,",
    "build {spec} -o {out} --target rust",
    "build {spec} -o {out} --backend casadi --target numpy",
    "derive {spec} --check --states -5",
    "derive {spec} --check --states 0",
    "simulate {spec} --out {out} --dt -1",
    "simulate {spec} --out {out} --dt nan",
    "simulate {spec} --out {out} --t-final inf",
    "simulate {spec} --out {out} --t-final 0",
    "embed-check {spec} --keep {out} --states 0",
    "scaffold formation -o {out} --robots -3",
    "scaffold formation -o {out} --robots x",
])
def test_bad_numbers_and_targets(args, tmp_path, capsys):
    argv = args.format(spec=_spec(tmp_path), out=tmp_path / "o").split()
    rc, err = _run(argv, capsys)
    assert rc == 2 and "error" in err, err
    assert not (tmp_path / "o").exists()  # refused before anything is written


def test_same_name_twice_is_refused(tmp_path, capsys):
    a = _spec(tmp_path, "0.5", "a.yaml")
    b = _spec(tmp_path, "0.7", "b.yaml")
    rc, err = _run(["build", str(a), str(b), "-o", str(tmp_path / "gen")], capsys)
    assert rc == 2 and "a.yaml" in err and "b.yaml" in err and not (tmp_path / "gen" / "tiny").exists()
    rc, err = _run(["build", str(a), f"{tmp_path}/./a.yaml", "-o", str(tmp_path / "gen")], capsys)
    assert rc == 0 and sorted(p.name for p in (tmp_path / "gen" / "tiny").iterdir()) == sorted(NAMES)


# --------------------------------------------------------------------------- atomic output


def test_build_replaces_symlink_not_target(built, tmp_path, capsys):
    gen = tmp_path / "gen" / "tiny"
    gen.mkdir(parents=True)
    victim = tmp_path / "victim.h"
    victim.write_text("precious\n")
    (gen / "tiny.h").symlink_to(victim)
    assert _run(["build", str(_spec(tmp_path)), "-o", str(tmp_path / "gen")], capsys)[0] == 0
    assert victim.read_text() == "precious\n"
    assert not (gen / "tiny.h").is_symlink()
    for n in NAMES:
        assert (gen / n).read_bytes() == (built / n).read_bytes()
    assert sorted(p.name for p in gen.iterdir()) == sorted(NAMES)  # no temporary files left


def _old_set(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for n in NAMES:
        (folder / n).write_text(f"old {n}\n")


def _set_state(folder: Path, built: Path) -> str:
    """'old', 'new' or 'none' if the folder holds one complete set; the assertion fails on a mix."""
    have = {n: (folder / n).read_bytes() for n in NAMES if (folder / n).exists()}
    if not have:
        return "none"
    if all(have.get(n) == f"old {n}\n".encode() for n in NAMES):
        return "old"
    if all(have.get(n) == (built / n).read_bytes() for n in NAMES):
        return "new"
    raise AssertionError(f"mixed or partial set in {folder}: {sorted(have)}")


@pytest.mark.parametrize("fail_at", [1, 2, 3])
def test_interrupt_mid_rename_keeps_old_set(fail_at, built, tmp_path, capsys, monkeypatch):
    gen = tmp_path / "gen"
    _old_set(gen / "tiny")
    real = os.replace
    calls = []

    def flaky(src, dst, *a, **k):
        calls.append(dst)
        if len(calls) == fail_at:
            raise KeyboardInterrupt
        return real(src, dst, *a, **k)

    monkeypatch.setattr(fsutil.os, "replace", flaky)
    rc, err = _run(["build", str(_spec(tmp_path)), "-o", str(gen)], capsys)
    monkeypatch.undo()
    assert rc == 130 and err.strip() == "ukgen: interrupted"
    assert _set_state(gen / "tiny", built) == "old"
    assert sorted(p.name for p in (gen / "tiny").iterdir()) == sorted(NAMES)  # temporaries and backups removed
    assert _run(["build", str(_spec(tmp_path)), "-o", str(gen)], capsys)[0] == 0
    assert _set_state(gen / "tiny", built) == "new"


def test_interrupt_mid_rename_of_a_new_folder_leaves_nothing(built, tmp_path, capsys, monkeypatch):
    real = os.replace
    calls = []

    def flaky(src, dst, *a, **k):
        calls.append(dst)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(src, dst, *a, **k)

    monkeypatch.setattr(fsutil.os, "replace", flaky)
    rc, _ = _run(["build", str(_spec(tmp_path)), "-o", str(tmp_path / "gen")], capsys)
    assert rc == 130 and _set_state(tmp_path / "gen" / "tiny", built) == "none"


def _default_sigint() -> None:
    """A background job may start with SIGINT ignored (and Python then keeps it ignored): restore it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_sigint_at_several_moments(built, tmp_path):
    """A real Ctrl-C (SIGINT) to `ukgen build` at moments from module loading (SymPy) to writing.

    The delays count from the child's first line: a signal before Python has even found the ukgen
    package (interpreter start-up) is outside ukgen's reach and not tested."""
    spec = _spec(tmp_path)
    seen = []
    for delay in (0.3, 0.7, 1.2, 1.8, 2.6, 4.0):
        gen = tmp_path / f"gen{delay}"
        _old_set(gen / "tiny")
        code = ("import sys; sys.stdout.write('start\\n'); sys.stdout.flush(); from ukgen.cli.main import main; "
                f"sys.exit(main(['build', {str(spec)!r}, '-o', {str(gen)!r}]))")
        proc = subprocess.Popen([sys.executable, "-c", code], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                preexec_fn=_default_sigint)
        assert proc.stdout.readline() == "start\n"
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
        assert "Traceback" not in err, err
        if proc.returncode == 130:
            assert err.strip() == "ukgen: interrupted"
        elif proc.returncode == -signal.SIGINT:
            # the build had finished: the signal reached the interpreter's own shutdown, after
            # main() returned, where Python has restored the default action (outside ukgen's reach)
            assert "wrote" in out or err == "", (out, err)
        else:
            assert proc.returncode == 0, err
        seen.append(proc.returncode)
        assert _set_state(gen / "tiny", built) == ("old" if proc.returncode == 130 else "new")
        assert sorted(p.name for p in (gen / "tiny").iterdir()) == sorted(NAMES)
    assert 130 in seen, seen


def test_interrupt_while_importing(tmp_path):
    """KeyboardInterrupt raised inside the import of a plugin (and SymPy): exit 130, one line."""
    code = ("import sys\n"
            "class Boom:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name == 'sympy': raise KeyboardInterrupt\n"
            "sys.meta_path.insert(0, Boom())\n"
            "from ukgen.cli.main import main\n"
            f"sys.exit(main(['build', {str(_spec(tmp_path))!r}, '-o', {str(tmp_path / 'gen')!r}]))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert res.returncode == 130 and res.stderr.strip() == "ukgen: interrupted", res.stderr


def _writer(folder: str, tag: int, barrier) -> None:
    real = os.replace

    def slow_replace(src, dst, *a, **k):  # widen the window between the renames of one set
        real(src, dst, *a, **k)
        time.sleep(0.005)

    os.replace = slow_replace  # in this forked child only
    barrier.wait()
    fsutil.write_files(folder, {n: f"{tag} {n}\n" * 200 for n in NAMES})


def test_concurrent_writers_leave_one_set(tmp_path):
    """Four processes publish a set into one folder at the same moment: the result is one writer's whole
    set (write-all-then-rename-all alone, without the folder lock, interleaves their renames)."""
    ctx = multiprocessing.get_context("fork")
    for trial in range(10):
        folder = tmp_path / f"t{trial}"
        barrier = ctx.Barrier(4)
        procs = [ctx.Process(target=_writer, args=(str(folder), tag, barrier)) for tag in range(4)]
        for p in procs:
            p.start()
        for p in procs:
            p.join(60)
            assert p.exitcode == 0
        tags = {(folder / n).read_text().split(" ")[0] for n in NAMES}
        assert len(tags) == 1, f"trial {trial}: mixed set from writers {sorted(tags)}"
        assert sorted(p.name for p in folder.iterdir()) == sorted(NAMES)


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="no Arm cross compiler")
def test_embed_keep_is_published_without_following_symlinks(tmp_path, capsys):
    keep = tmp_path / "keep"
    keep.mkdir()
    victim = tmp_path / "victim"
    victim.write_text("precious")
    (keep / "image.map").symlink_to(victim)
    rc, err = _run(["embed-check", str(_spec(tmp_path)), "--no-qemu", "--keep", str(keep)], capsys)
    assert rc == 0, err
    assert victim.read_text() == "precious" and not (keep / "image.map").is_symlink()
    names = {p.name for p in keep.iterdir()}
    assert {"tiny.c", "tiny.h", "image.elf", "image.map", "gen.su"} <= names
    assert not [n for n in names if n.startswith(".")]  # no stage or temporary files left
    (tmp_path / "afile").write_text("x")
    rc, err = _run(["embed-check", str(_spec(tmp_path)), "--keep", str(tmp_path / "afile")], capsys)
    assert rc == 2 and "--keep folder" in err and "not a folder" in err


def test_recursion_after_the_derivation_is_a_clear_error(tmp_path, capsys, monkeypatch):
    """A RecursionError in a stage after the derivation (the loader and the derivation report their
    own at the expression's line): exit 2 naming the spec, not an internal error."""
    import ukgen.codegen.c

    def deep(plan, precision="double"):
        raise RecursionError("maximum recursion depth exceeded")

    monkeypatch.setattr(ukgen.codegen.c, "emit_c", deep)
    spec = Path(__file__).resolve().parents[1] / "specs" / "zhu_yang_2022.yaml"
    code = main(["build", str(spec), "-o", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "nested too deeply" in err and "zhu_yang_2022.yaml" in err and "internal error" not in err
