"""SDO block transfer on the twin (drivers/twin/sdo_block.py): canopen's own block-mode
client against the served twin, and the protocol's corners frame by frame."""

import random
import struct

import pytest
from canopen.sdo import SdoAbortedError

from drivers.twin.sdo_block import SdoBlockServer, crc16


NAME = b"motor_twin linear drive"          # 0x1008, 23 bytes


@pytest.fixture
def served(served_twin):
    twin, node, _, listener = served_twin
    yield twin, node, listener


def _settled(node):
    """One plain SDO round trip: the twin has handled every earlier request (it serves them
    in order), so its counts and the frames it sent are final -- no waiting on a clock."""
    assert node.sdo[0x1000].raw == 0x00020192


def _responses(listener):
    out = []                               # the virtual bus delivers at send: recv(0) suffices
    msg = listener.recv(0)
    while msg is not None:
        if msg.arbitration_id == 0x581:
            out.append(bytes(msg.data))
        msg = listener.recv(0)
    return out


def _block_read(node, index, sub=0):
    with node.sdo.open(index, sub, "rb", block_transfer=True) as f:
        return f.read()


def test_block_upload_of_the_device_name_is_a_block(served):
    twin, node, listener = served
    assert _block_read(node, 0x1008) == NAME
    _settled(node)
    frames = _responses(listener)
    # initiate block upload response: scs 6, CRC supported, size indicated, 23 bytes
    assert frames[0][0] == 0xC6 and struct.unpack_from("<HBI", frames[0], 1) == (0x1008, 0, 23)
    segments = frames[1:5]                 # 4 segments of 7 bytes, the last flagged c = 1
    assert [f[0] for f in segments] == [1, 2, 3, 0x84]
    assert b"".join(f[1:] for f in segments)[:23] == NAME
    end = frames[5]
    assert end[0] == 0xC1 | (4 * 7 - 23) << 2 and struct.unpack_from("<H", end, 1)[0] == crc16(NAME)
    assert twin.sdo_block.counts["upload"] == 1


def test_block_download_and_upload_of_a_string(served):
    twin, node, _ = served
    assert _block_read(node, 0x2101) == b"axis 1"          # EDS default
    with node.sdo[0x2101].open("w", block_transfer=True, size=len("gantry X, left motor")) as f:
        f.write("gantry X, left motor")
    assert node.sdo[0x2101].raw == "gantry X, left motor"  # read back by plain SDO
    assert _block_read(node, 0x2101) == b"gantry X, left motor"
    _settled(node)
    assert twin.sdo_block.counts == {"upload": 2, "download": 1, "switched": 0, "aborted": 0}


def test_block_download_and_upload_of_a_large_domain(served):
    """4000 bytes: 572 segments, 5 blocks of 127 segments each way, CRC checked on both.
    (canopen 2.4's block client needs the size: without it, it never flags the last segment.)"""
    twin, node, _ = served
    blob = random.Random(15).randbytes(4000)
    with node.sdo.open(0x2100, 0, "wb", block_transfer=True, size=len(blob)) as f:
        f.write(blob)
    assert node.sdo.upload(0x2100, 0) == blob               # plain (segmented) upload agrees
    assert _block_read(node, 0x2100) == blob
    _settled(node)
    assert twin.sdo_block.counts["download"] == 1 and twin.sdo_block.counts["upload"] == 1


def test_block_download_aborts(served):
    twin, node, _ = served
    with pytest.raises(SdoAbortedError) as err:
        node.sdo.open(0x1008, 0, "wb", block_transfer=True, size=5)
    assert err.value.code == 0x06010002                      # read only
    with pytest.raises(SdoAbortedError) as err:
        node.sdo.open(0x5000, 0, "wb", block_transfer=True, size=5)
    assert err.value.code == 0x06020000                      # no such object
    with pytest.raises(SdoAbortedError) as err:
        with node.sdo.open(0x6060, 0, "wb", block_transfer=True, size=1) as f:
            f.write(b"\x01")                                  # profile position: refused by the twin
    assert err.value.code == 0x06090030
    assert node.sdo[0x6061].raw == 0
    node.sdo[0x6060].raw = 10                                 # plain SDO still works after aborts
    assert node.sdo[0x6061].raw == 10


# ---------------------------------------------------------------------- frame by frame

class _Objects:
    """A small object dictionary for the server alone: bytes by (index, sub)."""

    def __init__(self):
        self.data = {(0x2100, 0): b"", (0x1008, 0): NAME}
        self.sent = []
        self.server = SdoBlockServer(self.read, self.write, self.sent.append)

    def read(self, index, sub):
        return self.data[(index, sub)]

    def write(self, index, sub, value):
        self.data[(index, sub)] = value

    def request(self, *data):
        frame = bytes(data) + bytes(8 - len(data))
        self.sent.clear()
        return self.server.handle(frame)


