"""ukgen: Udwadia-Kalaba constraint-following adaptive robust controllers from YAML specs.

The Python API (see "Using ukgen from Python" in the README)::

    import ukgen
    system = ukgen.load("specs/zhu_yang_2022.yaml")   # parsed once; SpecError on bad input
    d = system.derive()                                # A, b, c, M, ... as SymPy matrices
    files = system.generate(target=("c", "numpy"))     # {name: text}, nothing written
    system.build("generated")                          # what `ukgen build` does
    ctrl = system.compile(backend="c")                 # an in-process controller
    result = system.simulate(t_final=20, dt=1e-3)      # what `ukgen simulate` reports
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ukgen.core.errors import SpecError, UkgenError
from ukgen.core.version import __version__

# The rest loads on first use (PEP 562), so `import ukgen.cli` imports no SymPy: the command line
# sets up its Ctrl-C handling before the heavy modules load.
_LAZY = {"System": "ukgen.system", "load": "ukgen.system",
         "Spec": "ukgen.spec.loader", "load_spec": "ukgen.spec.loader", "parse_spec": "ukgen.spec.loader",
         "Model": "ukgen.symbolic.model", "build_model": "ukgen.symbolic.model",
         "Derivation": "ukgen.symbolic.derivation", "derive": "ukgen.symbolic.derivation",
         "derive_file": "ukgen.symbolic.derivation"}

if TYPE_CHECKING:  # pragma: no cover
    from ukgen.spec.loader import Spec, load_spec, parse_spec
    from ukgen.symbolic.derivation import Derivation, derive, derive_file
    from ukgen.symbolic.model import Model, build_model
    from ukgen.system import System, load


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["__version__", "SpecError", "UkgenError", "System", "load", "Spec", "load_spec", "parse_spec",
           "Model", "build_model", "Derivation", "derive", "derive_file"]
