"""Running ``dieselgov`` in the test's process and checking its one-line errors (the CLI tests)."""

from __future__ import annotations


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    """Exit code, stdout and stderr of ``dieselgov argv`` run in this process."""
    from hil.cli.app import main

    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's errors
        rc = exc.code if isinstance(exc.code, int) else 1
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def one_line(rc: int, err: str, *names: str, code: int = 2, prefix: str = "") -> None:
    """The command failed with exit ``code`` and one line of error, no traceback, that starts with
    ``prefix`` and names every one of ``names``."""
    assert rc == code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err and "internal error" not in err, err
    assert lines[0].startswith(prefix), err
    for n in names:
        assert n in lines[0], f"{n!r} not in {lines[0]!r}"
