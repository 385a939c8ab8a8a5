"""Loading generated controllers in-process: the NumPy module, and the C compiled on the fly (ctypes)."""
from __future__ import annotations

import ctypes
import hashlib
import importlib.util
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from types import ModuleType

import numpy as np

from .errors import ToolchainError


def load_numpy_module(path: str | Path) -> ModuleType:
    """Import a generated ``NAME_numpy.py`` file as a module."""
    path = Path(path)
    name = f"_ukgen_generated_{path.stem}_{hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:8]}"
    spec = importlib.util.spec_from_file_location(name, path)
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


def compile_shared(c_path: str | Path, extra_flags: tuple[str, ...] = (), cache_dir: str | Path | None = None) -> Path:
    """Compile one generated C file into a shared library (cached by content and flags)."""
    c_path = Path(c_path)
    cc = find_compiler()
    flags = ("-std=c99", "-O2", "-fPIC", "-shared", *extra_flags)
    key = hashlib.sha256(c_path.read_bytes() + (c_path.with_suffix(".h").read_bytes() if c_path.with_suffix(".h").exists() else b"")
                         + " ".join((cc, *flags)).encode()).hexdigest()[:16]
    out_dir = Path(cache_dir or Path(tempfile.gettempdir()) / "ukgen-cc")
    out_dir.mkdir(parents=True, exist_ok=True)
    lib = out_dir / f"{c_path.stem}-{key}.so"
    if not lib.exists():
        tmp = lib.with_suffix(f".{os.getpid()}.tmp")
        cmd = [cc, *flags, "-I", str(c_path.parent), str(c_path), "-o", str(tmp), "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise ToolchainError(f"compiling {c_path} failed:\n{' '.join(cmd)}\n{res.stderr}")
        os.replace(tmp, lib)
    return lib


class CController:
    """A generated C controller loaded with ctypes, with the NumPy module's call signatures."""

    def __init__(self, c_path: str | Path, extra_flags: tuple[str, ...] = (),
                 defaults: dict[str, float] | None = None) -> None:
        c_path = Path(c_path)
        header = c_path.with_suffix(".h").read_text(encoding="utf-8")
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
        body = re.search(r"typedef struct \{(.*?)\} " + self.name + "_params;", header, re.S)
        assert body
        self.PARAMETERS = tuple(re.findall(r"_real (\w+);", body.group(1)))
        self.real = ctypes.c_float if self.precision == "float" else ctypes.c_double
        self.dtype = np.float32 if self.precision == "float" else np.float64
        self._Params = type("Params", (ctypes.Structure,), {"_fields_": [(n, self.real) for n in self.PARAMETERS]})
        self.lib = ctypes.CDLL(str(compile_shared(c_path, extra_flags)))
        ptr = np.ctypeslib.ndpointer(dtype=self.dtype, flags="C_CONTIGUOUS")
        self._control = getattr(self.lib, f"{self.name}_control")
        self._control.argtypes = [self.real, ptr, ptr, ptr, ctypes.POINTER(self._Params), ptr, ptr, ptr]
        self._control.restype = ctypes.c_int
        self._defaults = self._Params()
        self._alpha0 = np.ones(self.NALPHA, dtype=self.dtype)
        if hasattr(self.lib, f"{self.name}_constraints"):  # a ukgen controller (the CasADi one has control only)
            self._abc = getattr(self.lib, f"{self.name}_constraints")
            self._abc.argtypes = [self.real, ptr, ptr, ctypes.POINTER(self._Params), ptr, ptr, ptr]
            self._abc.restype = ctypes.c_int
            self._step = getattr(self.lib, f"{self.name}_step")
            self._step.argtypes = [self.real, self.real, ptr, ptr, ptr, ctypes.POINTER(self._Params), ptr, ptr]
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
        p = self._Params()
        values = self.default_params()
        if params:
            unknown = set(params) - set(values)
            if unknown:
                raise KeyError(f"unknown parameter(s): {', '.join(sorted(unknown))}")
            values.update(params)
        for n, v in values.items():
            setattr(p, n, v)
        return p

    def _vec(self, x, n: int) -> np.ndarray:
        a = np.ascontiguousarray(np.asarray(x, dtype=float).astype(self.dtype))
        if a.shape != (n,):
            raise ValueError(f"expected shape ({n},), got {a.shape}")
        return a

    def control(self, t, q, qd, alpha_hat, params=None):
        """(tau, beta, alpha_hat_dot, status) for one state."""
        tau = np.zeros(self.NQ, self.dtype)
        beta = np.zeros(self.NC, self.dtype)
        ahd = np.zeros(self.NALPHA, self.dtype)
        st = self._control(float(t), self._vec(q, self.NQ), self._vec(qd, self.NQ), self._vec(alpha_hat, self.NALPHA),
                           ctypes.byref(self._params(params)), tau, beta, ahd)
        return tau.astype(float), beta.astype(float), ahd.astype(float), int(st)

    def constraints(self, t, q, qd, params=None):
        """(A, b, c) for one state."""
        A = np.zeros(self.NC * self.NQ, self.dtype)
        b = np.zeros(self.NC, self.dtype)
        c = np.zeros(self.NC, self.dtype)
        self._abc(float(t), self._vec(q, self.NQ), self._vec(qd, self.NQ), ctypes.byref(self._params(params)), A, b, c)
        return A.reshape(self.NC, self.NQ).astype(float), b.astype(float), c.astype(float)

    def step(self, t, dt, q, qd, alpha_hat, params=None):
        """(tau, beta, new alpha_hat, status) for one fixed-rate step."""
        tau = np.zeros(self.NQ, self.dtype)
        beta = np.zeros(self.NC, self.dtype)
        alpha = self._vec(alpha_hat, self.NALPHA).copy()
        st = self._step(float(t), float(dt), self._vec(q, self.NQ), self._vec(qd, self.NQ), alpha,
                        ctypes.byref(self._params(params)), tau, beta)
        return tau.astype(float), beta.astype(float), alpha.astype(float), int(st)
