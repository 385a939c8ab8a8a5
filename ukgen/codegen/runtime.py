"""Loading generated controllers in-process: the NumPy module, and the C compiled on the fly (ctypes)."""
from __future__ import annotations

import contextlib
import ctypes
import hashlib
import importlib.machinery
import importlib.util
import os
import re
import shutil
import stat
import subprocess
import tempfile
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from ukgen.core.errors import ToolchainError, UkgenError


class _SourceOnlyLoader(importlib.machinery.SourceFileLoader):
    """Compiles the source itself: never reads (or writes) a ``__pycache__/*.pyc`` next to it, which
    anyone able to write in that folder could have planted to match the source's size and mtime."""

    def get_code(self, fullname: str):
        return self.source_to_code(self.get_data(self.path), self.path)


def load_numpy_module(path: str | Path) -> ModuleType:
    """Import a generated ``NAME_numpy.py`` file as a module (from its source, no bytecode cache)."""
    path = Path(path)
    name = f"_ukgen_generated_{path.stem}_{hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:8]}"
    spec = importlib.util.spec_from_file_location(name, path, loader=_SourceOnlyLoader(name, str(path)))
    if spec is None or spec.loader is None:
        raise ToolchainError(f"cannot import {path}")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def find_compiler() -> str:
    """The system C compiler ($CC, cc, gcc or clang)."""
    for cand in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cand and shutil.which(cand):
            return cand
    raise ToolchainError("no C compiler found (set CC, or install gcc: apt-get install gcc)")


class CacheError(UkgenError):
    """The compile cache folder or a file in it is not safe to use (owner, permissions, type)."""


def cache_dir() -> Path:
    """The per-user compile cache: ``$XDG_CACHE_HOME/ukgen``, else ``~/.cache/ukgen``."""
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if os.path.isabs(xdg) else Path.home() / ".cache"  # the XDG spec ignores relative paths
    return base / "ukgen"


def _unsafe(st: os.stat_result, uid: int) -> str | None:
    """Why a cache entry with this lstat is not trusted, or None."""
    if st.st_uid != uid:
        return f"owned by uid {st.st_uid}, not by you (uid {uid})"
    if st.st_mode & 0o022:
        who = {0o022: "group and others", 0o020: "group", 0o002: "others"}[st.st_mode & 0o022]
        return f"writable by {who} (mode {stat.S_IMODE(st.st_mode):04o})"
    return None


def _hint(path: Path) -> str:
    return (f"remove it, or fix its owner and mode (chmod go-w), or set XDG_CACHE_HOME to a folder of yours; "
            f"ukgen will not load compiled code from {path}")


def secure_cache_dir(path: str | Path | None = None) -> Path:
    """Create (0700) or check the cache folder: a real folder (not a symlink), owned by this user,
    not writable by group or others, in a parent others cannot rename it in; a CacheError otherwise."""
    path = Path(path) if path is not None else cache_dir()
    uid = os.geteuid()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        os.mkdir(path, 0o700)
    except FileExistsError:
        pass
    except OSError as exc:
        raise CacheError(f"compile cache {path}: cannot create it: {exc.strerror or exc} "
                         f"(set XDG_CACHE_HOME to a writable folder)") from None
    st = os.lstat(path)
    if not stat.S_ISDIR(st.st_mode):
        raise CacheError(f"compile cache {path}: is not a folder ({'a symlink' if stat.S_ISLNK(st.st_mode) else 'a file'}); "
                         + _hint(path))
    why = _unsafe(st, uid)
    if why:
        raise CacheError(f"compile cache {path}: {why}; {_hint(path)}")
    parent = os.stat(path.parent)
    if parent.st_mode & 0o002 and not parent.st_mode & stat.S_ISVTX:  # others could swap the folder
        raise CacheError(f"compile cache {path}: its parent {path.parent} is writable by others without the "
                         f"sticky bit (mode {stat.S_IMODE(parent.st_mode):04o}); set XDG_CACHE_HOME to a folder of yours")
    return path


