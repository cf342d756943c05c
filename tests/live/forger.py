"""A third process on the network that speaks for a boat: it sends, from its own port,
forged HEARTBEATs (MANUAL), readings, positions with an older boot time, a
MISSION_ITEM_REACHED and a COMMAND_ACK with the boat's system id (as its autopilot,
component 1, and as a companion, component 191) to fly's port, and writes every packet
that reaches it to a file.

``python -m tests.live.forger PORT SYSID OUT SECONDS [KEYHEX]`` (with KEYHEX: signed
with that, wrong, key).
"""

from __future__ import annotations

import json
import socket
import sys
import time
from pathlib import Path

from aslap.live.link import ARMED, CUSTOM, mavlink
from aslap.live.signing import Signing


def main(port: int, sysid: int, out: str, seconds: float, key: bytes | None) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)

    class Wire:
        def write(self, buf: bytes) -> None:
            sock.sendto(buf, ("127.0.0.1", port))

    autopilot = mavlink.MAVLink(Wire(), sysid, 1)
    companion = mavlink.MAVLink(Wire(), sysid, 191)
    parser = mavlink.MAVLink(None, 0, 0)
    parser.robust_parsing = True
    if key is not None:
        for m in (autopilot, companion):
            Signing(key).attach(m)
    heard = []
    end = time.monotonic() + seconds
    boot = 1000
    while time.monotonic() < end:
        boot += 100
        autopilot.heartbeat_send(
            mavlink.MAV_TYPE_SURFACE_BOAT,
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            CUSTOM | ARMED,
            mavlink.ROVER_MODE_MANUAL,
            mavlink.MAV_STATE_ACTIVE,
        )
        autopilot.gps_raw_int_send(boot * 1000, 3, 0, 0, 0, 0, 0, 0, 0, 12)
        autopilot.global_position_int_send(boot, 10_000_000, 10_000_000, 0, 0, 0, 0, 0, 0)
        for m in (autopilot, companion):
            m.named_value_float_send(boot, b"z1", 0.5)
            m.named_value_float_send(boot, b"z2", 0.5)
        autopilot.mission_item_reached_send(1)
        autopilot.command_ack_send(mavlink.MAV_CMD_DO_FENCE_ENABLE, 0, 0, 0, 250, 191)
        autopilot.position_target_global_int_send(
            boot,
            mavlink.MAV_FRAME_GLOBAL,
            0xFDF8,
            10_000_000,
            10_000_000,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )
        ready = Path(out + ".sending")
        if not ready.exists():
            ready.touch()  # the test may now count on it being heard
        stop = time.monotonic() + 0.02  # 50 a second: heard by any start, however quick
        while time.monotonic() < stop:
            try:
                data = sock.recv(65535)
            except (TimeoutError, BlockingIOError):
                continue
            for msg in parser.parse_buffer(data) or []:
                heard.append(msg.get_type())
    with open(out, "w", encoding="utf-8") as fh:
        json.dump(heard, fh)


if __name__ == "__main__":
    a = sys.argv[1:]
    main(int(a[0]), int(a[1]), a[2], float(a[3]), bytes.fromhex(a[4]) if len(a) > 4 else None)
