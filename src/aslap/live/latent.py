"""Direct readings of the latent during a flight (issue 26): a settled ORP probe's value,
a lab's result for a water sample, told to the session as ``session step
--latent-readings`` tells them (:meth:`~aslap.field.session.Session.tell_latent`: they
condition g's error δ, and never move a boat).

**What.** A boat's NAMED_VALUE_FLOAT named after the session's latent (its name cut to
10 bytes, as a sensor's: :func:`~aslap.live.link.value_name`), from the component its
readings come from (the autopilot, or ``--value-component``), timed by that
component's clock and placed on the boat's track like any reading
(:func:`~aslap.live.track.place_pending`): the boat's fix at the reading's time. Or the
rows the crew appends to a ``--latent-log FILE`` (the columns of a ``--latent-readings``
file, robot,time,lat,lon,value: the fix is the row's own), followed like
``--readings-log`` (:class:`~aslap.live.tail.LatentTail`).

**Checks.** A repeat of a packet (boot time and value) counts once; a reading is the
boat's (robot, time, value), and one already taken (this flight, or in the session's
latent log) is dropped. A NaN, or a value more than 10 survey sds from the survey's
mean (:func:`~aslap.field.latent.unit_bounds`, the session's own unit check), is
dropped with a ``warning:`` naming the boat, once per boat and reason. A session that
does not model δ ignores latent readings, with one ``note:``.

**Nothing lost.** Each latent reading taken is appended at once to a second journal,
``SESSION_DIR/latent-journal/journal.csv`` (:data:`~aslap.field.latent.LATENT_JOURNAL`;
:class:`~aslap.field.journal.Journal`'s format and syncing: at least once a second and
before every decision). A resumed fly takes in what the latent log lacks as one step
(:func:`~aslap.field.latent.unlogged_latent`, then the session's own step), commits and
starts it afresh.

**When told.** At the next decision, after the readings (as ``session step`` takes
readings, then latent readings, then plans), and at the stop; a decision with only
latent readings new is a step like any other. Told with the observables, a latent
reading waits for no decision of its own: the planners read g's part, which it does not
change.
"""

from __future__ import annotations

import math
from collections import Counter, deque

import numpy as np
import pandas as pd

from aslap.errors import InputError
from aslap.field.journal import JOURNAL, Journal, restart_journal
from aslap.field.latent import LATENT_JOURNAL, unit_bounds, unlogged_latent
from aslap.field.store import advance
from aslap.live.contact import with_cells
from aslap.live.link import value_name
from aslap.live.tail import LatentTail
from aslap.live.track import place_pending

#: Latent packets remembered per boat for dropping repeats.
REMEMBER = 256
#: The once-key of the note that a session without δ ignores latent readings.
OFF = ("latent-off",)


def off_line(session) -> str:
    return (
        f"latent readings ({session.model.world.latent}) are ignored: this session does not "
        "model g's error (it was made with --discrepancy off, or by an aslap before latent "
        "readings)"
    )


def range_line(robot: int, value: float, bounds: tuple[float, float], latent: str):
    """Why a latent value is dropped ((reason, line)), or None if it is kept."""
    lo, hi = bounds
    if not math.isfinite(value):
        return "latent-nan", f"warning: robot {robot}: a latent reading of {value} dropped"
    if not lo <= value <= hi:
        return "latent-range", (
            f"warning: robot {robot}: a latent reading of {latent} {value:g} dropped (outside "
            f"{lo:.4g}..{hi:.4g}, ±10 sd of the survey: is it in the survey's units?)"
        )
    return None


class LatentIntake:
    """One boat's latent NAMED_VALUE_FLOATs (``name``): kept to be placed on its track
    (``pending``, as :class:`~aslap.live.contact.Contact` keeps readings), then
    ``ready`` as (robot, UTC s, lat, lon, value, boot s, cell). ``bounds``: the values
    taken (physical units); ``off``: why they are ignored (None: the session models δ)."""

    def __init__(self, name: str, latent: str, bounds: tuple[float, float], off: str | None = None):
        self.name, self.latent, self.bounds, self.off = name, latent, bounds, off
        self.pending: list[tuple[str, float, float]] = []
        self.ready: list[tuple] = []
        self._recent: deque = deque(maxlen=REMEMBER)
        self.dropped: Counter = Counter()

    def take(self, robot: int, kind: str, t: float, boot_ms: int, value: float):
        """A packet (``kind`` "boot": ``t`` on the boat's clock; "utc"): kept, or why
        not ((reason, line[, once-key]); None: kept or a repeat)."""
        if self.off is not None:
            return "latent-off", self.off, OFF
        key = (int(boot_ms), float(value))
        if key in self._recent:
            return None
        self._recent.append(key)
        why = range_line(robot, value, self.bounds, self.latent)
        if why is not None:
            self.dropped[why[0]] += 1
            return why
        self.pending.append((kind, t, float(value)))
        return None

    def place(self, c, cells_of) -> None:
        """Place what ``c`` (the boat's :class:`~aslap.live.contact.Contact`) has a
        track for, as its readings are placed."""
        offset = c.clock.offset
        if offset is None or not self.pending:
            return
        self.pending, placed, dropped = place_pending(self.pending, offset, c.track, c.fix_until)
        self.dropped.update(dropped)
        self.ready += with_cells(c.robot, placed, cells_of)


