"""The build pipeline (spec -> model -> derivation -> controller -> emitters) and ``ukgen build``."""
from __future__ import annotations

import argparse
import difflib
import os
import sys
from pathlib import Path

from .cli import command
from .controller import Plan, synthesize
from .derivation import derive
from .emitters.printers import PrintError
from .errors import UkgenError
from .fsutil import OutputError, check_output_dir, describe, ensure_dir, write_files
from .model import build_model
from .spec import load_spec

TARGETS = ("c", "numpy")
BACKENDS = ("ukgen", "casadi")


def plan_for(spec_path: str | Path) -> Plan:
    """Run the pipeline up to the controller plan."""
    return synthesize(derive(build_model(load_spec(spec_path))))


def generate_files(spec_path: str | Path, targets: tuple[str, ...] = TARGETS, precision: str = "double",
                   backend: str = "ukgen") -> dict[str, str]:
    """Generate the code for one spec: ``{file name: text}`` (nothing is written)."""
    if precision not in ("double", "float"):
        raise UkgenError(f"unknown precision {precision!r} (double or float)")
    if backend == "casadi":
        from .emitters.casadi_backend import emit_casadi

        spec = load_spec(spec_path)
        return emit_casadi(build_model(spec), precision)
    if backend != "ukgen":
        raise UkgenError(f"unknown backend {backend!r} ({', '.join(BACKENDS)})")
    plan = plan_for(spec_path)
    out: dict[str, str] = {}
    try:
        _emit(plan, targets, precision, out)
    except PrintError as exc:  # e.g. a complex constant in the dynamics
        raise UkgenError(f"{spec_path}: {exc}") from None
    return out


def _emit(plan: Plan, targets: tuple[str, ...], precision: str, out: dict[str, str]) -> None:
    for target in targets:
        if target == "c":
            from .emitters.c import emit_c

            out.update(emit_c(plan, precision))
        elif target == "numpy":
            from .emitters.numpy_emitter import emit_numpy

            out.update(emit_numpy(plan))
        else:
            raise UkgenError(f"unknown target {target!r} ({', '.join(TARGETS)})")


def spec_name(spec_path: str | Path) -> str:
    return load_spec(spec_path).name


def build(spec_path: str | Path, out_dir: str | Path = "generated", targets: tuple[str, ...] = TARGETS,
          precision: str = "double", backend: str = "ukgen", check: bool = False) -> tuple[Path, list[str]]:
    """Write (or with ``check`` compare) the generated files; returns the folder and a list of problems.

    The files are written as one set (:func:`ukgen.fsutil.write_files`): each through a temporary
    file and a rename, never through a symlink, all renamed under a lock on the folder.
    """
    files = generate_files(spec_path, targets, precision, backend)
    folder = Path(out_dir) / spec_name(spec_path)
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


def parse_targets(text: str) -> tuple[str, ...]:
    """``--target``: comma-separated names from TARGETS (at least one; no empty or unknown item)."""
    items = [t.strip() for t in text.split(",")]
    bad = [t for t in items if t not in TARGETS]
    if bad:
        raise argparse.ArgumentTypeError(
            f"{'empty target' if bad[0] == '' else f'unknown target {bad[0]!r}'} in {text!r} "
            f"(comma-separated: {', '.join(TARGETS)})")
    return tuple(dict.fromkeys(items))


def _add(p: argparse.ArgumentParser) -> None:
    p.add_argument("specs", nargs="+", help="spec files (YAML)")
    p.add_argument("-o", "--out", default="generated", help="output folder (default generated/)")
    p.add_argument("--target", type=parse_targets, default=None,
                   help="comma-separated targets: c, numpy (default both; c with --backend casadi)")
    p.add_argument("--precision", choices=["double", "float"], default="double")
    p.add_argument("--backend", choices=list(BACKENDS), default="ukgen",
                   help="ukgen's own emitters, or CasADi's code generator (C only, a cross-check)")
    p.add_argument("--check", action="store_true", help="regenerate in memory; fail with a diff if files differ")


@command("build", "generate the C99 and NumPy controllers for specs")(_add)
def _run(args: argparse.Namespace) -> int:
    targets = args.target or (("c",) if args.backend == "casadi" else TARGETS)
    if args.backend == "casadi" and targets != ("c",):
        raise UkgenError("--backend casadi generates C only (use --target c)")
    if not args.check:
        check_output_dir(args.out)
    names: dict[str, str] = {}
    seen: set[Path] = set()
    failed = 0
    for spec in args.specs:
        if Path(spec).resolve() in seen:  # the same file twice: build it once
            continue
        seen.add(Path(spec).resolve())
        name = spec_name(spec)
        if name in names:  # the second would silently replace the first one's files
            raise UkgenError(f"{spec}: spec name {name!r} is also the name of {names[name]}; "
                             f"both would write {Path(args.out) / name}/")
        names[name] = spec
        if not args.check:
            check_output_dir(Path(args.out) / name)  # before the (slow) generation, not after it
    for spec in names.values():
        folder, problems = build(spec, args.out, targets, args.precision, args.backend, args.check)
        if problems:
            failed += 1
            for pr in problems:
                print(pr, file=sys.stderr)
        else:
            print(f"{spec}: {'up to date' if args.check else 'wrote'} {folder}/")
    return 1 if failed else 0
