"""``aslap fly``: a session that commands its boats itself, over MAVLink (the whole
sequence, with the ArduPilot sources it follows: ``docs/live.md``).

One loop, one thread, no blocking call: every link is polled with ``select``, every
exchange with a boat is a state machine ticked by the loop, so a boat that stops
answering never holds up another (qgroundcontrol #3471).

1. **Start** (:mod:`.start`, :mod:`.fencing`; nothing is written to the session until
   it has worked): the writers' lock; the links; aslap's heartbeat (an onboard
   controller, system 250, never the GCS's 255); each boat pinned to its autopilot's
   source (:mod:`.radio`) with a 3-D fix, its streams asked for, in the area; the
   crew's fence read, backed up and, where safe, replaced by the area; the boats
   handed over. Then an earlier flight's journal is taken in.
2. **Readings** (NAMED_VALUE_FLOAT from the autopilot or ``--value-component``, or
   ``--readings-log``) are checked, placed on the track (:mod:`.track`) and journaled
   (:mod:`aslap.field.journal`); latent readings likewise, in their own journal
   (:mod:`.latent`).
3. **Arrival**: the latest fix within the acceptance radius of the target, or
   MISSION_ITEM_REACHED near it.
4. **Decision** (Algorithm 1, lines 7–13, for the boats that arrived, once a reading
   from the target cell is in, or ``--resend`` s later any reading since): the
   journal synced, the readings told (then the latent readings), the plan asked, the
   step committed, and only then the commands sent (:mod:`.commands`); then the light
   outputs, the maps at most every ``--maps-every`` s. A boat where the next latent
   sample pays most is held there instead, for ``--latent-dwell`` s (:mod:`.hold`).
5. **Stalls** are said (:mod:`.health`); every line goes to the run's log ``fly.log``.
6. **Stop**: ``--steps N``, ``--until-sd X``, Ctrl-C, SIGTERM or SIGHUP: commands stop,
   what is left is told and committed, the crew's fences put back.
"""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd

from aslap.errors import InputError
from aslap.field.folder import open_session
from aslap.field.journal import Journal
from aslap.field.lock import writer_lock
from aslap.field.store import commit, take_journal, write_outputs
from aslap.gis.formats import load_writers
from aslap.live import commands, fencing, start
from aslap.live.check import check_fleet
from aslap.live.contact import HANDOVER_WAIT_S, Contact, reached_within
from aslap.live.fleet import Vehicle
from aslap.live.health import Health
from aslap.live.hold import Holds
from aslap.live.latent import LatentFeed
from aslap.live.link import mavlink, position_target
from aslap.live.radio import Radio
from aslap.live.settings import FlyConfig, Stats
from aslap.live.signing import Signing
from aslap.live.streams import ask_all
from aslap.live.tail import ReadingsTail

#: The session folder's file of the last MAVLink signing timestamp (:mod:`.signing`).
SIGNING_STAMP = "signing.json"
#: The run's log in the session folder: every line fly said, UTC-stamped.
RUN_LOG = "fly.log"


