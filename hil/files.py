"""Output files and folders written whole or not at all.

* :func:`write_atomic`, :func:`write_text`: a file is written under a temporary name in its
  folder and renamed into place (a crash never leaves half a file behind).
* :func:`output_folder`: a run's results are written into a temporary folder beside the output
  folder and swapped in as a whole at the end, so an interrupt leaves either the old results or
  the new ones, never a mix (e.g. an old ``metrics.md`` beside new traces).

Files and folders are created with the permissions the umask gives (0666 / 0777 less the
umask), as ``open()`` and ``mkdir`` would, not the 0600 / 0700 of :mod:`tempfile`.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fnmatch
import os
import secrets
import shutil
import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path


def _temp_name(path: Path, tag: str) -> Path:
    return path.with_name(f".{path.name}.{tag}-{os.getpid()}-{secrets.token_hex(4)}")


def write_atomic(path: Path, write: Callable[[str], None]) -> Path:
    """Create ``path`` whole or not at all: written under a temporary name, then renamed into place.

    Parameters
    ----------
    path : Path
        The file to create or replace; its folder is made when missing.
    write : callable of (str) to None
        Writes the content into the temporary file whose name it is given (created empty beside
        ``path``, with the umask's permissions).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OSError
        The folder or file cannot be written; the temporary file is removed and an existing
        ``path`` is unchanged (so is it on any exception ``write`` raises).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_name(path, "tmp")
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        write(str(tmp))
        os.replace(tmp, path)
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)
    return path


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`write_atomic`).

    Parameters
    ----------
    path : Path
        The file to create or replace.
    text : str
        Its content.

    Returns
    -------
    Path
        ``path``.
    """
    return write_atomic(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


# ------------------------------------------------------------------------- folders --
def _renameat2():
    """``renameat2`` of the C library (Linux, glibc >= 2.28), or None."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_RENAMEAT2 = _renameat2()
_AT_FDCWD, _RENAME_EXCHANGE = -100, 2


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (``RENAME_EXCHANGE``); False where the system cannot."""
    if _RENAMEAT2 is None:
        return False
    if _RENAMEAT2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(a), None, str(b))


@contextlib.contextmanager
def _interrupts_deferred() -> Iterator[None]:
    """Hold Ctrl-C (SIGINT) and SIGTERM for the few system calls of a swap (main thread only); one
    that came meanwhile is raised as KeyboardInterrupt after it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list = []
    old = {s: signal.signal(s, lambda *a: caught.append(a)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        if caught:
            raise KeyboardInterrupt


def _carry_over(old: Path, new: Path, owns: Iterable[str]) -> None:
    """Hard-link (or copy) into ``new`` every entry of ``old`` that the run does not own."""
    pats = tuple(owns)
    for entry in old.iterdir():
        if any(fnmatch.fnmatch(entry.name, p) for p in pats) or (new / entry.name).exists():
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.copytree(entry, new / entry.name, symlinks=True, copy_function=_link_or_copy)
        else:
            _link_or_copy(entry, new / entry.name)


def _link_or_copy(src, dst) -> None:
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:
        shutil.copy2(src, dst, follow_symlinks=False)


@contextlib.contextmanager
def output_folder(out: Path, *, owns: Iterable[str] = ("*",)) -> Iterator[Path]:
    """Write a run's results as a whole, swapped in for ``out`` at the end or not at all.

    Yields a new temporary folder beside ``out`` to write into; on success, the entries of an existing ``out`` that the run does not own (``owns``:
    glob patterns of the names it writes; by default everything) are carried into it and it
    replaces ``out`` in one step (``renameat2(RENAME_EXCHANGE)`` where the system has it, else
    two renames with Ctrl-C held). On an exception (an interrupt) the temporary folder is
    removed and ``out`` is as it was.

    Parameters
    ----------
    out : Path
        The output folder (created if missing, with its parents).
    owns : iterable of str
        ``fnmatch`` patterns of the entries the run produces: an old entry matching one is
        dropped with the old results (e.g. a trace of a scenario not run this time), any other
        is kept (e.g. ``dieselgov demo``'s figures beside the study's).

    Yields
    ------
    Path
        The temporary folder to write the results into (it becomes ``out``).
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_name(out, "new")
    os.mkdir(tmp, 0o777)
    try:
        yield tmp
        if out.is_dir():
            _carry_over(out, tmp, owns)
        with _interrupts_deferred():
            if not out.exists():
                os.rename(tmp, out)
            elif _exchange(tmp, out):
                pass  # tmp now holds the old results
            else:
                aside = _temp_name(out, "old")
                os.rename(out, aside)
                os.rename(tmp, out)
                tmp = aside
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
