"""SDO block transfer, server side (CiA 301 v4.2, 7.2.4.3: the block download and block
upload protocols, with their CRC).

canopen's SdoServer (what the twin's LocalNode runs) answers a block upload with a
segmented upload and refuses a block download. CiA 301 lets a server switch from a
block upload to the plain upload protocol only when the client allows it: when the
object is no longer than the client's protocol switch threshold (pst, byte 5 of the
initiate request; 0 forbids the switch). A client asking for a larger object, or one with
pst = 0 (canopen's own), must get a block. This module serves both directions:

  upload    client  initiate (ccs 5, cs 0: cc, index, sub, blksize, pst)
            server  initiate response (scs 6, ss 0: sc, s, size)   -- or the plain upload
                    protocol when pst != 0 and size <= pst
            client  start (ccs 5, cs 3)
            server  blksize segments: byte 0 = c << 7 | seqno (1..127), 7 data bytes; c = 1 on
                    the last segment of the object
            client  block ack (ccs 5, cs 2: ackseq, blksize of the next block); the server
                    goes on after segment ackseq, so an unacknowledged tail is sent again
            server  end (scs 6, ss 1: n = unused bytes of the last segment, CRC)
            client  end response (ccs 5, cs 1)
  download  client  initiate (ccs 6, cs 0: cc, s, size)
            server  initiate response (scs 5, ss 0: sc, blksize)
            client  segments as above; the server takes them in sequence only and, at the
                    block's end (seqno = blksize, or c = 1), acks the last one in sequence
            client  end (ccs 6, cs 1: n, CRC)
            server  checks length and CRC, writes the object, end response (scs 5, ss 1)

The CRC is CRC-16 with the polynomial x^16 + x^12 + x^5 + 1, initial value 0 (CiA 301's
block CRC), over the data bytes only; it is used when both sides support it (cc and sc).
A transfer ends with an SDO abort (0x80, index, sub, code) on any protocol error, and a
new initiate request of any kind drops a transfer in progress. There is no timeout: the
twin has no timer of its own, and a client that stops in the middle is superseded by its
next request.
"""

from __future__ import annotations

import struct
from typing import Callable

from canopen.sdo import SdoAbortedError

# abort codes (CiA 301, table "SDO abort codes")
ABORT_COMMAND = 0x05040001          # client/server command specifier not valid or unknown
ABORT_BLOCK_SIZE = 0x05040002       # invalid block size
ABORT_SEQUENCE = 0x05040003         # invalid sequence number
ABORT_CRC = 0x05040004              # CRC error
ABORT_MEMORY = 0x05040005           # out of memory
ABORT_NO_OBJECT = 0x06020000        # object does not exist in the object dictionary
ABORT_NO_SUB = 0x06090011           # sub-index does not exist
ABORT_READ_ONLY = 0x06010002        # attempt to write a read only object
ABORT_LENGTH = 0x06070010           # data type does not match, length of service parameter does not match
ABORT_NO_DATA = 0x08000024          # no data available
ABORT_GENERAL = 0x08000000

MAX_DOWNLOAD_BYTES = 65536          # what the twin accepts into one object
SERVER_BLKSIZE = 127                # segments per download block the twin asks for

_IDLE, _UP_INIT, _UP_BLOCK, _UP_END, _DOWN_SEG, _DOWN_END = range(6)


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def writable_in(od) -> Callable[[int, int], None]:
    """The pre-check of a block download against a canopen ObjectDictionary: the object
    exists and may be written (the abort codes canopen's LocalNode gives for them)."""
    from canopen.objectdictionary import ODVariable

    def check(index: int, sub: int) -> None:
        if index not in od:
            raise SdoAbortedError(ABORT_NO_OBJECT)
        obj = od[index]
        if not isinstance(obj, ODVariable):
            if sub not in obj:
                raise SdoAbortedError(ABORT_NO_SUB)
            obj = obj[sub]
        if not obj.writable:
            raise SdoAbortedError(ABORT_READ_ONLY)
    return check


