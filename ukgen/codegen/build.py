"""The build pipeline (spec -> model -> derivation -> controller -> emitters) behind ``ukgen build``."""
from __future__ import annotations

import difflib
import os
from pathlib import Path
from typing import Union

from ukgen.synthesis.controller import Plan, synthesize
from ukgen.symbolic.derivation import derive
from ukgen.codegen.printers import PrintError
from ukgen.core.errors import UkgenError
from ukgen.core.fsutil import OutputError, check_output_dir, describe, ensure_dir, write_files
from ukgen.symbolic.model import build_model
from ukgen.spec.loader import Spec, load_spec

TARGETS = ("c", "numpy")
BACKENDS = ("ukgen", "casadi")


SpecLike = Union[Spec, str, Path]


def as_spec(spec: SpecLike) -> Spec:
    """A loaded spec as it is; a path is read and checked (:func:`ukgen.spec.loader.load_spec`)."""
    return spec if isinstance(spec, Spec) else load_spec(spec)


def plan_for(spec: SpecLike) -> Plan:
    """Run the pipeline up to the controller plan."""
    return synthesize(derive(build_model(as_spec(spec))))


def generate_files(spec: SpecLike, targets: tuple[str, ...] = TARGETS, precision: str = "double",
                   backend: str = "ukgen", plan: Plan | None = None) -> dict[str, str]:
    """Generate the code for one spec: ``{file name: text}`` (nothing is written).

    ``plan``: the spec's controller plan when the caller has it already (:class:`ukgen.System` does).
    """
    if precision not in ("double", "float"):
        raise UkgenError(f"unknown precision {precision!r} (double or float)")
    if backend == "casadi":
        from ukgen.codegen.casadi_backend import emit_casadi

        return emit_casadi(build_model(as_spec(spec)), precision)
    if backend != "ukgen":
        raise UkgenError(f"unknown backend {backend!r} ({', '.join(BACKENDS)})")
    if plan is None or precision == "float":
        spec = as_spec(spec)
    if precision == "float":  # numbers float cannot hold, located at their line (review F10)
        from ukgen.spec.floatrange import check_float_range

        check_float_range(spec)
    if plan is None:
        plan = plan_for(spec)
    return emit(plan, targets, precision)


def emit(plan: Plan, targets: tuple[str, ...] = TARGETS, precision: str = "double") -> dict[str, str]:
    """The emitters' files for a plan: ``{file name: text}``."""
    out: dict[str, str] = {}
    try:
        _emit(plan, targets, precision, out)
    except PrintError as exc:  # e.g. a complex constant in the dynamics
        raise UkgenError(f"{plan.spec_file}: {exc}") from None
    return out


def _emit(plan: Plan, targets: tuple[str, ...], precision: str, out: dict[str, str]) -> None:
    for target in targets:
        if target == "c":
            from ukgen.codegen.c import emit_c

            out.update(emit_c(plan, precision))
        elif target == "numpy":
            from ukgen.codegen.numpy_emitter import emit_numpy

            out.update(emit_numpy(plan))
        else:
            raise UkgenError(f"unknown target {target!r} ({', '.join(TARGETS)})")


def build(spec: SpecLike, out_dir: str | Path = "generated", targets: tuple[str, ...] = TARGETS,
          precision: str = "double", backend: str = "ukgen", check: bool = False,
          files: dict[str, str] | None = None) -> tuple[Path, list[str]]:
    """Write (or with ``check`` compare) the generated files; returns the folder and a list of problems.

    The files are written as one set (:func:`ukgen.core.fsutil.write_files`): each through a temporary
    file and a rename, never through a symlink, all renamed under a lock on the folder. ``files``: the
    generated files when the caller has them already.
    """
    spec = as_spec(spec)
    if files is None:
        files = generate_files(spec, targets, precision, backend)
    folder = Path(out_dir) / spec.name
    problems: list[str] = []
    if check:
        for fname, text in sorted(files.items()):
            path = folder / fname
            old = _read_existing(path)
            if old != text:
                diff = difflib.unified_diff((old or "").splitlines(True), text.splitlines(True),
                                            str(path) + " (on disk)", str(path) + " (regenerated)", n=1)
                problems.append(f"{path}: {'missing' if old is None else 'stale'}\n" + "".join(list(diff)[:60]))
        return folder, problems
    check_output_dir(out_dir)
    write_files(ensure_dir(folder), dict(sorted(files.items())))
    return folder, problems


def _read_existing(path: Path) -> str | None:
    """The text of a generated file on disk, None if there is none; an OutputError if it cannot be read."""
    try:
        data = path.read_bytes()
    except (FileNotFoundError, NotADirectoryError):
        probe = path.parent
        while not os.path.lexists(probe) and probe.parent != probe:
            probe = probe.parent
        if not probe.is_dir():  # `-o FILE`, or DIR/NAME a file: not merely missing
            raise OutputError(f"{probe}: is a file, not a folder (looking for {path})") from None
        return None
    except IsADirectoryError:
        raise OutputError(f"{path}: is a folder, not a generated file") from None
    except OSError as exc:
        raise OutputError(f"cannot read {path}: {describe(exc)}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise OutputError(f"{path}: not UTF-8 text (byte {data[exc.start]:#04x} at offset {exc.start}), "
                          "not a generated file") from None
