"""Pacing a loop on a fixed control cycle (the RC8's 8 ms).

`DeadlinePacer` waits for absolute deadlines t0 + k * period: it sleeps until shortly before the
deadline and spins the rest, so neither the loop's own work nor sleep overshoot accumulates.
A late loop skips the deadlines it missed (and counts them) instead of bursting to catch up.
`SleepPacer` is the naive baseline, `time.sleep(period)` after each pass, kept for the benchmark.
`realtime_section` keeps the interpreter's own pauses out of a streaming loop, `make_realtime`
asks the kernel for real-time priority.
"""

import gc
import os
import sys
import time
from contextlib import contextmanager

#: The RC8's control cycle [s] (125 Hz; DENSO's driver refuses any other period).
CYCLE_S = 0.008
#: GIL switch interval inside a real-time section [s] (CPython's default is 5 ms, most of a
#: cycle: a streaming thread woken by its reply could wait that long for another thread).
SWITCH_INTERVAL_S = 0.0005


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


@contextmanager
def realtime_section():
    """Keep CPython's own pauses out of a time-critical loop (the 8 ms stream).

    A full cyclic garbage collection takes 8 ms in the bridge's process and 21 ms with rclpy
    loaded (measured on the shared test machine), one or two whole cycles. Inside the
    section garbage collection is off and what exists is frozen (no collection on entry: it
    would itself be such a pause; garbage frozen now is collected after the section), and
    the GIL is switched every SWITCH_INTERVAL_S instead of 5 ms. On exit everything is as it
    was. Process-wide: for one stream at a time.
    """
    was_enabled, interval = gc.isenabled(), sys.getswitchinterval()
    gc.disable()
    gc.freeze()
    sys.setswitchinterval(min(interval, SWITCH_INTERVAL_S))
    try:
        yield
    finally:
        sys.setswitchinterval(interval)
        gc.unfreeze()
        if was_enabled:
            gc.enable()


def make_realtime(priority: int = 50) -> bool:
    """Run the calling thread (and threads it starts later) SCHED_FIFO at `priority`.

    What a controller PC does for its streaming loop; returns False where not permitted.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError):
        return False
    return True
