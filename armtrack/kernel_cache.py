"""numba's cached kernels, kept true to the code they were compiled from.

numba keys a kernel's on-disk cache on the kernel's own source file. What it inlines or calls
from other modules, and the constants it reads from them, are compiled into it but are not
part of that key (numba's documented limitation, numba/numba#1833). So a change to such a
module alone leaves the old machine code in use: an edit in a checkout, or an upgrade of
armtrack whose new version changed only, say, the filter's shared steps.

Each module with cached kernels calls :func:`refresh` once they are defined. It keeps a digest
of the package's modules the kernels' module refers to (and those they refer to in turn) beside
numba's cache. When the digest changes, the module's cached kernels are dropped, and numba
compiles them again at their first call.
"""

from __future__ import annotations

import hashlib
import os
import sys
import types
from pathlib import Path

#: numba's cache files: an index and the compiled overloads
CACHE_SUFFIXES = (".nbi", ".nbc")
#: the digest's file beside them, per module: ``<module stem>.<this>``
DIGEST_SUFFIX = "kernel-deps"


def dependencies(namespace: dict) -> list[str] | None:
    """Names of the modules of the same top-level package that ``namespace`` (a module's globals)
    refers to, by module or by anything defined there, and that those refer to in turn; None
    when one of them is still being imported (an import cycle), whose names are not all there
    yet: the set would then depend on the order of the imports."""
    own = namespace["__name__"]
    package = own.split(".")[0] + "."
    seen: set[str] = set()
    todo = [namespace]
    while todo:
        for value in list(todo.pop().values()):
            name = value.__name__ if isinstance(value, types.ModuleType) else getattr(value, "__module__", None)
            if (not isinstance(name, str) or not name.startswith(package) or name in (own, __name__)
                    or name in seen):
                continue
            module = sys.modules.get(name)
            if module is None or not getattr(module, "__file__", None):
                continue
            if getattr(module.__spec__, "_initializing", False):
                return None
            seen.add(name)
            todo.append(vars(module))
    return sorted(seen)


def digest(names: list[str]) -> str:
    """SHA-256 of the modules' names and sources."""
    h = hashlib.sha256()
    for name in names:
        h.update(name.encode() + b"\0")
        h.update(Path(sys.modules[name].__file__).read_bytes())
    return h.hexdigest()


def refresh(namespace: dict) -> None:
    """Drop the cached kernels of the module whose globals are ``namespace`` if the code they
    depend on changed since they were cached (see the module docstring)."""
    own = namespace["__name__"]
    kernels = [v for v in namespace.values()
               if getattr(getattr(v, "py_func", None), "__module__", None) == own and getattr(v, "_cache", None)]
    if not kernels:
        return
    try:
        cache = Path(kernels[0].stats.cache_path)
    except (AttributeError, TypeError):  # a cache numba did not set up: nothing to keep true
        return
    names = dependencies(namespace)
    if names is None:  # mid-cycle: numba's own key alone, rather than a digest that flips with the order
        return
    stem = Path(namespace["__file__"]).stem
    marker = cache / f"{stem}.{DIGEST_SUFFIX}"
    now = digest(names)
    try:
        if marker.read_text() == now:
            return
    except OSError:
        pass  # no digest yet: whatever is cached may be from any version
    try:
        for f in cache.glob(f"{stem}.*"):
            if f.suffix in CACHE_SUFFIXES:
                f.unlink(missing_ok=True)
        part = marker.with_name(f"{marker.name}.{os.getpid()}")
        part.write_text(now)
        os.replace(part, marker)
    except OSError:
        pass  # a cache directory numba cannot write either: it compiles in memory
