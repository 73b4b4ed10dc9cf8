"""The realtime clock's bookkeeping, with a fake time source (no timed assertions)."""

import pytest

from motor_twin.runtime.clock import LockstepClock, RealtimeClock


class FakeTime:
    def __init__(self):
        self.t = 0.0
        self.sleeps = []

    def now(self):
        self.t += 1e-6                # every reading of the clock costs 1 us
        return self.t

    def sleep(self, dt):
        self.sleeps.append(dt)
        self.t += dt + 80e-6          # the OS oversleeps by 80 us


def test_hybrid_wait_sleeps_short_of_the_deadline_then_spins_to_it():
    ft = FakeTime()
    clock = RealtimeClock("hybrid", spin_s=150e-6, now=ft.now, sleep=ft.sleep)
    clock.start(1e-3, 10)
    assert clock.wait(0) == 0
    assert ft.sleeps == [pytest.approx(1e-3 - 150e-6, abs=3e-6)]
    assert 0.0 <= clock.lateness_s()[0] <= 2e-6


def test_plain_sleep_is_late_by_the_oversleep():
    ft = FakeTime()
    clock = RealtimeClock("sleep", now=ft.now, sleep=ft.sleep)
    clock.start(1e-3, 10)
    clock.wait(0)
    assert clock.lateness_s()[0] == pytest.approx(80e-6, abs=3e-6)
    assert clock.stats()["late_over_100us"] == 0


def test_missed_cycles_are_skipped_and_counted_not_run_in_a_burst():
    ft = FakeTime()
    clock = RealtimeClock("hybrid", now=ft.now, sleep=ft.sleep)
    clock.start(1e-3, 100)
    assert clock.wait(0) == 0
    ft.t += 3.5e-3                    # a 3.5 ms stall (hypervisor) during cycle 0
    k = clock.wait(1)
    # now ~4.5 ms: deadlines 2, 3 and 4 ms are half a period gone or more (skipped); cycle 4
    # runs at its own deadline, 5 ms, not 0.5 ms late under cycle 3's time
    assert k == 4 and clock.missed == 3
    assert 0.0 <= clock.lateness_s()[1] <= 5e-6
    assert clock.stats()["missed"] == 3 and clock.stats()["cycles"] == 2


def test_a_cycle_late_by_less_than_half_a_period_runs_late_as_itself():
    ft = FakeTime()
    clock = RealtimeClock("hybrid", now=ft.now, sleep=ft.sleep)
    clock.start(1e-3, 100)
    clock.wait(0)
    ft.t += 1.4e-3                    # cycle 1's deadline (2 ms) is 0.4 ms gone
    assert clock.wait(1) == 1 and clock.missed == 0
    assert clock.lateness_s()[1] == pytest.approx(0.4e-3, abs=5e-6)


def test_a_stall_inside_the_sleep_skips_to_the_cycle_of_now():
    """The OS wakes the loop 4.2 ms late from a cycle's sleep (a VM stall): that cycle's time
    has gone, so the clock hands out the cycle whose time it is now, counted as missed (run
    under its own time, over the bus, the axis was sampled 4 ms later than the controller
    thought: 4 mm of false error at 1 m/s)."""
    ft = FakeTime()
    clock = RealtimeClock("sleep", now=ft.now, sleep=ft.sleep)
    clock.start(5e-4, 100)
    assert clock.wait(0) == 0
    stall = ft.sleep

    def stalled(dt):
        stall(dt)
        ft.t += 4.2e-3 - 80e-6              # this sleep ends 4.2 ms past its deadline

    ft.sleep = stalled
    clock._sleep = stalled
    k = clock.wait(1)
    assert k == 1 + 8 and clock.missed == 8                  # 4.2 ms: the nearest deadline is 8 on
    assert 0.0 <= clock.lateness_s()[1] < 2.5e-4             # less than half a period late


def test_lockstep_never_waits():
    clock = LockstepClock()
    clock.start(5e-4, 3)
    assert [clock.wait(k) for k in range(3)] == [0, 1, 2] and clock.stats() == {}


def test_the_loop_runs_with_everything_built_before_it_frozen_out_of_the_collector():
    """A full collection walks every object; frozen, the run's set-up (tens of thousands of
    objects) is not walked in the middle of a realtime run. Unfrozen again afterwards."""
    import gc

    from drivers.direct import DirectDrive
    from motor_twin.config import load_session
    from motor_twin.runtime.drives import build_plant
    from motor_twin.runtime.session import run_session

    session = load_session(None, ["duration_s=0.01"])
    frozen = []

    class WatchingDrive(DirectDrive):
        def read(self, t_s):
            frozen.append(gc.get_freeze_count())
            return super().read(t_s)

    plant = build_plant(session)
    run_session(session, drive=WatchingDrive(plant, session.period_s))
    assert frozen and min(frozen) > 1000
    assert gc.get_freeze_count() == 0