def _cache_key(c_path: Path, cc: str, flags: tuple[str, ...], deps: tuple[Path, ...] = ()) -> str:
    """sha256 over the source, its header, the files it includes (``deps``), the compiler (resolved
    path, size, mtime) and the flags."""
    h = hashlib.sha256()
    exe = shutil.which(cc) or cc
    try:
        st = os.stat(exe)
        compiler = f"{os.path.realpath(exe)}:{st.st_size}:{st.st_mtime_ns}"
    except OSError:
        compiler = exe
    header = c_path.with_suffix(".h")
    parts = [c_path.read_bytes(), header.read_bytes() if header.exists() else b"", cc.encode(),
             compiler.encode(), "\0".join(flags).encode(), *(Path(d).read_bytes() for d in deps)]
    for part in parts:  # length-prefixed: no two inputs give the same byte stream
        h.update(len(part).to_bytes(8, "little"))
        h.update(part)
    return h.hexdigest()


def _check_cached(lib: Path) -> bool:
    """True if a trusted compiled library is at ``lib``, False if there is none; CacheError if one is there
    that is not a regular file of this user, or is writable by group or others (it is never loaded)."""
    try:
        st = os.lstat(lib)
    except FileNotFoundError:
        return False
    if not stat.S_ISREG(st.st_mode):
        raise CacheError(f"compile cache entry {lib}: is not a regular file; {_hint(lib)}")
    why = _unsafe(st, os.geteuid())
    if why:
        raise CacheError(f"compile cache entry {lib}: {why}; {_hint(lib)}")
    return True


def compile_shared(c_path: str | Path, extra_flags: tuple[str, ...] = (), cache_dir: str | Path | None = None,
                   include_dir: str | Path | None = None, deps: tuple[Path, ...] = ()) -> Path:
    """Compile one generated C file into a shared library in the per-user cache (see :func:`cache_dir`).

    The library's name holds the full sha256 of the source, header, compiler and flags; it is compiled
    to a temporary file in the cache folder and renamed into place (concurrent compiles are safe), and a
    cached library is used only if it is a regular file of this user not writable by group or others.
    ``include_dir`` (default: the source's folder) is searched for includes; ``deps`` are the included
    files that are part of the key.
    """
    c_path = Path(c_path)
    cc = find_compiler()
    flags = ("-std=c99", "-O2", "-fPIC", "-shared", *extra_flags)
    out_dir = secure_cache_dir(cache_dir)
    stem = re.sub(r"[^A-Za-z0-9_]", "_", c_path.stem)[:40]
    lib = out_dir / f"{stem}-{_cache_key(c_path, cc, flags, deps)}.so"
    if _check_cached(lib):
        with contextlib.suppress(OSError):
            os.utime(lib)  # last use, for the eviction below
        return lib
    fd, tmp_name = tempfile.mkstemp(prefix=f".{stem}-", suffix=".so.tmp", dir=out_dir)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        cmd = [cc, *flags, "-I", str(include_dir or c_path.parent), str(c_path), "-o", str(tmp), "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True, stdin=subprocess.DEVNULL)
        if res.returncode != 0:
            raise ToolchainError(f"compiling {c_path} failed:\n{' '.join(cmd)}\n{res.stderr}")
        os.chmod(tmp, 0o700)  # the linker applies the umask (002 would leave it group-writable)
        os.replace(tmp, lib)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    _evict(out_dir)
    return lib


#: The cache keeps at most this many libraries (about 25 kB each) ...
CACHE_MAX_ENTRIES = 2000
#: ... removing the least recently used first, but only those unused for a day (another process may
#: be about to load a fresh one), and temporary files a killed compile left behind.
CACHE_MIN_AGE_S = 86400.0


def _evict(out_dir: Path, suffix: str = ".so", max_entries: int | None = None) -> None:
    """Delete the least recently used ``*suffix`` entries of a cache folder beyond ``max_entries`` (default
    CACHE_MAX_ENTRIES) and stale ``*suffix.tmp`` files, never one younger than CACHE_MIN_AGE_S."""
    import time

    limit = CACHE_MAX_ENTRIES if max_entries is None else max_entries
    old = time.time() - CACHE_MIN_AGE_S
    try:
        entries = [(e.stat(follow_symlinks=False).st_mtime, e.path, e.name) for e in os.scandir(out_dir)]
    except OSError:
        return
    libs = sorted((m, p) for m, p, n in entries if n.endswith(suffix) and not n.startswith("."))
    stale = [p for m, p, n in entries if n.endswith(suffix + ".tmp") and m < old]
    stale += [p for m, p in libs[:max(0, len(libs) - limit)] if m < old]
    for p in stale:
        with contextlib.suppress(OSError):
            os.unlink(p)


def load_shared(lib: str | Path) -> ctypes.CDLL:
    """Load a compiled library from the cache after checking it again (owner, mode, regular file)."""
    lib = Path(lib)
    if not _check_cached(lib):
        raise CacheError(f"compile cache entry {lib}: missing")
    return ctypes.CDLL(str(lib))


def real_array(x, what: str) -> np.ndarray:
    """``x`` as a float64 array, with the generated NumPy module's rules (its ``_real``): ValueError for
    anything that is not real numbers -- bool, complex, strings, None, ragged nesting, integers too
    large for a float -- instead of a silent cast (complex would lose its imaginary part)."""
    try:
        a = np.asarray(x)
    except (ValueError, TypeError) as exc:  # ragged nesting
        raise ValueError(f"{what} must be real numbers: {exc}") from None
    if a.dtype.kind == "O":
        if not all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))
                   for v in a.flat):
            raise ValueError(f"{what} must be real numbers (int or float), got {x!r}")
        try:
            return a.astype(float)
        except OverflowError:
            raise ValueError(f"{what} holds an integer too large for a float") from None
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{what} must be real numbers (int or float), got dtype {a.dtype}")
    return a.astype(float, copy=False)


