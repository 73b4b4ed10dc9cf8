"""The stiction plant (motor.friction_model: stiction): against a tight solve_ivp with
events, an axis that stays put below static friction, and its config rules."""

import math
from pathlib import Path

import can
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from drivers.protocol import profile as p
from drivers.twin.node import TwinNode
from motor_twin.config import ConfigError, load_session
from motor_twin.plant.motor import LinearMotor

from bus_helpers import channel

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
STICTION = ["motor.friction_model=stiction", "motor.static_friction=9", "motor.stribeck_velocity=0.01"]


def _stick_slip_forces(n, ts):
    # 1.5 s of swings that stop the axis and break it away again in both directions (the
    # -5 N cancels the default offset), then square-wave pushes that reverse it without
    # stopping; held per sample (ZOH)
    t = np.arange(n) * ts
    return -5.0 + 13.0 * np.sin(2 * np.pi * 1.5 * t) + 30.0 * np.sign(np.sin(2 * np.pi * 5 * t)) * (t > 1.5)


class _Reference:
    """The same hybrid model, integrated by solve_ivp (DOP853, tight tolerances) with the
    switchings as terminal events: v = 0 while sliding, |F_e| = Fs while stuck."""

    def __init__(self, s):
        m = s.motor
        self.m, self.b, self.fc, self.fs, self.vs = m.mass, m.viscous, m.coulomb, m.static_friction, m.stribeck_velocity
        self.dn = m.offset
        self.amp, self.k = m.ripple.amplitude, 2 * math.pi / m.ripple.period
        self.sines = [(d.amplitude, 2 * math.pi * d.frequency_hz, d.phase) for d in m.disturbances]
        self.x = self.v = 0.0
        self.mode = 0                      # 0 stuck, +1 / -1 sliding direction
        self.counts = {"stick": 0, "breakaway": 0, "reversal": 0}

    def fe(self, t, x, u):
        return (u + self.dn + self.amp * math.sin(self.k * x)
                + sum(a * math.sin(w * t + ph) for a, w, ph in self.sines))

    def advance(self, u, t0, t1):
        opts = dict(method="DOP853", rtol=1e-12, atol=1e-15)
        t = t0
        while t1 - t > 1e-15:
            if self.mode == 0:
                f = self.fe(t, self.x, u)
                if abs(f) > self.fs:
                    self.mode = 1 if f > 0 else -1
                    self.counts["breakaway"] += 1
                    continue
                x = self.x

                def breaks(t, y):
                    return self.fe(t, x, u) ** 2 - self.fs ** 2
                breaks.terminal, breaks.direction = True, 1
                sol = solve_ivp(lambda t, y: [0.0, 0.0], (t, t1), [x, 0.0], events=breaks, **opts)
                if sol.t_events[0].size:
                    t = float(sol.t_events[0][0])
                    self.mode = 1 if self.fe(t, x, u) > 0 else -1
                    self.counts["breakaway"] += 1
                else:
                    t = t1
                continue
            s = self.mode

            def rhs(t, y):
                x, v = y
                fr = s * (self.fc + (self.fs - self.fc) * math.exp(-(v / self.vs) ** 2))
                return [v, (self.fe(t, x, u) - self.b * v - fr) / self.m]

            def stops(t, y):
                return y[1]
            stops.terminal, stops.direction = True, -s
            sol = solve_ivp(rhs, (t, t1), [self.x, self.v], events=stops, **opts)
            if sol.t_events[0].size:
                t = float(sol.t_events[0][0])
                self.x, self.v = float(sol.y_events[0][0][0]), 0.0
                f = self.fe(t, self.x, u)
                if abs(f) <= self.fs:
                    self.mode = 0
                    self.counts["stick"] += 1
                else:
                    self.mode = 1 if f > 0 else -1
                    self.counts["reversal"] += 1
            else:
                t = t1
                self.x, self.v = float(sol.y[0, -1]), float(sol.y[1, -1])


@pytest.mark.parametrize("extra", [
    [],
    # ripple (a force that depends on where the axis sticks) and a sine disturbance (the
    # breakaway falls inside a sample and must be located there)
    ["motor.ripple.amplitude=2.5", "motor.disturbances=[{kind: sine, amplitude: 3, frequency_hz: 7}]"],
])
def test_stick_slip_matches_solve_ivp_with_events(extra):
    s = load_session(None, STICTION + extra)
    ts, n = s.period_s, 4000                               # 2 s
    u = _stick_slip_forces(n, ts)
    plant, ref = LinearMotor(s.motor, s.encoder, ts), _Reference(s)
    worst = 0.0
    for k in range(n):
        plant.advance(u[k], ts)
        ref.advance(u[k], k * ts, (k + 1) * ts)
        worst = max(worst, abs(plant.position_m - ref.x))
    print(f"stick-slip vs solve_ivp: max |dx| {worst:.3g} m, events {plant.stick_slip.counts}")
    counts = plant.stick_slip.counts
    # the scenario really sticks, breaks away and reverses, in the same order as the reference
    assert counts == ref.counts
    assert counts["stick"] >= 3 and counts["breakaway"] >= 3 and counts["reversal"] >= 3
    assert worst < s.encoder.resolution                  # within one encoder increment
    assert worst < 5e-9, f"max position error {worst:.3g} m"   # and in fact by far (0.9 nm measured)


def _disabled_twin(overrides):
    """A twin node, NMT operational, left in 'switch on disabled': zero drive force."""
    ch = channel()
    session = load_session(None, [f"bus.channel={ch}", *overrides])
    bus = can.Bus(interface="virtual", channel=ch)
    twin = TwinNode(bus, session)
    twin.handle(can.Message(arbitration_id=p.NMT_COB, data=[0x01, session.drive.node_id],
                            is_extended_id=False), 0.0)
    return twin, bus, session.period_s


