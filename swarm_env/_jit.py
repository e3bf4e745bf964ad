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
import numba.extending

__all__ = ["jit", "pjit", "prange", "numba", "borrowed", "announce_compile"]

#: Compile a function with the house defaults (serial).
jit = functools.partial(numba.njit, cache=True, fastmath=False, error_model="numpy", nogil=True)
#: The same, with ``prange`` loops run in parallel threads.
pjit = functools.partial(numba.njit, cache=True, fastmath=False, error_model="numpy", nogil=True,
                         parallel=True)
prange = numba.prange


@numba.extending.intrinsic
def borrowed(typingctx, arr):
    """A view of array ``arr`` that is not reference counted (no meminfo): valid only while
    a *caller* holds ``arr``, and never to be returned (to Python or otherwise) or stored.

    Never borrow an array that the same function owns (one it allocated, or a local
    returned to it): numba releases a local after its last use, and the borrowed view does
    not count as one, so the memory is freed under the view (a review showed it:
    ``b = borrowed(np.ones(n))`` then reads freed memory).

    numba increfs every array argument on entry to a compiled function and decrefs it on
    exit; its pruning pass removes these pairs only in simple control flow, so each call
    of a per-robot function with several exits (the kernel's phases) cost two atomic
    operations per array, about a quarter of the kernel's time (measured with perf:
    ``NRT_decref`` 24 %). On a borrowed view they are calls that find no meminfo and
    return. The kernel borrows its arguments once per world (``kernel._world``) or per
    call (``kernel._robots_body``), below callers that own them.
    """
    from numba.core import cgutils, types

    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, signature, args):
        src = context.make_array(arr)(context, builder, value=args[0])
        out = context.make_array(arr)(context, builder)
        out.meminfo = cgutils.get_null_value(out.meminfo.type)
        out.parent = cgutils.get_null_value(out.parent.type)
        out.nitems = src.nitems
        out.itemsize = src.itemsize
        out.data = src.data
        out.shape = src.shape
        out.strides = src.strides
        return out._getvalue()

    return arr(arr), codegen


_called: set[str] = set()


def announce_compile(dispatcher, what: str = "the simulation kernel") -> None:
    """Before the first call of ``dispatcher`` in this process: if nothing compiled for it is
    loaded or cached, say on stderr (``logging``, once) that it is compiling and about how
    long that takes, so that a first ``reset()`` of 20-60 s is not taken for a hang.
    Cheap after the first call (one set lookup)."""
    name = dispatcher.__name__
    if name in _called:
        return
    _called.add(name)
    if dispatcher.signatures:
        return
    try:
        cache = dispatcher._cache
        cached = cache._cache_file._index_path
        where = cache._cache_path
    except AttributeError:  # numba's internals moved: say nothing rather than fail
        return
    import os

    if os.path.exists(cached):
        return
    import logging

    logging.getLogger("swarm_env").warning(
        "swarm_env: compiling %s (%s) for this machine: about 20-40 s on a quiet 2-core machine, longer "
        "on a busy one; once, later runs load it from %s", what, name, where)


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
