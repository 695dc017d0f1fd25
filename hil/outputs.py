"""Output files and directories: checked before a run, created exclusively.

Every file this project writes goes through :func:`create_exclusive`: ``O_CREAT |
O_EXCL | O_NOFOLLOW``, so an existing file is never truncated in place and a symlink
planted at the path is never followed. With ``force`` an existing *regular file or
symlink* at the path is unlinked first (the link itself, never its target); anything
else there (a directory, a FIFO, a device) is refused, so opening it cannot block or
write into a device.

:func:`check_output_file` and :func:`check_output_dir` say, before anything starts,
whether a path can be written: the directory exists and is a directory, a probe file
can be created in it (this catches read-only mounts, ``/proc``, ``/sys``, missing
permissions), and the path is not something other than a regular file. They raise
:class:`~hil.errors.UsageError` with one line naming the path.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from hil.errors import UsageError

# Pseudo file systems: files there are kernel interfaces, never recordings.
_PSEUDO_ROOTS = (Path("/proc"), Path("/sys"), Path("/dev"))


def _under_pseudo(path: Path) -> Path | None:
    try:
        resolved = path.resolve()
    except (OSError, RuntimeError):
        resolved = path.absolute()
    for root in _PSEUDO_ROOTS:
        if resolved == root or root in resolved.parents:
            if Path("/dev/shm") in (resolved, *resolved.parents):
                continue  # tmpfs: an ordinary place for files
            return root
    return None


def _probe_dir(d: Path, what: str) -> None:
    """Create and remove a probe file in ``d``: the only reliable writability test."""
    probe = d / f".hil-probe-{os.getpid()}-{os.urandom(4).hex()}"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    except OSError as exc:
        raise UsageError(f"{what}: cannot create files in {d}: "
                         f"{exc.strerror or exc}") from None
    os.close(fd)
    try:
        os.unlink(probe)
    except OSError:
        pass


def check_output_file(path: str | os.PathLike, *, what: str = "output") -> Path:
    """Refuse, with one line, an output file path that cannot be written as a new file.

    Existence of a regular file is *not* refused here (``--force`` decides that later);
    a directory, FIFO, socket or device at the path is.
    """
    p = Path(path)
    if str(p) == "" or p.name in ("", ".", ".."):
        raise UsageError(f"{what}: {str(p)!r} is not a file name")
    root = _under_pseudo(p)
    if root is not None:
        raise UsageError(f"{what}: {p} is under {root}, a kernel pseudo file system, "
                         "not a place for output files")
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        st = None
    except NotADirectoryError:
        raise UsageError(f"{what}: {p}: a part of the path is a file, not a "
                         "directory") from None
    except OSError as exc:
        raise UsageError(f"{what}: {p}: {exc.strerror}") from None
    if st is not None and not (stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode)):
        kind = ("a directory" if stat.S_ISDIR(st.st_mode) else "a FIFO" if
                stat.S_ISFIFO(st.st_mode) else "a device" if stat.S_ISCHR(st.st_mode)
                or stat.S_ISBLK(st.st_mode) else "not a regular file")
        raise UsageError(f"{what}: {p} is {kind}; give the path of a file to write")
    parent = p.parent if str(p.parent) else Path(".")
    _check_dir_exists(parent, what)
    _probe_dir(parent, what)
    return p


def _check_dir_exists(d: Path, what: str) -> None:
    try:
        st = os.stat(d)
    except FileNotFoundError:
        raise UsageError(f"{what}: directory {d} does not exist") from None
    except NotADirectoryError:
        raise UsageError(f"{what}: {d}: a part of the path is a file, not a "
                         "directory") from None
    except OSError as exc:
        raise UsageError(f"{what}: {d}: {exc.strerror}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise UsageError(f"{what}: {d} is a file, not a directory")


def check_output_dir(path: str | os.PathLike, *, what: str = "output directory") -> Path:
    """Refuse a directory that cannot hold new files: an existing one must be a writable
    directory; a missing one needs an existing, writable directory above it."""
    p = Path(path)
    root = _under_pseudo(p)
    if root is not None:
        raise UsageError(f"{what}: {p} is under {root}, a kernel pseudo file system, "
                         "not a place for output files")
    probe = p
    while True:
        try:
            st = os.stat(probe)
        except FileNotFoundError:
            if probe.parent == probe:
                raise UsageError(f"{what}: no part of {p} exists") from None
            probe = probe.parent
            continue
        except NotADirectoryError:
            raise UsageError(f"{what}: {p}: a part of the path is a file, not a "
                             "directory") from None
        except OSError as exc:
            raise UsageError(f"{what}: {probe}: {exc.strerror}") from None
        break
    if not stat.S_ISDIR(st.st_mode):
        raise UsageError(f"{what}: {probe} is a file, not a directory")
    _probe_dir(probe, what)
    return p


def create_exclusive(path: str | os.PathLike, *, force: bool = False,
                     mode: int = 0o644) -> int:
    """Create ``path`` for writing and return the file descriptor; see the module docstring.

    Raises FileExistsError if the path exists and not ``force``; UsageError if something
    other than a regular file or a symlink is there; OSError for the rest.
    """
    p = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
    if force:
        try:
            st = os.lstat(p)
        except FileNotFoundError:
            st = None
        if st is not None:
            if not (stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode)):
                raise UsageError(f"{p} exists and is not a regular file; not overwriting it")
            os.unlink(p)  # the link itself, never what it points to
    try:
        return os.open(p, flags, mode)
    except OSError as exc:
        if exc.errno == errno.ELOOP:  # O_NOFOLLOW on a symlink that appeared meanwhile
            raise FileExistsError(errno.EEXIST, "a symlink is at the path", str(p)) from None
        raise


def open_exclusive(path: str | os.PathLike, *, force: bool = False):
    """:func:`create_exclusive` as a binary file object (``"wb"``)."""
    return os.fdopen(create_exclusive(path, force=force), "wb")
