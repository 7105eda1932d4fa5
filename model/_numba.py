"""numba in one place: the model's kernels are compiled when numba is importable, and run as plain Python (the same
numbers, slower) where it is not.

numba is a declared dependency; the fallback keeps the model usable where it cannot be installed (a new Python
release before numba supports it) and lets the tests compare the two paths.  Every module takes :func:`jit` and
:data:`HAVE_NUMBA` from here, so the rule is written once.
"""

from __future__ import annotations

try:
    import numba
except ImportError:  # pragma: no cover - only where numba is missing
    numba = None

__all__ = ["HAVE_NUMBA", "jit"]

#: whether the kernels run numba-compiled (False: the same functions as plain Python)
HAVE_NUMBA = numba is not None


def jit(func=None, *, cache: bool = True, inline: bool = False):
    """``numba.njit(cache=cache, nogil=True)`` of ``func`` (``inline``: inlined into its callers) when numba is
    importable, else ``func`` itself.  Use as ``@jit`` or ``@jit(cache=False)`` (code bundled into an FMU, whose
    folder may be read-only)."""

    def wrap(f):
        if numba is None:
            return f
        options = {"cache": cache, "nogil": True}
        if inline:
            options["inline"] = "always"
        return numba.njit(**options)(f)

    return wrap(func) if func is not None else wrap
