"""Where numba keeps the compiled kernels: one cache directory per state of the sources.

Numba checks a cached kernel against the file it is defined in, and nothing else
(numba's "Notes on Caching": changes in symbols defined in another file are not detected,
and a module's globals are frozen into the kernel). Here kernels call kernels of other
files and read their constants: the pipeline's step inlines the laws, the allocator and the
kinematics, and the laws index their arrays by row numbers defined in
``controller.control.kernels``. After an edit of such a file, numba's own cache goes on
loading the old machine code, and nothing says so: a tuning run flies yesterday's law.

:func:`configure` points ``NUMBA_CACHE_DIR`` at a directory named by a digest of every
Python source of ``firmware_iface``, ``controller`` and ``hil_sim`` (path, size and
modification time, as numba stamps a file), so a change anywhere starts a fresh cache.
``firmware_iface/__init__`` calls it, once a process; ``controller``, ``hil_sim`` and
``tests`` import ``firmware_iface`` first thing, before any of their modules imports numba.

* A ``NUMBA_CACHE_DIR`` set in the environment (the systemd unit's) is where the digest
  directories go, instead of the user's cache: a hand edit on the vehicle is caught too.
* When numba is already imported, nothing is done (numba reads the variable once, at
  import) and a warning says so, unless the directory in use is already a digest one.
* When no cache directory can be made (a read-only home, say), numba's own default stays,
  with a warning.
* A process that inherits another source state's digest directory (a file edited while a
  parent runs) puts its own beside it, not inside.
* Digest directories of other source states are removed after :data:`KEEP_DAYS` unused
  (only those: names of 16 hex digits). Their compiled code can be used by no tree, and a
  younger one may belong to another checkout still running.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import sys
import time
from collections.abc import Iterable
from pathlib import Path

__all__ = ["KEEP_DAYS", "PACKAGES", "configure", "source_digest"]

#: the packages whose kernels call each other's
PACKAGES = ("firmware_iface", "controller", "hil_sim")
#: a cache directory unused this long is removed (days)
KEEP_DAYS = 7.0
_ENV = "NUMBA_CACHE_DIR"
log = logging.getLogger("rov.jit")


def source_digest(roots: Iterable[Path]) -> str:
    """16 hex digits naming the state of every ``*.py`` under ``roots``: their paths (relative
    to the root's parent), sizes and modification times."""
    h = hashlib.sha256()
    for root in roots:
        base = root.parent
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
            for name in sorted(filenames):
                if name.endswith(".py"):
                    p = Path(dirpath, name)
                    st = p.stat()
                    h.update(f"{p.relative_to(base)}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


def _default_base() -> Path:
    xdg = os.environ.get("XDG_CACHE_HOME")
    return Path(xdg) if xdg else Path.home() / ".cache"


def _is_digest(name: str) -> bool:
    return len(name) == 16 and all(c in "0123456789abcdef" for c in name)


def _prune(parent: Path, keep: Path, now: float) -> None:
    try:
        entries = list(parent.iterdir())
    except OSError:
        return
    for d in entries:
        try:
            if (d != keep and _is_digest(d.name) and d.is_dir()
                    and now - d.stat().st_mtime > KEEP_DAYS * 86400.0):  # fmt: skip
                shutil.rmtree(d, ignore_errors=True)
        except OSError:
            continue


def configure(roots: Iterable[Path] | None = None, base: Path | None = None) -> str | None:
    """Set ``NUMBA_CACHE_DIR`` for this process and its children; returns the directory in
    use, or None where numba's own default stays (numba already imported, no writable
    place). ``roots``: the source trees (default: :data:`PACKAGES` beside this one);
    ``base``: where the caches live (default: ``$NUMBA_CACHE_DIR`` if set, else
    ``$XDG_CACHE_HOME`` or ``~/.cache``, then ``ariana-rov/numba``)."""
    given = os.environ.get(_ENV)
    if "numba" in sys.modules:
        if not (given and _is_digest(Path(given).name)):
            log.warning("numba was imported before the control packages: its cache "
                        "(%s) is keyed on each kernel's own file only, and a kernel whose "
                        "callee changed in another file may run old code "
                        "(firmware_iface.jit_cache)", given or "numba's default")  # fmt: skip
        return None
    if roots is None:
        here = Path(__file__).resolve().parent.parent
        roots = [here / p for p in PACKAGES if (here / p).is_dir()]
    try:
        digest = source_digest(roots)
        if given and Path(given).name == digest:
            return given  # set by this process or its parent, on the same sources
        if base is not None:
            parent = base / "ariana-rov" / "numba"
        elif given and _is_digest(Path(given).name):
            parent = Path(given).parent  # a parent's, on other sources: beside it
        elif given:
            parent = Path(given)
        else:
            parent = _default_base() / "ariana-rov" / "numba"
        cache = parent / digest
        cache.mkdir(parents=True, exist_ok=True)
        if not os.access(cache, os.W_OK | os.X_OK):
            raise PermissionError(f"{cache} is not writable")
        now = time.time()
        os.utime(cache, (now, now))  # in use: not pruned by another tree's process
    except (OSError, RuntimeError) as e:  # RuntimeError: Path.home() without a home
        # (a NUMBA_CACHE_DIR given stays: without any usable cache location numba refuses
        # to import a cache=True kernel at all)
        log.warning("numba's cache keyed on the sources is not available (%s): numba uses "
                    "%s, keyed on each kernel's own file only", e,
                    given or "its own default")  # fmt: skip
        return None
    _prune(parent, cache, now)
    os.environ[_ENV] = str(cache)
    return str(cache)
