"""BacklogMeter (issue 9, input age): the extra delay of the autopilot's stamped fixes, from the
stamps alone. Invariant (mav_bridge/daemon/stamps.py): delay = (now - stamp) - its least value over
the window; a fixed clock offset and jitter-free delivery give 0, a growing queue gives its length."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from mav_bridge.daemon.stamps import BacklogMeter


@settings(max_examples=50, deadline=None)
@given(offset_s=st.floats(-1e5, 1e5), period_s=st.floats(0.02, 1.0), n=st.integers(2, 200))
def test_a_fixed_offset_between_the_clocks_is_no_delay(offset_s, period_s, n):
    m = BacklogMeter()
    for i in range(n):
        stamp_ms = int(round(i * period_s * 1000))
        assert m.update(offset_s + stamp_ms / 1000.0, stamp_ms) == pytest.approx(0.0, abs=1e-6)


def test_jitter_is_bounded_by_the_jitter_and_a_growing_queue_is_measured():
    rng = np.random.default_rng(0)
    m = BacklogMeter()
    for i in range(600):                       # 60 s at 10 Hz, up to 30 ms of jitter
        m.update(50.0 + i * 0.1 + rng.uniform(0, 0.03), i * 100)
    assert m.max_delay_s <= 0.03 + 1e-9
    # the reader falls behind: each fix arrives 0.1 s later than the one before, for 2 s of backlog
    for j in range(1, 21):
        d = m.update(50.0 + (600 + j) * 0.1 + 0.1 * j, (600 + j) * 100)
    assert d == pytest.approx(2.0, abs=0.031)
    # the queue drains: the delay goes back to the jitter
    assert m.update(50.0 + 622 * 0.1, 622 * 100) <= 0.03 + 1e-9


def test_a_reboot_starts_a_new_baseline_and_duplicates_change_nothing():
    m = BacklogMeter()
    m.update(100.0, 900_000)
    assert m.update(101.0, 901_000) == 0.0
    assert m.update(103.0, 901_000) == 0.0     # a duplicate (same stamp) later: not a delay
    assert m.update(104.0, 50) == 0.0          # stamps restarted: the autopilot rebooted
    assert m.update(105.5, 1_050) == pytest.approx(0.5)


def test_a_sender_that_never_advances_its_stamp_is_never_late():
    m = BacklogMeter()
    assert all(m.update(10.0 + 0.1 * i, 0) == 0.0 for i in range(100))


def test_clock_drift_of_100_ppm_over_three_hours_stays_under_60_ms():
    """The boards' crystals drift; the baseline is the least transit of the last 600 s, so the drift
    adds at most 600 s * 1e-4 = 60 ms whichever way it goes."""
    for ppm in (100e-6, -100e-6):
        m = BacklogMeter()
        for i in range(0, 3 * 3600 * 5):         # 5 Hz for 3 h
            t = i * 0.2
            m.update(t, int(round(t * (1 + ppm) * 1000)))
        assert m.max_delay_s <= 0.061


def test_a_backlog_longer_than_the_window_becomes_the_baseline():
    """The documented limit: a queue that stays for longer than window_s is no longer seen."""
    m = BacklogMeter(window_s=60.0, bucket_s=10.0)
    for i in range(100):
        m.update(i * 0.1, i * 100)
    for i in range(100, 2000):                  # 2 s late from here on, for 190 s
        m.update(i * 0.1 + 2.0, i * 100)
    assert m.max_delay_s == pytest.approx(2.0, abs=1e-6)
    assert m.delay_s == pytest.approx(0.0, abs=1e-6)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError):
        BacklogMeter(window_s=10.0, bucket_s=20.0)
