"""Reading the files a command is given, each refused in one line that names it and the way out
(a binary file is not a UnicodeDecodeError reaching the user). The stages' loaders check the
content; these only make sure the text reaches them."""

from __future__ import annotations

from pathlib import Path


def read_design(path: Path):
    """The design file ``path`` (:func:`controllers.design_file.load_design`): a missing one or
    one that is not UTF-8 text is a DesignError naming it."""
    from controllers.config import DesignError
    from controllers.design_file import load_design

    path = Path(path)
    if not path.exists():
        raise DesignError(f"{path} not found: make it with `make identify` (or dieselgov identify --out {path})")
    try:
        path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise DesignError(f"cannot read design file {path}: not a UTF-8 text file (a design file is the JSON "
                          "`dieselgov identify` writes)") from None
    return load_design(path)


def check_gains_file(path: Path) -> None:
    """A tuned-gains file (TOML) that can be read and is not empty, before minutes of identification;
    :func:`controllers.design_file.attach_gains` checks its gains against the design after."""
    import tomllib

    from controllers.config import DesignError

    try:
        raw = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise DesignError(f"cannot read the tuned-gains file {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise DesignError(f"{path}: not a UTF-8 text file (a tuned-gains file is TOML: `dieselgov tune --gains-out`)") \
            from None
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"{path}: not a TOML tuned-gains file: {exc}") from None
    if not raw:
        raise DesignError(f"{path}: no gains; a tuned-gains file has pid_tuned, pid_schedule, pid_tuning (write one "
                          "with `dieselgov tune --gains-out`)")


def read_text_file(path: Path, what: str, error: type[Exception], kind: str = "TOML") -> None:
    """Refuse (``error``) a ``what`` at ``path`` that exists but is not UTF-8 text (``kind``: what
    it should be, for the message); its content is its loader's to check."""
    path = Path(path)
    if path.is_file():
        try:
            path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise error(f"{path}: not a UTF-8 text file (a {what} is {kind})") from None
