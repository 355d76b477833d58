"""Progress per stage: a rich bar on a TTY, plain periodic lines otherwise (logs, CI)."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.progress import Progress as RichProgress

from homegrasp.schemas.tolerances import ELAPSED_FLOOR_S


class Progress:
    def __init__(self, stage: str, total: int, tty: bool | None, echo: Callable[[str], None], every_s: float = 10.0):
        self.stage, self.total, self.echo, self.every_s = stage, total, echo, every_s
        self.tty = sys.stdout.isatty() if tty is None else tty
        self.done = self.failed = 0
        self._t0 = self._last = time.perf_counter()
        self._rich: RichProgress | None = None

    def __enter__(self) -> Progress:
        if self.tty:
            self._rich = RichProgress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                      TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TextColumn("ETA"),
                                      TimeRemainingColumn())
            self._rich.start()
            self._task = self._rich.add_task(self.stage, total=self.total, rate="")
        else:
            self.echo(f"{self.stage}: {self.total} units to run")
        return self

    def note(self, text: str) -> None:
        if self._rich is not None:
            self._rich.console.print(text)
        else:
            self.echo(text)

    def advance(self, failed: bool = False) -> None:
        self.done += 1
        self.failed += int(failed)
        now = time.perf_counter()
        rate = self.done / max(now - self._t0, ELAPSED_FLOOR_S)
        if self._rich is not None:
            self._rich.update(self._task, advance=1, rate=f"{rate:.2f} u/s")
        elif now - self._last >= self.every_s or self.done == self.total:
            eta = (self.total - self.done) / rate if rate > 0 else float("inf")
            self.echo(f"{self.stage}: {self.done}/{self.total} units ({self.failed} failed), "
                      f"{rate:.2f} units/s, ETA {eta:.0f} s")
            self._last = now

    def __exit__(self, *exc) -> None:
        if self._rich is not None:
            self._rich.stop()
        self.echo(f"{self.stage}: {self.done - self.failed} done, {self.failed} failed in "
                  f"{time.perf_counter() - self._t0:.1f} s")