class OversleepingTime(FakeTime):
    def __init__(self, oversleep_s):
        super().__init__()
        self.oversleep_s = oversleep_s

    def sleep(self, dt):
        self.sleeps.append(dt)
        self.t += dt + self.oversleep_s


def test_hybrid_margin_grows_to_what_the_os_oversleeps_and_is_capped_by_the_period():
    ft = OversleepingTime(300e-6)           # a noisy host: every sleep wakes 300 us late
    clock = RealtimeClock("hybrid", spin_s=150e-6, window=16, guard_s=50e-6, now=ft.now, sleep=ft.sleep)
    clock.start(1e-3, 100)
    for k in range(16):
        clock.wait(k)
    late = clock.lateness_s()
    assert late[:16].min() > 100e-6                             # 150 us of margin is not enough
    assert clock.spin_s == pytest.approx(350e-6, abs=5e-6)      # 300 us oversleep + 50 us guard
    for k in range(16, 32):
        clock.wait(k)
    assert clock.lateness_s()[16:32].max() < 5e-6               # now on time
    assert clock.stats()["spin_us"] == pytest.approx(350, abs=5)

    ft = OversleepingTime(800e-6)           # most of the period: spin at most 60 % of it
    clock = RealtimeClock("hybrid", window=16, now=ft.now, sleep=ft.sleep)
    clock.start(1e-3, 1000)
    k = 0
    while k < 1000 and clock.spin_s < 0.6e-3:
        k = clock.wait(k) + 1                # as the session loop does (skips included)
    assert clock.spin_s == pytest.approx(0.6e-3)


def test_hybrid_margin_stays_at_its_minimum_on_a_quiet_host():
    ft = FakeTime()                          # 80 us oversleep: under the 150 us minimum
    clock = RealtimeClock("hybrid", spin_s=150e-6, window=16, now=ft.now, sleep=ft.sleep)
    clock.start(1e-3, 100)
    for k in range(48):
        clock.wait(k)
    assert clock.spin_s == pytest.approx(150e-6)
    assert clock.lateness_s().max() < 5e-6


def test_hybrid_margin_comes_back_down_when_the_os_calms_down():
    ft = OversleepingTime(300e-6)
    clock = RealtimeClock("hybrid", spin_s=150e-6, window=16, now=ft.now, sleep=ft.sleep)
    clock.start(1e-3, 200)
    for k in range(16):
        clock.wait(k)
    assert clock.spin_s == pytest.approx(350e-6, abs=5e-6)
    ft.oversleep_s = 20e-6
    for k in range(16, 32):
        clock.wait(k)
    assert clock.spin_s == pytest.approx(150e-6)


def test_hybrid_margin_halves_after_a_window_without_sleeps():
    """Cycles whose work leaves less than the margin never sleep, so they say nothing about
    the OS: the margin is lowered instead of holding the core at its cap for good."""
    ft = OversleepingTime(400e-6)
    clock = RealtimeClock("hybrid", spin_s=150e-6, window=16, now=ft.now, sleep=ft.sleep)
    clock.start(0.5e-3, 200)
    for k in range(16):
        clock.wait(k)
    assert clock.spin_s == pytest.approx(300e-6)              # capped: 60 % of 500 us
    for k in range(16, 32):
        clock.wait(k)
        ft.t += 250e-6                                       # 250 us of work: never sleeps now
    assert clock.spin_s == pytest.approx(150e-6)


def test_hybrid_minimum_margin_wins_over_the_cap_at_high_rates():
    ft = OversleepingTime(300e-6)
    clock = RealtimeClock("hybrid", spin_s=150e-6, window=16, now=ft.now, sleep=ft.sleep)
    clock.start(0.2e-3, 200)                                 # 5 kHz: 60 % of the period is 120 us
    k = 0
    while k < 64:
        k = clock.wait(k) + 1
    assert clock.spin_s == pytest.approx(150e-6)


def test_a_callers_own_freeze_is_left_alone_and_a_failed_run_unfreezes():
    import gc

    from motor_twin.config import load_session
    from motor_twin.runtime.session import run_session

    session = load_session(None, ["duration_s=0.01"])
    gc.freeze()
    try:
        before = gc.get_freeze_count()
        run_session(session)
        # a frozen object that dies (its last reference dropped by another thread, say) leaves
        # the count; unfreezing the caller's objects would empty it
        assert gc.get_freeze_count() > before // 2
    finally:
        gc.unfreeze()

    from drivers.base import Drive

    class FailingDrive(Drive):
        def read(self, t_s):
            raise RuntimeError("drive gone")

        def write(self, command, demand_m=None):
            pass

    with pytest.raises(RuntimeError, match="drive gone"):
        run_session(session, drive=FailingDrive())
    assert gc.get_freeze_count() == 0
