"""Where numba caches this package's compiled functions: a directory keyed on the source.

numba's ``cache=True`` re-checks only the cached function's own file. A change in a
compiled function it calls from another file (``law.py`` under ``controller_tick``)
is not seen, so a warm ``__pycache__`` can serve code compiled from old sources
(FACTS.md; numba pull requests 8396 and 9563 were not merged).

The rule: every compiled function of ``hil`` is cached under
``<base>/hil-<key>``, where ``key`` is a hash of every ``.py`` file of the ``hil``
package. Any edit anywhere in the package gives a new key, so nothing compiled from
other sources is ever served. ``<base>`` is ``$NUMBA_CACHE_DIR`` if the user set it,
else ``$XDG_CACHE_HOME/hil-gripper/numba`` (``~/.cache/...``), else a per-user
directory under the system temp dir when neither is writable. The keyed path is put
into ``NUMBA_CACHE_DIR`` itself (numba re-reads it at every compile, and child
processes inherit it). Keyed directories unused for a week are removed.

This runs from ``hil/__init__.py``, before any ``@njit(cache=True)`` is decorated.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
PREFIX = "hil-"
STALE_AFTER_S = 7 * 24 * 3600.0


def source_key(package_dir: Path = PACKAGE_DIR) -> str:
    """16 hex digits of a SHA-256 over every ``.py`` file of the package (path and bytes)."""
    h = hashlib.sha256()
    for path in sorted(package_dir.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        h.update(path.relative_to(package_dir).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def _default_base() -> Path:
    xdg = os.environ.get("XDG_CACHE_HOME")
    root = Path(xdg) if xdg else Path.home() / ".cache"
    return root / "hil-gripper" / "numba"


def _writable_dir(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=path, prefix=".probe-", delete=True)
        probe.close()
        return True
    except OSError:
        return False


def _prune(base: Path, keep: str) -> None:
    now = time.time()
    try:
        entries = list(base.iterdir())
    except OSError:
        return
    for entry in entries:
        if not entry.name.startswith(PREFIX) or entry.name == keep:
            continue
        try:
            if now - entry.stat().st_mtime > STALE_AFTER_S:
                shutil.rmtree(entry, ignore_errors=True)
        except OSError:
            pass


def configure(package_dir: Path = PACKAGE_DIR) -> Path:
    """Point numba's cache at ``<base>/hil-<key>`` and return that path."""
    key_dir = PREFIX + source_key(package_dir)
    current = os.environ.get("NUMBA_CACHE_DIR", "")
    if current and Path(current).name == key_dir:
        path = Path(current)          # set by a parent process for the same sources
    else:
        if current:
            base = Path(current)
            if base.name.startswith(PREFIX):   # keyed for other sources: use its base
                base = base.parent
        else:
            base = _default_base()
        if not _writable_dir(base):
            base = Path(tempfile.gettempdir()) / f"hil-gripper-numba-{os.getuid()}"
        path = base / key_dir
        _prune(base, keep=key_dir)
    os.environ["NUMBA_CACHE_DIR"] = str(path)
    config = sys.modules.get("numba.core.config")
    if config is not None:            # numba imported before hil: set the live value too
        config.CACHE_DIR = str(path)
    return path
