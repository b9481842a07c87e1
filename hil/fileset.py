"""A set of output files written all or none (the generated C: a header that does not match its
table source is worse than no change at all).

Every file whose content changes is first written whole to a temporary file beside it; only
when all of them are written are they renamed into place. A failure before the renames removes
the temporary files and any folder made for them, so nothing on disk has changed; a failure
during the renames (same folder, so only a vanishing disk does that) puts back the files
already renamed from the contents read beforehand.
"""

from __future__ import annotations

import os
from pathlib import Path

from hil.files import _temp_name


def _make_folders(folder: Path) -> list[Path]:
    """Make ``folder`` and its missing parents; returns those made, outermost first."""
    missing = []
    for p in [folder, *folder.parents]:
        if p.exists():
            break
        missing.append(p)
    for p in reversed(missing):
        p.mkdir()
    return list(reversed(missing))


def write_all_or_none(folder: Path, files: dict[str, str]) -> list[Path]:
    """Write a set of files into ``folder`` all or none, touching only those whose content changes.

    Parameters
    ----------
    folder : Path
        Where they go (made, with its parents, when missing).
    files : dict of str to str
        File name -> text (written UTF-8).

    Returns
    -------
    list of Path
        The files whose content changed (the others are left alone, so that builds stay
        incremental).

    Raises
    ------
    OSError
        A file could not be written; nothing on disk has changed.
    """
    folder = Path(folder)
    data = {name: text.encode("utf-8") for name, text in files.items()}
    before: dict[str, bytes | None] = {}
    for name, new in data.items():
        path = folder / name
        try:
            old = path.read_bytes()
        except FileNotFoundError:
            old = None
        if old != new:
            before[name] = old
    if not before:
        return []
    made = _make_folders(folder)
    temps: dict[str, str] = {}
    renamed: list[str] = []
    try:
        for name in before:
            tmp = str(_temp_name(folder / name, "tmp"))  # created with the umask's permissions, as files.py's
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            temps[name] = tmp
            with os.fdopen(fd, "wb") as f:
                f.write(data[name])
        for name, tmp in temps.items():
            os.replace(tmp, folder / name)
            renamed.append(name)
    except BaseException:
        for name in renamed:  # put back what was there
            old = before[name]
            if old is None:
                (folder / name).unlink(missing_ok=True)
            else:
                (folder / name).write_bytes(old)
        for tmp in temps.values():
            if os.path.exists(tmp):
                os.unlink(tmp)
        for p in reversed(made):
            try:
                p.rmdir()
            except OSError:
                pass
        raise
    return [folder / name for name in before]
