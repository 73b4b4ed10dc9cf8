"""Loop health reaches telemetry: bus load per cycle, lateness, drive events (state, faults, EMCY)."""

import numpy as np
import pytest

from drivers.base import DriveFault
from motor_twin.config import load_session
from motor_twin.runtime.clock import RealtimeClock
from motor_twin.runtime.hil import run_over_bus
from motor_twin.telemetry.recorder import Recorder


def test_bus_session_records_bus_load_per_cycle_and_drive_state_events():
    s = load_session(None, ["duration_s=0.5", "bus.channel=loop_health_1"])
    result = run_over_bus(s)
    rec, report = result.recorder, result.report
    load = rec.view("bus_load_pct")
    assert load[0] == 0.0                                     # nothing was sent before cycle 0
    # SYNC + TPDO + RPDO each cycle (269 bits of 500), and the master's 1-byte heartbeat (55
    # bits) in every 20th (10 ms at 2 kHz); the drive's own heartbeat every 100 ms
    levels = np.unique(np.round(load[2:], 1))
    assert set(levels) <= {53.8, 64.8, 75.8}
    assert np.count_nonzero(np.round(load[2:], 1) == 64.8) == pytest.approx(len(load) / 20, abs=6)
    levels_texts = [(lvl, text) for _, lvl, text in rec.events]
    assert levels_texts[0][0] == "INFO" and "operation enabled" in levels_texts[0][1]
    assert levels_texts[-1][0] == "INFO" and "shutdown" in levels_texts[-1][1]


def test_a_drive_fault_becomes_an_emcy_and_a_critical_event(pair_factory):
    pair = pair_factory()
    rec = Recorder(10, ())
    m, ts = pair.master, pair.ts
    m.attach_recorder(rec)
    m.read(0.0)
    m.send_rpdo(0x0F, 5001, 0)                    # above max force 0x6072: the twin faults
    with pytest.raises(DriveFault):
        m.read(ts)
    levels = [lvl for _, lvl, _ in rec.events]
    texts = " | ".join(text for _, _, text in rec.events)
    assert "ERROR" in levels and "EMCY 0x8311" in texts
    assert levels[-1] == "CRITICAL" and "left operation enabled" in texts


def test_realtime_clock_writes_lateness_and_missed_cycles_into_the_recorder():
    from test_clock import FakeTime

    ft = FakeTime()
    clock = RealtimeClock("sleep", now=ft.now, sleep=ft.sleep)
    rec = Recorder(20, ())
    clock.attach_recorder(rec)
    clock.start(1e-3, 20)
    k = clock.wait(0)
    ft.t += 3.5e-3                                # a stall of 3.5 periods
    k = clock.wait(k + 1)
    assert k == 4 and clock.missed == 3          # cycles 1-3 gone by half a period or more
    late = np.frombuffer(rec.channels["lateness_us"], dtype=float)[:clock.count]
    missed = np.frombuffer(rec.channels["missed_cycles"], dtype=float)[:clock.count]
    assert late[0] == pytest.approx(80.0, abs=3.0)           # the fake OS oversleeps by 80 us
    assert list(missed) == [0.0, 3.0]
    assert clock.stats()["late_max_us"] == pytest.approx(late.max())
