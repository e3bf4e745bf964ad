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


def _refresh_cache() -> None:
    """Drop compiled files that may be stale.

    numba keys each cached function on its own source file only, so after an edit of
    ``sensing.py`` a cached ``kernel`` (which has ``sensing``'s functions compiled into it)
    would still be loaded. A stamp of all compiled sources beside the cache catches that:
    when it differs, this package's cache files there are removed (numba recompiles
    them). Only the in-tree cache and ``NUMBA_CACHE_DIR`` are checked, and only where
    writable; an installed package's files all change together anyway.
    """
    import hashlib
    import os
    from pathlib import Path

    here = Path(__file__).resolve().parent
    sources = sorted(here.glob("*.py"))
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sources)).hexdigest()
    dirs = [here / "__pycache__"]
    if os.environ.get("NUMBA_CACHE_DIR"):
        dirs.append(Path(os.environ["NUMBA_CACHE_DIR"]))
    for d in dirs:
        stamp = d / "swarm_env_sources.sha256"
        try:
            if stamp.exists() and stamp.read_text() == digest:
                continue
            for f in list(d.rglob("*.nbi")) + list(d.rglob("*.nbc")):
                if f.name.split(".")[0] in {p.stem for p in sources}:
                    f.unlink()
            d.mkdir(parents=True, exist_ok=True)
            stamp.write_text(digest)
        except OSError:  # a read-only install: nothing to do
            continue


_refresh_cache()
