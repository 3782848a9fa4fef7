"""Progress of a long loop on stderr, visible wherever the output goes.

On a terminal, a tqdm bar; elsewhere (a log, ``make run`` in CI, a batch job) one line every 10%
of the work or every 30 s, whichever comes first, with what is done, the rate and the time left,
and a last line at the end. Nothing at all until the first unit of work: a reused calibration
shows no empty bar. With ``estimate_after``, one line (terminal or not) once that many units are
timed after as many of warm-up: the rate, the wall time left and the peak memory so far, so that a
long run says early what it will cost.
"""

from __future__ import annotations

import resource
import sys
import time

#: Off a terminal: a line at least every this fraction of the work, and every this many seconds.
LINE_FRACTION, LINE_SECONDS = 0.1, 30.0


class Progress:
    """Progress of ``total`` units (None: unknown) of ``unit``; ``update(n)`` after n more.

    ``seconds_per_unit`` (a step's simulated time [s]) adds the simulated time to the lines;
    one estimate line, timed over ``estimate_after`` units after as many of warm-up. ``stream``
    and ``clock`` are for tests (default: stderr, `time.monotonic`).
    """

    def __init__(
        self,
        total: int | None,
        description: str,
        unit: str = "step",
        seconds_per_unit: float | None = None,
        stream=None,
        clock=time.monotonic,
        estimate_after: int | None = None,
    ):
        self.total, self.description, self.unit = total, description, unit
        self.estimate_after = estimate_after
        self._warm = None  # (units done, clock) where the estimate's timing starts
        self.seconds_per_unit, self.clock = seconds_per_unit, clock
        self.stream = stream or sys.stderr
        self.done = 0
        self._bar = self._start = None
        self._first = self._last_line = self._last_done = 0

    def update(self, count: int, total: int | None = None) -> None:
        """``count`` more units done (the first call may pass the units already done before);
        ``total``, the whole work where it is known only once the work has begun."""
        if total is not None and self._start is None:
            self.total = total
        self.done += count
        if self._start is None:  # the rate counts from here: the first units are its start
            self._begin()
            self._first = self._last_done = self.done
            return
        if self.estimate_after:
            timed = self.done - self._first
            if self._warm is None and timed >= self.estimate_after:
                self._warm = (self.done, self.clock())  # past the warm-up (compilation, plans)
            elif self._warm is not None and timed >= 2 * self.estimate_after:
                self._estimate(self.clock())
        if self._bar is not None:
            self._bar.update(count)
            return
        now = self.clock()
        every = LINE_FRACTION * self.total if self.total else None
        if now - self._last_line >= LINE_SECONDS or (
            every and self.done - self._last_done >= every
        ):
            self._line(now)

    def close(self) -> None:
        """The end: the bar closed, or a last line (when anything was done)."""
        if self._bar is not None:
            self._bar.close()
        elif self._start is not None and self.done != self._last_done:
            self._line(self.clock())

    def _begin(self) -> None:
        self._start = self._last_line = self.clock()
        if self.stream.isatty():
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.total,
                initial=self.done,
                desc=self.description,
                unit=self.unit,
                file=self.stream,
                dynamic_ncols=True,
            )

    def _estimate(self, now: float) -> None:
        """The one estimate line: rate, wall time left, peak memory."""
        self.estimate_after = None
        done, since = self._warm
        rate = (self.done - done) / max(now - since, 1e-9)
        left = (
            f", about {duration_text((self.total - self.done) / rate)} left" if self.total else ""
        )
        message = (
            f"{self.description}: estimate: {1 / rate:.3g} s a {self.unit} (timed over "
            f"{self.done - done:,} {self.unit}s after {done:,}){left}; peak memory so far "
            f"{peak_memory_gib():.1f} GiB"
        )
        if self._bar is not None:
            self._bar.write(message, file=self.stream)
        else:
            print(message, file=self.stream, flush=True)

    def _line(self, now: float) -> None:
        done, since = self._warm or (self._first, self._start)  # past the warm-up when known
        rate = (self.done - done) / max(now - since, 1e-9)
        parts = [f"{self.done:,}" + (f"/{self.total:,}" if self.total else "") + f" {self.unit}s"]
        if self.total:
            parts[0] += f" ({100 * self.done / self.total:.0f}%)"
        if self.seconds_per_unit:
            parts.append(f"{self.done * self.seconds_per_unit:g} s simulated")
        parts.append(f"{rate:.3g} {self.unit}s/s")
        if self.total and rate > 0:
            parts.append(f"{(self.total - self.done) / rate:.0f} s left")
        print(f"{self.description}: {', '.join(parts)}", file=self.stream, flush=True)
        self._last_line, self._last_done = now, self.done


def duration_text(seconds: float) -> str:
    """A wall time as a reader wants it: ``40 s``, ``12 min``, ``3.4 h``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def peak_memory_gib() -> float:
    """Peak resident memory of this process so far (Linux reports kilobytes)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
