"""The ``ukgen`` command line: a thin layer over the library API.

Exit codes: 0 success, 1 a check failed (``--check``, ``--strict``, embed-check), 2 bad input
or an unusable path (one ``ukgen: error:`` line, no traceback), 3 an internal error (a bug),
130 interrupted (Ctrl-C, at any moment: also while the modules load).  Only the standard
library is imported before :func:`main` has set up its handlers; the plugins (and SymPy)
load inside it.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from typing import Callable, Sequence

#: Subcommands register themselves here: name -> (add_arguments, run)
COMMANDS: dict[str, tuple[Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int], str]] = {}


def command(name: str, help: str):
    """Decorator pairing an argument-adder with a runner for subcommand ``name``."""

    def wrap(add: Callable[[argparse.ArgumentParser], None]):
        def with_run(run: Callable[[argparse.Namespace], int]):
            COMMANDS[name] = (add, run, help)
            return run

        return with_run

    return wrap


def _int_at_least(text: str, low: int, what: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a {what} integer, got {text!r}") from None
    if v < low:
        raise argparse.ArgumentTypeError(f"expected a {what} integer, got {v}")
    return v


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0 (a seed)."""
    return _int_at_least(text, 0, "non-negative")


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _int_at_least(text, 1, "positive")


def path_arg(text: str) -> str:
    """argparse type of a path option (``--out``, ``--keep``, ``--mjcf``): not empty. ``''`` would silently
    become the current folder (``Path('')`` is ``.``), or for ``scaffold -o ''`` standard output."""
    if text == "":
        raise argparse.ArgumentTypeError("an empty path (give a name)")
    return text


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a finite positive number, got {text!r}")
    if not 1e-300 <= v <= 1e300:  # as numbers in a spec (a subnormal 1e-320 printed as 9.99989e-321, inf steps)
        raise argparse.ArgumentTypeError(f"expected a positive number within 1e-300 .. 1e300, got {text!r}")
    return v
def _load_plugins() -> None:
    """Import the modules that register further subcommands."""
    import importlib

    for mod in ("ukgen.cli.derive", "ukgen.cli.build", "ukgen.cli.simulate", "ukgen.cli.embed", "ukgen.cli.scaffold",
                "ukgen.cli.check", "ukgen.cli.sweep"):
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise


def build_parser() -> argparse.ArgumentParser:
    from ukgen.core.version import __version__

    _load_plugins()
    parser = argparse.ArgumentParser(prog="ukgen", description=__doc__.split("\n\n")[0],
                                     epilog="exit codes: 0 ok, 1 a check failed, 2 bad input or path, "
                                            "3 internal error, 130 interrupted")
    parser.add_argument("--version", action="version", version=f"ukgen {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (add, _run, help_text) in COMMANDS.items():
        add(sub.add_parser(name, help=help_text, description=help_text))
    return parser


def _interrupted() -> int:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C while we report the first one
    print("ukgen: interrupted", file=sys.stderr)
    return 130


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:
        return _interrupted()


def _main(argv: Sequence[str] | None) -> int:
    from ukgen.core.errors import UkgenError

    try:  # the plugins' imports too: a broken install is an internal error, not a traceback
        parser = build_parser()
        args = parser.parse_args(argv)
        return COMMANDS[args.command][1](args)
    except UkgenError as exc:
        print(f"ukgen: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return _interrupted()
    except BrokenPipeError:  # `ukgen derive ... | head`: the reader went away
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 1
    except RecursionError:  # SymPy or a printer on an expression deeper than its stack allows
        spec = next((a for a in (argv if argv is not None else sys.argv[1:]) if str(a).endswith((".yaml", ".yml"))), "")
        print(f"ukgen: error: {spec + ': ' if spec else ''}an expression is nested too deeply to process "
              f"(Python's recursion limit was reached in SymPy or a printer): simplify or split it",
              file=sys.stderr)
        return 2
    except OSError as exc:  # a path the checks did not foresee: still the path and the reason, exit 2
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"ukgen: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug in ukgen, not in the input
        if os.environ.get("UKGEN_DEBUG"):
            import traceback

            traceback.print_exc()
        print(f"ukgen: internal error: {type(exc).__name__}: {exc} (set UKGEN_DEBUG=1 for a traceback)",
              file=sys.stderr)
        return 3


if __name__ == "__main__":  # pragma: no cover - `python -m ukgen.cli.main`: use the registry of the real module
    from ukgen.cli import main as _real

    sys.exit(_real.main())
