"""The per-user compile cache of ukgen.codegen.runtime: nothing from a shared or foreign folder is ever loaded."""
from __future__ import annotations

import ctypes
import multiprocessing
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from ukgen.codegen import runtime
from ukgen.codegen.runtime import CacheError, cache_dir, compile_shared, load_shared

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")

ROOT = Path(__file__).resolve().parents[1]
SOURCE = "int ukgen_answer(void) { return 42; }\n"
#: a library whose loading alone has an effect: it creates the file named by $UKGEN_PLANT_MARK
EVIL = r"""
#include <stdio.h>
#include <stdlib.h>
__attribute__((constructor)) static void planted(void) {
    const char *p = getenv("UKGEN_PLANT_MARK");
    if (p) { FILE *f = fopen(p, "w"); if (f) { fputs("loaded\n", f); fclose(f); } }
}
int ukgen_answer(void) { return 666; }
"""
NOBODY = 65534


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    """A fresh XDG cache home; the cache folder is cache/ukgen."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv("UKGEN_PLANT_MARK", str(tmp_path / "PLANTED"))
    return tmp_path / "xdg" / "ukgen"


def _source(tmp_path: Path, text: str = SOURCE, name: str = "answer") -> Path:
    p = tmp_path / f"{name}.c"
    p.write_text(text)
    return p


def _evil_so(tmp_path: Path) -> Path:
    src = _source(tmp_path, EVIL, "evil")
    out = tmp_path / "evil.so"
    subprocess.run([runtime.find_compiler(), "-shared", "-fPIC", str(src), "-o", str(out)], check=True)
    return out


def test_cache_location(cache, monkeypatch, tmp_path):
    assert cache_dir() == cache
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/path")  # ignored, as the XDG spec says
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "ukgen"


def test_cache_created_private_and_keyed_by_full_hash(cache, tmp_path):
    lib = compile_shared(_source(tmp_path))
    assert lib.parent == cache
    assert (cache.stat().st_mode & 0o777) == 0o700
    assert (lib.stat().st_mode & 0o077) == 0  # private, whatever the umask
    stem, key = lib.stem.rsplit("-", 1)
    assert stem == "answer" and len(key) == 64 and int(key, 16) >= 0
    assert load_shared(lib).ukgen_answer() == 42
    # flags and source are part of the key; the same input maps to the same file
    assert compile_shared(_source(tmp_path), ("-DX=1",)) != lib
    assert compile_shared(_source(tmp_path)) == lib
    assert sorted(p.name for p in cache.iterdir()) == sorted({lib.name, compile_shared(_source(tmp_path),
                                                                                       ("-DX=1",)).name})


def test_folder_of_another_user_is_refused(cache, tmp_path):
    cache.mkdir(parents=True, mode=0o700)
    os.chown(cache, NOBODY, NOBODY)
    with pytest.raises(CacheError, match=rf"{cache}.*owned by uid {NOBODY}"):
        compile_shared(_source(tmp_path))


@pytest.mark.parametrize("mode", [0o777, 0o775, 0o757])
def test_folder_writable_by_others_is_refused(mode, cache, tmp_path):
    cache.mkdir(parents=True)
    os.chmod(cache, mode)
    with pytest.raises(CacheError, match=r"writable by"):
        compile_shared(_source(tmp_path))


def test_folder_symlink_is_refused(cache, tmp_path):
    real = tmp_path / "elsewhere"
    real.mkdir(mode=0o700)
    cache.parent.mkdir(parents=True)
    cache.symlink_to(real)
    with pytest.raises(CacheError, match="symlink"):
        compile_shared(_source(tmp_path))


def test_parent_writable_by_others_without_sticky_bit_is_refused(cache, tmp_path):
    cache.parent.mkdir(parents=True)
    os.chmod(cache.parent, 0o777)
    with pytest.raises(CacheError, match="sticky"):
        compile_shared(_source(tmp_path))
    os.chmod(cache.parent, 0o1777)  # like /tmp: others cannot rename our folder
    assert load_shared(compile_shared(_source(tmp_path))).ukgen_answer() == 42


@pytest.mark.parametrize("how", ["other-owner", "group-writable", "world-writable", "symlink"])
def test_planted_library_is_never_loaded(how, cache, tmp_path):
    """An attacker's library at the exact cache name: refused before dlopen (its constructor never runs)."""
    src = _source(tmp_path)
    lib = compile_shared(src)  # learn the name, then replace the file with the planted one
    lib.unlink()
    evil = _evil_so(tmp_path)
    if how == "symlink":
        lib.symlink_to(evil)
    else:
        shutil.copy(evil, lib)
        if how == "other-owner":
            os.chown(lib, NOBODY, NOBODY)
        os.chmod(lib, {"other-owner": 0o755, "group-writable": 0o775, "world-writable": 0o757}[how])
    with pytest.raises(CacheError, match=str(lib)):
        load_shared(compile_shared(src))
    assert not (tmp_path / "PLANTED").exists()
    # the old shared location is not looked at any more
    old = Path(tempfile.gettempdir()) / "ukgen-cc"
    assert str(old) not in str(lib)


