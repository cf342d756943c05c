"""The commands a rehearsal boat answers, as ArduPilot answers them (``GCS_Common.cpp``
unless named otherwise; COMMAND_INT carries the same commands as COMMAND_LONG).

- COMPONENT_ARM_DISARM (``handle_command_component_arm_disarm``): param1 1 arms, 0
  disarms, anything else is UNSUPPORTED.
- DO_SET_MODE (``handle_command_do_set_mode`` → ``_set_mode_common``): needs the
  CUSTOM_MODE flag (else UNSUPPORTED); a mode Rover refuses is FAILED.
- SET_MESSAGE_INTERVAL (``set_message_interval``): 0 → the default interval, −1 → off,
  under 1 ms → 1 ms, over 60 s → 60 s; an id the boat cannot send is FAILED (no
  ``ap_message`` for it).
- REQUEST_MESSAGE (``handle_command_request_message``): an id the boat can send
  (:mod:`.streams`, HOME_POSITION included) is sent at once; another is FAILED.
- DO_SET_MISSION_CURRENT (``handle_command_do_set_mission_current``): param1 the seq, an
  invalid one (``is_valid_index``: ≥ the item count) DENIED; param2 1 ``reset``s the
  mission first and ``resume``s it after; ``set_current_cmd`` failing is FAILED; then
  MISSION_CURRENT is volunteered (``send_message(MSG_CURRENT_WAYPOINT)``).
- DO_FENCE_ENABLE (``GCS_Fence.cpp``, ``handle_command_do_fence_enable``): the fence
  types param2 names enabled (1) or disabled (0, 2: ALT_MIN only), as
  :meth:`.fencing.Fencing.command` says.
- DO_REPOSITION (COMMAND_INT only: its x, y are the place): :mod:`.guided`.
- The parameter protocol (PARAM_*) is messages, not commands: :mod:`.params`.
- Anything else: UNSUPPORTED.
"""

from __future__ import annotations

from aslap.live.link import CUSTOM, mavlink
from aslap.rehearsal.guided import reposition
from aslap.rehearsal.streams import MISSION_CURRENT, STREAMS, send


def result(ok: bool) -> int:
    return mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_FAILED


def command(boat, msg) -> int:
    """The MAV_RESULT for COMMAND_LONG or COMMAND_INT ``msg`` to ``boat``."""
    c, p1, p2 = msg.command, msg.param1, msg.param2
    if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
        if p1 not in (0.0, 1.0):
            return mavlink.MAV_RESULT_UNSUPPORTED
        if boat.armed != bool(p1):
            boat.armed = bool(p1)
            boat._event("armed" if boat.armed else "disarmed")
        return mavlink.MAV_RESULT_ACCEPTED
    if c == mavlink.MAV_CMD_DO_SET_MODE:
        return set_mode_common(boat, int(p1), int(p2))
    if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
        return set_interval(boat, int(p1), int(p2))
    if c == mavlink.MAV_CMD_REQUEST_MESSAGE:
        if int(p1) in STREAMS:
            send(boat, int(p1))
        return result(int(p1) in STREAMS)
    if c == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
        return set_mission_current(boat, int(p1), p2 == 1.0)
    if c == mavlink.MAV_CMD_DO_FENCE_ENABLE:
        return boat.fencing.command(p1, p2)
    if c == mavlink.MAV_CMD_DO_REPOSITION and msg.get_type() == "COMMAND_INT":
        return reposition(boat, msg.x, msg.y, int(p2), "command")
    return mavlink.MAV_RESULT_UNSUPPORTED


def set_mode_common(boat, base_mode: int, custom_mode: int) -> int:
    if not int(base_mode) & CUSTOM:
        return mavlink.MAV_RESULT_UNSUPPORTED
    return result(boat.set_mode(custom_mode, "command"))


def set_interval(boat, msg_id: int, interval_us: int) -> int:
    if msg_id not in STREAMS:
        return mavlink.MAV_RESULT_FAILED
    if interval_us == 0:
        interval = STREAMS[msg_id]
    elif interval_us == -1:
        interval = None
    else:
        interval = min(max(interval_us, 1000), 60_000_000) / 1e6
    boat.intervals[msg_id] = interval
    boat._due[msg_id] = boat.now + (interval or 0.0)
    return mavlink.MAV_RESULT_ACCEPTED


def set_mission_current(boat, seq: int, reset: bool) -> int:
    mission = boat.auto.mission
    if not 0 <= seq < mission.total:
        return mavlink.MAV_RESULT_DENIED
    if reset:
        mission.reset()
    if not mission.set_current_cmd(seq):
        return mavlink.MAV_RESULT_FAILED
    if reset:
        mission.resume()
    boat._event("mission-current", seq=seq, state=mission.state, reset=reset)
    boat._due[MISSION_CURRENT] = boat.now  # volunteered, after the ACK
    return mavlink.MAV_RESULT_ACCEPTED
