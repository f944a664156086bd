"""The machine's own floor for the realtime rows: an empty timer loop, timed like the controller's.

Why: a missed period or a late command can come from the package or from the machine under it. A
thread that does nothing but sleep to each tick, at the controller's SCHED_FIFO priority and with
an rcl timer's rule for late ticks, shows what the machine alone gives: on a virtual machine a
sleeping vCPU is woken by the hypervisor, and that wake-up can come milliseconds late however
little the loop does. The bench measures this next to the runs, in the same minutes, and reports
it with the same definitions (:func:`.realtime_bench.period_figures`), as a ceiling rather than a
target: no node that sleeps between ticks does better than this loop on the same machine.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any

import numpy as np

from .processes import REALTIME_PRIORITY
from .realtime_bench import period_figures


def tick_times(
    rate_hz: float, duration: float, priority: int = REALTIME_PRIORITY
) -> tuple[np.ndarray, np.ndarray, str | None]:
    """Wake-up times and their lateness past the deadline (ns, monotonic) of an empty loop at
    ``rate_hz`` for ``duration`` s, and why SCHED_FIFO was refused (None: it ran at ``priority``;
    0 asks for normal scheduling).

    Each tick sleeps to its deadline, does nothing, and moves to the next deadline; a tick woken
    after the next one was due skips the ticks it is late for, as an rcl timer does. The loop runs
    in a thread of its own, so only that thread is put under SCHED_FIFO.
    """
    period_ns = int(round(1e9 / rate_hz))
    n = max(2, int(round(duration * rate_hz)))
    wakes = np.zeros(n, dtype=np.int64)
    lateness = np.zeros(n, dtype=np.int64)
    outcome: dict[str, Any] = {"count": 0, "refused": None}

    def loop() -> None:
        if priority > 0:
            try:  # pid 0: the calling thread only
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            except (AttributeError, OSError) as exc:
                outcome["refused"] = " ".join(str(exc).split()) or type(exc).__name__
        due = time.monotonic_ns() + period_ns
        end = due + n * period_ns
        k = 0
        while due < end:
            wait = due - time.monotonic_ns()
            if wait > 0:
                time.sleep(wait * 1e-9)
            now = time.monotonic_ns()
            wakes[k], lateness[k] = now, now - due
            k += 1
            due += period_ns
            if now >= due:  # late by a period or more: those ticks are skipped
                due += ((now - due) // period_ns + 1) * period_ns
        outcome["count"] = k

    thread = threading.Thread(target=loop, name="timer-floor", daemon=True)
    thread.start()
    thread.join()
    k = outcome["count"]
    return wakes[:k], lateness[:k], outcome["refused"]


def timer_floor(rate_hz: float, duration: float, priority: int = REALTIME_PRIORITY) -> dict[str, Any]:
    """The empty loop's missed periods and jitter at ``rate_hz``, as the realtime rows define them,
    with the lateness of its wake-ups (ms past each tick's deadline)."""
    wakes, lateness, refused = tick_times(rate_hz, duration, priority)
    figures = period_figures(wakes, 1.0 / rate_hz)
    late_ms = lateness * 1e-6
    return {
        "rate_hz": float(rate_hz),
        "duration": float(duration),
        "priority": int(priority) if refused is None else 0,
        "sched_fifo_refused": refused,
        "ticks": int(wakes.size),
        "missed_share": figures["missed_share"],
        "jitter_p99_ms": figures["jitter_p99_ms"],
        "late_periods": figures.get("late_periods"),
        "lateness_ms": {
            "median": float(np.median(late_ms)) if late_ms.size else None,
            "p99": float(np.percentile(late_ms, 99)) if late_ms.size else None,
        },
    }
