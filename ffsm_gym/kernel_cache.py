"""numba's on-disk cache of the project's kernels, invalidated by a change in any source they may inline.

numba keys a cached function on its own source file only. The kernels inline building blocks from
other modules (a closed loop in ``baselines`` inlines the laws of ``baselines.laws`` and the task step
of ``ffsm_gym.task``; the agent period of ``agents.loop`` inlines both), so an edit of a law would leave
the closed loops' cached machine code silently running the old law: a wrong result, not an error.

This module puts a locator in front of numba's own ones for the functions of the *kernel packages*:
``ffsm_gym`` and every package that registers itself with :func:`register_kernel_package` (in layer
order: ``baselines``, then ``agents``). A function's source stamp is then numba's own stamp of its file
and a digest of the contents of every ``.py`` file of its package and of the packages registered
before it (the layers it may import, hence inline, from). Any change there invalidates its cache
entry, which numba recompiles on first use; caches elsewhere are untouched. The digest is computed
once per process and package set (a few milliseconds).

The locators are numba internals (``numba.core.caching``); if they are missing, numba's own caching
applies unchanged and :data:`INSTALLED` is ``False``.
"""

from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path
from typing import Any

#: The kernel packages' directories, in layer order (``ffsm_gym`` first).
_ROOTS: list[Path] = [Path(__file__).resolve().parent]


def register_kernel_package(directory: str | Path) -> None:
    """Declare a package whose kernels may inline those of the packages registered before it.

    Call it from the package's ``__init__`` before importing any of its modules with kernels.
    Registering the same directory again does nothing.
    """
    path = Path(directory).resolve()
    if path not in _ROOTS:
        _ROOTS.append(path)


def _dependencies(py_file: str) -> tuple[Path, ...] | None:
    """The kernel packages a function in ``py_file`` may inline from (its own and the earlier ones)."""
    path = Path(py_file).resolve()
    for k, root in enumerate(_ROOTS):
        if root == path.parent or root in path.parents:
            return tuple(_ROOTS[:k + 1])
    return None


@cache
def sources_digest(roots: tuple[Path, ...]) -> str:
    """SHA-256 of the relative names and contents of every ``.py`` file under ``roots``."""
    digest = hashlib.sha256()
    for root in roots:
        for path in sorted(root.rglob("*.py")):
            digest.update(str(path.relative_to(root.parent)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def _install() -> bool:
    """Put the dependency-stamped locators first in numba's list; ``False`` if numba lacks the hooks."""
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover - depends on the numba version
        return False
    impl = getattr(caching, "CacheImpl", None)
    bases = [getattr(caching, name, None) for name in
             ("UserProvidedCacheLocator", "InTreeCacheLocator", "UserWideCacheLocator")]
    if impl is None or not hasattr(impl, "_locator_classes") or any(b is None for b in bases):
        return False  # pragma: no cover - depends on the numba version

    class _Stamped:
        """A numba locator whose source stamp also covers the kernel packages the function depends on."""

        _roots: tuple[Path, ...]

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            roots = _dependencies(py_file)
            if roots is None:
                return None  # not a kernel package's function: numba's own locators
            self = super().from_function(py_func, py_file)  # type: ignore[misc]
            if self is not None:
                self._roots = roots
            return self

        def get_source_stamp(self) -> Any:
            return super().get_source_stamp(), sources_digest(self._roots)  # type: ignore[misc]

    locators = [type(f"Stamped{base.__name__}", (_Stamped, base), {}) for base in bases]
    if not any(getattr(c, "__name__", "").startswith("Stamped") for c in impl._locator_classes):
        impl._locator_classes[:0] = locators
    return True


#: Whether the dependency-stamped locators are in use (numba's internals as expected).
INSTALLED = _install()