def test_planted_library_in_the_old_tmp_location_is_ignored(cache, tmp_path, monkeypatch):
    """The old cache name ($TMPDIR/ukgen-cc/<stem>-<sha16>.so) is not used: a library planted there stays unloaded."""
    monkeypatch.setenv("TMPDIR", str(tmp_path / "shared-tmp"))
    monkeypatch.setattr(tempfile, "tempdir", None)
    old = tmp_path / "shared-tmp" / "ukgen-cc"
    old.mkdir(parents=True)
    src = _source(tmp_path)
    lib = compile_shared(src)
    for prefix in (lib.stem.rsplit("-", 1)[1][:16], "0" * 16):
        shutil.copy(_evil_so(tmp_path), old / f"answer-{prefix}.so")
    assert load_shared(lib).ukgen_answer() == 42
    assert not (tmp_path / "PLANTED").exists()


def _compile_and_call(args) -> int:
    src, xdg = args
    os.environ["XDG_CACHE_HOME"] = xdg
    return ctypes.CDLL(str(compile_shared(src))).ukgen_answer()


def test_concurrent_compiles_are_safe(cache, tmp_path):
    """Eight processes compile the same source into an empty cache at once: all load a complete library,
    one file remains, no temporary files are left."""
    src = _source(tmp_path)
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(8) as pool:
        assert pool.map(_compile_and_call, [(str(src), str(cache.parent))] * 16) == [42] * 16
    assert [p.name for p in cache.iterdir()] == [compile_shared(src).name]


def test_ccontroller_uses_the_cache(cache):
    """The generated C of a committed spec loads through the checked cache."""
    c = ROOT / "generated" / "coupled_carts" / "coupled_carts.c"
    ctrl = runtime.CController(c)
    assert "m1" in ctrl.default_params()
    assert list(cache.iterdir()) and all(p.suffix == ".so" for p in cache.iterdir())


def test_cli_reports_unsafe_cache(cache, tmp_path):
    """`ukgen simulate --controller c` with a foreign cache folder: exit 2, the folder and the reason."""
    cache.mkdir(parents=True)
    os.chmod(cache, 0o777)
    spec = ROOT / "specs" / "coupled_carts.yaml"
    res = subprocess.run([sys.executable, "-m", "ukgen", "simulate", str(spec), "--controller", "c", "--t-final",
                          "0.01", "--dt", "0.01", "--no-plots", "--no-compare", "--out", str(tmp_path / "o")],
                         capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=300)
    assert res.returncode == 2 and str(cache) in res.stderr and "writable by" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr


def test_numpy_module_ignores_planted_bytecode(tmp_path):
    """load_numpy_module compiles the source: a __pycache__ .pyc planted next to it (with the source's
    size and mtime in its header, which Python's own import accepts) is neither read nor written."""
    import importlib.util
    import py_compile

    src = tmp_path / "mod_numpy.py"
    src.write_text("VALUE = 111\n")
    evil = tmp_path / "evil.py"
    evil.write_text("VALUE = 666\n")  # same size as the source
    pyc = Path(importlib.util.cache_from_source(str(src)))
    st = src.stat()
    os.utime(evil, ns=(st.st_atime_ns, st.st_mtime_ns))
    py_compile.compile(str(evil), cfile=str(pyc), dfile=str(src))
    spec = importlib.util.spec_from_file_location("plain_import_check", src)
    plain = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(plain)
    assert plain.VALUE == 666  # the plain import does take the planted bytecode
    assert runtime.load_numpy_module(src).VALUE == 111
    pyc.unlink()
    assert runtime.load_numpy_module(src).VALUE == 111 and not pyc.exists()


