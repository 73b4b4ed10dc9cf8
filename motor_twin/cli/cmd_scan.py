"""``motor-twin scan``: the nodes answering on the configured bus (reads only)."""

from __future__ import annotations

from motor_twin.cli.shared import _hex
from motor_twin.config import load_session


def cmd_scan(args) -> int:
    from motor_twin.runtime.bus import describe as where
    from motor_twin.runtime.scan import scan_bus

    session = load_session(args.session, args.overrides)
    nodes = scan_bus(session)
    if not nodes:
        print(f"no node answered on {where(session.bus)} (heartbeat or SDO 0x1000 within 0.8 s)\n"
              f"check bus.interface, bus.channel, bus.bitrate and the drive's power")
        return 1
    for n in nodes:
        dt = n["device_type"]
        profile = f" (CiA {dt & 0xFFFF})" if dt is not None else ""
        print(f"node {n['node_id']:3d}: device type {_hex(dt)}{profile}, NMT {n['nmt']}\n"
              f"          vendor {_hex(n['vendor_id'])}, product {_hex(n['product_code'])}, "
              f"revision {_hex(n['revision'])}")
    return 0
