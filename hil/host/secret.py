"""The XCP device secret: a build input, never a file in git.

The firmware's seed generator and key check (``firmware/src/dg_xcp_key.c``) and the master's seed&key
library (:mod:`hil.xcp.seedkey`) are compiled with the same 128-bit secret, written as a C header,
``build/xcp/dg_xcp_secret.h``, that only ``dg_xcp_key.c`` includes. Where the secret comes from:

- ``DIESELGOV_XCP_SECRET`` set: the file it names, holding the secret as 32 hexadecimal digits
  (whitespace and a ``0x`` prefix allowed; an all-zero secret is refused). A release build gets its
  device secret this way, from wherever the supplier keeps it;
- unset: the development default, a random secret drawn once per checkout into
  ``build/xcp/dev-secret.hex`` (git-ignored, as all of ``build/``; mode 0600) and reused by every
  later build of that checkout. ``make clean`` draws a new one; keys of one checkout do not open
  the firmware of another.

Run as ``python -m hil.host.secret``: writes the header (only when its content changes, so that
``make`` sees a change of secret as a change of input) and prints its path and the secret's source,
never the secret.
"""

from __future__ import annotations

import os
import re
import secrets
import sys
from pathlib import Path

__all__ = ["ENV", "SECRET_DIR", "SecretError", "header", "include_dir", "secret_source", "secret_words"]

ROOT = Path(__file__).resolve().parents[2]
SECRET_DIR = ROOT / "build" / "xcp"
DEV_SECRET = SECRET_DIR / "dev-secret.hex"
HEADER = SECRET_DIR / "dg_xcp_secret.h"
ENV = "DIESELGOV_XCP_SECRET"
SECRET_BYTES = 16
_HINT = ("the XCP secret is 32 hexadecimal digits (128 bits), e.g. "
         "python3 -c 'import secrets; print(secrets.token_hex(16))' > FILE; then export DIESELGOV_XCP_SECRET=FILE")


class SecretError(ValueError):
    """The secret named by DIESELGOV_XCP_SECRET is missing or malformed."""


def _parse(text: str, where: str) -> bytes:
    digits = re.sub(r"\s+", "", text)
    if digits[:2].lower() == "0x":
        digits = digits[2:]
    if not re.fullmatch(r"[0-9a-fA-F]*", digits):
        raise SecretError(f"{where} holds characters that are not hexadecimal digits: {_HINT}")
    if len(digits) != 2 * SECRET_BYTES:
        raise SecretError(f"{where} holds {len(digits)} hexadecimal digits, not {2 * SECRET_BYTES}: {_HINT}")
    value = bytes.fromhex(digits)
    if not any(value):
        raise SecretError(f"{where} holds an all-zero secret: {_HINT}")
    return value


def secret_source() -> str:
    """Where the secret comes from, for messages (never the secret itself).

    Returns
    -------
    str
        ``DIESELGOV_XCP_SECRET=<file>`` or the development default's path.
    """
    named = os.environ.get(ENV)
    return f"{ENV}={named}" if named else f"the development default {DEV_SECRET.relative_to(ROOT)}"


def _load() -> bytes:
    named = os.environ.get(ENV)
    if named:
        path = Path(named).expanduser()
        if not path.is_file():
            raise SecretError(f"{ENV} names {path}, which is not a file: {_HINT}")
        return _parse(path.read_text(errors="replace"), f"{path} (named by {ENV})")
    if not DEV_SECRET.is_file():
        SECRET_DIR.mkdir(parents=True, exist_ok=True)
        tmp = DEV_SECRET.with_suffix(f".tmp{os.getpid()}")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(secrets.token_hex(SECRET_BYTES) + "\n")
        try:
            os.link(tmp, DEV_SECRET)  # the first writer wins: concurrent builds share one secret
        except FileExistsError:
            pass
        except OSError:  # a file system without hard links: the rename, unless another build was first
            if not DEV_SECRET.exists():
                os.replace(tmp, DEV_SECRET)
        finally:
            tmp.unlink(missing_ok=True)
    return _parse(DEV_SECRET.read_text(), str(DEV_SECRET))


def secret_words() -> tuple[int, int, int, int]:
    """The secret as four 32-bit words, big-endian (as dg_xcp_key.c takes them).

    Returns
    -------
    tuple of (int, int, int, int)
        The words.

    Raises
    ------
    SecretError
        The file DIESELGOV_XCP_SECRET names is missing, or the secret is malformed.
    """
    raw = _load()
    return tuple(int.from_bytes(raw[i:i + 4], "big") for i in range(0, SECRET_BYTES, 4))  # type: ignore[return-value]


def header() -> Path:
    """Write ``build/xcp/dg_xcp_secret.h`` when its content changes.

    Returns
    -------
    Path
        The header.

    Raises
    ------
    SecretError
        The secret is malformed.
    """
    words = secret_words()
    text = ("/* The XCP device secret (hil/host/secret.py wrote it; build/ is never committed). Included by\n"
            " * firmware/src/dg_xcp_key.c only: the firmware and the seed&key library are built with it. */\n"
            "#ifndef DG_XCP_SECRET_H\n#define DG_XCP_SECRET_H\n"
            + "".join(f"#define XCP_SECRET_W{i} 0x{w:08X}UL\n" for i, w in enumerate(words))
            + "#endif\n")
    SECRET_DIR.mkdir(parents=True, exist_ok=True)
    if not HEADER.is_file() or HEADER.read_text() != text:
        tmp = HEADER.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(text)
        os.chmod(tmp, 0o600)
        os.replace(tmp, HEADER)
    return HEADER


def include_dir() -> Path:
    """The folder holding the header (written first): for ``-I``.

    Returns
    -------
    Path
        The folder.
    """
    return header().parent


def main(argv: list[str] | None = None) -> int:
    try:
        path = header()
    except SecretError as exc:
        print(f"python -m hil.host.secret: error: {exc}", file=sys.stderr)
        return 2
    print(f"{path.relative_to(ROOT)} (from {secret_source()})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