@pytest.mark.parametrize("offset", [5.0, -8.9, 8.99])
def test_disabled_axis_stays_put_below_static_friction(offset):
    """The smooth plant's disabled axis creeps 1-2 mm/s under the 5 N
    offset; with stiction it does not move by a single nanometre under any force < Fs."""
    moved = {}
    for model in ("smooth", "stiction"):
        twin, bus, ts = _disabled_twin(STICTION[1:] + [f"motor.friction_model={model}",
                                                        f"motor.offset={offset}",
                                                        "motor.ripple.amplitude=0.005"])
        try:
            assert twin.nmt_state == p.NMT_OPERATIONAL
            assert twin.state != p.OPERATION_ENABLED
            for k in range(1, 4001):                      # 2 s of SYNCs
                twin.handle(can.Message(arbitration_id=p.SYNC_COB, data=b"", is_extended_id=False), k * ts)
            assert twin.plant.t_s == pytest.approx(2.0 - ts)   # it did advance its motor (from SYNC 1 on)
            moved[model] = abs(twin.plant.position_m)
        finally:
            bus.shutdown()
    assert moved["stiction"] == 0.0
    assert moved["smooth"] > 1e-4                          # the creep the issue reported


def test_breaks_away_just_above_static_friction_and_sticks_again():
    s = load_session(None, STICTION + ["motor.offset=0"])
    plant = LinearMotor(s.motor, s.encoder, s.period_s)
    for _ in range(200):
        plant.advance(8.999, s.period_s)
    assert plant.position_m == 0.0 and plant.stick_slip.stuck
    plant.advance(9.001, s.period_s)                      # above Fs: it goes
    assert plant.velocity_m_s > 0.0 and not plant.stick_slip.stuck
    for _ in range(200):                                  # back below Coulomb: it stops
        plant.advance(5.0, s.period_s)
    assert plant.stick_slip.stuck and plant.velocity_m_s == 0.0
    x = plant.position_m
    assert x > 0.0
    for _ in range(200):                                  # and holds there, below Fs
        plant.advance(-8.5, s.period_s)
    assert plant.position_m == x


def test_stiction_config_rules():
    with pytest.raises(ConfigError, match="motor.static_friction: 5 N is below motor.coulomb 6.25 N"):
        load_session(None, ["motor.friction_model=stiction", "motor.static_friction=5"])
    load_session(None, ["motor.static_friction=5"])       # smooth: the key is not used
    with pytest.raises(ConfigError, match="motor.friction_model: 'lugre' is not allowed"):
        load_session(None, ["motor.friction_model=lugre"])
    with pytest.raises(ConfigError, match="motor.stribeck_velocity: 0 is out of range"):
        load_session(None, ["motor.stribeck_velocity=0"])
    with pytest.raises(ConfigError, match="rigid only"):
        load_session(CONFIGS / "electrical.yaml", ["motor.friction_model=stiction"])


def test_closed_loop_under_stiction_what_the_readme_says():
    """configs/stiction.yaml in-process: DIARC keeps the best e_rms; IARC's estimates take
    the Stribeck excess the smooth model lacks as more Coulomb and less viscous."""
    from motor_twin.runtime.session import run_session

    s = load_session(CONFIGS / "stiction.yaml")
    rep = {k: run_session(s, k).report for k in ("diarc", "iarc")}
    assert rep["diarc"]["metrics"]["e_rms_m"] < rep["iarc"]["metrics"]["e_rms_m"] < 2.5e-6
    _, viscous, coulomb, _ = rep["iarc"]["parameters"]["final"]
    assert coulomb - s.motor.coulomb > 0.1 and s.motor.viscous - viscous > 0.1
    assert coulomb < s.motor.static_friction
    mass, viscous, coulomb, offset = rep["diarc"]["parameters"]["final"]
    assert abs(viscous / s.motor.viscous - 1) < 0.01 and abs(coulomb / s.motor.coulomb - 1) < 0.01
    assert abs(mass / s.motor.mass - 1) < 0.01 and abs(offset - s.motor.offset) < 0.05


def test_the_stribeck_fall_is_exps_own_float_on_both_sides_of_the_skipped_call():
    """The sliding friction takes exp(-(v / v_s)^2) without calling exp where exp gives 0.0
    (a fast move): the friction a fast or a slow axis feels is the very float exp gives, so
    skipping the call changes no position, on either side of where it is skipped."""
    from motor_twin.plant.layout import P_COUL, P_DFS, P_INV_STRIBECK, P_VISC, plant_arrays
    from motor_twin.plant.stiction_step import STRIBECK_ZERO, sliding_friction, stribeck_decay

    edge = math.sqrt(STRIBECK_ZERO)
    ys = np.concatenate([np.linspace(0.0, 2.0 * edge, 20001),        # rest to twice the edge
                         np.linspace(edge - 2.0, edge + 0.5, 250001),  # where exp reaches 0.0
                         [edge, np.nextafter(edge, 0.0), np.nextafter(edge, 99.0), 1e3, 1e200, math.inf]])
    ys = np.concatenate([ys, -ys])
    differ = [y for y in ys.tolist() if stribeck_decay(y) != math.exp(-y * y)]
    assert differ == []
    s = load_session(None, STICTION)
    par = plant_arrays(s.motor, s.encoder)[0]
    for v in (-1.0, -0.05, -0.004, 0.0, 0.003, 0.2735, 0.2736, 2.0):
        for direction in (-1.0, 1.0):
            y = v * par[P_INV_STRIBECK]
            want = par[P_VISC] * v + direction * (par[P_COUL] + par[P_DFS] * math.exp(-y * y))
            assert sliding_friction(par, v, direction) == want
