"""A rehearsal boat's parameters: the few ArduPilot Rover parameters it follows, with
Rover's defaults and types, and the vehicle side of the MAVLink parameter protocol.

**The parameters** (name: default, type; where ArduPilot defines them):

- FENCE_ENABLE 0, FENCE_TYPE 6 (circle 2 + polygon 4, ``AC_FENCE_TYPE_DEFAULT`` for
  Rover), FENCE_ACTION 1 (RTL or Hold), all INT8; FENCE_RADIUS 300 m and FENCE_MARGIN
  2 m, REAL32; FENCE_OPTIONS 0, INT16 (bit 1: the union of inclusion areas) —
  ``libraries/AC_Fence/AC_Fence.cpp`` (``var_info``) and ``AC_Fence.h`` (types).
- AVOID_ENABLE 3 (bit 0 stop at the fence, bit 1 proximity), INT8 —
  ``libraries/AC_Avoidance/AC_Avoid.cpp`` (``var_info``), ``AC_Avoid.h``
  (``AC_AVOID_DEFAULT``).
- WP_RADIUS 2 m, REAL32 — ``libraries/AR_WPNav/AR_WPNav.cpp``
  (``AR_WPNAV_RADIUS_DEFAULT``).
- ATC_ACCEL_MAX 1 m/s² and ATC_DECEL_MAX 0 (0: the acceleration limit), REAL32 —
  ``libraries/APM_Control/AR_AttitudeControl.cpp`` (``AR_ATTCONTROL_THR_ACCEL_MAX``);
  they set the stopping distance of the stopping point (:mod:`.guided`).
- OA_TYPE 0 (no object avoidance), INT8 —
  ``libraries/AC_Avoidance/AP_OAPathPlanner.cpp`` (``var_info``).
- SYSID_THISMAV 1 (the boat's system id here), SYSID_MYGCS 255, INT16 —
  ``Rover/Parameters.cpp``, ``Parameters.h``; SYSID_ENFORCE 0 and MIS_DONE_BEHAVE 0
  (Hold), INT8 — ``Rover/Parameters.cpp`` (``ParametersG2``); MIS_RESTART 0 (resume),
  INT8 — ``libraries/AP_Mission/AP_Mission.cpp`` (``AP_MISSION_RESTART_DEFAULT``);
  FS_EKF_ACTION 1 (Hold; 0 disabled, 2 report only), INT8 — ``Rover/Parameters.cpp``
  (``GSCALAR(fs_ekf_action, …, FS_EKF_HOLD)``), acted on by ``Rover/ekf_check.cpp``
  (``failsafe_ekf_event``, :mod:`.gps`).

**Renamed** (``--param-names 4.7``): ArduPilot 4.7 moved the GCS parameters into
``libraries/GCS_MAVLink/GCS.cpp`` (``var_info``): SYSID_THISMAV became MAV_SYSID,
SYSID_MYGCS became MAV_GCS_SYSID, SYSID_ENFORCE became bit 0 of MAV_OPTIONS, and
MAV_GCS_SYSID_HI (default 0) makes the GCS a range of system ids, MAV_GCS_SYSID to
MAV_GCS_SYSID_HI, where it is not below MAV_GCS_SYSID. A boat of those names has no
SYSID_* parameter at all (a read of one goes unanswered); a setting given under an old
name is stored under the new one. (The ArduPilot copy this project can read predates
the rename: the names and the range follow issue 34's reading of it.)

A boat's store starts from these, then its spec's own settings (system id, arrival
radius, the union option), then ``BoatSpec.params``. Changing SYSID_THISMAV is kept but
takes effect, as on a vehicle, only after a reboot (never, here).

**Setting one** (``AP_Param::set_float``, ``libraries/AP_Param/AP_Param.cpp``): a NaN
or infinite value is ignored; an integer parameter takes the value plus 0.01 towards
its sign, clamped to its type's range, truncated; a REAL32 one is kept as a float32.

**The protocol** (``libraries/GCS_MAVLink/GCS_Param.cpp``): PARAM_REQUEST_READ with
``param_index`` −1 looks the name up, any other index the parameter at that index (an
unknown name or index: no answer at all); the PARAM_VALUE echoes the request's index
(−1, a uint16 on the wire, as 65535). PARAM_REQUEST_LIST sends every parameter, index by
index. PARAM_SET of an unknown name is dropped without an answer; otherwise the value is
set and the parameter is sent back, as ``AP_Param::save`` sends it, with index −1.
PARAM_VALUE carries the value as the float of the number (an integer parameter's 6 as
6.0, not its bytes), its MAV_PARAM_TYPE, the parameter count and the index. The order of
the parameters (their index) is alphabetical here; ArduPilot's follows its tables.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aslap.errors import InputError
from aslap.live.link import mavlink

INT8, INT16 = mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_INT16
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
RANGES = {INT8: (-128, 127), INT16: (-32768, 32767)}


@dataclass(frozen=True)
class Param:
    """One parameter's ArduPilot default and MAV_PARAM_TYPE."""

    default: float
    type: int