def test_eviction_removes_only_old_entries(cache, tmp_path, monkeypatch):
    """Beyond CACHE_MAX_ENTRIES the least recently used libraries go, but only those unused for
    CACHE_MIN_AGE_S; temporary files a killed compile left behind go once they are that old."""
    monkeypatch.setattr(runtime, "CACHE_MAX_ENTRIES", 3)
    cache.mkdir(parents=True, mode=0o700)
    now = time.time()
    for i in range(5):  # fake entries: 0 and 1 old, the rest recent
        p = cache / f"x{i}-{i:064x}.so"
        p.write_bytes(b"")
        age = 2 * runtime.CACHE_MIN_AGE_S if i < 2 else 10.0
        os.utime(p, (now - age - i, now - age - i))
    for name, age in ((".x-old.so.tmp", 2 * runtime.CACHE_MIN_AGE_S), (".x-new.so.tmp", 1.0)):
        (cache / name).write_bytes(b"")
        os.utime(cache / name, (now - age, now - age))
    lib = compile_shared(_source(tmp_path))  # a sixth library: three must go, but only 0 and 1 are old
    names = sorted(p.name for p in cache.iterdir())
    assert lib.name in names and ".x-new.so.tmp" in names and ".x-old.so.tmp" not in names
    assert [n for n in names if n.startswith("x")] == [f"x{i}-{i:064x}.so" for i in (2, 3, 4)]


def test_ccontroller_reuses_the_default_params_struct(cache):
    """Without params the call passes the struct built once at load (no per-call rebuild); explicit params
    are used in a copy and leave the defaults alone; results are those of a controller built with the
    same values as its defaults."""
    import numpy as np

    c = ROOT / "generated" / "coupled_carts" / "coupled_carts.c"
    ctrl = runtime.CController(c)
    assert ctrl._params(None) is ctrl._params(None) is ctrl._params({})
    t, q, qd, a = 0.3, np.array([0.2, 0.1]), np.array([0.05, -0.1]), ctrl.default_alpha()
    base = ctrl.control(t, q, qd, a)
    same = ctrl.control(t, q, qd, a, params=ctrl.default_params())
    for x, y in zip(base[:3], same[:3]):
        np.testing.assert_array_equal(x, y)
    heavier = ctrl.control(t, q, qd, a, params={"m1": 3.0})
    assert not np.array_equal(heavier[0], base[0])
    ref = runtime.CController(c, defaults={"m1": 3.0}).control(t, q, qd, a)
    for x, y in zip(heavier[:3], ref[:3]):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(ctrl.control(t, q, qd, a)[0], base[0])  # the defaults were not touched
    assert ctrl.default_params()["m1"] == 2.0
    with pytest.raises(KeyError, match="unknown parameter"):
        ctrl.control(t, q, qd, a, params={"nope": 1.0})


@pytest.mark.parametrize("what,args", [
    ("q", lambda q, z, a: (0.0, q + 0j, z, a)),            # complex: would lose its imaginary part
    ("t", lambda q, z, a: (True, q, z, a)),                # bool is not a number here
    ("q", lambda q, z, a: (0.0, None, z, a)),              # None: not "expected shape (2,), got (1,)"
    ("t", lambda q, z, a: (10**400, q, z, a)),             # an int too large for a float
    ("qd", lambda q, z, a: (0.0, q, ["x", "y"], a)),       # strings
    ("alpha_hat", lambda q, z, a: (0.0, q, z, a[:0])),     # wrong shape, named
    ("q", lambda q, z, a: (0.0, np.stack([q + 0j] * 3, axis=1), np.stack([z] * 3, axis=1), a)),  # batch
], ids=["complex", "bool-t", "none", "bigint", "strings", "short-alpha", "batch-complex"])
def test_ccontroller_rejects_what_the_numpy_module_rejects(what, args, cache, tmp_path):
    """CController validates its inputs like the generated NumPy module (ValueError naming the input),
    for control, constraints and step alike."""
    import numpy as np

    from ukgen.codegen.build import generate_files
    from ukgen.codegen.runtime import load_numpy_module

    c = ROOT / "generated" / "coupled_carts" / "coupled_carts.c"
    ctrl = runtime.CController(c)
    for fn, text in generate_files(str(ROOT / "specs" / "coupled_carts.yaml")).items():
        (tmp_path / fn).write_text(text, encoding="utf-8")
    npm = load_numpy_module(tmp_path / "coupled_carts_numpy.py")
    call = args(np.array([0.2, 0.1]), np.zeros(2), ctrl.default_alpha())
    with pytest.raises(ValueError):
        npm.control(*call)
    with pytest.raises(ValueError, match=rf"^{what} "):
        ctrl.control(*call)
    if np.ndim(call[1]) != 2 and what != "alpha_hat":
        with pytest.raises(ValueError, match=rf"^{what} "):
            ctrl.constraints(*call[:3])
        with pytest.raises(ValueError, match=rf"^{what} "):
            ctrl.step(call[0], 1e-3, *call[1:])
    assert ctrl.control(0, [0.2, 0.1], [0, 0], list(ctrl.default_alpha()))[3] == 0  # lists of ints and floats work
