"""Writing files safely: atomically, never through a symlink, and as a consistent set.

Every file ukgen writes goes through :func:`write_files` (or :func:`write_file`, a set of
one).  Each file is written to a new temporary file in its destination folder (created with
``O_EXCL | O_NOFOLLOW``, so a planted name or symlink cannot redirect it) and moved into
place with :func:`os.replace`, which replaces a symlink itself, never its target.  A set is
published under an exclusive :func:`fcntl.flock` on the destination folder: all temporary
files are written first, then all are renamed with SIGINT held back, and if a rename fails
the files already renamed are rolled back from hard-link backups of the old ones.  A reader
therefore sees the old set or the new set, and two writers of the same folder never mix their
files.  (A power cut in the middle of the renames can still leave a mix: the renames are
several system calls.)

Problems with a path (a file where a folder should be, no permission, ``/proc``) raise
:class:`OutputError` naming the path and the reason; the CLI prints it and exits with 2.
"""
from __future__ import annotations

import contextlib
import errno
import os
import secrets
import shutil
import signal
import stat
import tempfile
import threading
from pathlib import Path
from typing import Iterator, Mapping

from ukgen.core.errors import UkgenError

try:  # POSIX; elsewhere the set is still written atomically per file, without the folder lock
    import fcntl
except ImportError:  # pragma: no cover - not on Linux
    fcntl = None  # type: ignore[assignment]

_OPEN_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)


class OutputError(UkgenError):
    """A file or folder ukgen was asked to write cannot be written (message: path and reason)."""


def describe(exc: OSError) -> str:
    """The reason of an OSError in words (``strerror``, or the text of the exception)."""
    return exc.strerror or str(exc)


def read_problem(exc: OSError, path: str | Path | None = None) -> str:
    """Why a file could not be opened for reading, in words (no errno noise): ``is a directory, not a
    file``, ``no such file``, ``permission denied`` ..."""
    if isinstance(exc, IsADirectoryError):
        return "is a directory, not a file"
    if isinstance(exc, NotADirectoryError):
        return "no such file (a part of its path is a file, not a folder)"
    if isinstance(exc, FileNotFoundError):
        if path is not None and os.path.islink(path):
            return "no such file (a symbolic link to a missing file)"
        return "no such file"
    if isinstance(exc, PermissionError):
        return "permission denied"
    return describe(exc)


def input_file_problem(path: str | Path) -> str | None:
    """Why ``path`` cannot be read as a file (an empty path, a directory, missing, unreadable), or None.
    (An empty string is not the current folder here: ``Path('')`` would silently be ``.``.)"""
    if str(path) == "":
        return "the path is empty"
    if os.path.isdir(path):  # os.open opens a directory read-only without complaint
        return "is a directory, not a file"
    try:  # non-blocking: a FIFO without a writer must not hang the check
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        return read_problem(exc, path)
    os.close(fd)
    return None


def check_input_file(path: str | Path, what: str = "input file") -> Path:
    """``Path(path)``, or an :class:`UkgenError` ``'<what> <path>: <why>'`` (see :func:`input_file_problem`)."""
    why = input_file_problem(path)
    if why:
        raise UkgenError(f"{what} {str(path) or repr('')}: {why}")
    return Path(path)


def ensure_dir(path: str | Path, what: str = "output folder") -> Path:
    """Create folder ``path`` (and its parents) if needed; an OutputError if it is not a usable folder."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"{what} {path}: exists and is not a folder") from None
    except NotADirectoryError:
        raise OutputError(f"{what} {path}: a parent of it is a file, not a folder") from None
    except OSError as exc:
        raise OutputError(f"{what} {path}: cannot create it: {describe(exc)}") from None
    if not path.is_dir():
        raise OutputError(f"{what} {path}: exists and is not a folder")
    return path


def _dir_problem(path: Path) -> str | None:
    """Why folder ``path`` could not be created or written, or None (nothing is left behind)."""
    probe = path
    while not os.path.lexists(probe) and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        return f"{probe} is a file, not a folder"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"{probe} is not writable"
    try:  # os.access says yes to root everywhere; /proc or a read-only mount still refuse: try it
        os.rmdir(tempfile.mkdtemp(prefix=".ukgen-probe-", dir=probe))
    except OSError as exc:
        return f"cannot write in {probe}: {describe(exc)}"
    return None


def check_output_dir(path: str | Path, what: str = "output folder") -> None:
    """Fail early (before a long computation) if folder ``path`` could not be created or written."""
    why = _dir_problem(Path(path))
    if why:
        raise OutputError(f"{what} {path}: {why}")


def check_output_file(path: str | Path, what: str = "output file") -> None:
    """Fail early if file ``path`` could not be written (an existing folder, a missing or read-only parent)."""
    path = Path(path)
    why = "is a folder" if path.is_dir() else _dir_problem(path.parent)
    if why:
        raise OutputError(f"{what} {path}: {why}")


@contextlib.contextmanager
def folder_lock(folder: Path) -> Iterator[None]:
    """An exclusive flock on the folder itself (no lock file is left behind)."""
    if fcntl is None:  # pragma: no cover
        yield
        return
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError:  # e.g. a folder without read permission: write without the lock (the files stay atomic)
        yield
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError as exc:
            if exc.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):  # e.g. no locks on this file system
                raise OutputError(f"output folder {folder}: cannot lock it: {describe(exc)}") from None
        yield
    finally:
        os.close(fd)  # closing releases the lock


@contextlib.contextmanager
def _sigint_held() -> Iterator[None]:
    """Hold back SIGINT (delivered when the block ends) so a Ctrl-C cannot split the renames."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _tmp_name(name: str) -> str:
    return f".{name[:80]}.{secrets.token_hex(6)}.tmp"


