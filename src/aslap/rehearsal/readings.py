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
- **Latent samples** (``latent_after``, simulated seconds; issue 26): a boat that has
  stood still that long sends one NAMED_VALUE_FLOAT named after the latent (cut to 10
  bytes), from the same component and on the same clock as its readings: the latent's
  truth at its cell plus the survey's latent noise (:class:`LatentSampler`), as the
  crew's settled probe would report it. One per stop: the next once the boat has moved
  and stood still that long again.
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
        self.latent = None
        if spec.latent_after is not None and boat.latent_probe is not None:
            self.latent = LatentSampler(boat, spec.latent_after)

    def companion_ms(self) -> int | None:
        """The companion's ``time_boot_ms``, or None before it boots."""
        up = self.boat.now - self.boat.spec.companion_boot_offset
        return None if up < 0 else int(up * 1000) & 0xFFFFFFFF

    def sender(self):
        """The sender of the readings and its ``time_boot_ms`` now (None before it
        boots)."""
        if self.companion is not None:
            return self.companion, self.companion_ms()
        return self.boat.mav, self.boat.boot_ms()

    def step(self) -> None:
        """Send what is due at ``boat.now``."""
        boat, spec = self.boat, self.boat.spec
        now = boat.now
        if self.latent is not None:
            self.latent.step(*self.sender())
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
        sender, ms = self.sender()
        if ms is None:
            return
        lat, lon = boat.position
        value = boat.probe.read(lat, lon, boat.rng)
        if value is None:
            return
        value = float(np.float32(value))  # as it goes on the wire
        sender.named_value_float_send(ms, value_name(boat.probe.name).encode(), value)
        lost = not boat._gate.passed
        # utc: when the reading was taken, on the clock the boat's SYSTEM_TIME tells.
        utc = round(boat.unix_start + now, 3)
        boat._event("reading", value=value, lat=lat, lon=lon, utc=utc, lost=lost)


class LatentSampler:
    """One latent reading per stop of ``boat`` (see the module notes): once it has stood
    still ``after`` simulated seconds, ``boat.latent_probe``'s reading at its place,
    drawn from ``boat.latent_rng``."""

    def __init__(self, boat, after: float):
        self.boat, self.after = boat, float(after)
        self._still: tuple[float, float] | None = None  # where it stands (local m)
        self._since = 0.0
        self._sent = False

    def step(self, sender, ms: int | None) -> None:
        boat = self.boat
        here = (boat.x, boat.y)
        if here != self._still:
            self._still, self._since, self._sent = here, boat.now, False
            return
        if self._sent or ms is None or boat.now - self._since < self.after:
            return
        self._sent = True
        lat, lon = boat.position
        value = boat.latent_probe.read(lat, lon, boat.latent_rng)
        if value is None:
            return  # outside the area: nothing to sample
        value = float(np.float32(value))
        name = value_name(boat.latent_probe.name).encode()
        sender.named_value_float_send(ms, name, value)
        lost = not boat._gate.passed
        boat._event("latent-reading", value=value, lat=lat, lon=lon, lost=lost)


def _next_due(due: float, interval: float, now: float) -> float:
    """The next time a stream is due: one interval on, or one interval from now if it
    fell behind (a stream never bursts to catch up, as ArduPilot's scheduler)."""
    due += interval
    return due if due > now else now + interval
