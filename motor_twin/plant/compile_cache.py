"""Numba's on-disk cache kept in step with the sources the compiled functions call.

numba checks only the source file of a cached function itself: a cached caller keeps the
old body of a callee defined in another file after that file changed (``plant_advance``
of plant/step.py inlines ``rigid_advance`` of plant/rigid_step.py; the batch kernel compiles
both into its own code). The scalar plant and the batch kernel would then step different
plants. So each group of compiled functions keeps a digest of all its source files beside its
cache, and its caches are flushed when the digest changes.
"""

from __future__ import annotations

import hashlib
import inspect
from pathlib import Path

from numba import njit
from numba.core.dispatcher import Dispatcher


def leaf(fn):
    """``fn`` compiled (cached on disk) without numba's reference counting (``_nrt=False``).

    A step function takes its state and tables as arrays, and indexes a matrix as
    ``g[i][j]`` (so that the scalar path can run it on lists). Under numba's reference
    counting each array handed to a function inlined at numba's level, and each row view
    ``g[i]``, costs an atomic increment and a call to ``NRT_decref``: in the batch kernel's
    sample loop about 35 such pairs a sample, 30-40 % of its time (perf and gdb, 2026-12-21).
    A step function allocates nothing and keeps no view beyond its call, so the counts
    protect nothing; numba refuses to compile one that would allocate. The arithmetic is
    compiled as before, so the floats are the same."""
    return njit(cache=True, _nrt=False)(fn)


def refresh_when_sources_change(name: str, modules) -> None:
    """Flush the cache of every compiled function found in ``modules`` when any source file
    of those modules or of those functions changed since the caches were written."""
    dispatchers = list({id(v): v for m in modules for v in vars(m).values()
                        if isinstance(v, Dispatcher)}.values())
    files = {inspect.getsourcefile(m) for m in modules}
    files |= {d.py_func.__code__.co_filename for d in dispatchers}
    digest = hashlib.sha256()
    for f in sorted(files):
        digest.update(f.encode() + b"\0" + Path(f).read_bytes())
    try:
        stamp = Path(dispatchers[0]._cache._cache_path) / f"{name}.sources.sha256"
    except (AttributeError, IndexError):     # no disk cache (or another numba): nothing kept
        return
    try:
        if stamp.read_text() == digest.hexdigest():
            return
    except OSError:
        pass
    for d in dispatchers:
        try:
            d._cache.flush()
        except (AttributeError, OSError):
            pass
    try:
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:                          # a read-only tree: flushed again next time
        pass
