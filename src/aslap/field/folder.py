"""Reading a session folder (:mod:`aslap.field.store` writes it; its notes say how):
the names of its files, and the last committed step, read without writing anything.

Everything read here comes from files that others may have damaged or crafted: a name
must match its pattern and resolve inside the folder, every number is checked before it
sizes anything, and anything a damaged ``session.json`` or ``state.json`` can raise
becomes one :class:`~aslap.errors.InputError` (for ``state.json``, naming ``aslap
session recover``).
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

from aslap.belief.fields import FormRule
from aslap.config import MissionConfig
from aslap.data.times import validate_timezone
from aslap.errors import InputError
from aslap.field.log import LOG_COLUMNS, log_dtype
from aslap.field.model import Model
from aslap.field.session import Session
from aslap.io import inside, sha256_hex
from aslap.models.discrepancy import DiscrepancyPrior
from aslap.version import refuse_newer

SCHEMA = 1
STATE_SCHEMA = 1
KIND = "aslap-session"
STATE_KIND = "aslap-session-state"
LOG = "readings.csv"
LATENT_LOG = "latent.csv"
HISTORY = "history.f64"
STATE = "state.json"
META = "session.json"
CHECKPOINT = r"belief-[0-9a-f]{16}\.npz"

DAMAGED = (KeyError, TypeError, ValueError, IndexError, AttributeError, OverflowError)


def recover_hint(folder: Path) -> str:
    return f"rebuild it from the log with: aslap session recover {folder}"


def _load_json(path: Path, what: str, hint: str = "") -> dict:
    hint = f"; {hint}" if hint else ""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        if hint:
            raise InputError(f"{path.parent}: no {path.name}{hint}") from None
        raise InputError(f"{path.parent}: not a session folder (no {path.name})") from None
    except (UnicodeDecodeError, ValueError, RecursionError, OSError) as exc:
        # ValueError: JSON's own errors, and an integer of more digits than Python reads
        raise InputError(f"{path}: damaged {what} ({exc}){hint}") from None
    if not isinstance(doc, dict):
        raise InputError(f"{path}: damaged {what} (not a JSON object){hint}")
    return doc


def session_of(folder: Path) -> Session:
    """The session ``session.json`` describes, before any reading."""
    if not folder.is_dir():
        raise InputError(f"{folder}: no such session folder")
    meta = _load_json(folder / META, "session file")
    if meta.get("kind") != KIND or not isinstance(meta.get("schema"), int):
        raise InputError(f"{folder}: {META} is not an aslap session")
    refuse_newer(str(folder), "session", meta["schema"], SCHEMA)
    model = Model.load(folder / "model")
    try:
        config = MissionConfig(**dict(meta["mission"]))
        team = [(str(a), int(b)) for a, b in meta["team"]]
        rule = FormRule(**meta["form_rule"])
        zone = meta.get("timezone")
        zone = None if zone is None else validate_timezone(str(zone))
        prior = meta.get("discrepancy_prior")
        prior = None if prior is None else _prior(prior)
        return Session(
            model, team, np.array(meta["start_cells"], dtype=np.int64), config,
            _whole(meta["seed"], "seed"), rule, zone, prior,
        )  # fmt: skip
    except (*DAMAGED, MemoryError, InputError) as exc:  # MemoryError: a huge horizon
        raise InputError(f"{folder}: damaged {META} ({type(exc).__name__}: {exc})") from None


def _prior(doc) -> DiscrepancyPrior:
    """δ's prior as ``session.json`` keeps it, its numbers within what a survey fits
    (normalised units: a variance or a white noise beyond 10⁶, a length beyond 10⁹ m,
    a log-sd beyond 100 are damage)."""
    if not isinstance(doc, dict):
        raise ValueError("discrepancy_prior must be an object")
    prior = DiscrepancyPrior.from_dict(doc)
    limits = {"variance": 1e6, "length_scale": 1e9, "variance_log_sd": 100.0}
    limits |= {"length_log_sd": 100.0, "white": 1e6}
    for name, high in limits.items():
        if not 0 <= getattr(prior, name) <= high:
            raise ValueError(f"discrepancy_prior.{name} must be from 0 to {high:g}")
    return prior


def _whole(value, what: str, low: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{what} must be a whole number ≥ {low}, got {value!r}")
    return value


def _load_state(folder: Path) -> dict:
    hint = recover_hint(folder)
    state = _load_json(folder / STATE, "session state", hint)
    schema = state.get("schema", 0)
    if not isinstance(schema, int) or state.get("kind") != STATE_KIND:
        raise InputError(f"{folder / STATE}: damaged session state; {hint}")
    refuse_newer(str(folder), "state", schema, STATE_SCHEMA)
    if schema < 1:  # before checkpoints and history.f64: the log says everything
        raise InputError(
            f"{folder}: a session from an older aslap; bring it up to date from its log "
            f"with: aslap session recover {folder}"
        )
    return state


def open_session(folder: str | Path) -> tuple[Session, dict]:
    """The session saved in ``folder``, as it was after its last committed step, and
    its state document; reads only (see the module notes)."""
    folder = Path(folder)
    session = session_of(folder)
    # With online kernels the belief's fields have the refitted models, which a
    # checkpoint does not hold: the log, replayed, refits them as the session did.
    for attempt in range(5 if session.config.online_kernels == "off" else 0):
        state = _load_state(folder)
        try:
            _restore(folder, session, state, from_checkpoint=True)
            return session, state
        except FileNotFoundError:  # a writer replaced the checkpoint meanwhile
            if attempt < 4 and _load_state(folder) != state:
                session = session_of(folder)
                continue
        except _CheckpointUnusable:
            pass
        break
    else:
        state = _load_state(folder)
    session = session_of(folder)
    _restore(folder, session, state, from_checkpoint=False)
    return session, state


class _CheckpointUnusable(Exception):
    """The checkpoint is damaged or absent from the state: rebuild from the log."""


def _restore(folder: Path, session: Session, state: dict, from_checkpoint: bool) -> None:
    try:
        log_bytes = _whole(state["log_bytes"], "log_bytes", 1)
        log_rows = _whole(state["log_rows"], "log_rows")
        step = _whole(state["step"], "step")
        N = session.team.n_robots
        waypoints = np.array(state["waypoints"], dtype=np.int64)
        gains = np.array(state["gains"], dtype=np.float64)
        if waypoints.shape != (N,) or gains.shape != (N,):
            raise ValueError(f"waypoints and gains must list the {N} robot(s)")
        if ((waypoints < 0) | (waypoints >= session.model.world.grid.n_cells)).any():
            raise ValueError("a waypoint is not a water cell")
        rng = state["plan_rng"]
        rows = _whole(state.get("history_rows", 0), "history_rows")
        latent_rows = latent_bytes = 0
        if session.models_discrepancy:
            latent_bytes = _whole(state["latent_bytes"], "latent_bytes", 1)
            latent_rows = _whole(state["latent_rows"], "latent_rows")
        elif state.get("latent_rows", 0) != 0:
            raise ValueError(f"latent readings in a session whose {META} has no δ")
        # The next step cuts the logs and the history to what this state committed, so
        # that must be there: whole lines of the logs, whole records of the history.
        try:
            recorded = os.path.getsize(folder / HISTORY) // (session.snapshots.width * 8)
            if rows > step or recorded < rows:
                raise ValueError(f"{HISTORY} does not match {STATE}")
            committed = _committed(folder, LOG, log_bytes, log_rows)
            if session.models_discrepancy:
                latent = _committed(folder, LATENT_LOG, latent_bytes, latent_rows)
        except FileNotFoundError as exc:  # not a writer's race: only checkpoints go
            raise ValueError(f"no {Path(exc.filename).name}") from None
        if from_checkpoint:
            _load_checkpoint(folder, session, state, (log_rows, latent_rows), step)
        else:
            log = parse_log(committed)
            if len(log) != log_rows:
                raise ValueError(f"{LOG} does not match {STATE}")
            more = parse_log(latent, LATENT_LOG) if session.models_discrepancy else None
            if more is not None and len(more) != latent_rows:
                raise ValueError(f"{LATENT_LOG} does not match {STATE}")
            session.replay_log(log, latent=more)
            # each step ends in a plan
            if step != (session.steps + 1 if log_rows or latent_rows else 0):
                raise ValueError(f"the step in {STATE} does not follow {LOG}")
        stream = np.array(state.get("stream_m", np.zeros(N)), dtype=np.float64)
        if stream.shape != (N,) or not (np.isfinite(stream) & (stream >= 0)).all():
            raise ValueError(f"stream_m must list {N} distance(s) ≥ 0")
        session.steps = step
        session.waypoints = waypoints
        session.gains = gains
        session.stream_m = stream
        session.plan_rng.bit_generator.state = rng
        if from_checkpoint:  # the history is read when something asks for it
            session.snapshots.saved_in(lambda: _read_history(folder, session, rows))
        else:  # the replay has taken every snapshot again
            session.snapshots.mark_saved()
    except (_CheckpointUnusable, FileNotFoundError):
        raise
    except (*DAMAGED, OSError, pd.errors.ParserError) as exc:
        raise InputError(
            f"{folder}: damaged session ({type(exc).__name__}: {exc}); {recover_hint(folder)}"
        ) from None


def _committed(folder: Path, name: str, size: int, rows: int) -> bytes:
    """The first ``size`` bytes of the log ``name``: its header and ``rows`` whole
    lines, or a ValueError."""
    if os.path.getsize(folder / name) < size:
        raise ValueError(f"{name} is shorter than {STATE} says")
    with open(folder / name, "rb") as fh:
        committed = fh.read(size)
    if not committed.endswith(b"\n") or committed.count(b"\n") != rows + 1:
        raise ValueError(f"{name} does not match {STATE}")
    return committed


def parse_log(data: bytes, name: str = LOG) -> pd.DataFrame:
    log = pd.read_csv(io.BytesIO(data), dtype={c: log_dtype(c) for c in LOG_COLUMNS})
    if list(log.columns) != list(LOG_COLUMNS):
        raise ValueError(f"{name} has columns {list(log.columns)}; expected {list(LOG_COLUMNS)}")
    return log


def _load_checkpoint(
    folder: Path, session: Session, state: dict, rows: tuple[int, int], step: int
) -> None:
    ref = state.get("checkpoint")
    if not isinstance(ref, dict):
        raise _CheckpointUnusable
    try:
        path = inside(folder, ref.get("file"), f"{folder / STATE}: checkpoint", CHECKPOINT)
    except InputError:
        raise _CheckpointUnusable from None
    blob = path.read_bytes()  # FileNotFoundError: a writer's race (open_session retries)
    if sha256_hex(blob) != ref.get("sha256"):
        raise _CheckpointUnusable
    try:
        with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        meta = json.loads(bytes(arrays.pop("meta")).decode("utf-8"))
        session.restore(meta, arrays)
    except (*DAMAGED, OSError, UnicodeDecodeError) as exc:
        raise _CheckpointUnusable from exc
    if (session.n_readings, session.n_latent) != rows or session.steps != step:
        raise _CheckpointUnusable


def _read_history(folder: Path, session: Session, rows: int) -> list:
    try:
        return session.snapshots.read(folder / HISTORY, rows)
    except (OSError, ValueError) as exc:
        raise InputError(f"{folder}: {exc}; {recover_hint(folder)}") from None
