"""Pacing a sample loop to deadlines on a monotonic clock: the wall-time grid of a paced motor_sim.

Sample ``k`` is due at ``origin + k * period`` (ns of ``time.monotonic_ns``). Waiting for a deadline serves the
node's executor while the sample's command is still awaited (an executor wait returns on work, and its
overshoot -- 100-140 us measured here -- falls inside ``margin``), sleeps once the command is in, then spends
the last ``margin`` serving what is ready and sleeping the rest on the clock (Python's ``time.sleep`` is an
absolute ``clock_nanosleep``; the thread's timer slack is cut to 1 ns where Linux allows it, see
:func:`tighten_timer_slack`). Executor timeouts alone overshoot every period.

A sample published late keeps the grid: the next deadline is still one period after the missed one, so the
loop catches up instead of drifting. With ``serve_late`` (the fused loop, whose hand-over answers a sample in
one serve) a late wait still serves what is ready once, so that catching up never runs ahead of the commands.
One more than a period late is counted as ``skipped`` and, with ``skip_ahead``, the grid skips ahead to the
next deadline after now instead of bursting to catch up (simulated time then lags the wall clock by the periods
skipped; no simulated sample is dropped). Without it (samples stamped with the wall clock, whose stamps must
stay on it) the loop catches up however late.
Late (more than ``late_tolerance``, a tenth of the period) samples, their fraction, grid skips (periods more
than one late) and the lateness percentiles are the pacing's report.

Pure: the clock and the sleep are injected, so a fake clock makes it deterministic (test/test_pacer.py).
"""
import ctypes
import ctypes.util
import time
from collections import deque
from collections.abc import Callable

import numpy as np

#: Wake-up this long before a deadline (ns): covers an executor wait's overshoot (100-140 us here).
DEFAULT_MARGIN_NS = 200_000
#: Lateness samples kept for the percentiles (the newest; a minute at 1 kHz).
LATENESS_WINDOW = 65536
_PR_SET_TIMERSLACK = 29


def _sleep_ns(duration_ns: int) -> None:
    time.sleep(duration_ns * 1e-9)


def tighten_timer_slack() -> bool:
    """Cut this thread's timer slack (Linux: 50 us by default, added to every sleep) to 1 ns; False where
    it cannot (another OS, no libc): sleeps are then that much longer, and the margin covers it."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
        return libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


class Pacer:
    """The deadline grid of a paced loop, its waiting, and its lateness figures (see the module docstring)."""

    def __init__(self, period_ns: int, *, margin_ns: int = DEFAULT_MARGIN_NS,
                 now_ns: Callable[[], int] = time.monotonic_ns, sleep_ns: Callable[[int], None] = _sleep_ns,
                 skip_ahead: bool = True, serve_late: bool = False):
        self.now_ns = now_ns
        self.skip_ahead = skip_ahead
        self.serve_late = serve_late
        self.sleep_ns = sleep_ns
        self.margin_ns = margin_ns
        self.period_ns = int(period_ns)
        self.deadline_ns: int | None = None
        self.samples = 0
        self.late = 0
        self.skipped = 0
        self.lateness_ns = deque(maxlen=LATENESS_WINDOW)

    @property
    def late_tolerance_ns(self) -> int:
        return self.period_ns // 10

    def start(self, period_ns: int | None = None, origin_ns: int | None = None) -> None:
        """A new grid from ``origin_ns`` (default now; the start, or a new real-time factor): the first deadline
        one period on. A loop whose stamps count from an instant passes that instant, so that whatever it does
        before waiting (its first sample) does not shift every deadline from its stamp."""
        if period_ns is not None:
            self.period_ns = int(period_ns)
        self.deadline_ns = (self.now_ns() if origin_ns is None else int(origin_ns)) + self.period_ns

    def wait(self, serve: Callable[[float], None], answered: Callable[[], bool],
             stop: Callable[[], bool] = lambda: False) -> int:
        """Until the next deadline; returns how late it returned (ns) and moves the grid on.

        ``serve(timeout_s)`` runs the callbacks that are ready, waiting at most ``timeout_s`` for one
        (``executor.spin_once``); ``answered()`` says the sample's command is in (then the wait sleeps);
        ``stop()`` ends the wait early (counted as on time).
        """
        deadline = self.deadline_ns
        early = deadline - self.margin_ns
        served = False
        while not stop():
            before = early - self.now_ns()
            if before <= 0:
                break
            if answered():
                self.sleep_ns(before)
                break
            serve(before * 1e-9)
            served = True
        # The margin: what arrived meanwhile, then the rest of the way on the clock. With serve_late, what is ready
        # is served once even when late: the fused loop's hand-over answers the sample at once, and a loop catching
        # up must not publish its next sample before the command of this one (the drive would time it out).
        while not stop() and not answered() and (self.now_ns() < deadline or (self.serve_late and not served)):
            serve(0.0)
            served = True
        rest = deadline - self.now_ns()
        if rest > 0 and not stop():
            self.sleep_ns(rest)
        return self._account(max(0, self.now_ns() - deadline) if not stop() else 0)

    def _account(self, lateness: int) -> int:
        self.samples += 1
        self.lateness_ns.append(lateness)
        if lateness > self.late_tolerance_ns:
            self.late += 1
        if lateness > self.period_ns:
            self.skipped += 1
        if lateness > self.period_ns and self.skip_ahead:
            # Too late to catch up within one period: the grid moves on to the next deadline after now.
            self.deadline_ns += (lateness // self.period_ns + 1) * self.period_ns
        else:
            self.deadline_ns += self.period_ns
        return lateness

    def report(self) -> dict:
        """Samples paced, late ones (count and fraction), grid skips, lateness p50/p99/max (s)."""
        figures = {'samples': self.samples, 'late': self.late,
                   'late_fraction': self.late / self.samples if self.samples else 0.0,
                   'skipped': self.skipped, 'late_tolerance': self.late_tolerance_ns * 1e-9}
        if self.lateness_ns:
            values = np.fromiter(self.lateness_ns, dtype=np.int64) * 1e-9
            p50, p99 = np.percentile(values, [50, 99])
            figures['lateness'] = {'p50': float(p50), 'p99': float(p99), 'max': float(values.max())}
        return figures
