"""Host build of the firmware: strict-flag object files, wrapped by cffi (API mode, out of line).

The firmware sources (``firmware/src/*.c``) and the sources of a generated folder
(``build/generated/*.c`` by default; written only by ``dieselgov generate``, checked here and
never regenerated: see :func:`generated_folder`) are compiled with the flags the ECU build uses (``-std=c99 -Wall -Wextra -Wconversion
-Wsign-conversion -Werror -pedantic``) into object files, then linked into a cffi extension module. The module is rebuilt
whenever a source, a header, the flags or the declarations below change (a hash in a stamp file).

Variants: ``"release"`` (``-O2``) and ``"sanitize"`` (``-O1 -fsanitize=address,undefined``,
aborting on the first finding; load it in a process started with libasan preloaded, see
:func:`sanitizer_env`).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
GENERATED = ROOT / "build" / "generated"
BUILD = ROOT / "build" / "ecu"

STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wconversion", "-Wsign-conversion", "-Werror", "-pedantic",
          "-ffreestanding", "-fno-common"]
VARIANTS = {
    "release": ["-O2"],
    # the decoder without its short paths (every edge fully classified): the reference the tests
    # hold the short paths to
    "reference": ["-O2", "-DDG_CRANK_FULL_ONLY=1"],
    "sanitize": ["-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
                 "-fno-sanitize-recover=all"],
}

# What Python sees of the firmware: its public headers (and the generated ones), in include order. The
# cffi declarations are rendered from them (hil/host/cdef.py), not kept by hand: structs whole, so
# cffi checks every field against the real headers when it compiles the module.
HEADERS = ["dg_status.h", "dg_fixed.h", "dg_crank.h", "dg_formats.h", "dg_tables.h", "dg_cal.h", "dg_laws.h",
           "dg_gov.h", "dg_ecu.h", "dg_meas.h", "dg_xcp.h", "dg_comm.h"]


def firmware_cdef(generated: Path = GENERATED) -> str:
    """The cffi declarations of HEADERS, from the headers themselves (the generated folder's among them)."""
    from hil.host.cdef import render_cdef

    return render_cdef(HEADERS, [FIRMWARE / "include", generated])


class BuildError(RuntimeError):
    """The firmware did not compile; the message carries the compiler's output."""


DESIGN = ROOT / "build" / "design" / "design.json"


def generated_folder(generated: Path | None = None, design: Path | None | str = "default") -> Path:
    """The generated folder a build compiles, checked (codegen.artifacts.check_generated): the
    default ``build/generated`` against the design in force ``build/design/design.json``; another
    folder against ``design`` when one is given. Never regenerates: a missing or stale folder is a
    GeneratedError naming the file and the command that makes it (``make generate``)."""
    from codegen.artifacts import check_generated

    folder = Path(generated) if generated is not None else GENERATED
    if design == "default":
        design = DESIGN if folder.resolve() == GENERATED.resolve() else None
    check_generated(folder, design=design)
    return folder.resolve()  # absolute: cffi compiles in its own folder


def _sources(generated: Path) -> list[Path]:
    from codegen.artifacts import C_SOURCES

    return sorted((FIRMWARE / "src").glob("*.c")) + [generated / name for name in C_SOURCES]


def secret_header() -> Path:
    """The XCP device secret's header (build/xcp/dg_xcp_secret.h, written by hil.host.secret from its
    build input): the firmware's key source includes it; every build of the firmware adds its folder."""
    from hil.host.secret import SecretError, header

    try:
        return header()
    except SecretError as exc:
        raise BuildError(str(exc)) from None


def _inputs_digest(variant: str, cdef: str, headers: list[str], generated: Path, secret: Path) -> str:
    h = hashlib.sha256()
    for path in _sources(generated) + sorted((FIRMWARE / "include").glob("*.h")) + \
            sorted((FIRMWARE / "src").glob("*.h")) + sorted(generated.glob("*.h")) + [secret]:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(" ".join(STRICT + VARIANTS[variant]).encode())
    cc = os.environ.get("CC", "gcc")
    version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout if shutil.which(cc) else ""
    import cffi

    h.update(f"{cc} {version} cffi {cffi.__version__}".encode())
    h.update(cdef.encode())
    h.update(" ".join(headers).encode())
    h.update(sys.version.encode())
    return h.hexdigest()


def module_name(variant: str) -> str:
    return f"_dg_ecu_{variant}"


def build(variant: str = "release", *, generated: Path | None = None, design: Path | None | str = "default",
          force: bool = False) -> Path:
    """Compile the firmware and the generated folder ``generated`` (default build/generated,
    checked by :func:`generated_folder`, never regenerated) with its cffi wrapper; returns the
    folder holding the module."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; choose from {', '.join(VARIANTS)}")
    folder = generated_folder(generated, design)
    with _lock(variant):
        return _build_locked(variant, force, folder)


@contextlib.contextmanager
def _lock(variant: str):
    """One build (and one import of it) at a time: two test runs must not share a half build."""
    import fcntl

    BUILD.mkdir(parents=True, exist_ok=True)
    with open(BUILD / f".{variant}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _build_locked(variant: str, force: bool, generated: Path) -> Path:
    import cffi

    cdef = firmware_cdef(generated)
    headers = HEADERS
    out = BUILD / variant
    stamp = out / "stamp"
    secret = secret_header()
    digest = _inputs_digest(variant, cdef, headers, generated, secret)
    if not force and stamp.exists() and stamp.read_text() == digest and list(out.glob(module_name(variant) + "*.so")):
        return out
    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        raise BuildError(f"C compiler {cc!r} not found: install gcc (apt-get install gcc) or set CC")
    if out.exists():
        shutil.rmtree(out)
    objdir = out / "obj"
    objdir.mkdir(parents=True)
    # firmware/src: the generated dispatch table (dg_laws.c) includes the laws' headers
    flags = STRICT + VARIANTS[variant] + ["-fPIC", "-DDG_XCP_LINK_OFFSET", f"-I{FIRMWARE / 'include'}",
                                          f"-I{FIRMWARE / 'src'}", f"-I{generated}", f"-I{secret.parent}"]
    objects = []
    for src in _sources(generated):
        obj = objdir / (src.stem + ".o")
        proc = subprocess.run([cc, *flags, "-c", str(src), "-o", str(obj)], capture_output=True, text=True)
        if proc.returncode != 0:
            raise BuildError(f"compiling {src.relative_to(ROOT)} failed:\n{proc.stderr}")
        objects.append(str(obj))
    ffi = cffi.FFI()
    ffi.cdef(cdef)
    link = ["-fsanitize=address,undefined"] if variant == "sanitize" else []
    ffi.set_source(
        module_name(variant),
        "".join(f'#include "{h}"\n' for h in headers),
        include_dirs=[str(FIRMWARE / "include"), str(generated)],
        extra_objects=objects,
        extra_compile_args=["-O1"] + (["-fsanitize=address,undefined"] if variant == "sanitize" else []),
        extra_link_args=link,
    )
    try:
        ffi.compile(tmpdir=str(out), verbose=False)
    except Exception as exc:  # cffi raises VerificationError / distutils errors
        raise BuildError(f"building the cffi module failed: {exc}") from exc
    stamp.write_text(digest)
    return out


def load(variant: str = "release", *, generated: Path | None = None, design: Path | None | str = "default"):
    """Build if needed (from the generated folder ``generated``, see :func:`build`) and import
    the module; returns it (``.ffi``, ``.lib``).

    Once imported, the module is returned as it is for the rest of the process (a shared
    object cannot be reloaded); a changed source is picked up by the next process."""
    name = module_name(variant)
    if name in sys.modules:
        return sys.modules[name]
    folder = generated_folder(generated, design)
    with _lock(variant):
        out = _build_locked(variant, False, folder)
        so = sorted(out.glob(name + "*.so"))[0]
        spec = importlib.util.spec_from_file_location(name, so)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    mod.__dg_stamp__ = (out / "stamp").read_text()
    sys.modules[name] = mod
    return mod


def sanitizer_env() -> dict[str, str]:
    """Environment for a Python process that loads the sanitize variant (libasan preloaded)."""
    cc = os.environ.get("CC", "gcc")
    libasan = subprocess.run([cc, "-print-file-name=libasan.so"], capture_output=True, text=True).stdout.strip()
    env = dict(os.environ)
    env["LD_PRELOAD"] = libasan
    env["ASAN_OPTIONS"] = "detect_leaks=0:abort_on_error=1"
    env["UBSAN_OPTIONS"] = "halt_on_error=1:print_stacktrace=1"
    return env


def main(argv: list[str] | None = None) -> int:
    """``python -m hil.host.build [--variant V] [--generated DIR] [--design FILE]``: build the
    host module (the Makefile's ``build/ecu`` rule); prints its folder."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m hil.host.build", description=main.__doc__)
    ap.add_argument("--variant", choices=list(VARIANTS), default="release")
    ap.add_argument("--generated", type=Path, default=GENERATED, help="generated folder (default build/generated)")
    ap.add_argument("--design", type=Path, default=None,
                    help="design file it must be generated from (default: build/design/design.json for the default folder)")
    args = ap.parse_args(argv)
    from codegen.generate import GenerationError

    try:
        print(build(args.variant, generated=args.generated, design=args.design or "default"))
    except (BuildError, GenerationError) as exc:
        print(f"python -m hil.host.build: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
