"""The derived design's generated functions compiled by numba (control/general/codegen.py).

The scalar derived controller runs the functions exec'd from a ``DesignSource``; here the same
module text is written to a file named by its digest and imported, and each function is
compiled with ``njit(cache=True)``. numba keys its disk cache on the source file, and the file
holds nothing but that text (constants and straight-line arithmetic calling ``math``), so a
cached compilation is of exactly this source: a changed design is another file, and no callee
in another file can go stale (the case ``plant/compile_cache.py`` guards against).

Where the cache directory cannot be written, the functions are compiled from the exec'd text
without a disk cache (the same code, compiled again in each process).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
from pathlib import Path

from numba import njit

_LOADED: dict = {}
_MODULES: dict = {}


def cache_directory() -> Path:
    """Where generated design modules are kept: $MOTOR_TWIN_DERIVED_DIR, else the user's cache."""
    env = os.environ.get("MOTOR_TWIN_DERIVED_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "motor_twin" / "derived"


def compiled_functions(source) -> dict:
    """name -> numba dispatcher for every function of ``source`` (a codegen.DesignSource)."""
    digest = source.digest()
    if digest in _LOADED:
        return _LOADED[digest]
    text = source.text()
    module = _module_from_file(digest, text)
    if module is None:
        namespace = source.load()
        out = {name: njit(namespace[name]) for name in source.functions}
    else:
        out = {name: njit(cache=True)(getattr(module, name)) for name in source.functions}
    _LOADED[digest] = out
    return out


def module_from_file(text: str):
    """A whole generated module (e.g. a design's functions and its session loop,
    batch/kernel_derived.py) imported from the file named by its digest, once per process;
    None where the cache directory cannot be written."""
    digest = hashlib.sha256(text.encode()).hexdigest()[:20]
    if digest not in _MODULES:
        _MODULES[digest] = _module_from_file(digest, text)
    return _MODULES[digest]


def _module_from_file(digest: str, text: str):
    """The generated module imported from its own file, or None where it cannot be written."""
    name = f"motor_twin_derived_{digest}"
    try:
        folder = cache_directory()
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{name}.py"
        if not path.exists() or path.read_text() != text:
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(text)
            os.replace(tmp, path)
    except OSError:
        return None
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
