"""A session as a folder that survives ``kill -9``, power cuts and a second writer.

::

    SESSION_DIR/
      session.json      what the session is (schema, team, starts, planner and goal,
                        seed, zone)
      model/            a copy of the model it plans on
      readings.csv      append-only log of the accepted readings
      latent.csv        append-only log of the accepted latent readings (a session
                        that models g's error δ; the same columns)
      history.f64       append-only: the belief each plan was made on (Ẑ's means and
                        variances per step, float64 records), for belief.nc
      belief-<hash>.npz checkpoint of the session after the last step (arrays, no
                        pickle; named by its SHA-256)
      state.json        the commit point: step, waypoints, the planner's stream, how
                        many bytes of the log and rows of the history are committed,
                        and the checkpoint's name and hash
      next.geojson      each robot's next waypoint
      plans/robot-<i>.plan, plans/robot-<i>.waypoints
      maps/             rasters of the current belief, tracks and readings as GeoJSON,
                        a goal's maps, belief.nc over the steps (:mod:`aslap.field.maps`)
      .lock             the writers' lock (:mod:`aslap.field.lock`)
      journal.csv       a live flight's readings as they arrive, before any commit
                        (:mod:`aslap.field.journal`; taken in by the next flight or
                        ``session recover``)
      fly.log           every line ``aslap fly`` said, UTC-stamped
      signing.json      the MAVLink signing timestamp reserved (:mod:`aslap.live.signing`)
      fence-backup/     the boats' own fences while a flight has replaced them

A step, under the writers' lock: the log's uncommitted tail (a step interrupted before
its commit) is cut and the new readings appended and synced; the history likewise; the
checkpoint is written (synced, its folder synced, renamed, the folder synced again); then
``state.json`` is replaced the same way, which commits the step; then the old
checkpoint goes and the derived files are rewritten from the session. Interrupted before
the commit, the previous state stands and the same command gives the same result.
Interrupted after, every reading of the rerun is a duplicate, and the rerun only rewrites
the derived files.

A command opens a session from its checkpoint (no replay of the log; the same bits as a
replay, tested) or, where the checkpoint is missing or damaged, by taking the logged
readings again in their original batches. ``aslap session recover`` rebuilds
``state.json``, the checkpoint, the history and every derived file from the log and
``session.json`` alone, asking the planner again after every step: the same files as the
uninterrupted session.

Readers take no lock and write nothing: they read ``state.json`` and what it names (the
log and history up to their committed lengths, the checkpoint, which a writer removes
only after naming its successor; a reader that loses that race reads again).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from aslap.config import to_dict
from aslap.data.times import validate_timezone
from aslap.errors import InputError
from aslap.field.folder import (
    CHECKPOINT,
    DAMAGED,
    HISTORY,
    KIND,
    LATENT_LOG,
    LOG,
    META,
    SCHEMA,
    STATE,
    STATE_KIND,
    STATE_SCHEMA,
    open_session,
    parse_log,
    session_of,
)
from aslap.field.formats import fence_polygons, qgc_plan, qgc_wpl, waypoints_geojson
from aslap.field.journal import JOURNAL, restart_journal, unlogged
from aslap.field.latent import LATENT_JOURNAL, read_latent_readings, unlogged_latent
from aslap.field.lock import writer_lock
from aslap.field.log import LOG_COLUMNS
from aslap.field.maps import write_session_maps
from aslap.field.model import MANIFEST, Model, arrays_file, read_manifest
from aslap.field.readings import read_readings
from aslap.field.session import Session
from aslap.field.team import TellReport
from aslap.io import (
    atomic_write,
    clear_temporaries,
    current_umask,
    fsync_path,
    npz_bytes,
    sha256_hex,
    write_json,
)
from aslap.version import __version__


# ---------------------------------------------------------------------- making one
def new_session(folder: str | Path, model_dir: str | Path, **create) -> Session:
    """Create ``folder`` (absent or empty) holding a new session on the model in
    ``model_dir``; ``create``: :meth:`Session.create`'s arguments but the model.

    The folder is built as a hidden sibling and renamed into place, so a failure at any
    point leaves nothing behind (and the same command can be run again)."""
    folder = Path(folder)
    if create.get("timezone") is not None:
        create["timezone"] = validate_timezone(create["timezone"])
    model = Model.load(model_dir)
    session = Session.create(model, **create)
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise InputError(f"--out {folder}: exists and is not an empty folder; choose another")
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}.new-"))
    except OSError as exc:
        raise InputError(f"--out {folder}: cannot create the folder ({exc.strerror})") from None
    try:
        os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp's is 0700
        _build(tmp, session, Path(model_dir))
        try:
            os.rename(tmp, folder)  # atomic; onto an empty folder too
        except OSError as exc:
            raise InputError(
                f"--out {folder}: cannot create the session there ({exc.strerror}); is "
                "another one being made?"
            ) from None
        fsync_path(folder.parent)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return session


def _build(folder: Path, session: Session, model_dir: Path) -> None:
    dest = folder / "model"
    dest.mkdir()
    source = arrays_file(model_dir, read_manifest(model_dir))
    for src, name in ((source, source.name), (model_dir / MANIFEST, MANIFEST)):
        blob = src.read_bytes()
        atomic_write(dest / name, lambda p, b=blob: p.write_bytes(b))
    meta = {
        "kind": KIND,
        "schema": SCHEMA,
        "aslap_version": __version__,
        "model_source": str(model_dir.resolve()),
        "team": [[name, k] for name, k in session.team_spec],
        "start_cells": session.start_cells.tolist(),
        "seed": session.seed,
        "mission": to_dict(session.config),
        "form_rule": dataclasses.asdict(session.rule),
        "timezone": session.timezone,
    }
    if session.models_discrepancy:  # fitted once, here: every later command reads it
        meta["discrepancy_prior"] = session.model.world.discrepancy_prior().to_dict()
    write_json(folder / META, meta)
    header = (",".join(LOG_COLUMNS) + "\n").encode()
    atomic_write(folder / LOG, lambda p: p.write_bytes(header))
    if session.models_discrepancy:
        atomic_write(folder / LATENT_LOG, lambda p: p.write_bytes(header))
    atomic_write(folder / HISTORY, lambda p: p.write_bytes(b""))
    _commit(folder, session, len(header), 0, len(header))
    write_outputs(folder, session, full=True)


# ---------------------------------------------------------------------- writing one
def step_session(
    folder: str | Path,
    readings: str | Path | pd.DataFrame | None = None,
    *,
    latent=(),
    wait: float = 0.0,
    timezone: str | None = None,
) -> tuple[Session, TellReport, tuple[str, ...]]:
    """Take in readings (a CSV file, or a table) and latent readings (one or several
    files or tables, :mod:`aslap.field.latent`), at least one of the two, and plan the
    next waypoints (see the module notes), holding the writers' lock (waiting up to
    ``wait`` seconds for it); ``timezone``: the zone of times that carry none (else the
    session's). Returns the session, what was done with the readings (``latent``: with
    the latent ones), and notes on how the files were read (each ``FILE: note``). Bad
    input, in any file, raises before anything is written."""
    folder = Path(folder)
    latent = [latent] if isinstance(latent, str | Path | pd.DataFrame) else list(latent)
    if readings is None and not latent:
        raise InputError("nothing to take in: give --readings FILE, --latent-readings FILE or both")
    if timezone is not None:
        timezone = validate_timezone(timezone)
    with writer_lock(folder, "aslap session step", wait):
        session, state = open_session(folder)
        zone = timezone or session.timezone
        notes: tuple[str, ...] = ()
        if readings is None or isinstance(readings, pd.DataFrame):
            frame, label = readings, "readings"
        else:
            frame, more = read_readings(readings, session.team.n_robots, zone)
            label, notes = str(readings), tuple(f"{readings}: {n}" for n in more)
        tables = []
        for i, item in enumerate(latent):
            if isinstance(item, pd.DataFrame):
                tables.append((item, f"latent readings {i + 1}"))
                continue
            session.require_discrepancy(str(item))  # before the file's own faults
            table, more = read_latent_readings(
                item, session.team.n_robots, session.model.world, zone
            )
            tables.append((table, str(item)))
            notes += tuple(f"{item}: {n}" for n in more)
        report = advance(folder, session, state, frame, label, timezone, tables)
    return session, report, notes


def advance(
    folder: Path,
    session: Session,
    state: dict,
    frame: pd.DataFrame | None,
    label: str,
    timezone: str | None = None,
    latent: list[tuple[pd.DataFrame, str]] = (),
) -> TellReport:
    """One step of an open session, by a caller that holds the writers' lock: tell the
    readings ``frame`` (None: none), then each latent table (with its label), ask if
    any was new, and commit (``state`` is updated); then the derived files."""
    report = TellReport(0, 0, 0) if frame is None else session.tell(frame, label, timezone)
    if latent:
        taken = [session.tell_latent(table, name, timezone) for table, name in latent]
        report = dataclasses.replace(report, latent=TellReport.total(taken))
    if report.taken:
        session.ask()
        commit(folder, session, state)
    else:
        _clear_checkpoints(folder, state)
    write_outputs(folder, session)
    return report


def commit(folder: Path, session: Session, state: dict) -> None:
    """Commit what ``session`` took in and planned since ``state`` (its last commit, by
    a caller that holds the writers' lock): the new log lines, the new history rows, the
    checkpoint, then ``state.json``; ``state`` is updated."""
    new = session.log.iloc[int(state["log_rows"]) :]
    log_bytes = _append(
        folder / LOG, int(state["log_bytes"]), new.to_csv(header=False, index=False).encode()
    )
    latent_bytes = None
    if session.models_discrepancy:
        new = session.latent_log.iloc[int(state["latent_rows"]) :]
        latent_bytes = _append(
            folder / LATENT_LOG,
            int(state["latent_bytes"]),
            new.to_csv(header=False, index=False).encode(),
        )
    width = session.snapshots.width * 8
    rows = int(state.get("history_rows", 0))
    pending = session.snapshots.unsaved()
    _append(folder / HISTORY, rows * width, session.snapshots.to_bytes(pending))
    state.clear()
    state.update(_commit(folder, session, log_bytes, rows + len(pending), latent_bytes))


def _append(path: Path, committed: int, data: bytes) -> int:
    """Cut ``path`` to its committed length (an interrupted step's tail), append
    ``data`` and sync it; returns the new length."""
    with open(path, "r+b") as fh:
        fh.truncate(committed)
        fh.seek(committed)
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
        return fh.tell()


def _commit(
    folder: Path,
    session: Session,
    log_bytes: int,
    history_rows: int,
    latent_bytes: int | None = None,
) -> dict:
    """Write the checkpoint, then ``state.json`` naming it (the commit), then remove the
    checkpoints it replaced. ``latent_bytes``: the latent log's committed length (a
    session that models δ)."""
    meta, arrays = session.state()
    arrays["meta"] = np.frombuffer(json.dumps(meta, allow_nan=False).encode(), dtype=np.uint8)
    blob = npz_bytes(arrays)
    digest = sha256_hex(blob)
    name = f"belief-{digest[:16]}.npz"
    atomic_write(folder / name, lambda p: p.write_bytes(blob))
    state = {
        "kind": STATE_KIND,
        "schema": STATE_SCHEMA,
        "step": session.steps,
        "batches": session.batches,
        "log_rows": session.n_readings,
        "log_bytes": int(log_bytes),
        "history_rows": int(history_rows),
        "checkpoint": {"file": name, "sha256": digest},
        "waypoints": session.waypoints.tolist(),
        "gains": session.gains.tolist(),
        "position": session.position.tolist(),
        "stream_m": session.stream_m.tolist(),
        "plan_rng": session.plan_rng.bit_generator.state,
    }
    if session.models_discrepancy:
        state |= {"latent_rows": session.n_latent, "latent_bytes": int(latent_bytes)}
    write_json(folder / STATE, state)
    session.snapshots.mark_saved()
    _clear_checkpoints(folder, state)
    return state


def _clear_checkpoints(folder: Path, state: dict) -> None:
    """Remove the checkpoints ``state`` does not name (replaced ones, and one a step
    killed before its commit, or after it but before this, left behind); none unless
    ``state`` names one of its own, present (a damaged state may name anything)."""
    ref = state.get("checkpoint")
    name = ref.get("file") if isinstance(ref, dict) else None
    if not (isinstance(name, str) and re.fullmatch(CHECKPOINT, name)):
        return
    if not (folder / name).is_file() or (folder / name).is_symlink():
        return
    for old in folder.glob("belief-*.npz"):
        if old.name != name:
            old.unlink(missing_ok=True)


def recover(folder: str | Path, wait: float = 0.0) -> Session:
    """Rebuild ``state.json``, the checkpoint, the history and the derived files of the
    session in ``folder`` from its logs and ``session.json`` (see the module notes):
    every complete line of the logs counts, each step planned again."""
    folder = Path(folder)
    with writer_lock(folder, "aslap session recover", wait):
        session = session_of(folder)
        log, log_bytes = _whole_log(folder, LOG)
        latent, latent_bytes = None, None
        if session.models_discrepancy:
            latent, latent_bytes = _whole_log(folder, LATENT_LOG, missing_ok=True)
        session.replay_log(log, plan=True, latent=latent)
        session.stream_m = _stream_of(folder, session.team.n_robots)
        atomic_write(
            folder / HISTORY, lambda p: p.write_bytes(session.snapshots.to_bytes(session.history))
        )
        state = _commit(folder, session, log_bytes, len(session.history), latent_bytes)
        for place in (folder, folder / "plans", folder / "maps"):
            clear_temporaries(place)
        write_outputs(folder, session, full=True)
        take_journal(folder, session, state)
    return session


def _whole_log(folder: Path, name: str, missing_ok: bool = False) -> tuple[pd.DataFrame, int]:
    """The complete lines of the log ``name`` (a line cut by a crash is no reading, and
    is cut off the file) and their length in bytes; ``missing_ok``: a missing log is
    written afresh, empty."""
    path = folder / name
    header = (",".join(LOG_COLUMNS) + "\n").encode()
    if missing_ok and not path.exists():
        atomic_write(path, lambda p: p.write_bytes(header))
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{folder}: cannot read its log {name} ({exc.strerror})") from None
    whole = data[: data.rfind(b"\n") + 1]
    try:
        log = parse_log(whole, name)
    except (*DAMAGED, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise InputError(f"{path}: damaged log ({exc}); nothing to recover from") from None
    if len(whole) < len(data):
        _append(path, len(whole), b"")
    return log, len(whole)


def _stream_of(folder: Path, n: int) -> np.ndarray:
    """The position streams' distances the old ``state.json`` kept, if it still reads
    (the log holds only the readings' fixes); else none."""
    try:
        value = np.array(json.loads((folder / STATE).read_text())["stream_m"], dtype=float)
        if value.shape == (n,) and (np.isfinite(value) & (value >= 0)).all():
            return value
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return np.zeros(n)


def take_journal(folder: Path, session: Session, state: dict) -> tuple[int, int]:
    """Take in the readings a flight journaled that the log lacks (:mod:`.journal`), as
    one step, commit, and start the journal afresh; by a caller that holds the
    writers' lock. The latent readings it journaled
    (:data:`~aslap.field.latent.LATENT_JOURNAL`) follow, as another step, where the
    session models δ. Returns how many readings and latent readings were taken."""
    rows = unlogged(folder, session)
    taken = 0
    if len(rows):
        try:
            taken = advance(folder, session, state, rows, f"{folder / JOURNAL}").accepted
        except InputError:  # every fix outside the area: nothing to take
            taken = 0
    if (folder / JOURNAL).exists():
        restart_journal(folder)
    latent_folder, latent_taken = folder / LATENT_JOURNAL, 0
    if session.models_discrepancy and (latent_folder / JOURNAL).exists():
        more = unlogged_latent(folder, session)
        if len(more):
            label = f"{latent_folder / JOURNAL}"
            try:
                report = advance(folder, session, state, None, label, latent=[(more, label)])
                latent_taken = report.latent.accepted
            except InputError:  # every fix outside the area: nothing to take
                pass
        restart_journal(latent_folder)
    return taken, latent_taken


def write_outputs(
    folder: Path, session: Session, full: bool = False, maps: bool = True, since=None
) -> None:
    """next.geojson, the per-robot Plan and WPL files and (``maps``) the maps, from the
    session's state (first clearing what writes killed part way left behind); ``full``:
    rewrite what is otherwise appended to; ``since``: the step the maps were last
    written at, if not the step before."""
    for place in (folder, folder / "plans", folder / "maps"):
        clear_temporaries(place)
    model = session.model
    rows = session.waypoint_table().to_dict("records")
    sample = session.latent_sample()
    doc = waypoints_geojson(rows, session.steps, None if sample is None else sample.to_dict())
    write_json(folder / "next.geojson", doc)
    plans = folder / "plans"
    plans.mkdir(exist_ok=True)
    fence = fence_polygons(model)
    acceptance = 0.5 * min(model.world.grid.cell)
    hlat, hlon = model.cell_degrees(session.position)
    for r in rows:
        i = int(r["robot"])
        home, wp = (float(hlat[i]), float(hlon[i])), (float(r["lat"]), float(r["lon"]))
        write_json(plans / f"robot-{i}.plan", qgc_plan(home, wp, acceptance, fence))
        text = qgc_wpl(home, wp, acceptance)
        atomic_write(plans / f"robot-{i}.waypoints", lambda p, t=text: p.write_text(t))
    if maps:
        write_session_maps(folder / "maps", session, full, since)