def crc16(data: bytes, crc: int = 0) -> int:
    """CiA 301 block-transfer CRC (CRC-16, polynomial 0x1021, MSB first, initial value 0)."""
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[(crc >> 8) ^ b]
    return crc


class SdoBlockServer:
    """Block upload and download for one SDO server channel.

    ``read(index, sub) -> bytes`` and ``write(index, sub, data)`` are the object
    dictionary's access (raising ``SdoAbortedError`` with the abort code, or ``KeyError``);
    ``writable(index, sub)`` (optional) refuses a download before any data moves;
    ``send(data)`` puts an 8-byte response on the server's COB-ID (0x580 + node id).
    """

    def __init__(self, read: Callable[[int, int], bytes], write: Callable[[int, int, bytes], None],
                 send: Callable[[bytes], None], writable: Callable[[int, int], None] | None = None):
        self._read, self._write, self._send, self._writable = read, write, send, writable
        self.counts = {"upload": 0, "download": 0, "switched": 0, "aborted": 0}
        self._reset()

    def _reset(self) -> None:
        self._state = _IDLE
        self._index = self._sub = 0
        self._crc_on = False
        self._data = b""                # upload: the object; download: what has arrived
        self._buf = bytearray()
        self._blksize = 0
        self._pos = 0                   # upload: first segment of the current block
        self._sent = 0                  # upload: segments sent in the current block
        self._ackseq = 0                # download: last segment in sequence in this block
        self._size = None               # download: size the client indicated
        self._final = False             # download: the segment with c = 1 has arrived

    @property
    def busy(self) -> bool:
        return self._state != _IDLE

    # ------------------------------------------------------------------ entry point

    def handle(self, data: bytes) -> bool:
        """One 8-byte request on the server's COB-ID; True when it belonged to block transfer
        (answered or taken here), False for the plain SDO server to handle."""
        cmd = data[0]
        if self._state == _DOWN_SEG:
            if cmd == 0x80:                              # the client aborts
                self.counts["aborted"] += 1
                self._reset()
            else:
                self._segment(cmd, data)
            return True
        ccs = cmd >> 5
        if ccs == 4:                                     # abort: ours if a block is running
            if self._state == _IDLE:
                return False
            self.counts["aborted"] += 1
            self._reset()
            return True
        try:
            if ccs == 5:
                return self._upload(cmd, data)
            if ccs == 6:
                self._download(cmd, data)
                return True
        except SdoAbortedError as exc:
            self._abort(exc.code)
            return True
        except KeyError:
            self._abort(ABORT_NO_OBJECT)
            return True
        if self._state != _IDLE:                         # a plain request ends a block transfer
            self._reset()
        return False

    def _abort(self, code: int) -> None:
        self._send(struct.pack("<BHBI", 0x80, self._index, self._sub, code))
        self.counts["aborted"] += 1
        self._reset()

    # ------------------------------------------------------------------ upload

    def _upload(self, cmd: int, data: bytes) -> bool:
        cs = cmd & 0x03
        if cs == 0:                                      # initiate block upload
            self._reset()
            _, self._index, self._sub, blksize, pst = struct.unpack_from("<BHBBB", data)
            value = bytes(self._read(self._index, self._sub))
            if pst and len(value) <= pst:
                # the client allows the plain upload protocol for an object this short
                self.counts["switched"] += 1
                self._reset()
                return False
            if not 1 <= blksize <= 127:
                raise SdoAbortedError(ABORT_BLOCK_SIZE)
            if not value:
                raise SdoAbortedError(ABORT_NO_DATA)
            self._crc_on = bool(cmd & 0x04)              # we support CRC; used if the client does
            self._data, self._blksize = value, blksize
            self._send(struct.pack("<BHBI", 0xC2 | self._crc_on << 2, self._index, self._sub, len(value)))
            self._state = _UP_INIT
        elif cs == 3 and self._state == _UP_INIT:        # start: first block
            self._state = _UP_BLOCK
            self._send_block()
        elif cs == 2 and self._state == _UP_BLOCK:       # block ack
            ackseq, blksize = data[1], data[2]
            if ackseq > self._sent:
                raise SdoAbortedError(ABORT_SEQUENCE)
            if not 1 <= blksize <= 127:
                raise SdoAbortedError(ABORT_BLOCK_SIZE)
            self._pos += ackseq
            self._blksize = blksize
            if self._pos * 7 >= len(self._data):         # the last segment is acknowledged
                n = 7 * self._pos - len(self._data)      # unused bytes in it
                crc = crc16(self._data) if self._crc_on else 0
                self._send(struct.pack("<BHxxxxx", 0xC1 | n << 2, crc))
                self._state = _UP_END
            else:                                        # next block (or the unacked tail again)
                self._send_block()
        elif cs == 1 and self._state == _UP_END:         # end response: done
            self.counts["upload"] += 1
            self._reset()
        else:
            raise SdoAbortedError(ABORT_COMMAND)
        return True

    def _send_block(self) -> None:
        data, first = self._data, self._pos
        total = (len(data) + 6) // 7
        count = min(self._blksize, total - first)
        for seq in range(1, count + 1):
            i = (first + seq - 1) * 7
            chunk = data[i:i + 7]
            last = 0x80 if first + seq == total else 0
            self._send(bytes([last | seq]) + chunk + bytes(7 - len(chunk)))
        self._sent = count

    # ------------------------------------------------------------------ download

    def _download(self, cmd: int, data: bytes) -> None:
        cs = cmd & 0x01
        if cs == 0:                                      # initiate block download
            self._reset()
            _, self._index, self._sub, size = struct.unpack_from("<BHBI", data)
            if self._writable is not None:
                self._writable(self._index, self._sub)
            if cmd & 0x02:
                if size > MAX_DOWNLOAD_BYTES:
                    raise SdoAbortedError(ABORT_MEMORY)
                self._size = size
            self._crc_on = bool(cmd & 0x04)
            self._send(struct.pack("<BHBBxxx", 0xA4, self._index, self._sub, SERVER_BLKSIZE))
            self._blksize, self._state = SERVER_BLKSIZE, _DOWN_SEG
        elif cs == 1 and self._state == _DOWN_END:       # end block download
            n = (cmd >> 2) & 0x07
            value = bytes(self._buf[:len(self._buf) - n])
            if self._size is not None and len(value) != self._size:
                raise SdoAbortedError(ABORT_LENGTH)
            if self._crc_on and crc16(value) != struct.unpack_from("<H", data, 1)[0]:
                raise SdoAbortedError(ABORT_CRC)
            self._write(self._index, self._sub, value)
            self._send(struct.pack("<Bxxxxxxx", 0xA1))
            self.counts["download"] += 1
            self._reset()
        else:
            raise SdoAbortedError(ABORT_COMMAND)

    def _segment(self, cmd: int, data: bytes) -> None:
        seq, last = cmd & 0x7F, bool(cmd & 0x80)
        if seq == 0:
            self._abort(ABORT_SEQUENCE)
            return
        if seq == self._ackseq + 1:                      # in sequence: keep it
            self._ackseq = seq
            self._buf += data[1:8]
            self._final = last
            if len(self._buf) > MAX_DOWNLOAD_BYTES + 7:
                self._abort(ABORT_MEMORY)
                return
        # anything else (a lost segment before it, a repeat) is dropped; the ack below tells
        # the client where to resume
        if seq >= self._blksize or last:                 # the client's block ends here
            self._send(struct.pack("<BBBxxxxx", 0xA2, self._ackseq, SERVER_BLKSIZE))
            self._ackseq = 0
            if self._final:
                self._state = _DOWN_END
