"""``aslap fly``: a session that commands its boats itself, over MAVLink.

One loop, one thread, no blocking call: every link is polled with ``select``, every
exchange with a boat (the fence upload, a mission upload, a command) is a state machine
ticked by the loop, so a boat that stops answering never holds up another
(qgroundcontrol #3471).

1. **Start.** Take the session's writers' lock (for the whole flight), open the links,
   send aslap's own heartbeat (``MAV_TYPE_ONBOARD_CONTROLLER``, system 250, component
   191: never the crew's GCS id 255), and wait ``--connect-timeout`` for each boat's
   heartbeat and first fix. Ask for GLOBAL_POSITION_INT at 5 Hz
   (MAV_CMD_SET_MESSAGE_INTERVAL) and SYSTEM_TIME at 1 Hz. Check that every boat is in
   the area, then upload the area as each boat's geofence (:mod:`.protocol`,
   ``MAV_MISSION_TYPE_FENCE``). Until then nothing is written to the session.
2. **Readings** (NAMED_VALUE_FLOAT, or the rows of ``--readings-log``) are checked
   (finite, within ±10 sd of the survey), placed on the track (:mod:`.track`) and wait
   to be told.
3. **Arrival.** A boat has arrived when its latest fix is within the acceptance radius
   of its target (half a cell, or ``--radius``), or on MISSION_ITEM_REACHED near it.
4. **Decision** (Algorithm 1, lines 7–13, for the boats that arrived): once an arrived
   boat has a reading from its target cell (or, failing that, after ``--resend``
   seconds, any reading since it was sent), the session is told every reading since
   the last decision, plans, and the new waypoints of the arrived boats leave at once;
   then the step is committed as ``session step`` commits it, and the light outputs
   (``next.geojson``, the plans) are written. Maps are refreshed at most every
   ``--maps-every`` seconds. A boat that needs a target for another reason (the
   start, a return to GUIDED, a lost link back) is decided on its next reading, from
   where it is.
5. **Commands.** In GUIDED, SET_POSITION_TARGET_GLOBAL_INT (position only) is re-sent
   every ``--resend`` seconds until arrival; with ``--command mission`` a one-waypoint
   mission is uploaded and made current. Only armed boats in GUIDED (AUTO) are
   commanded; aslap never arms a boat and switches none to GUIDED unless
   ``--take-control``.
6. **Stop.** ``--steps N`` (every boat made N decisions in this run), ``--until-sd X``
   (φ̂'s mean sd below X), or Ctrl-C: commands stop (boats in GUIDED hold at their last
   target), the readings not yet told are told and committed, the maps written.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pandas as pd

from aslap.errors import InputError
from aslap.field.folder import open_session
from aslap.field.lock import writer_lock
from aslap.field.store import commit, write_outputs
from aslap.live import start
from aslap.live.contact import Contact
from aslap.live.fleet import Vehicle
from aslap.live.link import mavlink, position_target, waypoint_items
from aslap.live.protocol import Upload
from aslap.live.radio import Radio
from aslap.live.settings import FlyConfig, Stats
from aslap.live.tail import ReadingsTail


class Flight:
    """Fly the session in ``folder`` with ``fleet`` (:func:`~.fleet.build_fleet`);
    ``say`` prints a line (events, notes); ``view`` (optional) is called with the
    contacts about twice a second."""

    def __init__(self, folder, fleet: list[Vehicle], config: FlyConfig, say=print, view=None):
        self.folder, self.fleet, self.config = Path(folder), fleet, config
        self.say, self.view = say, view
        self.stop = False
        self.stats = Stats()
        self.contacts: list[Contact] = []
        self._noted: set = set()

    # ------------------------------------------------------------------ the run
    def run(self) -> dict:
        """Fly until a stop (see the module notes); returns a summary."""
        cfg = self.config
        with writer_lock(self.folder, "aslap fly"):
            self.session, self.state = open_session(self.folder)
            model = self.session.model
            self.radio = Radio(cfg.source_system, self.note)
            self.contacts = self.radio.contacts
            try:
                self._open()
                start.connect(self.radio, cfg, self.say)
                start.check_starts(self.radio, model)
                start.upload_fences(self.radio, model, cfg, self.say)
                start.take_control(self.radio, cfg, self.say)
                self._loop()
            finally:
                self.radio.close()
        return self.summary()

    def summary(self) -> dict:
        return {
            "decisions": {c.robot: c.decisions for c in self.contacts},
            "readings": {c.robot: c.readings for c in self.contacts},
            "dropped": {c.robot: dict(c.dropped) for c in self.contacts},
            "step": self.session.steps,
            "log_rows": self.session.n_readings,
        }

    def _open(self) -> None:
        cfg = self.config
        w = self.session.model.world
        radius = cfg.radius or 0.5 * float(min(w.grid.cell))
        reach = max(radius, float(max(w.grid.cell)))
        for spec in self.fleet:
            link = self.radio.link_for(spec.connection)
            col = np.asarray(w.survey.column(self.session.robot_sensor(spec.robot)), float)
            mu, sd = float(np.mean(col)), float(np.std(col))
            bounds = (mu - 10 * sd, mu + 10 * sd)
            c = Contact(spec, link, cfg.command == "mission", bounds, radius, reach)
            if spec.readings_log is not None:
                c.tail = ReadingsTail(spec.readings_log, cfg.timezone or self.session.timezone)
            self.contacts.append(c)

    def note(self, line: str, once=None) -> None:
        """Print ``note: line``; with ``once`` (a key), only the first time."""
        if once is not None:
            if once in self._noted:
                return
            self._noted.add(once)
            line += " (further such readings are dropped without a note)"
        self.say(f"note: {line}")

    # ------------------------------------------------------------------ the loop
    def _on_signal(self, signum, frame) -> None:
        self.stop = True

    def _loop(self) -> None:
        handlers = {}
        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                handlers[s] = signal.signal(s, self._on_signal)
            except ValueError:  # not the main thread (a library caller): no handlers
                pass
        session = self.session
        self._told = set(
            zip(session.log["robot"].tolist(), session.log["time"].tolist(), strict=True)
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
            for s, h in handlers.items():
                signal.signal(s, h)
            self._finish()

    def _turn(self) -> None:
        """One pass of the loop: who is in charge, readings placed, decisions, resends."""
        cfg, wall, now = self.config, time.time(), time.monotonic()
        for c in self.contacts:
            self._status(c, wall)
            c.place(self._cells_of)
            if c.upload is not None:
                c.upload.tick(now)
                if c.upload.done:
                    self._uploaded(c)
        deciding = [c for c in self.contacts if self._ready(c)]
        if deciding:
            w0, c0 = time.perf_counter(), time.process_time()
            self._decide(deciding)
            self.stats.decide_wall += time.perf_counter() - w0
            self.stats.decide_cpu += time.process_time() - c0
        for c in self.contacts:
            if c.commanding and c.target is not None and c.arrived_at is None:
                self._keep_sending(c, now)
        if self.view is not None and now - self._viewed >= 0.5:
            self._viewed = now
            self.view(self)
        if cfg.steps is not None and all(
            c.decisions >= cfg.steps or c.finished for c in self.contacts
        ):
            self.say(f"every boat made {cfg.steps} decision(s): stopping")
            self._deliver()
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
                self.say(f"{c.spec.label}: link back ({c.mode_name})")
        ok = c.commandable
        if ok and not c.commanding:
            c.commanding = True
            c.target, c.arrived_at, c.upload = None, None, None
            boot, lat, lon = c.track.latest
            c.need_boot = boot
            self.say(f"{c.spec.label}: {c.mode_name}: commanding it from ({lat:.6f}, {lon:.6f})")
        elif not ok and c.commanding:
            c.commanding = False
            c.target, c.arrived_at, c.need_boot, c.upload = None, None, None, None
            why = "link lost" if c.lost else (c.mode_name + ("" if c.armed else ", disarmed"))
            self.say(f"{c.spec.label}: {why}: aslap stopped commanding it")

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

    def _cells_of(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        cells, inside = self.session.model.cells_of(lat, lon)
        return np.where(inside, cells, -1)

    def _take_ready(self) -> pd.DataFrame | None:
        rows = []
        for c in self.contacts:
            for r in c.ready:
                key = (r[0], r[1])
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
        """Lines 7–13 of Algorithm 1 for the boats in ``deciding`` (see the notes)."""
        t_in = time.perf_counter()
        session = self.session
        if not self._tell(self._take_ready()):
            return  # nothing new to plan on: the boats wait for their next reading
        arrived = [c.arrived_at for c in deciding]
        t_told = time.perf_counter()
        session.ask(robots=[c.robot for c in deciding])
        self.stats.tell.append(t_told - t_in)
        self.stats.ask.append(time.perf_counter() - t_told)
        lat, lon = session.model.cell_degrees(session.waypoints)
        budgets = session.budget_status()
        for n in session.notes:
            self.say(n)
        for c in list(deciding):
            r = c.robot
            if budgets is not None and budgets[r]["home_for_good"]:
                c.finished = True
                deciding.remove(c)
                self.say(f"{c.spec.label}: home for good; aslap no longer commands it")
                continue
            c.set_target(float(lat[r]), float(lon[r]), int(session.waypoints[r]))
            c.route = None
            if (
                budgets is not None
                and budgets[r]["heading_home"]
                and self.config.command == "mission"
            ):
                cells = session.way_home(r)  # the whole way home, as one mission
                if cells:
                    wlat, wlon = session.model.cell_degrees(cells)
                    c.route = list(zip(wlat.tolist(), wlon.tolist(), strict=True))
                    c.set_target(c.route[-1][0], c.route[-1][1], int(cells[-1]))
            self._send(c)
            c.decisions += 1
        t_out = time.perf_counter()
        self.stats.latency.append(t_out - t_in)
        self.stats.hold += [t_out - t for t in arrived if t is not None]
        self.stats.decisions += 1
        self._commit(maps=False)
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
                self._deliver()
                self.stop = True

    def _commit(self, maps: bool) -> None:
        commit(self.folder, self.session, self.state)
        self.stats.readings = self.session.n_readings
        now = time.monotonic()
        due = maps or now - self._maps_at >= self.config.maps_every
        write_outputs(self.folder, self.session, maps=due, since=self._maps_step)
        if due:
            self._maps_at, self._maps_step = time.monotonic(), self.session.steps

    def _send(self, c: Contact) -> None:
        """Send ``c`` its target: a position target, or (``--command mission``) the upload
        of a one-waypoint mission, then making its waypoint current."""
        lat, lon, _ = c.target
        now = time.monotonic()
        c.sent = now
        if self.config.dry_run:
            if c.announced != c.target:
                c.announced = c.target
                kind = "mission item" if self.config.command == "mission" else "position target"
                self.say(f"dry run: would send {c.spec.label} a {kind} ({lat:.7f}, {lon:.7f})")
            return
        if self.config.command == "guided":
            boot = int(c.track.latest[0] * 1e3) if c.track.latest else 0
            position_target(c.link, c.sysid, c.compid, lat, lon, boot)
        else:
            _, hlat, hlon = c.track.latest
            route = c.route if c.route else [(lat, lon)]
            items = waypoint_items(c.sysid, c.compid, (hlat, hlon), *route)
            c.upload = Upload(
                c.link.mav, c.sysid, c.compid, items, mavlink.MAV_MISSION_TYPE_MISSION
            )
            c.upload.start(now)
            c.mission_state = "uploading"
        self.stats.commands += 1

    def _keep_sending(self, c: Contact, now: float) -> None:
        """Until arrival: re-send a position target every ``--resend`` s; a mission whose
        upload failed is uploaded again after as long, and the making current is re-sent
        every half second until its COMMAND_ACK."""
        if self.config.command == "guided" or self.config.dry_run:
            if now - c.sent >= self.config.resend:
                self._send(c)
            return
        state = c.mission_state
        if state == "failed" and now - c.sent >= self.config.resend:
            self._send(c)
        elif state == "current" and now - c.sent >= 0.5:
            if mavlink.MAV_CMD_DO_SET_MISSION_CURRENT in c.acks:
                c.mission_state = "flying"
            else:
                c.sent = now
                self.radio.command(c, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 1)

    def _uploaded(self, c: Contact) -> None:
        error, c.upload = c.upload.error, None
        if error is not None:
            self.note(f"{c.spec.label}: mission upload failed (the boat {error}); retrying")
            c.mission_state = "failed"
            return
        c.acks.pop(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, None)
        self.radio.command(c, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 1)
        c.mission_state, c.sent = "current", time.monotonic()

    def _deliver(self, seconds: float = 10.0) -> None:
        """Before a planned stop: finish the mission uploads under way (no new decision)
        for up to ``seconds``, so the last decision reaches its boat."""
        deadline = time.monotonic() + seconds
        while not self.stop and time.monotonic() < deadline:
            busy = [
                c
                for c in self.contacts
                if c.upload is not None
                or (
                    c.mission_state == "current"
                    and mavlink.MAV_CMD_DO_SET_MISSION_CURRENT not in c.acks
                )
            ]
            if not busy:
                return
            self.radio.heartbeat(time.time())
            self.radio.poll(0.02)
            now = time.monotonic()
            for c in busy:
                if c.upload is not None:
                    c.upload.tick(now)
                    if c.upload.done:
                        self._uploaded(c)
                else:
                    self._keep_sending(c, now)

    def _finish(self) -> None:
        """Tell and commit what is left (a last plan that moves no boat), write the maps."""
        for c in self.contacts:
            c.place(self._cells_of)
        if self._tell(self._take_ready()):
            self.session.ask(robots=[])
            self._commit(maps=True)
        elif self._maps_step != self.session.steps:
            write_outputs(self.folder, self.session, since=self._maps_step)
        kept = self.session.n_readings
        self.say(
            f"stopped: {kept} readings kept, step {self.session.steps}; decisions "
            + ", ".join(f"robot {c.robot}: {c.decisions}" for c in self.contacts)
        )