def test_protocol_switch_only_when_the_object_is_within_the_threshold():
    """The issue's case: 23 bytes against the client's threshold of 21 must be a block;
    with a threshold of 23 or more the server may answer with the plain upload protocol."""
    o = _Objects()
    assert o.request(0xA4, 0x08, 0x10, 0x00, 127, 21) is True
    assert o.sent == [struct.pack("<BHBI", 0xC6, 0x1008, 0, 23)]
    o = _Objects()
    assert o.request(0xA4, 0x08, 0x10, 0x00, 127, 23) is False    # left to the plain server
    assert o.sent == [] and o.server.counts["switched"] == 1
    assert o.request(0xA4, 0x08, 0x10, 0x00, 127, 0) is True      # pst 0: never switch
    assert o.sent[0][0] == 0xC6


def test_upload_resends_what_the_client_did_not_acknowledge():
    o = _Objects()
    o.request(0xA4, 0x08, 0x10, 0x00, 2, 0)                       # blocks of 2 segments
    o.request(0xA3)
    assert [f[0] for f in o.sent] == [1, 2]
    o.request(0xA2, 1, 2)                                          # segment 2 was lost
    assert o.sent == [bytes([1]) + NAME[7:14], bytes([2]) + NAME[14:21]]
    o.request(0xA2, 2, 2)
    assert o.sent == [bytes([0x81]) + NAME[21:23] + bytes(5)]
    o.request(0xA2, 1, 2)
    assert o.sent == [struct.pack("<BHxxxxx", 0xC1 | 5 << 2, crc16(NAME))]
    assert o.request(0xA1) and o.server.counts["upload"] == 1 and not o.server.busy


def test_download_acks_the_last_segment_in_sequence_and_checks_the_crc():
    payload = bytes(range(20))                                     # 3 segments
    segs = [payload[0:7], payload[7:14], payload[14:20] + b"\x00"]
    o = _Objects()
    o.request(0xC6, 0x00, 0x21, 0x00, *struct.pack("<I", 20))
    assert o.sent == [struct.pack("<BHBBxxx", 0xA4, 0x2100, 0, 127)]
    o.request(1, *segs[0])
    o.request(0x83, *segs[2])                                      # segment 2 lost
    assert o.sent == [bytes([0xA2, 1, 127]) + bytes(5)]
    o.request(1, *segs[1])                                         # client resends from 2 as a new block
    o.request(0x82, *segs[2])
    assert o.sent == [bytes([0xA2, 2, 127]) + bytes(5)]
    bad = crc16(payload) ^ 1
    o.request(0xC1 | 1 << 2, *struct.pack("<H", bad))
    assert o.sent == [struct.pack("<BHBI", 0x80, 0x2100, 0, 0x05040004)]   # CRC error
    assert o.data[(0x2100, 0)] == b""                              # nothing written
    # again, with the right CRC
    o.request(0xC6, 0x00, 0x21, 0x00, *struct.pack("<I", 20))
    o.request(1, *segs[0])
    o.request(2, *segs[1])
    o.request(0x83, *segs[2])
    o.request(0xC1 | 1 << 2, *struct.pack("<H", crc16(payload)))
    assert o.sent == [bytes([0xA1]) + bytes(7)]
    assert o.data[(0x2100, 0)] == payload


def test_download_length_mismatch_and_bad_block_size_abort():
    o = _Objects()
    o.request(0xC6, 0x00, 0x21, 0x00, *struct.pack("<I", 30))     # announces 30 bytes
    o.request(0x81, *b"abcdefg")
    o.request(0xC1, *struct.pack("<H", crc16(b"abcdefg")))
    assert o.sent == [struct.pack("<BHBI", 0x80, 0x2100, 0, 0x06070010)]
    o.request(0xA4, 0x08, 0x10, 0x00, 0, 0)                        # blksize 0
    assert o.sent == [struct.pack("<BHBI", 0x80, 0x1008, 0, 0x05040002)]
    o.request(0xA3)                                                # start with nothing initiated
    assert o.sent[0][0] == 0x80 and struct.unpack_from("<I", o.sent[0], 4)[0] == 0x05040001


def test_crc_is_cia_301s():
    # CRC-16 with polynomial 0x1021 and initial value 0: the check value of "123456789"
    assert crc16(b"123456789") == 0x31C3
    assert crc16(b"") == 0
