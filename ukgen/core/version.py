"""The ukgen version (printed into every generated file's header)."""

__version__ = "0.1.0"
