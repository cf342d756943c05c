"""MAVLink for the live link: the one place pymavlink is loaded, and the messages aslap
and its rehearsal boats exchange.

**MAVLink 2 throughout.** ``mission_type`` (and so the geofence upload) exists only in
MAVLink 2, and pymavlink picks its wire protocol from the ``MAVLINK20`` environment
variable when it loads its dialect (``pymavlink/mavutil.py``, ``set_dialect``). This
module sets it and reloads the dialect if pymavlink was loaded before without it, so
every connection aslap opens speaks v2 (tested).

**Connections** are pymavlink's strings, limited to links: ``udpin:HOST:PORT``,
``udpout:HOST:PORT``, ``udpbcast:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, or
a serial device (``/dev/ttyUSB0`` or ``COM3``, optionally ``,BAUD``). pymavlink would
also open log files, CSV files and websockets from the same call; a connection string
naming a file is refused.

**Constants** come from pymavlink's ``ardupilotmega`` dialect (the MAVLink common and
ArduPilot definitions); the Rover modes are ArduPilot's ``Rover/mode.h``
(``enum class Number``: MANUAL 0, HOLD 4, AUTO 10, RTL 11, GUIDED 15).
"""

from __future__ import annotations

import os
import re
import socket
from dataclasses import dataclass

os.environ["MAVLINK20"] = "1"  # before pymavlink loads its dialect (see the notes)

from pymavlink import mavutil  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # loaded before, without MAVLINK20
    mavutil.set_dialect(mavutil.current_dialect)

from aslap.errors import InputError  # noqa: E402

mavlink = mavutil.mavlink

#: SET_POSITION_TARGET_*: position only; velocity, acceleration, yaw and yaw rate
#: ignored. ArduPilot Rover drops a target whose mask asks for acceleration
#: (Rover/GCS_Mavlink.cpp, handle_set_position_target_global_int).
POSITION_ONLY = 0x0DFC
#: Rover custom modes (Rover/mode.h).
MODES = {
    mavlink.ROVER_MODE_MANUAL: "MANUAL",
    mavlink.ROVER_MODE_ACRO: "ACRO",
    mavlink.ROVER_MODE_STEERING: "STEERING",
    mavlink.ROVER_MODE_HOLD: "HOLD",
    mavlink.ROVER_MODE_LOITER: "LOITER",
    mavlink.ROVER_MODE_FOLLOW: "FOLLOW",
    mavlink.ROVER_MODE_SIMPLE: "SIMPLE",
    mavlink.ROVER_MODE_AUTO: "AUTO",
    mavlink.ROVER_MODE_RTL: "RTL",
    mavlink.ROVER_MODE_SMART_RTL: "SMART_RTL",
    mavlink.ROVER_MODE_GUIDED: "GUIDED",
    mavlink.ROVER_MODE_INITIALIZING: "INITIALISING",
}
MODE_NUMBERS = {name: number for number, name in MODES.items()}
GUIDED = mavlink.ROVER_MODE_GUIDED
AUTO = mavlink.ROVER_MODE_AUTO
HOLD = mavlink.ROVER_MODE_HOLD
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
#: aslap on the link: a companion planner, never the crew's ground station (255), so
#: ArduPilot's GCS failsafe still sees the real GCS link (FS_GCS_ENABLE counts
#: SYSID_MYGCS's heartbeats only).
SOURCE_SYSTEM = 250
SOURCE_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
#: Heartbeats from these are not vehicles (ground stations, companions, routers).
NOT_VEHICLES = {
    mavlink.MAV_TYPE_GCS,
    mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
    mavlink.MAV_TYPE_GIMBAL,
    mavlink.MAV_TYPE_ADSB,
    mavlink.MAV_TYPE_CAMERA,
}

_NET = re.compile(
    r"(udpin|udpout|udpbcast|tcp|tcpin):([A-Za-z0-9.\-]+|\[[0-9a-fA-F:]+\]):(\d{1,5})"
)
_SERIAL = re.compile(r"(/dev/[A-Za-z0-9_\-./]+|COM\d{1,3})(,(\d{3,7}))?")


@dataclass(frozen=True)
class Connection:
    """A checked pymavlink connection string: ``device`` (without the baud) and ``baud``
    (serial only)."""

    text: str
    device: str
    baud: int | None = None


def parse_connection(text: str, what: str = "connection") -> Connection:
    """Check a pymavlink connection string (see the module notes); an InputError names
    the forms that are accepted."""
    text = str(text).strip()
    m = _NET.fullmatch(text)
    if m:
        port = int(m.group(3))
        if not 0 < port < 65536:
            raise InputError(f"{what} {text!r}: port {port} is not 1..65535")
        return Connection(text, text)
    m = _SERIAL.fullmatch(text)
    if m and ".." not in m.group(1):
        return Connection(text, m.group(1), int(m.group(3)) if m.group(3) else 57600)
    raise InputError(
        f"{what} {text!r} is not a MAVLink link (expected udpin:HOST:PORT, udpout:HOST:PORT, "
        "udpbcast:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial device such as "
        "/dev/ttyUSB0,57600)"
    )


#: The receive buffer a UDP link asks of the system (bytes; Linux grants at most
#: ``net.core.rmem_max``). What arrives while fly's one loop is busy (a decision, the
#: maps) waits there: at the default 208 KiB a few hundred datagrams, a second of a
#: fleet streaming positions at 5 Hz through one router, or of rehearsal boats at ×20;
#: beyond it the system drops them unseen.
UDP_RECEIVE_BUFFER = 4 << 20