#: The parameters a rehearsal boat keeps (see the module notes).
DEFAULTS: dict[str, Param] = {
    "ATC_ACCEL_MAX": Param(1.0, REAL32),
    "ATC_DECEL_MAX": Param(0.0, REAL32),
    "AVOID_ENABLE": Param(3, INT8),
    "FENCE_ACTION": Param(1, INT8),
    "FENCE_ENABLE": Param(0, INT8),
    "FENCE_MARGIN": Param(2.0, REAL32),
    "FENCE_OPTIONS": Param(0, INT16),
    "FENCE_RADIUS": Param(300.0, REAL32),
    "FENCE_TYPE": Param(6, INT8),
    "FS_EKF_ACTION": Param(1, INT8),
    "MIS_DONE_BEHAVE": Param(0, INT8),
    "MIS_RESTART": Param(0, INT8),
    "OA_TYPE": Param(0, INT8),
    "SYSID_ENFORCE": Param(0, INT8),
    "SYSID_MYGCS": Param(255, INT16),
    "SYSID_THISMAV": Param(1, INT16),
    "WP_RADIUS": Param(2.0, REAL32),
}
NAMES = sorted(DEFAULTS)
#: The old names that ArduPilot 4.7 renamed, and what they became (module notes).
RENAMED = {"SYSID_THISMAV": "MAV_SYSID", "SYSID_MYGCS": "MAV_GCS_SYSID"}
#: The parameters of a boat of ArduPilot 4.7's names.
DEFAULTS_47: dict[str, Param] = {
    n: p for n, p in DEFAULTS.items() if n not in (*RENAMED, "SYSID_ENFORCE")
} | {
    "MAV_GCS_SYSID": Param(255, INT16),
    "MAV_GCS_SYSID_HI": Param(0, INT16),
    "MAV_OPTIONS": Param(0, INT16),
    "MAV_SYSID": Param(1, INT16),
}
#: Every name a boat of either generation keeps (``--param`` takes any of them).
KNOWN = DEFAULTS | DEFAULTS_47
#: ``--param-names``: the firmware generation whose names the boats answer to.
GENERATIONS = {"4.6": DEFAULTS, "4.7": DEFAULTS_47}


def stored(name: str, value: float) -> float | None:
    """What ``AP_Param::set_float`` keeps of ``value`` for ``name`` (None: ignored)."""
    if not math.isfinite(value):
        return None
    kind = KNOWN[name].type
    if kind == REAL32:
        return float(np.float32(value))
    lo, hi = RANGES[kind]
    return float(int(min(max(value + math.copysign(0.01, value), lo), hi)))


def check(name: str, value, option: str = "--param") -> tuple[str, float]:
    """A (name, value) a boat may start with: a parameter it keeps, a finite number, an
    integer within its type's range for an integer parameter; an InputError names
    ``option`` and what would be valid."""
    key = str(name).strip().upper()
    if key not in KNOWN:
        raise InputError(
            f"{option}: unknown parameter {name!r}; the boats keep {', '.join(sorted(KNOWN))}"
        )
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{option} {key}: the value must be a number, got {value!r}") from None
    kind = KNOWN[key].type
    if not math.isfinite(number):
        raise InputError(f"{option} {key}: the value must be finite, got {value!r}")
    if kind != REAL32:
        lo, hi = RANGES[kind]
        if number != int(number) or not lo <= number <= hi:
            raise InputError(
                f"{option} {key}: the value must be an integer {lo}..{hi}, got {value}"
            )
    return key, stored(key, number)


