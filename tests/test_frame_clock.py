"""FrameClock: the live loop keeps real time (analytic cases with a synthetic clock)."""
import pytest

from addon.core.frame_clock import FrameClock

STEP = 1.0 / 30.0


def test_on_time_ticks_give_one_step_each():
    clock = FrameClock(STEP)
    assert clock.advance(0.0) == 0  # the first call only starts the clock
    assert [clock.advance(k * STEP) for k in range(1, 61)] == [1] * 60


def test_late_ticks_catch_up_so_steps_match_elapsed_time():
    clock = FrameClock(STEP)
    clock.start(0.0)
    # A timer that fires every 50 ms (Blender busy): 1.5 steps per tick on average.
    total = sum(clock.advance(k * 0.05) for k in range(1, 121))  # 6 s
    assert total == int(6.0 / STEP + 1e-9) == 180
    assert clock.dropped_s == 0.0


def test_a_long_stall_is_capped_and_the_dropped_time_reported():
    clock = FrameClock(STEP, max_steps=4)
    clock.start(0.0)
    assert clock.advance(1.0) == 4  # 30 steps owed, 4 run
    assert clock.dropped_s == pytest.approx(26 * STEP)
    assert clock.advance(1.0 + STEP) == 1  # and then back on time, not 26 steps behind


def test_fractions_carry_over_and_time_never_runs_backwards():
    clock = FrameClock(STEP)
    clock.start(10.0)
    assert clock.advance(10.0 + 0.6 * STEP) == 0
    assert clock.advance(10.0 + 1.2 * STEP) == 1  # 0.6 + 0.6 carried
    assert clock.advance(9.0) == 0  # a clock that went back owes nothing


def test_bad_settings_are_refused():
    with pytest.raises(ValueError):
        FrameClock(0.0)
    with pytest.raises(ValueError):
        FrameClock(STEP, max_steps=0)
