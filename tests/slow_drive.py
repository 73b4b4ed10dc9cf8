"""A SYNC-paced drive that times heartbeats by the wall clock, the way a HIL plant simulator does.

Its plant moves one cycle period per SYNC (lockstep), but each SYNC costs it 12 ms of wall
time (a slow model), and its heartbeat consumer (0x1016, written by the master) runs on
``time.monotonic`` alone, as CiA 301 defines it: a SYNC does not count as a heartbeat. So
a master that heartbeats by cycle time only starves it whenever a cycle takes longer than
master.heartbeat_ms over the cycles per heartbeat.

Run as ``python slow_drive.py URL REPORT`` on python-can-remote: it prints one line when it
serves, one per heartbeat event (``heartbeat event: ...`` with the silence it measured), and
writes its stats and those events as JSON to REPORT when it gets SIGTERM.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time

import can

from drivers.protocol import profile as p
from drivers.twin.node import TwinNode
from motor_twin.config import load_session

SYNC_COST_S = 0.012


class SlowWallClockDrive(TwinNode):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.events: list[dict] = []

    def _drive_time(self, now: float) -> float:
        return now                      # serving: the monotonic time the frame was read

    def _wall_silence(self, now: float) -> list:
        return []                       # only its own consumer, which takes no SYNC for a heartbeat

    def _on_sync(self, now: float) -> None:
        time.sleep(SYNC_COST_S)
        super()._on_sync(now)

    def _watch_heartbeats(self, now: float) -> None:
        heard = {cob: seen for cob, (_, seen) in self._consumed.items()}
        before = len(self.heartbeat_losses)
        super()._watch_heartbeats(now)
        for _, node in self.heartbeat_losses[before:]:
            timeout_s = self._consumed[p.HEARTBEAT_BASE + node][0]
            event = {"node": node, "timeout_s": timeout_s, "silence_s": now - heard[p.HEARTBEAT_BASE + node]}
            self.events.append(event)
            print(f"heartbeat event: {json.dumps(event)}", flush=True)


def main(url: str, report: str) -> int:
    session = load_session(None, ["bus.interface=remote", f"bus.channel={url}", "clock=lockstep"])
    bus = can.Bus(interface="remote", channel=url)
    drive = SlowWallClockDrive(bus, session, clock="lockstep")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    print(f"slow drive node {drive.node_id} on {url}", flush=True)
    try:
        drive.serve(stop)
    finally:
        bus.shutdown()
    with open(report, "w") as f:
        json.dump({**drive.stats(), "events": drive.events}, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
