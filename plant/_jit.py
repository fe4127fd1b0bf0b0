"""The switch between compiled and pure-Python kernels (numba), for the plants' per-tick arithmetic.

:func:`kernel` marks a plain Python function on floats and tuples of floats as a kernel: with numba available
and ``EPOS_HIL_NO_JIT`` unset, empty or ``"0"``, it is compiled on its first call (``numba.njit(cache=True)``,
the compiled code kept in ``__pycache__`` for the next process); otherwise it is returned unchanged. Either way
the source is the one definition of the arithmetic, and the compiled kernel gives the same bits as its Python
function (``kernel.py_func``): numba is used without ``fastmath`` (no reassociation, no fused multiply-add)
and with the default ``"python"`` error model (a float division by zero raises ``ZeroDivisionError`` as in
Python). ``tests/unit/plant/test_jit_kernels.py`` holds the two equal bit for bit.

The variable is read once, at import: set it before the first import of :mod:`plant` (a subprocess, a
shell) to run the pure-Python code, e.g. for debugging or to compare against the compiled path.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Final, TypeVar

__all__ = ["JIT_DISABLED_BY_ENVIRONMENT", "JIT_ENABLED", "NO_JIT_VARIABLE", "kernel"]

F = TypeVar("F", bound=Callable[..., object])

#: The environment variable that turns the compilation off (any value but empty or ``"0"``).
NO_JIT_VARIABLE: Final = "EPOS_HIL_NO_JIT"

#: Whether ``EPOS_HIL_NO_JIT`` asked for the pure-Python kernels.
JIT_DISABLED_BY_ENVIRONMENT: Final = os.environ.get(NO_JIT_VARIABLE, "") not in ("", "0")

try:
    if JIT_DISABLED_BY_ENVIRONMENT:
        raise ImportError(f"{NO_JIT_VARIABLE} is set")
    import numba as _numba
except ImportError:
    _numba = None

#: Whether :func:`kernel` compiles (numba imported and not turned off by ``EPOS_HIL_NO_JIT``).
JIT_ENABLED: Final = _numba is not None


def kernel(fn: F) -> F:
    """``numba.njit(cache=True)(fn)`` when :data:`JIT_ENABLED`, else ``fn`` itself.

    Parameters
    ----------
    fn : callable
        A module-level function on floats, ints and tuples of them that numba's nopython mode compiles.
        It may call other kernels; keep those in the same source file, because numba's cache is
        invalidated only by changes to the file of the function it compiled.

    Returns
    -------
    callable
        The compiled dispatcher (its Python function is ``.py_func``) or ``fn``.
    """
    if _numba is None:
        return fn
    return _numba.njit(cache=True)(fn)  # type: ignore[no-any-return]
