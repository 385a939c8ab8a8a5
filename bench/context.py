"""What the runner hands to every measurement family: options, output, the shared report and specs.

A *family* is a module of ``bench/`` that defines ``FAMILY = Family(name, summary, run)``
(optionally ``add_arguments``); ``bench/run.py`` lists the modules in ``FAMILY_MODULES``.
``run(ctx)`` measures, prints its markdown section through ``ctx.emit``, stores its numbers
in ``ctx.report`` (the JSON output) and appends its targets to ``ctx.targets``.
"""
from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from bench.common import PAPER, ROOT, log, param_values
from bench.specbench import SpecBench

T = TypeVar("T")
Target = tuple[str, bool, str]  # (what is promised, met?, the measured value as text)


@dataclass
class Context:
    """One benchmark run: parsed options, the output, the JSON report and the specs made so far."""

    args: argparse.Namespace
    quick: bool
    rounds: int            # interleaved rounds of the C measurements
    target_ms: float       # duration of one C measurement
    workdir: Path
    emit: Callable[..., None]
    report: dict[str, Any] = field(default_factory=lambda: {"specs": {}, "targets": []})
    skipped: dict[str, str] = field(default_factory=dict)   # spec file name -> why it was left out
    _benches: dict[Path, SpecBench] = field(default_factory=dict)

    @property
    def targets(self) -> list[Target]:
        return self.report["targets"]

    @property
    def spec_paths(self) -> list[Path]:
        """The paper's spec first; in a full run also every other spec in ``specs/``."""
        if self.quick:
            return [PAPER]
        return [PAPER] + sorted(p for p in (ROOT / "specs").glob("*.yaml") if p != PAPER)

    def spec(self, path: Path) -> SpecBench:
        """The :class:`SpecBench` of ``path``, made once per run (the paper's is number 0)."""
        if path not in self._benches:
            sb = SpecBench(path, self.spec_paths.index(path) if path in self.spec_paths else len(self._benches),
                           self.workdir)
            self._benches[path] = sb
            self.report["specs"][sb.name] = sb.info
            if path == PAPER:
                self.report["paper_states"] = sb.states
                self.report["paper_pv"] = param_values(sb.model)
        return self._benches[path]

    def paper(self) -> SpecBench:
        return self.spec(PAPER)

    def each_spec(self, fn: Callable[[SpecBench], T]) -> list[T]:
        """``fn`` on every spec of the run. A failure on the paper's spec propagates; on another spec it
        is logged and the spec is left out of this and every later family (``skipped``)."""
        out: list[T] = []
        for p in self.spec_paths:
            if p.name in self.skipped:
                continue
            try:
                out.append(fn(self.spec(p)))
            except Exception as exc:
                if p == PAPER:
                    raise
                self.skipped[p.name] = f"{type(exc).__name__}: {exc}"
                log(f"skipping {p.name}: {exc}")
        return out


@dataclass(frozen=True)
class Family:
    """A measurement family: ``--families NAME`` selects it; ``run`` prints its section."""

    name: str
    summary: str
    run: Callable[[Context], None]
    add_arguments: Callable[[argparse.ArgumentParser], None] | None = None
