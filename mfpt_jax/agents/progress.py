"""Progress of training runs: a tqdm bar fed from inside the compiled loop.

`train(..., progress=True)` and `train_batch(..., progress=True)` compile their
loop with one `jax.debug.callback` at each evaluation point (the first, before
any iteration, then one after each chunk of `eval_every` iterations): it sends
the run's index, its iterations so far and whether its greedy policy is optimal
to the host, where `Bar` advances a tqdm bar. The callback only reads values the
loop computes anyway, so the results are bitwise those without it. Without
evaluation (`eval_every=None`) each run reports once, at its end.

The bar counts iterations out of runs x max_iterations; a run that stops early
(converged) completes its share at once, so a finished bar is full.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

import jax


class Bar:
    """Iterations of `runs` runs of up to `max_iterations` each, on a tqdm bar.

    `point(run, iterations, done)` is what each evaluation point reports; points
    of runs >= `runs` (padding copies of a batch) are ignored.
    """

    def __init__(self, runs: int, max_iterations: int, *, desc: str = "train"):
        from tqdm import tqdm

        self.runs, self.max_iterations = int(runs), int(max_iterations)
        self.converged = 0
        self._shown: dict[int, int] = {}  # run -> iterations counted on the bar
        self._finished: set[int] = set()
        self._lock = threading.Lock()
        self._bar = tqdm(
            total=self.runs * self.max_iterations,
            desc=desc,
            unit="it",
            unit_scale=True,
            dynamic_ncols=True,
        )

    def point(self, run: int, iterations: int, done: bool) -> None:
        with self._lock:
            if run >= self.runs or run in self._finished:
                return
            finished = done or iterations >= self.max_iterations
            shown = self.max_iterations if finished else iterations
            delta = max(shown - self._shown.get(run, 0), 0)
            self._shown[run] = max(shown, self._shown.get(run, 0))
            if finished:
                self._finished.add(run)
                self.converged += bool(done)
            self._bar.set_postfix(
                iterations=iterations,
                converged=f"{self.converged}/{self.runs}",
                refresh=False,
            )
            self._bar.update(delta)

    def close(self) -> None:
        self._bar.close()


_ACTIVE: Bar | None = None  # the bar that `point` feeds (one `shown` at a time)


def _report(run, iterations, done) -> None:
    bar = _ACTIVE
    if bar is not None:
        bar.point(int(run), int(iterations), bool(done))


def point(run, iterations, done) -> None:
    """Reports an evaluation point to the host (traceable): run index int [],
    iterations int32 [], done bool []."""
    jax.debug.callback(_report, run, iterations, done)


@contextlib.contextmanager
def shown(runs: int, max_iterations: int, enabled: bool) -> Iterator[Bar | None]:
    """A `Bar` that the points of the runs started inside feed (None unless
    `enabled`). Block on the results inside: on exit JAX's pending callbacks are
    waited for, then the bar is closed."""
    global _ACTIVE
    if not enabled:
        yield None
        return
    bar = Bar(runs, max_iterations)
    previous, _ACTIVE = _ACTIVE, bar
    try:
        yield bar
    finally:
        jax.effects_barrier()
        _ACTIVE = previous
        bar.close()


def flag(progress) -> bool:
    """The `progress` argument, checked: a bool."""
    if not isinstance(progress, bool):
        raise TypeError(f"progress must be a bool, got {progress!r}")
    return progress


__all__ = ["Bar", "flag", "point", "shown"]
