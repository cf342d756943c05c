"""Holding a boat where a latent sample pays most, for as long as the sample takes
(``aslap fly --latent-samples K --latent-dwell SECONDS``; issue 26).

**When.** While samples remain (K, less the holds under way), at each decision, after
the readings and latent readings are told and before the plan: if the session's
:meth:`~aslap.field.session.Session.latent_sample` names the cell a boat being decided
for is in (``at`` "position", and the cell of the boat's latest fix), that boat is held
there. It is left out of the plan (its waypoint stays its cell, as ``next.geojson``
shows) and sent nothing, and fly says ``latent: hold boat r at LAT,LON for a latent
sample (N left)``. The other boats are decided for and keep flying.

**What the boat does meanwhile** is ArduPilot's, since fly sends it nothing: in GUIDED a
Rover that has reached its position target stays there, a boat loitering at it
(``Rover/mode_guided.cpp``, ``ModeGuided::update``, SubMode::WP: once
``wp_nav.reached_destination()``, "we have reached the destination so stay here",
``start_loiter()`` for a boat, else ``stop_vehicle()``); a position target has no
timeout (only the heading, turn-rate and steering submodes stop after 3 s without an
update). At the first decision after a handover the boat is already loitering where it
is (``ModeGuided::_enter``). In AUTO (``--command mission``) it loiters at the
mission's last item, NAV_LOITER_UNLIM, which never completes
(``Rover/mode_auto.cpp``, ``ModeAuto::verify_loiter_unlimited`` returns false).

**Release.** When a latent reading from the held boat arrives (placed, or a
``--latent-log`` row) in the held cell, or ``--latent-dwell`` seconds (wall clock) pass
without one: a line says which; either way one sample is counted done (K − 1). The boat
is then decided for again as after a handover: once a reading of it since the hold
began is in. A held boat that stops being commanded (the crew took it, its link or fix
lost) ends its hold without counting a sample.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Hold:
    """Boat ``robot`` held at water cell ``cell`` (centre ``lat``, ``lon``, degrees)
    since ``since`` (monotonic s) and the boat's boot time ``boot`` (s)."""

    robot: int
    cell: int
    lat: float
    lon: float
    since: float
    boot: float


class Holds:
    """The boats held for latent samples: ``samples`` still to take, ``dwell`` seconds
    each at most (see the module notes)."""

    def __init__(self, samples: int, dwell: float):
        self.left, self.dwell = int(samples), float(dwell)
        self.held: dict[int, Hold] = {}

    def holding(self, c) -> bool:
        return c.robot in self.held

    def choose(self, flight, deciding: list) -> list:
        """At a decision for ``deciding`` (contacts): the boats held now (at most one)."""
        if self.left - len(self.held) <= 0:
            return []
        sample = flight.session.latent_sample()
        if sample is None or sample.at != "position":
            return []
        c = next((c for c in deciding if c.robot == sample.robot), None)
        if c is None or c.track.latest is None or c.robot in self.held:
            return []
        boot, lat, lon = c.track.latest
        if int(flight.cells_of(np.array([lat]), np.array([lon]))[0]) != sample.cell:
            return []  # decided after --resend away from its target: not where it is
        self.held[c.robot] = Hold(
            c.robot, sample.cell, sample.lat, sample.lon, time.monotonic(), boot
        )
        flight.say(
            f"latent: hold boat {c.robot} at {sample.lat:.7f},{sample.lon:.7f} for a latent "
            f"sample ({self.left} left)"
        )
        return [c]

    def tick(self, flight, new: list[tuple], now: float) -> None:
        """Release the boats whose latent reading is in (``new``: the rows gathered this
        pass, (robot, UTC s, lat, lon, value, cell)) or whose dwell ran out."""
        for robot, _, _, _, value, cell in new:
            h = self.held.get(int(robot))
            if h is not None and int(cell) == h.cell:
                self._release(flight, h)
                flight.say(
                    f"latent: boat {h.robot}'s latent reading at {h.lat:.7f},{h.lon:.7f} is in "
                    f"({flight.session.model.world.latent} {value:.6g}): released "
                    f"({self.left} left)"
                )
        for h in list(self.held.values()):
            if now - h.since >= self.dwell:
                self._release(flight, h)
                flight.say(
                    f"latent: no latent reading from boat {h.robot} at {h.lat:.7f},{h.lon:.7f} "
                    f"in --latent-dwell {self.dwell:g} s: released, the sample counted as not "
                    f"taken ({self.left} left)"
                )

    def _release(self, flight, h: Hold) -> None:
        del self.held[h.robot]
        self.left -= 1
        for c in flight.contacts:
            if c.robot == h.robot and c.commanding:
                c.need_boot = h.boot  # decided for again, on its readings since the hold

    def drop(self, flight, c) -> None:
        """``c`` is no longer commanded: its hold ends, no sample counted."""
        h = self.held.pop(c.robot, None)
        if h is not None:
            flight.say(
                f"latent: boat {c.robot} is no longer commanded: its hold ends ({self.left} left)"
            )
