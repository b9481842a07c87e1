"""``python -m candb [--check | --write] [--dbc FILE]``: is the DBC's ``SpeedReference.Governor``
(choices, range, comment) the controller registry's ``on_ecu`` laws? ``--write`` rewrites those
lines in place when they differ (``make generate`` runs it); ``--check`` (the default) exits 1 when
they differ. Errors are one line on stderr, exit 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from candb.database import DBC_PATH
from candb.governor import SYNC_COMMAND, GovernorChoiceError, governor_dbc_text


def main(argv: list[str] | None = None) -> int:
    """Check or rewrite the DBC's Governor signal from the registry.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 when the file is (now) up to date, 1 when ``--check`` finds it stale, 2 on an error.
    """
    ap = argparse.ArgumentParser(prog="python -m candb", description=__doc__.split("\n\n")[0])
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true", help="exit 1 if the DBC differs from the registry (default)")
    mode.add_argument("--write", action="store_true", help="rewrite the Governor signal's lines when they differ")
    ap.add_argument("--dbc", type=Path, default=DBC_PATH, help=f"the DBC (default {DBC_PATH})")
    args = ap.parse_args(argv)
    try:
        text = args.dbc.read_text(encoding="utf-8")
        new = governor_dbc_text(text)
    except (OSError, UnicodeDecodeError) as exc:
        print(f"python -m candb: cannot read {args.dbc}: {exc}", file=sys.stderr)
        return 2
    except GovernorChoiceError as exc:
        print(f"python -m candb: {args.dbc}: {exc}", file=sys.stderr)
        return 2
    if new == text:
        return 0
    if not args.write:
        print(f"{args.dbc}: SpeedReference.Governor is not the registry's on_ecu laws: run `make generate` "
              f"({SYNC_COMMAND})", file=sys.stderr)
        return 1
    tmp = args.dbc.with_name(args.dbc.name + ".tmp")
    try:
        tmp.write_text(new, encoding="utf-8")
        tmp.replace(args.dbc)  # whole or not at all
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        print(f"python -m candb: cannot write {args.dbc}: {exc}", file=sys.stderr)
        return 2
    print(f"{args.dbc}: SpeedReference.Governor written from controllers/registry.py")
    return 0


if __name__ == "__main__":
    sys.exit(main())
