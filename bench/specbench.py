"""One spec's controller implementations, each made once and shared by the families that need it.

:class:`SpecBench` loads and derives a spec, then makes on first use: ukgen's C (double and
float), the C of ukgen's CasADi backend, CasADi's SX function with and without its own CSE,
and the naive SymPy controller printed by SymPy's C printer. What each step cost and counted
is recorded in ``info`` (``report["specs"][NAME]`` of the JSON output).
"""
from __future__ import annotations

import re
import time
from functools import cached_property
from pathlib import Path
from typing import Any

from bench import casadi_ref, cbench, naive
from bench.common import ROOT, State, make_impl, states_for

NAIVE_VARIANTS = (("sympy_cse", "SymPy C printer, sympy.cse", True),
                  ("sympy_nocse", "SymPy C printer, no CSE", False))


class SpecBench:
    """The implementations of the spec at ``path``; ``idx`` numbers the spec within a run (keys ``s{idx}_*``)."""

    def __init__(self, path: Path, idx: int, workdir: Path) -> None:
        from ukgen.spec.loader import load_spec
        from ukgen.symbolic.derivation import derive
        from ukgen.symbolic.model import build_model

        self.path, self.idx, self.workdir = path, idx, workdir
        self.spec = load_spec(path)
        self.model = build_model(self.spec)
        self.derivation = derive(self.model)
        self.name: str = self.spec.name
        self.states: list[State] = states_for(self.derivation, cbench.NS, seed=11 + idx)
        self.info: dict[str, Any] = {
            "spec": str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path), "name": self.name,
            "n": self.model.n, "k": self.model.k, "impls": {}}

    # ---- ukgen ------------------------------------------------------------
    @cached_property
    def c_double(self) -> dict[str, str]:
        """ukgen's C files in double precision (timed: ``generate_c_seconds``)."""
        from ukgen.codegen.build import generate_files

        t0 = time.perf_counter()
        files = generate_files(self.path, targets=("c",), precision="double")
        self.info["generate_c_seconds"] = time.perf_counter() - t0
        self.info["c_bytes"] = len(files[f"{self.name}.c"])
        return files

    @cached_property
    def ops_ukgen(self) -> int:
        """``plan_for(spec).op_count()``: ukgen's operation count after CSE."""
        from ukgen.codegen.build import plan_for

        self.info["ops_ukgen"] = plan_for(self.path).op_count()
        return self.info["ops_ukgen"]

    @cached_property
    def c_float(self) -> dict[str, str]:
        """ukgen's C in single precision, from a copy of the spec renamed ``NAME_f32`` (links with double)."""
        from ukgen.codegen.build import generate_files

        renamed = re.sub(r"(?m)^name:\s*\S+", f"name: {self.float_name}", self.path.read_text(encoding="utf-8"),
                         count=1)
        tmp = self.workdir / "specs"
        tmp.mkdir(parents=True, exist_ok=True)
        (tmp / f"{self.float_name}.yaml").write_text(renamed, encoding="utf-8")
        return generate_files(tmp / f"{self.float_name}.yaml", targets=("c",), precision="float")

    @property
    def float_name(self) -> str:
        return f"{self.name}_f32"

    # ---- CasADi -----------------------------------------------------------
    @cached_property
    def casadi_files(self) -> dict[str, str]:
        """The C of ``ukgen build --backend casadi``."""
        from ukgen.codegen.build import generate_files

        files = generate_files(self.path, backend="casadi")
        self.info["casadi_source"] = "ukgen.codegen.build.generate_files(spec, backend='casadi')"
        return files

    def _counted(self, fn: Any, key: str) -> Any:
        """``fn`` after recording its ``{key}_instructions`` and ``{key}_ops`` (arithmetic instructions)."""
        self.info[f"{key}_instructions"] = fn.n_instructions()
        self.info[f"{key}_ops"] = casadi_ref.arithmetic_ops(fn)
        return fn

    @cached_property
    def casadi_fn(self) -> Any:
        """The backend's controller as a CasADi SX Function (counts ``casadi_instructions``, ``casadi_ops``)."""
        return self._counted(casadi_ref.controller_function(self.model, f"{self.name}_cas_count"), "casadi")

    @cached_property
    def casadi_cse_fn(self) -> Any:
        """The same Function rebuilt with CasADi's ``cse=True`` (counts ``casadi_cse_*``)."""
        return self._counted(casadi_ref.with_cse(self.casadi_fn, f"{self.name}_cascse_impl"), "casadi_cse")

    @cached_property
    def casadi_cse_files(self) -> dict[str, str]:
        """CasADi's generated C of :attr:`casadi_cse_fn` with a ``NAME_cascse_control`` wrapper."""
        return casadi_ref.c_files(self.model, self.casadi_cse_fn, f"{self.name}_cascse")

    # ---- naive SymPy ------------------------------------------------------
    @cached_property
    def naive(self) -> naive.NaiveController:
        """Eqs. 16-23 as one SymPy expression (timed: ``naive_build_seconds``)."""
        t0 = time.perf_counter()
        nc = naive.naive_controller(self.derivation)
        self.info["naive_build_seconds"] = time.perf_counter() - t0
        self.info["naive_tree_ops"] = naive.op_count(nc.outputs)
        return nc

    @cached_property
    def naive_c(self) -> dict[str, dict[str, str]]:
        """``{variant: files}``: the naive controller through SymPy's C printer, with and without sympy.cse."""
        name, out = self.name, {}
        for variant, _label, use_cse in NAIVE_VARIANTS:
            prefix = f"{name}_{variant}"
            t0 = time.perf_counter()
            src, ops = naive.c_source(self.naive, f"{prefix}_control", f"{name}.h", f"{name}_params", use_cse)
            self.info[f"{variant}_print_seconds"] = time.perf_counter() - t0
            self.info[f"ops_{variant}"] = ops
            self.info[f"{variant}_c_bytes"] = len(src)
            hdr = (f'#include "{name}.h"\nint {prefix}_control(double t, const double q[], const double qd[], '
                   f"const double alpha_hat[], const {name}_params *p, double tau[], double beta[], "
                   "double alpha_hat_dot[]);\n")
            out[variant] = {f"{name}.h": self.c_double[f"{name}.h"], f"{prefix}.h": hdr, f"{prefix}.c": src}
        return out

    # ---- all of them ------------------------------------------------------
    def impls(self, extra: bool) -> list[cbench.CImpl]:
        """ukgen C (double), CasADi C, CasADi C with cse=True; with ``extra`` also ukgen C (float) and the
        two naive SymPy variants. Keys ``s{idx}_{variant}``, all in the group ``NAME``."""
        name, out = self.name, []

        def add(variant: str, label: str, real: str, prefix: str, files: dict[str, str],
                params_of: str | None = None) -> None:
            key = f"s{self.idx}_{variant}"
            out.append(make_impl(key, label, name, real, prefix, files, self.model, self.states, params_of))
            self.info["impls"][key] = label

        add("ukgen_d", "ukgen C (double)", "double", name, self.c_double)
        self.ops_ukgen  # noqa: B018 (recorded in info, as the op-count family would)
        add("casadi", "CasADi C (ukgen --backend casadi)", "double", f"{name}_casadi", self.casadi_files)
        add("casadi_cse", "CasADi C, Function option cse=True", "double", f"{name}_cascse", self.casadi_cse_files)
        if extra:
            add("ukgen_f", "ukgen C (float)", "float", self.float_name, self.c_float)
            for variant, label, _cse in NAIVE_VARIANTS:
                add(variant, label, "double", f"{name}_{variant}", self.naive_c[variant], params_of=name)
        return out

    def op_counts(self, naive_too: bool) -> dict[str, Any]:
        """``info`` with every count the op-count table reads (``ops_ukgen``, ``casadi_*``; with ``naive_too``
        the naive SymPy counts and sizes), computing what no family has computed yet."""
        self.ops_ukgen  # noqa: B018
        self.casadi_cse_fn  # noqa: B018 (and casadi_fn)
        if naive_too:
            self.naive_c  # noqa: B018 (and naive)
        return self.info
