"""Progress of a sweep: a tqdm bar on a terminal, one log line per cell otherwise.

The ETA is weighted by cell size: each cell counts its budget (seeds to run x
`max_iterations`), so a sweep whose last cells are the large worlds does not
promise an early finish after its many small cells. On a terminal a tqdm bar
shows cells done, elapsed time and the weighted ETA; when the stream is not a
terminal (a log file, CI) no bar is drawn and each finished cell prints one line
instead; `enabled=False` (the CLI's `--quiet`) prints nothing.
"""

from __future__ import annotations

import math
import sys
import time


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "--:--"
    s = int(round(s))
    return (
        f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
        if s >= 3600
        else (f"{s // 60:02d}:{s % 60:02d}")
    )


class Progress:
    """Cells done, elapsed and a size-weighted ETA.

    Args:
      total: number of cells of the sweep.
      done: cells already finished before this run (counted, not timed).
      weight: summed size of the cells this run has to do (default: one per cell).
      stream: where to write (default stderr).
      enabled: False prints nothing.
      bar: draw a tqdm bar (default: when `stream` is a terminal).
    """

    def __init__(
        self, total, done=0, *, weight=None, stream=None, enabled=True, bar=None
    ):
        self.total, self.done, self.ran = int(total), int(done), 0
        self.weight = float(total - done if weight is None else weight)
        self.weight_done = 0.0
        self.stream = sys.stderr if stream is None else stream
        self.enabled = bool(enabled)
        self.t0 = time.perf_counter()
        tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._bar = None
        if self.enabled and (tty if bar is None else bar):
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.total,
                initial=self.done,
                unit="cell",
                file=self.stream,
                dynamic_ncols=True,
                bar_format="[sweep] {n_fmt}/{total_fmt} cells |{bar}| {postfix}",
            )
            self._bar.set_postfix_str(self._times())

    def eta(self) -> float:
        """Seconds left: elapsed / weight done x weight left (NaN before a cell)."""
        el = time.perf_counter() - self.t0
        if self.weight_done <= 0:
            return math.nan
        return el / self.weight_done * max(self.weight - self.weight_done, 0.0)

    def _times(self) -> str:
        el = time.perf_counter() - self.t0
        return f"elapsed {_hms(el)} | ETA {_hms(self.eta())}"

    def update(self, label: str = "", weight: float = 1.0, ran: bool = True) -> None:
        """One more cell finished (`ran`: by this process) of size `weight`."""
        self.done += 1
        self.ran += ran
        self.weight_done += float(weight)
        if not self.enabled:
            return
        msg = f"{self._times()} | {label}"
        if self._bar is not None:
            self._bar.set_postfix_str(msg, refresh=False)
            self._bar.update(1)
            return
        print(
            f"[sweep] {self.done}/{self.total} cells | {msg}",
            file=self.stream,
            flush=True,
        )

    def note(self, text: str) -> None:
        """A message that does not break the bar."""
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.write(f"[sweep] {text}", file=self.stream)
        else:
            print(f"[sweep] {text}", file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
