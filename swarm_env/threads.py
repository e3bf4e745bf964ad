"""How many threads a kernel call runs on: measured, not assumed.

numba's OpenMP threads wait for each other at the end of every parallel region by
spinning. On a quiet machine that is the fastest wait there is; on a shared one (RL
training: torch's threads, env runners, a second experiment) a descheduled thread stalls
the one spinning for it, and the threaded drivers ran 3-8x *slower* than one thread
(``docs/performance.md``, "On a busy machine"). No static setting is best in both cases:
passive waiting (``OMP_WAIT_POLICY=PASSIVE``) loses 10-25 % on a quiet machine at
N = 1,000 and only works when it is set before the OpenMP runtime loads (torch loads the
same ``libgomp.so.1``), and TBB's workers spin too.

So each call's thread count is chosen by timing the calls themselves
(:class:`ThreadChooser`): the kernel keeps the count that gives the lower wall time per
robot, and now and then times one call at another count (a *probe*). A probe that
confirms the choice doubles the time to the next probe (up to :data:`PROBE_MAX_S`, or
longer where a probe lost so much time that probes would cost more than
:data:`MAX_OVERHEAD` of the run); one that wins switches the count. The results are
bit-identical for any thread count (every robot is computed by one thread in a fixed
order, the sums over a world run serially), so the choice changes the speed and never the numbers.

``SWARM_ENV_THREADS=fixed`` (read at import) turns the measurement off: every call then
runs on ``numba.get_num_threads()`` threads, as before.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import numba

__all__ = ["ThreadChooser", "PROBE_MIN_S", "PROBE_MAX_S", "SWITCH_MARGIN", "PROBE_CALLS", "MAX_OVERHEAD",
           "adaptive_enabled", "limit_threads", "max_threads", "keep_freed_memory"]

#: first wait before a probe [s]; doubled after every probe that confirms the choice
PROBE_MIN_S = 0.2
#: longest wait between probes [s]: the time it takes at most to notice a change of load
PROBE_MAX_S = 2.0
#: a probe must beat the current count's time per robot by this fraction to switch to it
SWITCH_MARGIN = 0.05
#: the most of the run's time that losing probes may cost
MAX_OVERHEAD = 0.02
#: consecutive calls that time a count (the faster one counts)
PROBE_CALLS = 2


def adaptive_enabled() -> bool:
    """Whether thread counts are measured (``SWARM_ENV_THREADS`` is not ``fixed``)."""
    return os.environ.get("SWARM_ENV_THREADS", "adaptive").strip().lower() != "fixed"


class ThreadChooser:
    """The thread count of the kernel calls of one problem size, chosen by their timings.

    Args:
        clock: seconds as a float (``time.perf_counter``; a fake one in tests).

    ``count(max_threads)`` gives the count for the next call; ``record(threads, seconds)``
    takes the call's wall time. The candidates are 1, ``max_threads // 2`` and
    ``max_threads``. A count is judged by the faster of two consecutive calls
    (:data:`PROBE_CALLS`): the first call after a pause may wake sleeping threads, and
    successive calls can alternate in cost (fresh output pages). The first call at each
    count, which may compile or load a driver, is not timed. The state is tiny and per
    problem size (:meth:`swarm_env.engine.Engine.run` keeps one for each shape it runs).
    """

    def __init__(self, clock: Callable[[], float] = time.perf_counter):
        self.clock = clock
        self.current: int | None = None
        self.recent: dict[int, list[float]] = {}  # the last PROBE_CALLS timings at each count [s]
        self.seen: set[int] = set()
        self.wait = PROBE_MIN_S
        self.next_probe = 0.0
        self.probing: int | None = None
        self.probes = 0
        self.switches = 0
        self._rotation = 0

    @staticmethod
    def candidates(max_threads: int) -> list[int]:
        return sorted({1, max(1, max_threads // 2), max(1, max_threads)})

    def seconds(self, threads: int) -> float | None:
        """The time of a call at ``threads`` as last measured (the faster of its last two)."""
        r = self.recent.get(threads, [])
        return min(r) if len(r) >= PROBE_CALLS else None

    def count(self, max_threads: int) -> int:
        """The thread count of the next call."""
        cands = self.candidates(max_threads)
        if self.current not in cands:
            self.current, self.probing = cands[-1], None
            self.next_probe = self.clock() + self.wait
        if self.probing is None and self.seconds(self.current) is not None:
            untimed = [c for c in cands if self.seconds(c) is None]
            if untimed:  # each count is timed once early on
                self._start(untimed[0])
            elif len(cands) > 1 and self.clock() >= self.next_probe:
                others = [c for c in cands if c != self.current]
                self._start(others[self._rotation % len(others)])
                self._rotation += 1
        return self.current if self.probing is None else self.probing

    def _start(self, threads: int) -> None:
        self.probing = threads
        self.recent[threads] = []

    def record(self, threads: int, seconds: float) -> None:
        """Take the wall time [s] of a call made at ``threads``."""
        if threads not in self.seen:  # a compile or a cold start: not a timing
            self.seen.add(threads)
            return
        r = self.recent.setdefault(threads, [])
        r.append(seconds)
        del r[:-PROBE_CALLS]
        if threads != self.probing or len(r) < PROBE_CALLS:
            return
        self.probing = None
        self.probes += 1
        mine = self.seconds(self.current)
        if mine is not None and min(r) < (1.0 - SWITCH_MARGIN) * mine:
            self.current = threads
            self.switches += 1
            self.wait = PROBE_MIN_S
        else:
            # a losing probe costs time: wait so long that probes stay under MAX_OVERHEAD
            lost = sum(r) - PROBE_CALLS * mine if mine is not None else 0.0
            self.wait = max(min(2.0 * self.wait, PROBE_MAX_S), lost / MAX_OVERHEAD)
        self.next_probe = self.clock() + self.wait


def _env_limit() -> int | None:
    text = os.environ.get("SWARM_ENV_MAX_THREADS", "").strip()
    if not text:
        return None
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"SWARM_ENV_MAX_THREADS={text!r}: must be a whole number >= 1")
    return n


_limit: int | None = _env_limit()


def limit_threads(n: int | None) -> None:
    """Cap the threads of every kernel call of this process at ``n`` (``None``: no cap
    beyond numba's own count). An RLlib env runner caps itself at its CPU share
    (``baselines.rllib_backend.make_env``); ``SWARM_ENV_MAX_THREADS`` sets it at import."""
    global _limit
    if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
        raise ValueError(f"limit_threads: n={n!r}, must be a whole number >= 1 or None")
    _limit = n


_launched = False


def numba_threads() -> int:
    """``numba.get_num_threads()``, launching numba's thread pool on the first call without
    changing OpenMP's thread count for the rest of the process.

    numba's OpenMP layer sets OpenMP's ``nthreads`` to its own count when it launches its
    threads; torch shares that OpenMP runtime (``libgomp.so.1``) and reads its intra-op
    thread count from it, so a ``torch.set_num_threads(1)`` made before the first threaded
    kernel call was silently undone (``train.py --torch-threads 1`` ran torch on 2 threads).
    The count OpenMP had before the launch is put back; numba passes its own count to each
    parallel region, so its calls are unaffected."""
    global _launched
    if _launched:
        return numba.get_num_threads()
    omp = _loaded_libgomp()
    before = omp.omp_get_max_threads() if omp is not None else None
    n = numba.get_num_threads()  # launches the pool
    _launched = True
    if omp is not None and before is not None and omp.omp_get_max_threads() != before:
        omp.omp_set_num_threads(before)
    return n


def _loaded_libgomp():
    """The process's GNU OpenMP runtime if one is loaded already (``ctypes``), else ``None``."""
    import ctypes

    try:
        return ctypes.CDLL("libgomp.so.1", mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
    except (OSError, AttributeError):  # not loaded, or not Linux
        return None


def max_threads() -> int:
    """The most threads a call may use: numba's current count (``NUMBA_NUM_THREADS``,
    ``numba.set_num_threads``) within the cap of :func:`limit_threads`."""
    top = numba_threads()
    return top if _limit is None else min(top, _limit)


#: glibc's mallopt parameters and the values set by :func:`keep_freed_memory`
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD = 32 * 2**20  # glibc's largest (HEAP_MAX_SIZE / 2 on 64-bit)
TRIM_THRESHOLD = 128 * 2**20
_malloc_tuned: bool | None = None


def keep_freed_memory() -> bool:
    """Let glibc keep freed memory for the next period instead of returning it to the
    kernel (``mallopt``: blocks under 32 MiB from the heap, the heap trimmed only past
    128 MiB free). A large swarm's period allocates its outputs and work space afresh
    (the pure ``control_period``), several MiB at N = 10,000, and with glibc's defaults
    every other period page-faulted them in again: 13.2 against 8.1 ms a period at
    N = 10,000 (``docs/performance.md``). Process-wide and done once, on the first large
    call (:meth:`swarm_env.engine.Engine.run`); ``SWARM_ENV_MALLOPT=0`` leaves the
    allocator alone, as do other C libraries than glibc. Returns whether it was set."""
    global _malloc_tuned
    if _malloc_tuned is not None:
        return _malloc_tuned
    _malloc_tuned = False
    if os.environ.get("SWARM_ENV_MALLOPT", "1").strip() == "0":
        return False
    import ctypes
    import platform

    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    _malloc_tuned = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD,
                                                                                     TRIM_THRESHOLD))
    return _malloc_tuned
