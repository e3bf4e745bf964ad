"""The one place that says how swarm_env compiles: numba's ``njit`` with our defaults.

* ``cache=True``: compiled machine code is written beside the sources (``__pycache__``);
  where that folder is not writable numba falls back to a per-user cache directory,
  and ``NUMBA_CACHE_DIR`` names another one explicitly (read when numba is imported).
* ``fastmath=False``: IEEE arithmetic, so results do not depend on reassociation.
* ``error_model="numpy"``: a division by zero gives ``inf``/``nan`` as numpy does instead
  of raising; every division in the kernel is guarded where it matters.
* ``nogil=True``: compiled code releases the GIL.

Results are bit-identical for any number of threads: every robot's quantities are
computed by one thread in a fixed order, and the sums over a world run serially.
"""

from __future__ import annotations

import functools

import numba

__all__ = ["jit", "pjit", "prange", "numba"]

#: Compile a function with the house defaults (serial).
jit = functools.partial(numba.njit, cache=True, fastmath=False, error_model="numpy", nogil=True)
#: The same, with ``prange`` loops run in parallel threads.
pjit = functools.partial(numba.njit, cache=True, fastmath=False, error_model="numpy", nogil=True,
                         parallel=True)
prange = numba.prange
