import pytest

from motor_twin.config import load_session


@pytest.fixture
def default_session():
    return load_session(None)


@pytest.fixture
def pair_factory():
    from bus_helpers import Pair

    made = []

    def make(*overrides, enable=True, lockstep=True, drive=None, drive_eds=None, **kw):
        pair = Pair(*overrides, enable=enable, lockstep=lockstep, drive=drive, drive_eds=drive_eds, **kw)
        made.append(pair)
        return pair

    yield make
    for pair in made:
        pair.close()


# ---------------------------------------------------------------- SocketCAN on a real kernel
# Tests marked kernel_can need socket(AF_CAN) and vcan0 up. tools/test-kernel-can runs them
# in a user-mode Linux guest with MOTOR_TWIN_KERNEL_CAN_REQUIRED=1, so there a missing vcan0
# fails them instead of skipping (a guest run that skipped everything would pass unseen);
# where the guest cannot boot it runs them here with MOTOR_TWIN_KERNEL_CAN_SKIP set to why.


def kernel_can_reason() -> str | None:
    """Why the kernel_can tests cannot run here, or None where they can."""
    import os
    import socket

    given = os.environ.get("MOTOR_TWIN_KERNEL_CAN_SKIP")
    if given:
        return given
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError) as exc:
        return f"no kernel CAN on this machine (socket(AF_CAN) failed: {exc}); tools/test-kernel-can runs them in a guest"
    import can

    try:
        can.Bus(interface="socketcan", channel="vcan0").shutdown()
    except (OSError, can.CanError) as exc:
        return f"vcan0 is not up ({exc}); run tools/setup-vcan"
    return None


def pytest_collection_modifyitems(config, items):
    import os

    marked = [item for item in items if item.get_closest_marker("kernel_can")]
    if not marked:
        return
    reason = kernel_can_reason()
    if reason is None:
        return
    if os.environ.get("MOTOR_TWIN_KERNEL_CAN_REQUIRED") == "1":
        raise pytest.UsageError(f"MOTOR_TWIN_KERNEL_CAN_REQUIRED=1 but {reason}")
    for item in marked:
        item.add_marker(pytest.mark.skip(reason=reason))


@pytest.fixture
def served_twin():
    """The twin serving a plain python-can virtual bus from its own thread (as it serves a
    real bus), and canopen's own client on the channel: (twin, RemoteNode, Network, listener)."""
    import threading

    import can
    import canopen

    from bus_helpers import channel
    from drivers.protocol.eds import twin_eds_path
    from drivers.twin.node import TwinNode

    ch = channel()
    session = load_session(None, [f"bus.channel={ch}"])
    listener = can.Bus(interface="virtual", channel=ch)
    twin_bus = can.Bus(interface="virtual", channel=ch)
    twin = TwinNode(twin_bus, session)
    stop = threading.Event()
    thread = threading.Thread(target=twin.serve, args=(stop,), daemon=True)
    thread.start()
    net = canopen.Network()
    net.connect(interface="virtual", channel=ch)
    node = net.add_node(1, twin_eds_path())
    yield twin, node, net, listener
    stop.set()
    thread.join(5)
    net.disconnect()
    twin_bus.shutdown()
    listener.shutdown()