class LatentFeed:
    """A flight's latent readings (see the module notes): gathered from every boat and
    ``--latent-log`` file, journaled, told at decisions. ``flight``: the
    :class:`~aslap.live.fly.Flight` (its session open)."""

    def __init__(self, flight, logs=()):
        self.flight = flight
        session = flight.session
        world = session.model.world
        self.enabled = session.models_discrepancy
        self.name, self.latent = value_name(world.latent), world.latent
        self.bounds = unit_bounds(world)[2:]
        zone = flight.config.timezone or session.timezone
        n = session.team.n_robots
        self.tails = [LatentTail(p, world.latent, n, zone) for p in logs] if self.enabled else []
        if logs and not self.enabled:
            flight.note(f"{off_line(session)}: --latent-log not followed", once=OFF)
        self.journal: Journal | None = None
        self.ready: list[tuple] = []  # (robot, UTC s, lat, lon, value, cell), to be told
        self.seen = set(
            zip(
                *(session.latent_log[k].tolist() for k in ("robot", "time", "value")),
                strict=True,
            )
        )
        self.told = 0

    def intake(self) -> LatentIntake:
        """A boat's intake of latent NAMED_VALUE_FLOATs."""
        off = None if self.enabled else off_line(self.flight.session)
        return LatentIntake(self.name, self.latent, self.bounds, off)

    def resume(self) -> int:
        """Take in what an earlier flight journaled and did not tell (module notes), then
        open this flight's journal; returns how many were taken."""
        if not self.enabled:
            return 0
        f = self.flight
        folder = f.folder / LATENT_JOURNAL
        rows, taken = unlogged_latent(f.folder, f.session), 0
        if len(rows):
            label = str(folder / JOURNAL)
            try:
                report = advance(f.folder, f.session, f.state, None, label, latent=[(rows, label)])
                taken = report.latent.accepted
            except InputError as exc:  # every fix outside the area
                f.note(str(exc))
        folder.mkdir(exist_ok=True)
        if (folder / JOURNAL).exists():
            restart_journal(folder)
        self.journal = Journal(folder)
        return taken

    def gather(self, contacts) -> list[tuple]:
        """The latent readings new since the last call, from the boats' intakes (placed
        by :meth:`LatentIntake.place`) and the logs, repeats dropped: journaled and kept
        to be told; returned as (robot, UTC s, lat, lon, value, cell)."""
        f = self.flight
        rows = []
        for c in contacts:
            if c.latent is not None:
                rows += [(r[0], r[1], r[2], r[3], r[4], r[6]) for r in c.latent.ready]
                c.latent.ready = []
        logged = []
        for tail in self.tails:
            got, notes = tail.poll()
            for line in notes:
                f.note(line)
            for r, t, lat, lon, v in got:
                why = range_line(r, v, self.bounds, self.latent)
                if why is not None:
                    f.note(f"{why[1]} ({tail.path}; further such readings are dropped without a "
                           "note)", once=(why[0], r))  # fmt: skip
                else:
                    logged.append((r, t, lat, lon, v))
        if logged:
            cells = f.cells_of(np.array([r[2] for r in logged]), np.array([r[3] for r in logged]))
            rows += [(*r, int(c)) for r, c in zip(logged, cells, strict=True)]
        new = []
        for row in rows:
            key = (int(row[0]), float(row[1]), float(row[4]))
            if key not in self.seen:
                self.seen.add(key)
                new.append(row)
        if new and self.journal is not None:
            self.journal.append(new)
        self.ready += new
        return new

    def sync(self, force: bool = False) -> None:
        if self.journal is not None:
            self.journal.sync(force)

    def tell(self) -> int:
        """Tell the session the latent readings gathered (:meth:`Session.tell_latent`);
        returns how many it took. Bad ones (every fix outside the area) are a note."""
        if not self.ready:
            return 0
        frame = pd.DataFrame(
            [r[:5] for r in self.ready], columns=["robot", "time", "lat", "lon", "value"]
        )
        self.ready = []
        try:
            report = self.flight.session.tell_latent(frame, "aslap fly (latent readings)")
        except InputError as exc:
            self.flight.note(str(exc))
            return 0
        if report.outside:
            self.flight.note(f"{report.outside} latent reading(s) outside the area dropped")
        self.told += report.accepted
        return report.accepted

    def close(self) -> None:
        if self.journal is not None:
            self.journal.close()
