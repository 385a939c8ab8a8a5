"""Shared pieces of the benchmark families: paths, logging, table formatting, spec parameters and states.

Nothing here measures anything; the families (``bench/cpercall.py``, ``bench/opcounts.py``,
``bench/pybench.py``, ``bench/scaling.py``) and the runner (``bench/run.py``) use these helpers.
"""
from __future__ import annotations

import random
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench.cbench import CImpl

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "specs" / "zhu_yang_2022.yaml"
GAINS = ("kappa", "lambda", "k1", "k2")  # controller gains, in the order of ukgen's parameter structs

State = tuple[float, list[float], list[float], list[float]]  # (t, q, qd, alpha_hat)


def log(msg: str) -> None:
    """Progress on stderr (stdout carries only the markdown report)."""
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


def fmt_ns(x: float | None) -> str:
    if x is None:
        return "-"
    return f"{x:,.1f} ns" if x < 1e4 else f"{x / 1e3:,.1f} µs"


def fmt_s(x: float) -> str:
    if x < 1e-6:
        return f"{x * 1e9:.1f} ns"
    if x < 1e-3:
        return f"{x * 1e6:.2f} µs"
    return f"{x * 1e3:.2f} ms"


def fmt_exponent(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A markdown table, columns padded to their widest cell."""
    cells = [[str(c) for c in r] for r in rows]
    w = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]

    def line(r: Sequence[str]) -> str:
        return "| " + " | ".join(c.ljust(w[i]) for i, c in enumerate(r)) + " |"

    return "\n".join([line(headers), "|" + "|".join("-" * (x + 2) for x in w) + "|", *map(line, cells)])


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def struct_fields(header: str, params_type: str) -> list[str]:
    """Field names of ``typedef struct {...} params_type;`` in a C header, in order."""
    m = re.search(r"typedef struct \{([^{}]*)\}\s*" + re.escape(params_type) + r"\s*;", header)
    if not m:
        raise RuntimeError(f"no struct {params_type} in header")
    body = re.sub(r"/\*.*?\*/", "", m.group(1), flags=re.S)
    return re.findall(r"(\w+)\s*;", body)


def param_values(model: Any) -> dict[str, float]:
    """Every value a parameter struct may hold: the spec's parameters and the controller gains."""
    ctrl = model.spec.controller
    gains = dict(zip(GAINS, (ctrl.kappa, ctrl.lam, ctrl.k1, ctrl.k2)))
    return {**{k: float(v) for k, v in model.parameters.items()}, **{k: float(v) for k, v in gains.items()}}


def states_for(d: Any, count: int, seed: int = 7) -> list[State]:
    """``count`` valid states (t, q, qd, alpha_hat) of a derivation; alpha_hat varied around alpha0."""
    from ukgen.symbolic.casadi_check import valid_states

    base = valid_states(d, count, seed)
    if not base:
        raise RuntimeError(f"no valid states found for {d.model.name}")
    rng = random.Random(seed)
    alpha0 = list(d.model.spec.controller.alpha0)
    out: list[State] = []
    for i in range(count):
        t, q, qd = base[i % len(base)]
        out.append((float(t), [float(x) for x in q], [float(x) for x in qd],
                    [a * rng.uniform(0.5, 1.5) for a in alpha0]))
    return out


def to_float32(states: list[State]) -> list[State]:
    """The states rounded to single precision (inputs of a float implementation)."""
    def f(xs: list[float]) -> list[float]:
        return [float(np.float32(x)) for x in xs]

    return [(float(np.float32(t)), f(q), f(qd), f(a)) for t, q, qd, a in states]


def make_impl(key: str, label: str, group: str, real: str, prefix: str, files: dict[str, str], model: Any,
              states: list[State], params_of: str | None = None) -> CImpl:
    """A :class:`CImpl` for ``{prefix}_control`` declared in ``{prefix}.h``, its parameter struct
    ``{P}_params`` (``P`` = ``params_of`` or ``prefix``, defined in ``{P}.h``) filled from the model's
    parameters and gains; an unknown struct field is an error. Float implementations get the states
    rounded to single precision."""
    owner = params_of or prefix
    ptype = f"{owner}_params"
    fields = struct_fields(files[f"{owner}.h"], ptype)
    pv = param_values(model)
    missing = [f for f in fields if f not in pv]
    if missing:
        raise RuntimeError(f"{label}: unknown struct fields {missing}")
    return CImpl(key, label, group, real, f"{prefix}_control", f"{prefix}.h", ptype, {f: pv[f] for f in fields},
                 model.n, model.k, len(model.spec.controller.phi_hat),
                 to_float32(states) if real == "float" else states, files)


def jsonable(x: Any) -> Any:
    """``x`` with tuples as lists, paths and other objects as strings (for ``json.dumps``)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    if isinstance(x, Path):
        return str(x)
    return repr(x)