def open_link(conn: Connection, source_system: int, source_component: int):
    """A pymavlink connection (a ``mavfile``) speaking MAVLink 2; an InputError if the
    system refuses it (a port in use, no such device, a host that does not resolve)."""
    try:
        link = mavutil.mavlink_connection(
            conn.device,
            baud=conn.baud or 57600,
            source_system=source_system,
            source_component=source_component,
            autoreconnect=conn.device.startswith("tcp:"),
            retries=0,
        )
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc).splitlines()[0]
        raise InputError(f"cannot open {conn.text}: {reason}") from None
    except Exception as exc:  # pyserial's SerialException is not an OSError
        raise InputError(f"cannot open {conn.text}: {str(exc).splitlines()[0]}") from None
    if isinstance(link, mavutil.mavudp):
        try:
            link.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER)
        except OSError:  # the system keeps its own size
            pass
    link.WIRE_PROTOCOL_VERSION = "2.0"
    link.mav = mavlink.MAVLink(link, srcSystem=source_system, srcComponent=source_component)
    link.mav.robust_parsing = True
    return link


def drain(link, limit: int = 1000, bad_data: bool = False):
    """The messages waiting on ``link`` (without blocking), at most ``limit``; BAD_DATA
    (a packet that did not parse, or that signing refused) only with ``bad_data``."""
    out = []
    for _ in range(limit):
        try:
            msg = link.recv_msg()
        except (OSError, ConnectionError):
            break
        if msg is None:
            break
        if bad_data or msg.get_type() != "BAD_DATA":
            out.append(msg)
    return out


#: NAMED_VALUE_FLOAT's ``name`` is char[10]: bytes, not characters.
NAME_BYTES = 10


def value_name(sensor: str) -> str:
    """A sensor's default NAMED_VALUE_FLOAT name: its name cut to 10 bytes of UTF-8 at a
    character boundary (``Temp °C`` stays whole; ``conductivité`` becomes
    ``conductivi``)."""
    return str(sensor).encode("utf-8")[:NAME_BYTES].decode("utf-8", errors="ignore")


def degrees_e7(value: float) -> int:
    """A latitude or longitude in MAVLink's int32 degrees × 1e7."""
    return int(round(float(value) * 1e7))


def position_target(mav, system: int, component: int, lat: float, lon: float, boot_ms: int):
    """SET_POSITION_TARGET_GLOBAL_INT to (lat, lon) sent with ``mav`` (a pymavlink
    ``MAVLink``): position only (mask 0x0DFC), frame MAV_FRAME_GLOBAL_INT, altitude 0."""
    mav.set_position_target_global_int_send(
        int(boot_ms) & 0xFFFFFFFF,
        system,
        component,
        mavlink.MAV_FRAME_GLOBAL_INT,
        POSITION_ONLY,
        degrees_e7(lat),
        degrees_e7(lon),
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    )


def fence_items(system: int, component: int, fence: list[dict]) -> list:
    """The session's area as MISSION_ITEM_INT fence items (``mission_type`` FENCE): each
    polygon's vertices as 5001 (inclusion) or 5002 (exclusion) with param1 = its vertex
    count; ``fence`` as :func:`aslap.field.formats.fence_polygons` gives it."""
    items = []
    for poly in fence:
        pts = poly["polygon"]
        cmd = (
            mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
            if poly["inclusion"]
            else mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
        )
        for lat, lon in pts:
            items.append(
                mission_item(
                    system,
                    component,
                    len(items),
                    cmd,
                    lat,
                    lon,
                    float(len(pts)),
                    mavlink.MAV_MISSION_TYPE_FENCE,
                )
            )
    return items


def waypoint_items(system: int, component: int, home: tuple, *waypoints: tuple) -> list:
    """A mission of NAV_WAYPOINTs: item 0 is home on ArduPilot (AP_Mission), items 1…
    the waypoints in order (one, or a way home cell by cell)."""
    return [
        mission_item(
            system,
            component,
            seq,
            mavlink.MAV_CMD_NAV_WAYPOINT,
            *place,
            0.0,
            mavlink.MAV_MISSION_TYPE_MISSION,
        )
        for seq, place in enumerate((home, *waypoints))
    ]


def loiter_item(system: int, component: int, seq: int, lat: float, lon: float):
    """MAV_CMD_NAV_LOITER_UNLIM at (lat, lon): never verified, so a mission that ends
    with it stays RUNNING (see :mod:`.commands`)."""
    return mission_item(
        system,
        component,
        seq,
        mavlink.MAV_CMD_NAV_LOITER_UNLIM,
        lat,
        lon,
        0.0,
        mavlink.MAV_MISSION_TYPE_MISSION,
    )


def mission_item(system, component, seq, command, lat, lon, param1, mission_type):
    frame = (
        mavlink.MAV_FRAME_GLOBAL
        if mission_type == mavlink.MAV_MISSION_TYPE_FENCE
        else mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    )
    return mavlink.MAVLink_mission_item_int_message(
        system,
        component,
        seq,
        frame,
        command,
        0,
        1,
        float(param1),
        0.0,
        0.0,
        0.0,
        degrees_e7(lat),
        degrees_e7(lon),
        0.0,
        mission_type,
    )
