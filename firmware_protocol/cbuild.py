"""Build the C reference core (firmware_protocol/c/) with the system C compiler.

``shared_library()`` compiles the core into a shared library for ctypes (the simulated
amplifier's ``--firmware c``) the first time it is asked for, into a cache directory keyed
by a hash of the sources, the compiler and the flags, so an edited source is never served
from a stale build and an unchanged one is compiled once:

* ``$HIL_FIRMWARE_CACHE`` if set, else ``$XDG_CACHE_HOME/hil-gripper/firmware`` (default
  ``~/.cache/hil-gripper/firmware``); the sources are read from the installed package (they
  are package data, so ``pip install -e .`` and a wheel install both carry them);
* the compiler is ``$CC`` if set, else ``cc``; a missing compiler is a
  :class:`FirmwareBuildError` that says so.

``compile_program()`` builds the C test programs (tests/c/) with extra flags, e.g. the
sanitizers.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path

C_DIR = Path(__file__).parent / "c"
CORE_SOURCES = ("hgp_codec.c", "hgp_frames.c", "hgp_device.c")
WARNINGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")
SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer",
            "-g")


class FirmwareBuildError(RuntimeError):
    """The C core could not be compiled (no compiler, or a compile error)."""


def compiler() -> list[str]:
    cc = os.environ.get("CC", "cc")
    argv = shlex.split(cc)
    if not argv or shutil.which(argv[0]) is None:
        raise FirmwareBuildError(
            f"no C compiler: '{cc}' not found (install gcc, or set CC); --firmware c needs one")
    return argv


def cache_dir() -> Path:
    if os.environ.get("HIL_FIRMWARE_CACHE"):
        return Path(os.environ["HIL_FIRMWARE_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "hil-gripper" / "firmware"


def _key(files: list[Path], argv: list[str]) -> str:
    h = hashlib.sha256()
    for arg in argv:
        h.update(arg.encode() + b"\0")
    for f in sorted(C_DIR.glob("*.h")) + files:
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _run(argv: list[str]) -> None:
    try:
        res = subprocess.run(argv, capture_output=True, text=True, check=False)
    except OSError as exc:
        raise FirmwareBuildError(f"cannot run {argv[0]}: {exc}") from None
    if res.returncode != 0:
        raise FirmwareBuildError(f"{' '.join(argv)} failed:\n{res.stderr.strip()}")


def compile_program(sources: list[Path], output: Path, flags: tuple[str, ...] = ("-O2",)) -> Path:
    """Compile the core plus ``sources`` into the executable ``output``."""
    argv = [*compiler(), *WARNINGS, *flags, f"-I{C_DIR}",
            *[str(C_DIR / s) for s in CORE_SOURCES], *map(str, sources), "-o", str(output)]
    _run(argv)
    return output


def shared_library(flags: tuple[str, ...] = ("-O2",)) -> Path:
    """Path of the core as a shared library, compiled into the cache if not there yet."""
    files = [C_DIR / s for s in CORE_SOURCES]
    argv = [*compiler(), *WARNINGS, *flags, "-fPIC", "-shared"]
    key = _key(files, argv)
    out = cache_dir() / key / "libhgp.so"
    if out.exists():
        return out
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FirmwareBuildError(
            f"cannot create the build cache {out.parent}: {exc.strerror} (set HIL_FIRMWARE_CACHE "
            "to a writable directory)") from None
    # build beside, then rename: a concurrent builder never loads a half-written file
    fd, tmp = tempfile.mkstemp(dir=out.parent, suffix=".so")
    os.close(fd)
    try:
        _run([*argv, f"-I{C_DIR}", *map(str, files), "-o", tmp])
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out
