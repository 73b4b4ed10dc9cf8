"""The loop that serves twin nodes from a bus until told to stop: one node
(``TwinNode.serve``) or several behind one reader (``TwinGroup.serve``)."""

from __future__ import annotations

import threading
import time

DRAIN_AT_MOST = 10000            # frames read at once before a master is judged silent


def serve_nodes(nodes, handle, stop: threading.Event, tick_s: float, wall_clock_consumer: bool) -> None:
    """Read the nodes' bus until ``stop`` is set, handing each frame to ``handle`` at the
    local monotonic time it was read, and let time pass without frames for every node
    (``tick``). ``wall_clock_consumer``: see ``TwinNode.serve``. A node whose bus went down
    raises it here, after every node has had its tick."""
    recv, clock = nodes[0].bus.recv, time.monotonic
    for node in nodes:
        node._bus_down = None
        node._wall_watch = wall_clock_consumer and node.clock == "lockstep"
    while not stop.is_set():
        msg = recv(tick_s)
        now = clock()
        if msg is not None:
            handle(msg, now)
        if any(n._wall_watch and n._consumed and n._wall_silence(now) for n in nodes):
            # before the master is judged silent, what queued up while this process was not
            # running (a busy core) is read: a heartbeat waiting there is a live master
            for _ in range(DRAIN_AT_MOST):
                msg = recv(0)
                if msg is None:
                    break
                handle(msg, clock())
            now = clock()
        for node in nodes:
            node.tick(now)
        for node in nodes:
            if node._bus_down is not None:
                raise node._bus_down
