"""Bus timing model: each classical CAN frame occupies the bus for its bit length.

An 11-bit-identifier frame with n data bytes is 47 + 8 n bits including the 3-bit
interframe space, before stuffing; worst-case stuffing makes it 55 + 10 n bits
(CAN 2.0A framing). At 1 Mbit/s: SYNC 47..55 us, 8-byte PDO 111..135 us.
python-can's virtual bus has no timing of its own: in lockstep these durations give the
frames their (virtual) timestamps, and they give the bus load in every mode.
"""

from __future__ import annotations


class BusTiming:
    def __init__(self, bitrate: int, worst_case_stuffing: bool = False):
        self.bitrate = bitrate
        self.worst_case = worst_case_stuffing
        self._seconds = [self.frame_bits(n) / bitrate for n in range(9)]

    def frame_bits(self, dlc: int) -> int:
        return 55 + 10 * dlc if self.worst_case else 47 + 8 * dlc

    def frame_time_s(self, dlc: int) -> float:
        return self._seconds[dlc]
