"""The one array layout the compiled kernels are built for.

A numba kernel is compiled (or loaded from the JIT cache) once per argument type, and a
read-only array is another type than a writable one: a broadcast view or a frozen array
handed to a kernel that ``guidance.compiled.warm_up`` warmed with writable ones compiles again
in the middle of a decision (tens of milliseconds from the cache, over a second cold).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, DTypeLike, NDArray


def kernel_array(a: ArrayLike, dtype: DTypeLike = np.float64) -> NDArray:
    """``a`` as a C-contiguous, writable array of ``dtype``: itself when it already is one,
    else a copy (the kernels only read their inputs). Half a microsecond where ``np.require``
    takes 2.4: it is called on every kernel argument of every tick."""
    out = np.ascontiguousarray(a, dtype=dtype)
    return out if out.flags.writeable else out.copy()
