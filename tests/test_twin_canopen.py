"""The twin node seen by canopen's own master classes (RemoteNode, SdoClient, NMT, PDO):
a client we did not write, over a served virtual bus."""


import canopen
import pytest
from canopen.sdo import SdoAbortedError

from drivers.protocol import profile as p
from drivers.protocol.eds import twin_eds_path



def test_boot_up_message_then_sdo_reads_of_the_object_dictionary(served_twin):
    twin, node, net, listener = served_twin
    boot = listener.recv(1)
    assert boot.arbitration_id == 0x701 and bytes(boot.data) == b"\x00"
    assert node.sdo[0x1000].raw == 0x00020192            # CiA 402 drive
    assert node.sdo[0x1006].raw == 500                   # cycle period, us (2 kHz session)
    assert node.sdo[0x6076].raw == 100_000               # rated force, mN
    assert node.sdo[0x6072].raw == 5000                  # 500 N force limit, per mille
    assert node.sdo[0x608F][1].raw == 1_000_000          # increments per metre (1 um)
    assert node.sdo[0x607D][1].raw == -1_000_000
    assert node.sdo["Manufacturer device name"].raw == "motor_twin linear drive"
    assert node.sdo[0x6041].raw & 0x4F == 0x40           # switch on disabled


def test_sdo_writes_and_aborts(served_twin):
    twin, node, net, _ = served_twin
    node.sdo[0x6060].raw = 10
    assert node.sdo[0x6061].raw == 10
    with pytest.raises(SdoAbortedError) as err:
        node.sdo[0x6060].raw = 1                         # profile position: not supported
    assert err.value.code == 0x06090030
    with pytest.raises(SdoAbortedError) as err:
        node.sdo.upload(0x5000, 0)
    assert err.value.code == 0x06020000                  # no such object
    with pytest.raises(SdoAbortedError) as err:
        node.sdo.download(0x6041, 0, b"\x00\x00")
    assert err.value.code == 0x06010002                  # read only
    with pytest.raises(SdoAbortedError) as err:
        node.sdo[0x1A00][1].raw = 0x60760020             # rated torque is not mappable
    assert err.value.code == 0x06040041
    node.sdo[0x1006].raw = 1000
    assert twin.period_s == pytest.approx(1e-3)


def test_nmt_states_and_heartbeat(served_twin):
    twin, node, net, _ = served_twin
    node.sdo[0x1017].raw = 10                            # heartbeat every 10 ms
    node.nmt.wait_for_heartbeat(1.0)
    assert node.nmt.state == "PRE-OPERATIONAL"
    node.nmt.state = "OPERATIONAL"
    node.nmt.wait_for_heartbeat(1.0)
    node.nmt.wait_for_heartbeat(1.0)
    assert node.nmt.state == "OPERATIONAL" and twin.nmt_state == p.NMT_OPERATIONAL
    node.nmt.state = "STOPPED"
    node.nmt.wait_for_heartbeat(1.0)
    node.nmt.wait_for_heartbeat(1.0)
    assert node.nmt.state == "STOPPED"
    with pytest.raises(canopen.SdoCommunicationError):  # no SDO in stopped
        node.sdo[0x1000].raw
    node.nmt.state = "RESET"
    node.nmt.wait_for_bootup(1.0)
    assert node.sdo[0x1000].raw == 0x00020192


def test_cia402_state_walk_by_sdo_with_quick_stop_and_illegal_commands(served_twin):
    twin, node, net, _ = served_twin
    cw, sw = node.sdo[0x6040], node.sdo[0x6041]
    cw.raw = 0x0F                                        # enable from "switch on disabled": not allowed
    assert p.state_of(sw.raw) == p.SWITCH_ON_DISABLED
    for command, state, value in ((0x06, p.READY_TO_SWITCH_ON, 0x21), (0x07, p.SWITCHED_ON, 0x23),
                                  (0x0F, p.OPERATION_ENABLED, 0x27), (0x02, p.QUICK_STOP_ACTIVE, 0x07),
                                  (0x0F, p.OPERATION_ENABLED, 0x27), (0x07, p.SWITCHED_ON, 0x23),
                                  (0x00, p.SWITCH_ON_DISABLED, 0x40)):
        cw.raw = command
        word = sw.raw
        assert p.state_of(word) == state
        assert word & (0x6F if value != 0x40 else 0x4F) == value


def test_canopen_pdo_classes_read_the_mapping_and_decode_the_cyclic_frames(served_twin):
    twin, node, net, _ = served_twin
    node.tpdo.read()
    node.rpdo.read()
    assert [v.name for v in node.tpdo[1].map] == ["Statusword", "Position actual value", "Torque actual value"]
    assert [v.name for v in node.rpdo[1].map] == ["Controlword", "Target torque", "Target position"]
    assert not node.tpdo[2].enabled
    node.sdo[0x6060].raw = 10
    node.nmt.state = "OPERATIONAL"
    for command in (0x06, 0x07, 0x0F):
        node.sdo[0x6040].raw = command
    node.rpdo[1]["Controlword"].raw = 0x0F
    node.rpdo[1]["Target torque"].raw = 250              # 25 N
    node.rpdo[1]["Target position"].raw = 0
    node.rpdo[1].transmit()
    seen = []
    for _ in range(3):                                   # the torque shows two SYNCs after the RPDO
        net.sync.transmit()
        node.tpdo[1].wait_for_reception(1.0)
        seen.append((node.tpdo[1]["Statusword"].raw, node.tpdo[1]["Torque actual value"].raw))
        node.rpdo[1].transmit()
    assert all(sw & 0x6F == 0x27 for sw, _ in seen)
    assert [t for _, t in seen] == [0, 250, 250]


def test_canopens_own_cia402_client_walks_the_twins_state_machine(served_twin):
    """canopen's BaseNode402 (a master we did not write) drives the twin through the 402
    states by SDO, reading the statusword back each step."""
    twin, _, net, _ = served_twin
    node = canopen.BaseNode402(1, twin_eds_path())
    net.add_node(node)
    node.nmt.state = "PRE-OPERATIONAL"
    node.setup_402_state_machine(read_pdos=False)            # controlword / statusword by SDO
    assert node.state == "SWITCH ON DISABLED"
    node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
    assert node.op_mode == "CYCLIC SYNCHRONOUS TORQUE" and node.is_op_mode_supported("CYCLIC SYNCHRONOUS TORQUE")
    node.state = "OPERATION ENABLED"                          # shutdown, switch on, enable operation
    assert node.state == "OPERATION ENABLED" and twin.state == p.OPERATION_ENABLED
    node.state = "SWITCH ON DISABLED"
    assert twin.state == p.SWITCH_ON_DISABLED
