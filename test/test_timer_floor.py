"""launch.timer_floor: the empty timer loop the bench measures the machine's floor with."""

from __future__ import annotations

import os

import numpy as np
import pytest

from baxter_ctc.launch.timer_floor import tick_times, timer_floor


def test_the_empty_loop_ticks_at_its_rate_and_reports_its_lateness() -> None:
    wakes, lateness, refused = tick_times(200.0, 0.5, priority=0)
    assert refused is None
    assert 80 <= wakes.size <= 100  # 100 ticks, less any skipped on a loaded machine
    assert np.all(np.diff(wakes) > 0) and np.all(lateness >= 0)
    # a tick never wakes before its deadline, and the deadlines are whole periods apart
    deadlines = wakes - lateness
    steps = np.diff(deadlines) / 5e6
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert np.all(np.round(steps) >= 1)


def test_the_floor_uses_the_realtime_rows_definitions() -> None:
    fl = timer_floor(100.0, 0.5, priority=0)
    assert fl["priority"] == 0 and fl["ticks"] >= 40
    assert 0.0 <= fl["missed_share"] < 0.2  # missed = periods from first to last tick - ticks
    assert fl["jitter_p99_ms"] >= 0.0 and fl["lateness_ms"]["p99"] >= fl["lateness_ms"]["median"] >= 0.0


def test_a_skipped_and_a_late_tick_count_as_the_realtime_rows_count_them(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """100 ticks at 100 Hz with tick 50 skipped and tick 70 woken 3 ms late: one missed period,
    the jitter of the rows' definition, and the lateness read from the ticks themselves."""
    from baxter_ctc.launch import timer_floor as module

    deadlines = np.delete(np.arange(100, dtype=np.int64) * 10_000_000, 50)
    lateness = np.zeros(deadlines.size, dtype=np.int64)
    lateness[69] = 3_000_000  # tick 70 (the 69th after the skip)
    monkeypatch.setattr(module, "tick_times", lambda *a, **k: (deadlines + lateness, lateness, None))
    fl = module.timer_floor(100.0, 1.0)
    assert fl["ticks"] == 99 and fl["missed_share"] == pytest.approx(0.01)
    assert fl["late_periods"] == 1  # the 20 ms gap; 13 ms is under 1.5 periods
    # deviations from 10 ms: 95 zeros, 3, 3 and 10 ms; the p99 interpolates between 3 and 10
    assert fl["jitter_p99_ms"] == pytest.approx(3.0 + 0.03 * 7.0)
    assert fl["lateness_ms"]["median"] == 0.0
    assert fl["lateness_ms"]["p99"] == pytest.approx(0.02 * 3.0)


@pytest.mark.skipif(not hasattr(os, "sched_getscheduler"), reason="no scheduling policies here")
def test_sched_fifo_stays_in_the_loops_own_thread() -> None:
    """The bench process itself must keep normal scheduling after measuring the floor."""
    before = os.sched_getscheduler(0)
    fl = timer_floor(200.0, 0.2, priority=50)
    assert os.sched_getscheduler(0) == before
    if fl["sched_fifo_refused"] is None:
        assert fl["priority"] == 50
    else:  # no CAP_SYS_NICE: said, and reported as normal scheduling
        assert fl["priority"] == 0 and fl["sched_fifo_refused"]
