"""Pacing a loop on a fixed control cycle (the RC8's 8 ms).

`DeadlinePacer` waits for absolute deadlines t0 + k * period: it sleeps until shortly before the
deadline and spins the rest, so neither the loop's own work nor sleep overshoot accumulates.
A late loop skips the deadlines it missed (and counts them) instead of bursting to catch up.
`SleepPacer` is the naive baseline, `time.sleep(period)` after each pass, kept for the benchmark.
"""

import os
import time


class DeadlinePacer:
    """Pace on absolute deadlines every `period_s` [s]; busy-wait the last `spin_s` [s]."""

    def __init__(self, period_s: float, spin_s: float = 0.0003, clock=time.perf_counter):
        self.period_s = period_s
        self.spin_s = spin_s
        self._clock = clock
        self._next = clock() + period_s
        #: Deadlines skipped because the loop was later than a whole period.
        self.missed = 0

    def wait(self) -> float:
        """Block until the next deadline; return the time of the deadline it met [s, clock]."""
        now = self._clock()
        late = now - self._next
        if late > self.period_s:
            skipped = int(late // self.period_s)
            self.missed += skipped
            self._next += skipped * self.period_s
        remaining = self._next - now - self.spin_s
        if remaining > 0:
            time.sleep(remaining)
        while self._clock() < self._next:
            pass
        deadline = self._next
        self._next += self.period_s
        return deadline


class SleepPacer:
    """Naive pacing: sleep `period_s` [s] after each pass (drifts by the work and the overshoot)."""

    def __init__(self, period_s: float, clock=time.perf_counter):
        self.period_s = period_s
        self._clock = clock
        self.missed = 0

    def wait(self) -> float:
        """Sleep one period; return the time it woke [s, clock]."""
        time.sleep(self.period_s)
        return self._clock()


PACERS = {'deadline': DeadlinePacer, 'sleep': SleepPacer}


def make_realtime(priority: int = 50) -> bool:
    """Run the calling thread (and threads it starts later) SCHED_FIFO at `priority`.

    What a controller PC does for its streaming loop; returns False where not permitted.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError):
        return False
    return True
