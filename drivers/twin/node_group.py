"""Several twin drive nodes on one bus, served by one process: one step per SYNC for all.

Each node is an ordinary :class:`~drivers.twin.node.TwinNode` (its own dictionary, plant,
protections, SDO server, heartbeat). The group is what a rig of several drives on one cable
shares: a frame reaches every node; on a SYNC the group

1. calls ``before_step(plants)`` once, if given (a coupling between the plants, such as a
   gantry beam, acts there before any of them moves),
2. lets every node take the SYNC -- each steps its plant, samples its encoder and builds its
   TPDOs -- with the TPDOs held back,
3. sends them in ascending COB-ID order, the order in which a real bus's arbitration lets
   frames that wait at the same moment go (the lowest identifier wins).

Everything else a node sends (SDO answers, EMCY, heartbeats) leaves as it is made, as a
node's own frames do.
"""

from __future__ import annotations

import threading

from drivers.protocol import profile as p
from drivers.twin.serve_loop import serve_nodes


def _cob_id(entry) -> int:
    return entry[0]


class TwinGroup:
    def __init__(self, nodes, *, before_step=None):
        ids = [n.node_id for n in nodes]
        if len(set(ids)) != len(ids):
            raise ValueError(f"twin nodes with the same node id: {ids}")
        self.nodes = list(nodes)             # handed each frame in this order (the axes')
        self.before_step = before_step
        self._held: list = []
        for node in self.nodes:
            node.tpdo_outbox = self._held

    @property
    def plants(self) -> list:
        return [n.plant for n in self.nodes]

    def handle(self, msg, now_s: float | None = None) -> None:
        """One frame for every node; on a SYNC, one coupled step and the TPDOs by COB-ID."""
        if msg.arbitration_id != p.SYNC_COB or msg.is_remote_frame or msg.is_extended_id \
                or msg.is_error_frame:
            for node in self.nodes:
                node.handle(msg, now_s)
            return
        if self.before_step is not None:
            self.before_step(self.plants)
        held = self._held
        for node in self.nodes:
            node.handle(msg, now_s)
        if held:
            held.sort(key=_cob_id)
            for _, frame, node in held:
                node._send_msg(frame)
            held.clear()

    def serve(self, stop: threading.Event, tick_s: float = 0.002, *, wall_clock_consumer: bool = False) -> None:
        """Serve the nodes' bus until ``stop`` is set (``motor-twin drive`` with several
        nodes): every frame handled at the local monotonic time it was read, and time passing
        without frames (``TwinNode.tick``) for every node; see ``TwinNode.serve``."""
        serve_nodes(self.nodes, self.handle, stop, tick_s, wall_clock_consumer)

    def stats(self) -> dict:
        return {"nodes": [n.stats() for n in self.nodes]}
