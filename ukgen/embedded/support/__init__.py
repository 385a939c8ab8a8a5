"""Support files for running generated controllers on a Cortex-M4F (QEMU ``mps2-an386``).

Package data:

* ``startup.S``   vector table and ``Reset_Handler`` (enables the FPU via CPACR first,
  copies ``.data``, clears ``.bss``, calls ``main``, exits through semihosting).
* ``mps2_an386.ld`` linker script (code at 0x0, RAM at 0x20000000, 16 KB stack).
* ``semihost.c`` / ``semihost.h``  ``semihost_write0`` and ``semihost_exit``.

:mod:`ukgen.embedded.support.testprog` writes the C test program that evaluates the
generated entry points on a fixed table of states.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

SUPPORT_FILES = ("startup.S", "mps2_an386.ld", "semihost.c", "semihost.h")


def support_text(filename: str) -> str:
    """The text of one support file shipped with the package."""
    if filename not in SUPPORT_FILES:
        raise KeyError(filename)
    return resources.files(__name__).joinpath(filename).read_text(encoding="utf-8")


def copy_support(dest: str | Path) -> dict[str, Path]:
    """Write the support files into ``dest``; returns filename -> path."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    out = {}
    for fn in SUPPORT_FILES:
        p = dest / fn
        p.write_text(support_text(fn), encoding="utf-8")
        out[fn] = p
    return out
