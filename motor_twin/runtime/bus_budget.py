"""The bus budget of a session, checked before it runs: do its cyclic frames fit the bus?

Every frame that comes back each cycle is counted (``cyclic_frames``): the SYNC, each RPDO
and TPDO as the drive's dictionary maps it (in CAN FD frames with ``bus.fd``), and the
heartbeats averaged over the cycles between two of them. Their bus time per cycle, at
worst-case bit stuffing (``motor_twin.runtime.timing``), must leave ``bus.margin_pct`` of
the period free: SDO transfers and EMCY frames are not periodic, and a bus whose cyclic
frames take it all has no time left for them. Over that, the session is refused in one line
naming the load and what would make it fit (``check_bus_budget``).

``budget_of`` takes any list of frames, so a session of several axes is checked by
handing it every node's frames after one SYNC.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.protocol import profile as p
from drivers.protocol.eds import import_eds
from drivers.cia402.pdo_plan import shared_rpdo_length
from drivers.protocol.pdo import default_maps
from motor_twin.config import ConfigError
from motor_twin.runtime.timing import BusTiming

# what a user can choose from when the frames do not fit (bit/s)
STANDARD_BITRATES = (125_000, 250_000, 500_000, 800_000, 1_000_000)
FD_DATA_BITRATES = (2_000_000, 4_000_000, 5_000_000, 8_000_000)


@dataclass(frozen=True)
class CyclicFrame:
    name: str            # "SYNC 0x080", "TPDO1 0x181", "heartbeat 0x77F"
    length: int          # data bytes
    pdo: bool            # a PDO: in a CAN FD frame on an FD bus (the rest stay classical)
    per_cycle: float     # how many go out per cycle on average (1 for SYNC and PDOs)


def cyclic_frames(session) -> list[CyclicFrame]:
    """One axis: SYNC, the drive's enabled RPDOs and TPDOs (from its EDS), the master's
    and the drive's heartbeats."""
    return cyclic_frames_of([session])


def check_shared_rpdo(sessions) -> None:
    """bus.shared_rpdo with several axes: their RPDO must fit one frame (8 bytes classical)
    and one mapping (8 entries: the drive's own two and a 4-byte dummy over each other part,
    24 bytes in a CAN FD frame); a ConfigError in one line otherwise."""
    first = sessions[0]
    if not (first.bus.shared_rpdo and len(sessions) > 1):
        return
    length, fits = shared_rpdo_length(len(sessions)), (24 if first.bus.fd else 8)
    if length > fits:
        raise ConfigError(f"bus.shared_rpdo: {len(sessions)} axes need {length} bytes in one RPDO, more than "
                          f"{'a mapping of 8 entries carries (24)' if first.bus.fd else 'a classical CAN frame carries (8)'}; "
                          + ("at most 6 axes" if first.bus.fd else "at most 2 axes, or bus.fd: true (up to 6)"))


def cyclic_frames_of(sessions, shared_rpdo: bool | None = None) -> list[CyclicFrame]:
    """Every node of one bus together: one SYNC, each drive's enabled RPDOs and TPDOs (from
    its EDS), the master's one heartbeat and each drive's own. With several axes and
    ``shared_rpdo`` (default: ``bus.shared_rpdo``) the RPDOs are one frame for all of them,
    4 bytes each (``pdo_plan.shared_rpdo_length``)."""
    first = sessions[0]
    shared = (first.bus.shared_rpdo if shared_rpdo is None else shared_rpdo) and len(sessions) > 1
    if shared_rpdo is None:
        check_shared_rpdo(sessions)
    frames = [CyclicFrame(f"SYNC 0x{p.SYNC_COB:03X}", 0, False, 1.0)]
    if shared:
        frames.append(CyclicFrame(f"RPDO1 0x{p.RPDO1_BASE + first.drive.node_id:03X} shared",
                                  shared_rpdo_length(len(sessions)), True, 1.0))
    for session in sessions:
        od = import_eds(session.drive.eds, session.drive.node_id)
        for kind in ("TPDO",) if shared else ("RPDO", "TPDO"):
            frames += [CyclicFrame(f"{m.name} 0x{m.cob_id:03X}", m.dlc, True, 1.0)
                       for m in default_maps(od, kind) if m.enabled]
    period_ms = first.period_s * 1e3
    heartbeats = [(first.master.node_id, first.master.heartbeat_ms)]
    heartbeats += [(s.drive.node_id, s.drive.heartbeat_ms) for s in sessions]
    frames += [CyclicFrame(f"heartbeat 0x{p.HEARTBEAT_BASE + node:03X}", 1, False, min(1.0, period_ms / every_ms))
               for node, every_ms in heartbeats if every_ms]
    return frames


