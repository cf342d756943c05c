"""A rehearsal boat's sensor readings: who sends them, on which clock, and when not.

- **From the autopilot** (default): NAMED_VALUE_FLOAT from component 1 with the
  autopilot's ``time_boot_ms``, as a Lua script's ``gcs:send_named_float`` sends them
  (ArduPilot ``libraries/AP_Scripting``, through ``GCS_MAVLINK::send_named_float``).
- **From a companion computer** (``value_component``): a second MAVLink sender on the
  same link, same system id, that component id, with its own boot clock: it booted
  ``companion_boot_offset`` simulated seconds after the autopilot, so its
  ``time_boot_ms`` is that much smaller, and says nothing before. It sends its own
  HEARTBEAT at 1 Hz: MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, base mode 0,
  MAV_STATE_ACTIVE (what a companion running e.g. MAVROS or a pymavlink script sends).
- **Sensor stops** (``sensor_stops``, (start, end) simulated seconds): no reading at all
  (the sensor is not read, nothing is drawn).
"""

from __future__ import annotations

import numpy as np

from aslap.live.link import mavlink, value_name


class Readings:
    """The readings of ``boat`` (a :class:`~.boat.Boat`), at ``boat.spec.rate`` Hz."""

    def __init__(self, boat):
        self.boat = boat
        spec = boat.spec
        self.companion = None
        if spec.value_component is not None:
            self.companion = mavlink.MAVLink(boat._gate, spec.sysid, spec.value_component)
            self.companion.robust_parsing = True
        self._next, self._beat = 0.0, float(spec.companion_boot_offset)
        self._stopped = False

    def companion_ms(self) -> int | None:
        """The companion's ``time_boot_ms``, or None before it boots."""
        up = self.boat.now - self.boat.spec.companion_boot_offset
        return None if up < 0 else int(up * 1000) & 0xFFFFFFFF

    def step(self) -> None:
        """Send what is due at ``boat.now``."""
        boat, spec = self.boat, self.boat.spec
        now = boat.now
        if self.companion is not None and now >= self._beat:
            self._beat = _next_due(self._beat, 1.0, now)
            self.companion.heartbeat_send(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
        if now < self._next:
            return
        self._next = _next_due(self._next, 1 / spec.rate, now)
        stopped = any(a <= now < b for a, b in spec.sensor_stops)
        if stopped != self._stopped:
            self._stopped = stopped
            boat._event("sensor-stop" if stopped else "sensor-resume")
        if stopped:
            return
        sender, ms = boat.mav, boat.boot_ms()
        if self.companion is not None:
            sender, ms = self.companion, self.companion_ms()
            if ms is None:
                return
        lat, lon = boat.position
        value = boat.probe.read(lat, lon, boat.rng)
        if value is None:
            return
        value = float(np.float32(value))  # as it goes on the wire
        sender.named_value_float_send(ms, value_name(boat.probe.name).encode(), value)
        lost = not boat._gate.passed
        boat._event("reading", value=value, lat=lat, lon=lon, lost=lost)


def _next_due(due: float, interval: float, now: float) -> float:
    """The next time a stream is due: one interval on, or one interval from now if it
    fell behind (a stream never bursts to catch up, as ArduPilot's scheduler)."""
    due += interval
    return due if due > now else now + interval
