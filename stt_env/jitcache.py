"""Stale-cache guard for numba's on-disk cache.

numba keys a cached function (``@njit(cache=True)``) on its own source file
only.  A jitted function that calls a jitted function of *another* file
(``sensing._sense`` calls ``spatial.neighbours_within``) keeps the machine code
it was cached with, the old callee compiled in, after that other file changes:
with an editable install an edit would silently keep running the old code.

``guard(files)`` stamps the cache directory of a group of files with a digest of
their sources and clears the group's cached code when the digest differs, so an
edit to any of them takes effect in the next process.  Packages call it at
import, before any of their jitted functions runs (stt_env/__init__.py,
policies/stt/__init__.py); each group lists the files whose jitted functions
call each other.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Iterable



def sources_digest(files: Iterable[Path]) -> str:
    """sha256 over the names and contents of ``files`` (in the given order)."""
    h = hashlib.sha256()
    for path in files:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def cache_dirs(source_dir: Path) -> list[Path]:
    """Where numba caches the functions of files in ``source_dir``: the in-tree
    ``__pycache__`` and, when set, the tree under ``$NUMBA_CACHE_DIR``."""
    dirs = [source_dir / "__pycache__"]
    root = os.environ.get("NUMBA_CACHE_DIR")
    if root:
        drive, tail = os.path.splitdrive(str(source_dir.resolve()))
        dirs.append(Path(root) / tail.lstrip(os.sep))
    return dirs


def guard(files: Iterable[str | os.PathLike]) -> bool:
    """Clear the cached numba code of ``files`` (one directory) if any of their
    sources changed since the stamp was written.  Returns True when it cleared.
    A read-only install (where numba cannot cache either) is left alone."""
    paths = [Path(f) for f in files]
    if not paths:
        return False
    digest = sources_digest(paths)
    cleared = False
    for cache in cache_dirs(paths[0].parent):
        stamp = cache / ("numba-" + "+".join(p.stem for p in paths) + ".sha256")
        try:
            if stamp.read_text() == digest:
                continue
        except OSError:
            pass
        for path in paths:
            for stale in cache.glob(f"{path.stem}.*.nb[ic]"):
                try:
                    stale.unlink()
                    cleared = True
                except OSError:
                    pass
        try:
            cache.mkdir(parents=True, exist_ok=True)
            stamp.write_text(digest)
        except OSError:
            pass
    return cleared