class Flight:
    """Fly the session in ``folder`` with ``fleet`` (:func:`~.fleet.build_fleet`);
    ``say`` prints a line (events, notes); ``view`` (optional) is called with the
    contacts about twice a second."""

    def __init__(self, folder, fleet: list[Vehicle], config: FlyConfig, say=print, view=None):
        self.folder, self.fleet, self.config = Path(folder), fleet, config
        self._say, self.view = say, view
        self._log, self._early = None, []  # the run's log (fly.log), lines before it opens
        self.health = Health()
        self._checked = -np.inf
        self.stop = False
        self.stats = Stats()
        self.contacts: list[Contact] = []
        self.journal: Journal | None = None
        self.latent: LatentFeed | None = None
        self.holds = Holds(config.latent_samples, config.latent_dwell)
        self._noted: set = set()
        self._handlers: dict = {}  # the signal handlers _catch_stops replaced

    # ------------------------------------------------------------------ the run
    def run(self) -> dict:
        """Fly until a stop (see the module notes); returns a summary."""
        cfg = self.config
        with writer_lock(self.folder, "aslap fly"):
            self.session, self.state = open_session(self.folder)
            model = self.session.model
            if cfg.latent_samples:
                self.session.require_discrepancy(f"--latent-samples {cfg.latent_samples}")
            self.latent = LatentFeed(self, cfg.latent_logs)
            signing = None
            if cfg.signing_key is not None:
                signing = Signing(cfg.signing_key, self.folder / SIGNING_STAMP)
            self.radio = Radio(cfg.source_system, self.note, signing, cfg.link_timeout)
            self.contacts = self.radio.contacts
            try:
                self._open()
                if cfg.check:
                    problems = check_fleet(self.radio, model, cfg, self.say)
                    if problems:
                        raise InputError(
                            f"--check: a flight would not work ({len(problems)} problem(s); "
                            f"the first: {problems[0]})"
                        )
                    self.say("check: a flight would work")
                    return self.summary()
                if cfg.restore_fence:
                    start.connect(self.radio, cfg, self.say, positions=False)
                    fencing.restore_fences(self.radio, self.folder, self.say)
                    return self.summary()
                start.connect(self.radio, cfg, self.say)
                start.check_starts(self.radio, model)
                fencing.prepare_fences(self.radio, model, cfg, self.folder, self.say)
                start.read_navigation(self.radio, cfg, self.say)
                start.take_control(self.radio, cfg, self.say)
                self._catch_stops()  # from here a Ctrl-C is a stop, never an abort
                try:
                    self._resume()
                    # The maps' writers load beside the loop, not at its first map write,
                    # where seconds of imports stalled it and overflowed the sockets (a
                    # crew's switch out of GUIDED and back in that moment went unheard).
                    threading.Thread(target=load_writers, daemon=True).start()
                    self._loop()
                finally:
                    self._release_stops()
            finally:
                if self.journal is not None:
                    self.journal.close()
                if self.latent is not None:
                    self.latent.close()
                changed = [c for c in self.contacts if c.fence_changed]
                if changed:
                    fencing.restore_fences(self.radio, self.folder, self.say, changed)
                self.radio.close()
                if self._log is not None:
                    self._log.close()
        return self.summary()

    def summary(self) -> dict:
        return {
            "decisions": {c.robot: c.decisions for c in self.contacts},
            "readings": {c.robot: c.readings for c in self.contacts},
            "dropped": {c.robot: dict(c.dropped) for c in self.contacts},
            "foreign": {c.robot: sum(c.foreign.values()) for c in self.contacts},
            "step": self.session.steps,
            "log_rows": self.session.n_readings,
            "latent": None if self.latent is None else self.latent.told,
            "latent_rows": self.session.n_latent,
        }

    def _open(self) -> None:
        cfg = self.config
        w = self.session.model.world
        radius = cfg.radius or 0.5 * float(min(w.grid.cell))
        reach = reached_within(radius, w.grid.cell)
        for spec in self.fleet:
            link = self.radio.link_for(spec.connection)
            col = np.asarray(w.survey.column(self.session.robot_sensor(spec.robot)), float)
            mu, sd = float(np.mean(col)), float(np.std(col))
            bounds = (mu - 10 * sd, mu + 10 * sd)
            c = Contact(spec, link, cfg.command == "mission", bounds, radius, reach)
            if spec.readings_log is not None:
                c.tail = ReadingsTail(spec.readings_log, cfg.timezone or self.session.timezone)
            c.latent = self.latent.intake()
            # the session's last waypoint: a boat still heading there is aslap's
            wlat, wlon = self.session.model.cell_degrees([self.session.waypoints[spec.robot]])
            c.known = [(float(wlat[0]), float(wlon[0]))]
            self.contacts.append(c)

    def _resume(self) -> None:
        """Take in what an earlier flight journaled but did not commit, then journal
        this one's readings (:mod:`aslap.field.journal`)."""
        taken, latent = take_journal(self.folder, self.session, self.state)
        if taken:
            self.say(
                f"took in {taken} reading(s) an earlier flight had received but not "
                f"committed (step {self.session.steps})"
            )
        taken = latent + self.latent.resume()
        if taken:
            self.say(
                f"took in {taken} latent reading(s) an earlier flight had received but not "
                f"told (step {self.session.steps})"
            )
        self.journal = Journal(self.folder)
        # What the budgets had charged each boat when this flight began: its stream's
        # distance is charged on top (Contact.moved_m, jitter filtered).
        self._stream_base = self.session.covered()
        self._log = open(self.folder / RUN_LOG, "a", encoding="utf-8")  # closed by run()
        self._log.writelines(self._early)
        self._early = []

    def say(self, line: str) -> None:
        """Print a line, and append it to the run's log ``fly.log`` (UTC-stamped) once
        the flight is under way (before, nothing is written to the session)."""
        self._say(line)
        stamped = f"{time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())} {line}\n"
        if self._log is None:
            self._early.append(stamped)
        else:
            self._log.write(stamped)
            self._log.flush()

    def note(self, line: str, once=None) -> None:
        """Print ``note: line`` (a line starting ``warning:`` as it is); with ``once``
        (a key), only the first time."""
        if once is not None:
            if once in self._noted:
                return
            self._noted.add(once)
        self.say(line if line.startswith("warning:") else f"note: {line}")

    # ------------------------------------------------------------------ the loop
    def _on_signal(self, signum, frame) -> None:
        self.stop = True

    def _catch_stops(self) -> None:
        """From now on SIGINT, SIGTERM and SIGHUP set :attr:`stop` (the loop ends at its
        next pass and commits), until :meth:`_release_stops`."""
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            try:
                self._handlers[s] = signal.signal(s, self._on_signal)
            except ValueError:  # not the main thread (a library caller): no handlers
                pass

    def _release_stops(self) -> None:
        """The handlers from before :meth:`_catch_stops` back (a second Ctrl-C during
        the last commit aborts it, as before the loop)."""
        while self._handlers:
            s, h = self._handlers.popitem()
            signal.signal(s, h)

    def _loop(self) -> None:
        session = self.session
        # A reading is the boat's (robot, time, value): its place comes from the track,
        # so a sonde log read again by a resumed flight, placed anew, is still a repeat.
        self._told = set(
            zip(
                session.log["robot"].tolist(),
                session.log["time"].tolist(),
                session.log["value"].tolist(),
                strict=True,
            )
        )
        self._maps_at, self._maps_step = time.monotonic(), session.steps
        self._viewed = -np.inf
        w0, c0 = time.perf_counter(), time.process_time()
        try:
            while not self.stop:
                self.radio.heartbeat(time.time())
                self.radio.poll(0.02)
                self._turn()
        finally:
            self.stats.loop_wall += time.perf_counter() - w0
            self.stats.loop_cpu += time.process_time() - c0
            self._release_stops()
            self._finish()

    def _place(self, c: Contact) -> None:
        """Place ``c``'s pending readings and journal them."""
        before = len(c.ready)
        c.place(self.cells_of)
        c.latent.place(c, self.cells_of)
        if self.journal is not None and len(c.ready) > before:
            self.journal.append(c.ready[before:])

    def _turn(self) -> None:
        """One pass of the loop: who is in charge, readings placed and journaled,
        decisions, resends."""
        cfg, wall, now = self.config, time.time(), time.monotonic()
        for c in self.contacts:
            self._status(c, wall)
            self._place(c)
            if c.exchange is not None:
                c.exchange.tick(now)
                if c.exchange.done:
                    commands.uploaded(self, c)
        self.journal.sync()
        new = self.latent.gather(self.contacts)
        self.latent.sync()
        self.holds.tick(self, new, now)
        if wall - self._checked >= 1.0:
            self._checked = wall
            for line in self.health.check(self.contacts, wall):
                self.say(line)
        deciding = [c for c in self.contacts if self._ready(c) and not self.holds.holding(c)]
        if deciding:
            w0, c0 = time.perf_counter(), time.process_time()
            self._decide(deciding)
            self.stats.decide_wall += time.perf_counter() - w0
            self.stats.decide_cpu += time.process_time() - c0
        for c in self.contacts:
            if c.commanding and c.target is not None and c.arrived_at is None:
                commands.keep_sending(self, c, now)
        if self.view is not None and now - self._viewed >= 0.5:
            self._viewed = now
            self.view(self)
        if cfg.steps is not None and all(
            c.decisions >= cfg.steps or c.finished for c in self.contacts
        ):
            self.say(f"every boat made {cfg.steps} decision(s): stopping")
            commands.deliver(self)
            self.stop = True

    def _status(self, c: Contact, wall: float) -> None:
        cfg = self.config
        if c.heard is not None:
            silent = wall - c.heard > cfg.link_timeout
            if silent and not c.lost:
                c.lost = True
                self.say(f"{c.spec.label}: link lost (no heartbeat for {cfg.link_timeout:g} s)")
            elif not silent and c.lost:
                c.lost = False
                c.watch.since = wall  # its streams get their time again (streams.py)
                self.say(f"{c.spec.label}: link back ({c.mode_name})")
        for line in c.news:
            self.say(line)
        c.news.clear()
        if not cfg.dry_run:
            for line in c.watch.check(c, wall, self._ask):
                self.say(line)
            if c.rebooted:
                c.rebooted = False
                self.say(
                    f"{c.spec.label}: rebooted (its boot time went back): every stream asked "
                    "for again"
                )
                ask_all(self.radio, c)
        if c.handing_overdue():
            self.say(
                f"{c.spec.label}: switched to {c.mode_name}, but no POSITION_TARGET_GLOBAL_INT "
                f"in {HANDOVER_WAIT_S:g} s of its clock: aslap cannot tell the crew's go-to "
                "from a plain switch, so it does not command it until the boat reports where "
                "it is going"
            )
        if c.restore_crew:
            self._restore_crew(c)
        ok = c.commandable
        if ok and not c.commanding:
            c.commanding, c.confirmed = True, False
            c.target, c.arrived_at, c.exchange = None, None, None
            boot, lat, lon = c.track.latest
            c.need_boot = boot
            self.say(f"{c.spec.label}: {c.mode_name}: commanding it from ({lat:.6f}, {lon:.6f})")
        elif not ok and c.commanding:
            c.commanding = False
            c.target, c.arrived_at, c.need_boot, c.exchange = None, None, None, None
            c.sent_targets.clear()
            self.say(f"{c.spec.label}: {c.why_not()}: aslap stopped commanding it")
            self.holds.drop(self, c)

    def _ask(self, c: Contact, msg_id: int, hz: float) -> None:
        self.radio.command(c, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def _restore_crew(self, c: Contact) -> None:
        """A target of aslap's landed after the crew's go-to and replaced it: the crew's
        target goes back, once (aslap puts back what it changed)."""
        c.restore_crew = False
        lat, lon = c.crew_target[0] / 1e7, c.crew_target[1] / 1e7
        if not self.config.dry_run:
            boot = int(c.track.latest[0] * 1e3) if c.track.latest else 0
            position_target(c.mav, c.sysid, c.compid, lat, lon, boot)
        self.say(
            f"{c.spec.label}: a target of aslap's reached it after the crew's go-to and "
            f"replaced it; the crew's target ({lat:.7f}, {lon:.7f}) sent back"
        )

    def _ready(self, c: Contact) -> bool:
        if not c.commanding or c.finished:
            return False
        if c.need_boot is not None:
            return c.read_since(c.need_boot)
        if c.arrived_at is None:
            return False
        if c.read_since(c.target_boot, c.target[2]):
            return True
        return time.perf_counter() - c.arrived_at >= self.config.resend and c.read_since(
            c.target_boot
        )

    def _charge(self) -> None:
        """The budgets charge each boat its position stream's distance (issue 24, 9)."""
        s = self.session
        for c in self.contacts:
            r = c.robot
            s.stream_m[r] = max(s.stream_m[r], self._stream_base[r] + c.moved_m)

    def cells_of(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        cells, inside = self.session.model.cells_of(lat, lon)
        return np.where(inside, cells, -1)

    def _take_ready(self) -> pd.DataFrame | None:
        rows = []
        for c in self.contacts:
            for r in c.ready:
                key = (r[0], r[1], r[4])
                if key not in self._told:
                    self._told.add(key)
                    rows.append(r[:5])
            c.ready = []
        if not rows:
            return None
        return pd.DataFrame(rows, columns=["robot", "time", "lat", "lon", "value"])

    def _tell(self, frame: pd.DataFrame | None) -> int:
        if frame is None:
            return 0
        try:
            return self.session.tell(frame, "aslap fly").accepted
        except InputError as exc:  # every fix outside the area: nothing taken
            self.note(str(exc))
            return 0

    def _decide(self, deciding: list[Contact]) -> None:
        """Lines 7–13 of Algorithm 1 for the boats in ``deciding`` (see the notes): the
        readings are on disk (journal) before they are told, and the step is committed
        before any command it makes leaves."""
        t_in = time.perf_counter()
        session = self.session
        self.journal.sync(force=True)
        self.latent.sync(force=True)
        if not self._tell(self._take_ready()) + self.latent.tell():
            return  # nothing new to plan on: the boats wait for their next reading
        t_told = time.perf_counter()
        self._charge()
        held = self.holds.choose(self, deciding)
        deciding = [c for c in deciding if c not in held]
        arrived = [c.arrived_at for c in deciding]
        session.ask(robots=[c.robot for c in deciding])
        self.stats.tell.append(t_told - t_in)
        self.stats.ask.append(time.perf_counter() - t_told)
        lat, lon = session.model.cell_degrees(session.waypoints)
        budgets = session.budget_status()
        for n in session.notes:
            self.say(n)
        deciding = commands.set_targets(self, deciding, lat, lon, budgets)
        t_planned = time.perf_counter()
        self._commit(maps=False, outputs=False)
        self.stats.commit.append(time.perf_counter() - t_planned)
        for c in deciding:
            commands.send(self, c)
            c.decisions += 1
        t_out = time.perf_counter()
        self.stats.latency.append(t_out - t_in)
        self.stats.hold += [t_out - t for t in arrived if t is not None]
        self.stats.decisions += 1
        self._outputs(maps=False)
        for c in deciding:
            r = c.robot
            self.say(
                f"step {session.steps}: robot {r} → ({lat[r]:.6f}, {lon[r]:.6f}) cell "
                f"{session.waypoints[r]}, {c.readings} readings, decision {c.decisions}"
            )
        if self.config.until_sd is not None:
            sd = float(np.mean(session.latent()[1]))
            if sd < self.config.until_sd:
                self.say(f"φ̂'s mean sd {sd:.4g} < --until-sd {self.config.until_sd:g}: stopping")
                commands.deliver(self)
                self.stop = True

    def _commit(self, maps: bool, outputs: bool = True) -> None:
        commit(self.folder, self.session, self.state)
        self.stats.readings = self.session.n_readings
        if outputs:
            self._outputs(maps)

    def _outputs(self, maps: bool) -> None:
        """The light outputs, and the maps if ``maps`` or ``--maps-every`` is due."""
        now = time.monotonic()
        due = maps or now - self._maps_at >= self.config.maps_every
        write_outputs(self.folder, self.session, maps=due, since=self._maps_step)
        if due:
            self._maps_at, self._maps_step = time.monotonic(), self.session.steps

    def _finish(self) -> None:
        """Tell and commit what is left (a last plan that moves no boat), write the maps."""
        for c in self.contacts:
            self._place(c)
        if self.journal is not None:
            self.journal.sync(force=True)
        self.latent.gather(self.contacts)
        self.latent.sync(force=True)
        if self._tell(self._take_ready()) + self.latent.tell():
            self._charge()
            self.session.ask(robots=[])
            self._commit(maps=True)
        elif self._maps_step != self.session.steps:
            write_outputs(self.folder, self.session, since=self._maps_step)
        kept = self.session.n_readings
        self.say(
            f"stopped: {kept} readings kept, step {self.session.steps}; decisions "
            + ", ".join(f"robot {c.robot}: {c.decisions}" for c in self.contacts)
        )
