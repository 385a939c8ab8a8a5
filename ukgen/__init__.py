"""ukgen: Udwadia-Kalaba constraint-following adaptive robust controllers from YAML specs."""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

from .errors import SpecError, UkgenError  # noqa: E402

# The rest loads on first use (PEP 562), so `import ukgen.cli` imports no SymPy: the command line
# sets up its Ctrl-C handling before the heavy modules load.
_LAZY = {"Spec": "spec", "load_spec": "spec", "parse_spec": "spec", "Model": "model", "build_model": "model",
         "Derivation": "derivation", "derive": "derivation"}

if TYPE_CHECKING:  # pragma: no cover
    from .derivation import Derivation, derive
    from .model import Model, build_model
    from .spec import Spec, load_spec, parse_spec


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def derive_file(path: str) -> "Derivation":
    """Load, model and derive a spec file in one call."""
    from .derivation import derive
    from .model import build_model
    from .spec import load_spec

    return derive(build_model(load_spec(path)))


__all__ = ["__version__", "SpecError", "UkgenError", "Spec", "load_spec", "parse_spec", "Model",
           "build_model", "Derivation", "derive", "derive_file"]
