"""A progress bar for long command-line jobs: tqdm when installed, else a plain counter."""

from __future__ import annotations

import sys
import time


class Progress:
    """``with Progress(total, desc) as p: p.update(1)``; writes to stderr only."""

    def __init__(self, total: int, desc: str = "", enabled: bool = True):
        self.total, self.desc, self.enabled = total, desc, enabled
        self.n = 0
        self._bar = None
        self._t0 = time.time()
        self._last = 0.0
        if enabled:
            try:
                from tqdm import tqdm

                self._bar = tqdm(total=total, desc=desc, unit="step", leave=True, file=sys.stderr,
                                 mininterval=0.5 if sys.stderr.isatty() else 5.0)
            except ImportError:
                self._bar = None

    def update(self, k: int = 1) -> None:
        self.n += k
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.update(k)
            return
        now = time.time()
        if now - self._last > 1.0 or self.n >= self.total:
            self._last = now
            pct = 100.0 * self.n / max(self.total, 1)
            sys.stderr.write(f"\r{self.desc} {self.n}/{self.total} ({pct:5.1f} %, {now - self._t0:6.1f} s)")
            if self.n >= self.total:
                sys.stderr.write("\n")
            sys.stderr.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.close()