def parse_param(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` (``aslap boats --param``), checked by :func:`check`."""
    name, sep, value = str(text).partition("=")
    if not sep or not name.strip() or not value.strip():
        raise InputError(f"--param {text!r}: expected NAME=VALUE, e.g. FENCE_RADIUS=30")
    return check(name, value.strip())


class Params(dict):
    """A boat's parameters, name → value (float), defaults first (see the module notes);
    ``names`` the generation (:data:`GENERATIONS`); ``on_set(name, value)`` is told of
    each value a PARAM_SET keeps."""

    def __init__(self, *settings: tuple[str, float], names: str = "4.6", on_set=None):
        self.generation, self.table = names, GENERATIONS[names]
        self.names = sorted(self.table)
        super().__init__({n: float(self.table[n].default) for n in self.names})
        for name, value in settings:
            key, kept = check(name, value, "params")
            self._boot(key, kept)
        self.on_set = on_set

    def _boot(self, key: str, value: float) -> None:
        """A setting at boot, under this generation's name for it."""
        if key in self.table:
            self[key] = value
        elif key in RENAMED and RENAMED[key] in self.table:
            self[RENAMED[key]] = value
        elif key == "SYSID_ENFORCE" and "MAV_OPTIONS" in self.table:
            options = int(self["MAV_OPTIONS"])
            self["MAV_OPTIONS"] = float(options | 1 if value else options & ~1)
        else:
            raise InputError(
                f"params: {key} is not a parameter of ArduPilot {self.generation}'s names "
                f"(--param-names {'4.6' if self.generation == '4.7' else '4.7'} has it)"
            )

    def gcs_enforced(self) -> bool:
        """Whether only the GCS (and the vehicle's own system) is heard: SYSID_ENFORCE 1,
        or bit 0 of MAV_OPTIONS."""
        if "MAV_OPTIONS" in self:
            return bool(int(self["MAV_OPTIONS"]) & 1)
        return bool(int(self["SYSID_ENFORCE"]))

    def gcs_ids(self) -> range:
        """The system ids the boat takes for its GCS (module notes)."""
        if "MAV_GCS_SYSID" in self:
            lo, hi = int(self["MAV_GCS_SYSID"]), int(self["MAV_GCS_SYSID_HI"])
            return range(lo, max(lo, hi) + 1)
        lo = int(self["SYSID_MYGCS"])
        return range(lo, lo + 1)

    def set(self, name: str, value: float) -> bool:
        """Set ``name`` as a PARAM_SET does; False if the value is ignored."""
        kept = stored(name, value)
        if kept is None:
            return False
        self[name] = kept
        if self.on_set is not None:
            self.on_set(name, kept)
        return True

    def handle(self, msg, mav) -> None:
        """Answer a PARAM_REQUEST_READ, PARAM_REQUEST_LIST or PARAM_SET through ``mav``."""
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            for i, name in enumerate(self.names):
                self._send(mav, name, i)
            return
        name = _name(msg.param_id)
        if kind == "PARAM_REQUEST_READ":
            if msg.param_index != -1:
                if not 0 <= msg.param_index < len(self.names):
                    return
                name = self.names[msg.param_index]
            if name in self:
                self._send(mav, name, msg.param_index)
        elif kind == "PARAM_SET" and name in self:
            self.set(name, msg.param_value)
            self._send(mav, name, -1)

    def _send(self, mav, name: str, index: int) -> None:
        kind = self.table[name].type  # param_index is a uint16 here: ArduPilot's −1 is 65535
        mav.param_value_send(name.encode(), self[name], kind, len(self.names), index & 0xFFFF)


def _name(param_id) -> str:
    """A param_id (char[16], bytes or str, NUL-padded) as a name."""
    if isinstance(param_id, bytes | bytearray):
        param_id = param_id.decode("ascii", errors="replace")
    return str(param_id).split("\x00", 1)[0]
