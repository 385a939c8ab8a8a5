"""Shared fixtures: generated code for every spec, compiled once per test session."""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
SPECS = sorted((ROOT / "specs").glob("*.yaml"))


def spec_ids() -> list[str]:
    return [p.stem for p in SPECS]


def have(tool: str) -> bool:
    return shutil.which(tool) is not None


@pytest.fixture(scope="session")
def generated(tmp_path_factory):
    """``generated(spec_path, precision='double', backend='ukgen') -> folder`` with the files written."""
    from ukgen.codegen.build import build

    cache: dict[tuple, Path] = {}

    def make(spec: Path, precision: str = "double", backend: str = "ukgen") -> Path:
        key = (str(spec), precision, backend)
        if key not in cache:
            out = tmp_path_factory.mktemp(f"gen-{spec.stem}-{precision}-{backend}")
            targets = ("c", "numpy") if backend == "ukgen" else ("c",)
            folder, _ = build(spec, out, targets=targets, precision=precision, backend=backend)
            cache[key] = folder
        return cache[key]

    return make
