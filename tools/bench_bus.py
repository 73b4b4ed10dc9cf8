#!/usr/bin/env python3
"""Bus benchmarks, printed as ratios measured in this one command.

1. Lockstep, default session (DIARC, 2 kHz, 1 Mbit/s), three ways in one command: in
   process (no bus), over the in-process bus (master and twin as nodes), and across two
   processes (`motor-twin drive --clock lockstep` over python-can-remote on loopback):
   cycles per second, x real time, and each one's ratio to the in-process loop. The
   cross-process run also checks that its figures equal the in-process bus run's.
   The cross-process run goes over both python-can-remote and the tcp interface, with the
   per-cycle cost split into the control step, the transport's round trip and the rest.
2. The cyclic PDO path: canopen's PDO classes (RemoteNode.rpdo[1] variables + transmit)
   against the hand-encoded struct path the master uses, per frame.
3. Several nodes on one bus, lockstep (800 Hz, so three default axes fit classic CAN): one,
   two and three axes over the in-process bus (one master, one SYNC per cycle, the twin nodes
   served together), cycles per second and axis-cycles per second, each beside the one-axis
   figures (over the bus and in process).
4. Realtime closed loop over the bus at 1 kHz and 2 kHz: hybrid sleep-then-spin clock next
   to a plain time.sleep loop, same session, same command: p50 / p99 / max lateness,
   cycles more than 100 us late, missed cycles, and the spin margin the hybrid clock
   settled on (it follows the OS's oversleep).

    .venv/bin/python tools/bench_bus.py               # 60 s per realtime run (4 runs)
    .venv/bin/python tools/bench_bus.py --seconds 10  # shorter
    .venv/bin/python tools/bench_bus.py --axes-only   # section 3 alone
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import canopen  # noqa: E402

from drivers.base import DriveFault  # noqa: E402
from drivers.protocol.frame import Frame  # noqa: E402
from drivers.transport import InProcessBus  # noqa: E402
from drivers.protocol.eds import twin_eds_path  # noqa: E402
from motor_twin.config import load_session  # noqa: E402
from motor_twin.runtime.hil import run_over_bus  # noqa: E402
from motor_twin.runtime.session import run_session  # noqa: E402

# The default gains are tuned for 2 kHz; at 1 kHz they limit-cycle, so the 1 kHz runs use gains
# that are stable there (the figure measured is the clock, not the controller).
GAINS_1KHZ = ["controller.k1=150", "controller.k2=500", "controller.gamma_d=50000"]


def lockstep(repeats: int) -> None:
    s = load_session(None, ["bus.channel=bench_lockstep"])
    bus, direct = [], []
    for _ in range(repeats):                 # alternated, so a slow phase of the host hits both
        r = run_over_bus(s).report
        bus.append(r["loop"]["cycles"] / r["wall_s"])
        r = run_session(s).report
        direct.append(r["loop"]["cycles"] / r["wall_s"])
    b, d = statistics.median(bus), statistics.median(direct)
    print(f"lockstep in process          : {d:8.0f} cycles/s = {d / s.rate_hz:5.1f} x real time at "
          f"{s.rate_hz:g} Hz (median of {repeats})")
    print(f"lockstep over in-process bus : {b:8.0f} cycles/s = {b / s.rate_hz:5.1f} x real time; "
          f"bus / in-process = {b / d:.2f} (target >= 10 x)")
    across_processes(s, d)


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _wait_listening(port: int) -> None:
    import socket

    deadline = time.monotonic() + 20
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            if time.monotonic() > deadline:
                raise SystemExit(f"bench_bus: nothing listens on 127.0.0.1:{port}") from None
            time.sleep(0.05)


def _echo(interface: str, channel: str, rounds: int, ready) -> None:
    """The other end of a round trip: a TPDO-sized answer to every SYNC, nothing else."""
    import can

    bus = can.Bus(interface=interface, channel=channel)
    ready.set()
    for _ in range(rounds):
        while True:
            msg = bus.recv(10)
            if msg is None:
                return
            if msg.arbitration_id == 0x80:
                break
        bus.send(can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False))
    bus.shutdown()


def _round_trip_us(interface: str, channel: str, rounds: int = 2000) -> float:
    """SYNC out, an 8-byte answer back from another process: the transport alone, per cycle."""
    import multiprocessing

    import can

    ready = multiprocessing.Event()
    peer = multiprocessing.Process(target=_echo, args=(interface, channel, rounds + 100, ready), daemon=True)
    peer.start()
    ready.wait(20)
    bus = can.Bus(interface=interface, channel=channel)
    sync = can.Message(arbitration_id=0x80, data=b"", is_extended_id=False)

    def trips(n):
        for _ in range(n):
            bus.send(sync)
            while (msg := bus.recv(10)) is not None and msg.arbitration_id != 0x181:
                pass
    trips(100)                                   # connections and caches warm
    t0 = time.perf_counter()
    trips(rounds)
    us = (time.perf_counter() - t0) / rounds * 1e6
    bus.shutdown()
    peer.join(10)
    return us


def across_processes(s, direct_rate: float) -> None:
    """The twin in a second process (`motor-twin drive --clock lockstep`), lockstep, over the
    two cross-process buses: python-can-remote (a websocket to a relay process on 127.0.0.1)
    and the tcp interface (drivers/tcp_bus.py: the drive is the hub, one hop a frame). Per
    cycle: the whole cycle, the master's control step, the transport's round trip alone
    (measured apart in the same command), and the rest (both nodes' frame handling, the
    drive's plant step, the master's waits)."""
    import subprocess

    ref = run_over_bus(s).report
    print("lockstep across processes (the twin in its own process); per cycle, us:")
    print(f"  {'bus':<26} {'cycles/s':>8} {'x real':>6} {'/ in-proc':>9} {'cycle':>6} {'control':>7} "
          f"{'round trip':>10} {'rest':>6}")
    same_as = []
    for interface in ("remote", "tcp"):
        port = _free_port()
        procs = []
        try:
            if interface == "remote":
                channel = f"ws://127.0.0.1:{port}/"
                procs.append(subprocess.Popen([sys.executable, "-m", "can_remote", "--interface=virtual",
                                               f"--channel=bench_{port}", "--host", "127.0.0.1", f"--port={port}"],
                                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
                _wait_listening(port)
                trip_us = _round_trip_us(interface, channel)
            else:
                channel = f"127.0.0.1:{_free_port()}"
                trip_us = _round_trip_us(interface, channel)     # a hub of its own, gone before the drive's
                channel = f"127.0.0.1:{port}"
            procs.append(subprocess.Popen([sys.executable, "-m", "motor_twin.cli", "drive", "--clock", "lockstep",
                                           "--set", f"bus.interface={interface}", "--set", f"bus.channel={channel}"],
                                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True))
            procs[-1].stdout.readline()                                # "twin drive node 1 on ..."
            there = load_session(None, ["drive.kind=cia402", f"bus.interface={interface}", f"bus.channel={channel}"])
            r = run_over_bus(there).report
        finally:
            for proc in reversed(procs):
                proc.terminate()
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
        rate = r["loop"]["cycles"] / r["wall_s"]
        cycle_us, control_us = 1e6 / rate, r["loop"]["compute_p50_us"]
        same = r["metrics"] == ref["metrics"] and r["parameters"]["final"] == ref["parameters"]["final"]
        label = "python-can-remote" if interface == "remote" else "tcp (drivers/tcp_bus.py)"
        print(f"  {label:<26} {rate:8.0f} {rate / s.rate_hz:6.2f} {rate / direct_rate:9.3f} {cycle_us:6.0f} "
              f"{control_us:7.1f} {trip_us:10.0f} {cycle_us - control_us - trip_us:6.0f}")
        same_as.append(f"{interface} {'yes' if same else 'NO'}")
    print(f"  figures identical to the in-process bus run: {', '.join(same_as)}")
    print("  (target: tcp >= 1 x real time; control: the master's control step, p50; round trip: SYNC out,")
    print("   an 8-byte answer back, measured apart; rest: frame handling at both ends, the drive's plant step)")


def pdo_path(n: int = 20000) -> None:
    ch = "bench_pdo"
    tx = InProcessBus(ch, virtual_time=True)
    rx = InProcessBus(ch, virtual_time=True)
    net = canopen.Network(tx)
    node = net.add_node(1, twin_eds_path())
    node.rpdo.read(from_od=True)
    pdo = node.rpdo[1]
    target, control = pdo["Target torque"], pdo["Controlword"]
    t0 = time.perf_counter()
    for i in range(n):
        control.raw = 0x0F
        target.raw = i % 1000
        pdo.transmit()
        rx.recv(0)
    canopen_us = (time.perf_counter() - t0) / n * 1e6
    import struct

    st = struct.Struct("<Hhi")
    t0 = time.perf_counter()
    for i in range(n):
        tx.send(Frame(0x201, st.pack(0x0F, i % 1000, 0)))
        rx.recv(0)
    struct_us = (time.perf_counter() - t0) / n * 1e6
    print(f"RPDO encode+send+recv : canopen PDO classes {canopen_us:6.1f} us/frame, hand-encoded struct "
          f"{struct_us:5.1f} us/frame (canopen / struct = {canopen_us / struct_us:.1f})")
    tx.shutdown()
    rx.shutdown()


def realtime(seconds: float) -> None:
    print(f"realtime closed loop over the in-process bus, {seconds:g} s per run "
          f"(this is a VM: stalls of ms happen; compare the two methods, not absolutes)")
    print(f"{'rate':>6} {'method':>7} {'p50 us':>8} {'p99 us':>8} {'max us':>8} {'>100us':>7} {'missed':>7} "
          f"{'spin us':>8}")
    for rate in (1000, 2000):
        extra = GAINS_1KHZ if rate == 1000 else []
        s = load_session(None, ["clock=realtime", f"rate_hz={rate}", f"duration_s={seconds}",
                                f"bus.channel=bench_rt_{rate}", *extra,
                                # the clock is measured, not the drive: a VM stall longer than
                                # the default watchdog (10 ms at 2 kHz) must not end the run
                                "drive.watchdog_cycles=1000"])
        got = {}
        for method in ("hybrid", "sleep"):
            try:
                c = run_over_bus(s, clock_method=method).report["clock"]
            except DriveFault as exc:          # a host too loaded for the rate: say so, go on
                print(f"{rate:>6} {method:>7} the run ended in a drive fault ({exc}); the host is too busy")
                break
            got[method] = c
            print(f"{rate:>6} {method:>7} {c['late_p50_us']:8.1f} {c['late_p99_us']:8.1f} {c['late_max_us']:8.0f} "
                  f"{c['late_over_100us']:7d} {c['missed']:7d} {c.get('spin_us', 0.0):8.0f}")
        if len(got) < 2:
            continue
        h, p = got["hybrid"], got["sleep"]
        fewer = p["late_over_100us"] / max(h["late_over_100us"], 1)
        print(f"{rate:>6}   ratio: p50 sleep / hybrid = {p['late_p50_us'] / max(h['late_p50_us'], 1e-3):.0f} x, "
              f"cycles > 100 us late: {fewer:.1f} x fewer with hybrid (targets: hybrid p50 <= 10 us, >= 5 x fewer)")


def _axes_cycles_per_s(sessions) -> float:
    """The multi-axis lockstep loop over the in-process bus (read every axis, compute every
    command, write every axis), timed; cycles per second of wall time."""
    from contextlib import ExitStack

    from motor_twin.control.registry import build_controller
    from motor_twin.control.trajectory import default_trajectory, session_cycles
    from motor_twin.runtime.drives import open_drives

    ctrls = [build_controller(s, default_trajectory(s), None) for s in sessions]
    n = session_cycles(sessions[0], default_trajectory(sessions[0]))
    ts = sessions[0].period_s
    with ExitStack() as stack:
        drives = [stack.enter_context(setup.drive) for setup in open_drives(sessions, stack)]
        pairs = list(zip(drives, ctrls))
        t0 = time.perf_counter()
        for k in range(n):
            t = k * ts
            states = [d.read(t) for d in drives]
            commands = [c.step(t, x, f) for c, (x, f) in zip(ctrls, states)]
            for (d, c), u in zip(pairs, commands):
                d.write(u, c.track.xd)
        wall_s = time.perf_counter() - t0
    return n / wall_s


def several_axes(repeats: int) -> None:
    import dataclasses

    rate = ["rate_hz=800", "duration_s=2.0", *GAINS_1KHZ]
    base = load_session(None, rate)
    reports = [run_session(base).report for _ in range(repeats)]
    direct = statistics.median(r["loop"]["cycles"] / r["wall_s"] for r in reports)
    rates = {}
    for axes in (1, 2, 3):
        runs = []
        for r in range(repeats):          # each on a channel of its own
            s = dataclasses.replace(base, bus=dataclasses.replace(base.bus, channel=f"bench_axes_{axes}_{r}"))
            sessions = [dataclasses.replace(s, drive=dataclasses.replace(s.drive, node_id=i + 1)) for i in range(axes)]
            runs.append(_axes_cycles_per_s(sessions))
        rates[axes] = statistics.median(runs)
    one = rates[1]
    print(f"several axes, lockstep over the in-process bus, {base.rate_hz:g} Hz (median of {repeats}); "
          f"one axis in process: {direct:.0f} cycles/s")
    for axes, c in rates.items():
        print(f"  {axes} {'axes' if axes > 1 else 'axis'}: {c:8.0f} cycles/s = {c / base.rate_hz:5.1f} x real time, "
              f"{axes * c:8.0f} axis-cycles/s; cycles / one axis's = {c / one:.2f}, "
              f"axis-cycles / one axis's = {axes * c / one:.2f}, cycles / in process = {c / direct:.3f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="duration of each realtime run (default 60)")
    ap.add_argument("--repeats", type=int, default=3, help="lockstep repetitions (median)")
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--axes-only", action="store_true", help="only the several-axes lockstep figures")
    args = ap.parse_args()
    if args.axes_only:
        several_axes(args.repeats)
        return 0
    lockstep(args.repeats)
    several_axes(args.repeats)
    pdo_path()
    if not args.skip_realtime:
        realtime(args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
