"""A per-user cache of generated controller files for ``ukgen simulate``, keyed by content.

``ukgen simulate`` generates the controller afresh for every run (so it can never be stale); for a 64-robot
formation the synthesis and the emitters take ~9 s of a ~60 s command, the same for every run of the same
spec. This cache keeps the generated files ``{name: text}`` under the key

    sha256(ukgen version, the sha256 of every ukgen source file and template, SymPy's version,
           the spec's bytes, the spec file's base name, targets, precision, backend)

so any change to the spec, to ukgen's code or templates, or to SymPy is a different key (a miss: generated
afresh). It reuses the compile cache's safety rules (:mod:`ukgen.codegen.runtime`): the folder
``<compile cache>/generated`` is created 0700 and checked like the compile cache (a real folder of this user,
not writable by others), an entry is used only if it is a regular file of this user not writable by group or
others (else a :class:`~ukgen.codegen.runtime.CacheError`, as for a compiled library), entries are written to
a temporary file in the folder and renamed into place (concurrent runs are safe), and an entry whose stored
key is not its name is ignored. The least recently used entries beyond :data:`MAX_ENTRIES` are removed once
unused for a day. ``UKGEN_NO_GENERATED_CACHE=1`` turns the cache off.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from importlib import resources
from pathlib import Path, PurePath

#: entries kept (a 64-robot chain's C is ~0.5 MB, its NumPy module about as much)
MAX_ENTRIES = 200
_SOURCE_HASH: str | None = None


def enabled() -> bool:
    return os.environ.get("UKGEN_NO_GENERATED_CACHE", "") in ("", "0")


def _tree_files(root) -> list[tuple[str, bytes]]:
    out: list[tuple[str, bytes]] = []

    def walk(node, prefix: str) -> None:
        for child in sorted(node.iterdir(), key=lambda c: c.name):
            if child.name == "__pycache__" or child.name.endswith((".pyc", ".pyo")):
                continue
            if child.is_dir():
                walk(child, f"{prefix}{child.name}/")
            elif child.is_file():
                out.append((prefix + child.name, child.read_bytes()))
    walk(root, "")
    return out


def source_hash() -> str:
    """sha256 over every file of the ukgen package and its templates (names and bytes), once per process."""
    global _SOURCE_HASH
    if _SOURCE_HASH is None:
        h = hashlib.sha256()
        package = Path(__file__).resolve().parents[1]  # the ukgen package folder (ukgen/sim/gencache.py)
        for tag, root in (("ukgen", package), ("templates", resources.files("ukgen.templates"))):
            for name, data in _tree_files(root):
                for part in (tag.encode(), name.encode(), data):
                    h.update(len(part).to_bytes(8, "little"))
                    h.update(part)
        _SOURCE_HASH = h.hexdigest()
    return _SOURCE_HASH


def key(spec, targets: tuple[str, ...], precision: str = "double", backend: str = "ukgen") -> str:
    """The cache key of the files generated for a loaded spec."""
    import sympy

    from ukgen.core.version import __version__

    h = hashlib.sha256()
    for part in (__version__, source_hash(), sympy.__version__, spec.text, PurePath(spec.file).name,
                 "\0".join(targets), precision, backend):
        b = part.encode("utf-8")
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.hexdigest()


def _folder() -> Path:
    from ukgen.codegen.runtime import cache_dir, secure_cache_dir

    secure_cache_dir()  # the compile cache itself: created 0700 or checked
    return secure_cache_dir(cache_dir() / "generated")


def load(k: str) -> dict[str, str] | None:
    """The files stored under key ``k``, or None (a miss). CacheError for an entry that is not safe to use."""
    from ukgen.codegen.runtime import _check_cached

    path = _folder() / f"{k}.json"
    if not _check_cached(path):
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not (isinstance(data, dict) and data.get("key") == k and isinstance(data.get("files"), dict)
            and all(isinstance(n, str) and isinstance(t, str) for n, t in data["files"].items())):
        return None
    with contextlib.suppress(OSError):
        os.utime(path)  # last use, for the eviction
    return dict(data["files"])


def store(k: str, files: dict[str, str]) -> None:
    """Store ``files`` under ``k`` (temporary file in the folder, then renamed into place)."""
    folder = _folder()
    fd, tmp_name = tempfile.mkstemp(prefix=f".{k[:16]}-", suffix=".json.tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump({"key": k, "files": files}, fh)
        os.chmod(tmp_name, 0o600)
        os.replace(tmp_name, folder / f"{k}.json")
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
    _evict(folder)


def _evict(folder: Path) -> None:
    from ukgen.codegen.runtime import _evict as evict  # the compile cache's policy: LRU, never younger than a day

    evict(folder, ".json", MAX_ENTRIES)


def generated_files(spec, targets: tuple[str, ...], make=None) -> tuple[dict[str, str], bool]:
    """The files ``ukgen.codegen.build.generate_files(spec, targets)`` returns (or ``make()``, which must
    return the same, e.g. :meth:`ukgen.System.generate` reusing its derivation), from the cache when they
    are there, else generated and stored; (files, whether they came from the cache)."""
    from ukgen.codegen.build import generate_files

    make = make or (lambda: generate_files(spec, targets=targets))
    if not enabled():
        return make(), False
    k = key(spec, targets)
    files = load(k)
    if files is not None:
        return files, True
    files = make()
    store(k, files)
    return files, False