def _ndim(x) -> int:
    try:
        return np.ndim(x)
    except ValueError:  # ragged: real_array reports it
        return 1


class CController:
    """A generated C controller loaded with ctypes, with the NumPy module's call signatures (and its
    input checks: :func:`real_array`)."""

    def __init__(self, c_path: str | Path, extra_flags: tuple[str, ...] = (),
                 defaults: dict[str, float] | None = None) -> None:
        c_path = Path(c_path)
        header = c_path.with_suffix(".h").read_text(encoding="utf-8")
        self._sources = (c_path.name, c_path.read_bytes(), header.encode("utf-8"), extra_flags)
        self._batch_lib: ctypes.CDLL | None = None
        m = re.search(r"typedef (double|float) (\w+)_real;", header)
        if not m:
            raise ToolchainError(f"{c_path.with_suffix('.h')} is not a ukgen header")
        self.precision, self.name = m.group(1), m.group(2)
        up = self.name.upper()

        def size(macro: str) -> int:
            mm = re.search(rf"#define {up}_{macro} (\d+)", header)
            assert mm, macro
            return int(mm.group(1))

        self.NQ, self.NC, self.NALPHA = size("NQ"), size("NC"), size("NALPHA")
        #: inputs of a spec with ``actuators`` (control() then returns u first), else 0
        self.NU = size("NU") if re.search(rf"#define {up}_NU ", header) else 0
        uarg = [np.ctypeslib.ndpointer(dtype=np.float32 if m.group(1) == "float" else np.float64,
                                       flags="C_CONTIGUOUS")] if self.NU else []
        body = re.search(r"typedef struct \{(.*?)\} " + self.name + "_params;", header, re.S)
        assert body
        self.PARAMETERS = tuple(re.findall(r"_real (\w+);", body.group(1)))
        self.real = ctypes.c_float if self.precision == "float" else ctypes.c_double
        self.dtype = np.float32 if self.precision == "float" else np.float64
        self._Params = type("Params", (ctypes.Structure,), {"_fields_": [(n, self.real) for n in self.PARAMETERS]})
        self.lib = load_shared(compile_shared(c_path, extra_flags))
        ptr = np.ctypeslib.ndpointer(dtype=self.dtype, flags="C_CONTIGUOUS")
        self._control = getattr(self.lib, f"{self.name}_control")
        self._control.argtypes = [self.real, ptr, ptr, ptr, ctypes.POINTER(self._Params), *uarg, ptr, ptr, ptr]
        self._control.restype = ctypes.c_int
        self._defaults = self._Params()
        self._alpha0 = np.ones(self.NALPHA, dtype=self.dtype)
        if hasattr(self.lib, f"{self.name}_constraints"):  # a ukgen controller (the CasADi one has control only)
            self._abc = getattr(self.lib, f"{self.name}_constraints")
            self._abc.argtypes = [self.real, ptr, ptr, ctypes.POINTER(self._Params), ptr, ptr, ptr]
            self._abc.restype = ctypes.c_int
            self._step = getattr(self.lib, f"{self.name}_step")
            self._step.argtypes = [self.real, self.real, ptr, ptr, ptr, ctypes.POINTER(self._Params), *uarg, ptr, ptr]
            self._step.restype = ctypes.c_int
            getattr(self.lib, f"{self.name}_default_params")(ctypes.byref(self._defaults))
            fn = getattr(self.lib, f"{self.name}_default_alpha")
            fn.argtypes = [ptr]
            fn(self._alpha0)
        for key, value in (defaults or {}).items():
            setattr(self._defaults, key, value)

    def default_params(self) -> dict[str, float]:
        return {n: float(getattr(self._defaults, n)) for n in self.PARAMETERS}

    def default_alpha(self) -> np.ndarray:
        return self._alpha0.astype(float)

    def _params(self, params: dict[str, float] | None) -> ctypes.Structure:
        """The parameter struct of a call: the defaults' own struct without ``params`` (built once in
        ``__init__`` and never written afterwards: every generated function takes ``const NAME_params *``),
        else a copy of it with ``params`` set (building the struct field by field on every call cost more
        than the C itself in a simulation loop)."""
        if not params:
            return self._defaults
        unknown = set(params) - set(self.PARAMETERS)
        if unknown:
            raise KeyError(f"unknown parameter(s): {', '.join(sorted(unknown))}")
        p = self._Params.from_buffer_copy(self._defaults)
        for n, v in params.items():
            setattr(p, n, v)
        return p

    def _vec(self, x, n: int, what: str) -> np.ndarray:
        a = real_array(x, what)
        if a.shape != (n,):
            raise ValueError(f"{what} must have shape ({n},), got {a.shape}")
        return np.ascontiguousarray(a.astype(self.dtype))

    @staticmethod
    def _scalar(x, what: str) -> float:
        a = real_array(x, what)
        if a.shape not in ((), (1,)):  # as the NumPy module: a scalar, or shape (B,) = (1,) for one state
            raise ValueError(f"{what} must be a scalar for one state, got shape {a.shape}")
        return float(a.reshape(()))

    def control(self, t, q, qd, alpha_hat, params=None):
        """(tau, beta, alpha_hat_dot, status) for one state, or for a batch on the trailing axis
        (``q``, ``qd`` of shape ``(NQ, B)``; ``t`` scalar or ``(B,)``; ``alpha_hat`` ``(NALPHA,)`` or
        ``(NALPHA, B)``): then the loop runs in C and ``status`` is an int array of shape ``(B,)``.
        A spec with ``actuators`` (``NU > 0``) returns ``(u, tau, beta, alpha_hat_dot, status)``, ``u`` of
        shape ``(NU,)`` or ``(NU, B)``, like its NumPy module."""
        if _ndim(q) == 2 or _ndim(qd) == 2:
            return self._control_batch(t, q, qd, alpha_hat, params)
        tau = np.zeros(self.NQ, self.dtype)
        beta = np.zeros(self.NC, self.dtype)
        ahd = np.zeros(self.NALPHA, self.dtype)
        u = [np.zeros(self.NU, self.dtype)] if self.NU else []  # actuators: (u, tau, beta, ...)
        st = self._control(self._scalar(t, "t"), self._vec(q, self.NQ, "q"), self._vec(qd, self.NQ, "qd"),
                           self._vec(alpha_hat, self.NALPHA, "alpha_hat"), ctypes.byref(self._params(params)), *u,
                           tau, beta, ahd)
        return (*[x.astype(float) for x in u], tau.astype(float), beta.astype(float), ahd.astype(float), int(st))

    def _rows(self, x, n: int, B: int, what: str) -> np.ndarray:
        """``x`` of shape (n,) or (n, B) as a C-contiguous (B, n) array of the controller's type."""
        a = real_array(x, what)
        shape = a.shape
        if a.ndim == 1:
            a = a[:, None]
        if a.ndim != 2 or a.shape[0] != n or a.shape[1] not in (1, B):
            raise ValueError(f"{what} must have shape ({n},) or ({n}, {B}), got {shape}")
        return np.ascontiguousarray(np.broadcast_to(a, (n, B)).T, dtype=self.dtype)

    def _control_batch(self, t, q, qd, alpha_hat, params):
        B = max(np.shape(q)[-1] if _ndim(q) == 2 else 1, np.shape(qd)[-1] if _ndim(qd) == 2 else 1)
        tt = real_array(t, "t")
        if tt.ndim > 1 or (tt.ndim == 1 and tt.shape[0] not in (1, B)):
            raise ValueError(f"t: expected a scalar or shape ({B},), got {tt.shape}")
        tt = np.ascontiguousarray(np.broadcast_to(tt.reshape(-1) if tt.ndim else tt, (B,)), dtype=self.dtype)
        Q, QD = self._rows(q, self.NQ, B, "q"), self._rows(qd, self.NQ, B, "qd")
        AL = self._rows(alpha_hat, self.NALPHA, B, "alpha_hat")
        tau = np.zeros((B, self.NQ), self.dtype)
        beta = np.zeros((B, self.NC), self.dtype)
        ahd = np.zeros((B, self.NALPHA), self.dtype)
        status = np.zeros(B, np.int32)
        u = [np.zeros((B, self.NU), self.dtype)] if self.NU else []  # actuators: (u, tau, beta, ...)
        self._batch()(B, tt, Q, QD, AL, ctypes.byref(self._params(params)), *u, tau, beta, ahd, status)
        return (*[x.T.astype(float) for x in u], tau.T.astype(float), beta.T.astype(float), ahd.T.astype(float),
                status.astype(np.int64))

    def _batch(self):
        """``NAME_control_batch``: a loop over ``NAME_control`` in a runtime-only translation unit that
        includes the generated C (compiled on first use into the same cache; not part of the generated API)."""
        if self._batch_lib is None:
            c_name, c_bytes, h_bytes, flags = self._sources
            n = self.name
            # a spec with actuators: NAME_control(..., u, tau, beta, alpha_hat_dot), u of NU per state
            u_par = f"{n}_real *u, " if self.NU else ""
            u_arg = f"u + i * {self.NU}, " if self.NU else ""
            wrapper = (f"/* runtime-only: a batch loop over {n}_control (see ukgen.codegen.runtime) */\n"
                       f'#include "{c_name}"\n'
                       f"void {n}_control_batch(int nb, const {n}_real *t, const {n}_real *q, const {n}_real *qd,\n"
                       f"    const {n}_real *alpha_hat, const {n}_params *p, {u_par}{n}_real *tau, {n}_real *beta,\n"
                       f"    {n}_real *alpha_hat_dot, int *status)\n{{\n"
                       f"    int i;\n    for (i = 0; i < nb; ++i) {{\n"
                       f"        status[i] = {n}_control(t[i], q + i * {self.NQ}, qd + i * {self.NQ},\n"
                       f"            alpha_hat + i * {self.NALPHA}, p, {u_arg}tau + i * {self.NQ}, beta + i * {self.NC},\n"
                       f"            alpha_hat_dot + i * {self.NALPHA});\n    }}\n}}\n")
            with tempfile.TemporaryDirectory(prefix="ukgen-batch-") as tmp:
                folder = Path(tmp)
                (folder / c_name).write_bytes(c_bytes)
                (folder / f"{Path(c_name).stem}.h").write_bytes(h_bytes)
                src = folder / f"{Path(c_name).stem}_batch.c"
                src.write_text(wrapper, encoding="utf-8")
                lib = load_shared(compile_shared(src, flags, deps=(folder / c_name, folder / f"{Path(c_name).stem}.h")))
            fn = getattr(lib, f"{n}_control_batch")
            ptr = np.ctypeslib.ndpointer(dtype=self.dtype, flags="C_CONTIGUOUS")
            iptr = np.ctypeslib.ndpointer(dtype=np.int32, flags="C_CONTIGUOUS")
            fn.argtypes = [ctypes.c_int, ptr, ptr, ptr, ptr, ctypes.POINTER(self._Params), *([ptr] if self.NU else []),
                           ptr, ptr, ptr, iptr]
            fn.restype = None
            self._batch_lib = lib
            self._batch_fn = fn
        return self._batch_fn

    def constraints(self, t, q, qd, params=None):
        """(A, b, c, status) for one state."""
        A = np.zeros(self.NC * self.NQ, self.dtype)
        b = np.zeros(self.NC, self.dtype)
        c = np.zeros(self.NC, self.dtype)
        st = self._abc(self._scalar(t, "t"), self._vec(q, self.NQ, "q"), self._vec(qd, self.NQ, "qd"),
                       ctypes.byref(self._params(params)),
                       A, b, c)
        return A.reshape(self.NC, self.NQ).astype(float), b.astype(float), c.astype(float), int(st)

    def step(self, t, dt, q, qd, alpha_hat, params=None):
        """(tau, beta, new alpha_hat, status) for one fixed-rate step."""
        tau = np.zeros(self.NQ, self.dtype)
        beta = np.zeros(self.NC, self.dtype)
        alpha = self._vec(alpha_hat, self.NALPHA, "alpha_hat").copy()
        u = [np.zeros(self.NU, self.dtype)] if self.NU else []  # actuators: (u, tau, beta, ...)
        st = self._step(self._scalar(t, "t"), self._scalar(dt, "dt"), self._vec(q, self.NQ, "q"),
                        self._vec(qd, self.NQ, "qd"), alpha,
                        ctypes.byref(self._params(params)), *u, tau, beta)
        return (*[x.astype(float) for x in u], tau.astype(float), beta.astype(float), alpha.astype(float), int(st))


#: An in-process controller: a :class:`CController` or a generated NumPy module (same call signatures).
Controller = Any


def compile_controller(files: dict[str, str], kind: str = "c") -> Controller:
    """Load generated files as a controller: ``kind`` ``"c"`` (the ``.c``/``.h`` pair, compiled into the
    per-user cache) or ``"numpy"`` (the ``*_numpy.py`` module). The files are written to a temporary
    folder that is removed again (the compiled library stays in the cache)."""
    if kind not in ("c", "numpy"):
        raise UkgenError(f"unknown controller kind {kind!r} (c or numpy)")
    with tempfile.TemporaryDirectory(prefix="ukgen-ctrl-") as tmp:
        for fname, text in files.items():
            (Path(tmp) / fname).write_text(text, encoding="utf-8")
        if kind == "numpy":
            found = [f for f in files if f.endswith("_numpy.py")]
            if not found:
                raise UkgenError("no generated NumPy module among the files")
            mod = load_numpy_module(Path(tmp) / found[0])
            mod.kind = "numpy"
            return mod
        found = [f for f in files if f.endswith(".c")]
        if not found:
            raise UkgenError("no generated C file among the files")
        ctrl = CController(Path(tmp) / found[0])
        ctrl.kind = "c"
        return ctrl
