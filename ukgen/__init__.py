"""ukgen: Udwadia-Kalaba constraint-following adaptive robust controllers from YAML specs."""
from __future__ import annotations

__version__ = "0.1.0"

from .errors import SpecError, UkgenError  # noqa: E402
from .spec import Spec, load_spec, parse_spec  # noqa: E402
from .model import Model, build_model  # noqa: E402
from .derivation import Derivation, derive  # noqa: E402


def derive_file(path: str) -> Derivation:
    """Load, model and derive a spec file in one call."""
    return derive(build_model(load_spec(path)))


__all__ = ["__version__", "SpecError", "UkgenError", "Spec", "load_spec", "parse_spec", "Model",
           "build_model", "Derivation", "derive", "derive_file"]