@dataclass(frozen=True)
class Budget:
    frames: tuple[CyclicFrame, ...]
    period_s: float
    timing: BusTiming            # worst-case stuffing: what the check stands on
    model: BusTiming             # the session's timing model (bus.worst_case_stuffing), what it prints
    margin_pct: float

    def cycle_time_s(self, timing: BusTiming | None = None) -> float:
        t = timing or self.timing
        return sum(f.per_cycle * t.frame_time_s(f.length, f.pdo and t.fd) for f in self.frames)

    @property
    def worst_pct(self) -> float:
        return 100.0 * self.cycle_time_s() / self.period_s

    @property
    def load_pct(self) -> float:
        """The load as the session's timing model counts it (what the bus line prints)."""
        return 100.0 * self.cycle_time_s(self.model) / self.period_s

    @property
    def limit_pct(self) -> float:
        return 100.0 - self.margin_pct

    @property
    def fits(self) -> bool:
        return self.worst_pct <= self.limit_pct + 1e-9

    def lines(self) -> list[str]:
        """The budget, frame by frame, for ``motor-twin check``."""
        t = self.timing
        out = [f"bus budget: {1.0 / self.period_s:g} Hz on {t.describe()}, per {self.period_s * 1e6:g} us "
               f"cycle at worst-case bit stuffing"]
        for f in self.frames:
            fd = f.pdo and t.fd
            each_us = t.frame_time_s(f.length, fd) * 1e6
            how = "" if f.per_cycle == 1.0 else f", {f.per_cycle:.3g} per cycle"
            out.append(f"  {f.name:<16} {'FD' if fd else 'classical':<9} {f.length:>2} B  "
                       f"{each_us:6.1f} us{how}")
        nominal = "" if self.model.worst_case else f" ({self.load_pct:.1f} % without stuff bits)"
        out.append(f"  cyclic frames {self.cycle_time_s() * 1e6:.1f} us = {self.worst_pct:.1f} %{nominal}")
        out.append(f"  limit {self.limit_pct:g} % (bus.margin_pct {self.margin_pct:g} kept for SDO and EMCY): "
                   f"{'fits' if self.fits else 'does not fit'}")
        return out


def budget_of(frames, period_s: float, bus_cfg, fd: bool | None = None, bitrate: int | None = None,
              data_bitrate: int | None = None) -> Budget:
    """The budget of ``frames`` each ``period_s`` on the configured bus, or on the same bus
    with another ``bitrate``, CAN FD on or off (``fd``) or another ``data_bitrate``."""
    fd = bus_cfg.fd if fd is None else fd
    bitrate = bitrate or bus_cfg.bitrate
    data = (data_bitrate or bus_cfg.data_bitrate) if fd else None
    return Budget(tuple(frames), period_s, BusTiming(bitrate, True, data),
                  BusTiming(bitrate, bus_cfg.worst_case_stuffing, data), bus_cfg.margin_pct)


def _as_list(session_or_sessions) -> list:
    if isinstance(session_or_sessions, (list, tuple)):
        return list(session_or_sessions)
    return [session_or_sessions]


def session_budget(session_or_sessions) -> Budget:
    """The budget of one session, or of several axes' sessions on one bus together."""
    sessions = _as_list(session_or_sessions)
    return budget_of(cyclic_frames_of(sessions), sessions[0].period_s, sessions[0].bus)


def check_bus_budget(session_or_sessions) -> Budget:
    """The budget of one session, or of several axes on one bus together; a ConfigError
    (one line: the load, the ways out) when it does not fit."""
    sessions = _as_list(session_or_sessions)
    budget = session_budget(sessions)
    if not budget.fits:
        raise ConfigError(refusal(sessions[0], budget, len(sessions), sessions))
    return budget


def refusal(session, budget: Budget, axes: int = 1, sessions=None) -> str:
    bus = session.bus
    worst = "" if bus.worst_case_stuffing else f" ({budget.worst_pct:.1f} % at worst-case bit stuffing)"
    whose = "one cycle's frames" if axes == 1 else f"one cycle's frames of {axes} nodes"
    text = (f"bus budget: at rate_hz {session.rate_hz:g} {whose} load the {budget.timing.describe()} "
            f"bus to {budget.load_pct:.1f} %{worst}, over the {budget.limit_pct:g} % that bus.margin_pct "
            f"{budget.margin_pct:g} leaves for them")
    return f"{text}; ways out: {', '.join(ways_out(session, budget, sessions))}"


def ways_out(session, budget: Budget, sessions=None) -> list[str]:
    """What would make the frames fit, each with the load it gives: a lower rate, a higher
    bitrate (below 1 Mbit/s), several axes' targets in one RPDO (``sessions``: the axes of
    the bus), CAN FD or a faster data phase."""
    bus, frames = session.bus, budget.frames
    out = []
    limit = budget.limit_pct / 100.0
    t = budget.timing
    fixed = sum(f.per_cycle * t.frame_time_s(f.length, f.pdo and t.fd) for f in frames if f.per_cycle < 1.0)
    per_cycle = budget.cycle_time_s() - fixed
    # the heartbeats' share does not fall with the rate: rate <= (limit - their share) / the rest
    heartbeat_share = fixed / budget.period_s
    if per_cycle > 0 and limit > heartbeat_share:
        top_hz = int((limit - heartbeat_share) / per_cycle)
        if top_hz >= 1:
            out.append(f"rate_hz {top_hz} or lower")
    for bitrate in STANDARD_BITRATES:
        if bitrate > bus.bitrate:
            b = budget_of(frames, budget.period_s, bus, bitrate=bitrate)
            if b.fits:
                out.append(f"bus.bitrate {bitrate} ({b.worst_pct:.1f} %)")
                break
    if sessions is not None and len(sessions) > 1 and not bus.shared_rpdo \
            and shared_rpdo_length(len(sessions)) <= (24 if bus.fd else 8):
        b = budget_of(cyclic_frames_of(sessions, shared_rpdo=True), budget.period_s, bus)
        if b.fits:
            out.append(f"several axes' targets in one RPDO (bus.shared_rpdo: true: {b.worst_pct:.1f} %)")
    for data_bitrate in FD_DATA_BITRATES:
        if bus.fd and data_bitrate <= bus.data_bitrate:
            continue
        b = budget_of(frames, budget.period_s, bus, fd=True, data_bitrate=data_bitrate)
        if b.fits:
            if bus.fd:
                out.append(f"a faster data phase, bus.data_bitrate {data_bitrate} ({b.worst_pct:.1f} %)")
            else:
                out.append(f"CAN FD (bus.fd: true with bus.data_bitrate {data_bitrate}: {b.worst_pct:.1f} %)")
            break
    if not out:
        out.append("fewer cyclic frames: a longer period or a faster bus")
    return out
