"""Progress of long commands: a tqdm bar on a terminal, one plain line per interval when the
output is a file or a pipe (a log then holds readable lines, not carriage returns)."""
from __future__ import annotations

import sys
import time
from typing import Any, TextIO


class LineProgress:
    """tqdm's update/set_postfix_str/close subset, printing a line every `interval` s."""

    def __init__(self, total: int, desc: str, unit: str, interval: float, file: TextIO,
                 initial: int = 0) -> None:
        self.total, self.desc, self.unit, self.interval, self.file = (total, desc, unit,
                                                                      interval, file)
        self.n = self.start_n = initial
        self.t0 = self.last = time.monotonic()
        self.postfix = ''

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.monotonic()
        if now - self.last >= self.interval:
            self.last = now
            self._line(now)

    def set_postfix_str(self, text: str, refresh: bool = False) -> None:
        self.postfix = text

    def _line(self, now: float) -> None:
        rate = (self.n - self.start_n) / max(now - self.t0, 1e-9)
        left = (self.total - self.n) / rate if rate > 0 and self.total else float('nan')
        eta = time.strftime('%H:%M:%S', time.gmtime(left)) if left == left else '--:--:--'
        pct = f' ({100 * self.n / self.total:.0f}%)' if self.total else ''
        post = f'  {self.postfix}' if self.postfix else ''
        print(f'{self.desc}: {self.n}/{self.total} {self.unit}{pct}, {rate:,.1f} '
              f'{self.unit}/s, ETA {eta}{post}', file=self.file, flush=True)

    def close(self) -> None:
        self._line(time.monotonic())


def progress(total: int, desc: str, unit: str = 'it', enabled: bool = True,
             initial: int = 0, interval: float = 30.0, file: TextIO | None = None) -> Any:
    """A bar for `total` units (None when disabled)."""
    if not enabled:
        return None
    file = file or sys.stderr
    if file.isatty():
        from tqdm import tqdm  # noqa: PLC0415 - only on a terminal
        return tqdm(total=total, desc=desc, unit=unit, initial=initial, file=file,
                    dynamic_ncols=True)
    return LineProgress(total, desc, unit, interval, file, initial)