def _write_temp(folder: Path, name: str, data: bytes) -> Path:
    tmp = folder / _tmp_name(name)
    try:
        fd = os.open(tmp, _OPEN_FLAGS, 0o666)  # the umask applies, as for a plain open()
    except OSError as exc:
        raise OutputError(f"cannot write {folder / name}: {describe(exc)}") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise OutputError(f"cannot write {folder / name}: {describe(exc)}") from None
        raise
    return tmp


def _unlink_quietly(paths) -> None:
    for p in paths:
        with contextlib.suppress(OSError):
            os.unlink(p)


def _publish(folder: Path, temps: dict[str, Path]) -> None:
    """Rename every temporary file onto its name; on failure restore the names already replaced."""
    backups: dict[str, Path | None] = {}
    done: list[str] = []
    committed = False
    try:
        for name in temps:
            dest = folder / name
            try:
                st = os.lstat(dest)
            except FileNotFoundError:
                backups[name] = None
            except OSError as exc:
                raise OutputError(f"cannot write {dest}: {describe(exc)}") from None
            else:
                if stat.S_ISDIR(st.st_mode):
                    raise OutputError(f"cannot write {dest}: is a folder")
                bak = folder / _tmp_name(name + ".old")
                try:
                    os.link(dest, bak, follow_symlinks=False)
                    backups[name] = bak
                except OSError:  # no hard links here: this file cannot be rolled back
                    backups[name] = None
        with _sigint_held():
            for name, tmp in temps.items():
                try:
                    os.replace(tmp, folder / name)
                except OSError as exc:
                    raise OutputError(f"cannot write {folder / name}: {describe(exc)}") from None
                done.append(name)
            committed = True  # a Ctrl-C held back above is raised after this point: keep the new set
    except BaseException:
        for name in ([] if committed else reversed(done)):  # undo: the old file back, or no file
            with contextlib.suppress(OSError):
                bak = backups.get(name)
                if bak is not None:
                    os.replace(bak, folder / name)
                else:
                    os.unlink(folder / name)
        raise
    finally:
        _unlink_quietly(b for b in backups.values() if b is not None)
    with contextlib.suppress(OSError):  # make the renames durable
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_files(folder: str | Path, files: Mapping[str, str | bytes], create: bool = True) -> list[Path]:
    """Write ``{file name: text or bytes}`` into ``folder`` as one consistent set (see the module docstring).

    Text is written as UTF-8 with the newlines as given.  Returns the paths written.
    """
    folder = ensure_dir(folder) if create else Path(folder)
    for name in files:
        if not name or "/" in name or os.sep in name or name in (".", ".."):
            raise OutputError(f"not a plain file name: {name!r}")
    data = {n: (t.encode("utf-8") if isinstance(t, str) else bytes(t)) for n, t in files.items()}
    with folder_lock(folder):
        temps: dict[str, Path] = {}
        try:
            for name, blob in data.items():
                temps[name] = _write_temp(folder, name, blob)
            _publish(folder, temps)
        finally:
            _unlink_quietly(p for p in temps.values() if os.path.lexists(p))
    return [folder / n for n in files]


def write_file(path: str | Path, data: str | bytes) -> Path:
    """Write one file atomically (its folder is created if needed)."""
    path = Path(path)
    if path.name in ("", ".", ".."):
        raise OutputError(f"cannot write {path}: not a file name")
    return write_files(ensure_dir(path.parent, f"folder of {path}"), {path.name: data}, create=False)[0]


@contextlib.contextmanager
def staged_folder(folder: str | Path) -> Iterator[Path]:
    """A private scratch folder whose regular files are published into ``folder`` as one set on success.

    For writers that need a path (a compiler, matplotlib): they write into the scratch folder
    (a fresh 0700 folder inside ``folder``, so nothing there can be a planted symlink), and
    :func:`write_files`' rename-all step moves the results.  Sub-folders are not published.
    On an exception nothing in ``folder`` changes.
    """
    folder = ensure_dir(folder)
    try:
        stage = Path(tempfile.mkdtemp(prefix=".ukgen-stage-", dir=folder))
    except OSError as exc:
        raise OutputError(f"cannot write into {folder}: {describe(exc)}") from None
    try:
        yield stage
        names = sorted(p.name for p in stage.iterdir() if p.is_file() and not p.is_symlink())
        with folder_lock(folder):
            _publish(folder, {n: stage / n for n in names})
    finally:
        shutil.rmtree(stage, ignore_errors=True)
