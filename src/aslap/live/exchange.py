"""Exchanges with every boat at once, each a state machine ticked by one loop (no boat
waits for another): uploads and downloads through the mission protocol, commands
re-sent until they take, parameters read."""

from __future__ import annotations

import time

import numpy as np

from aslap.live.protocol import Download, Upload

#: Whole uploads tried per boat when one is cancelled or not answered.
UPLOAD_TRIES = 3


def _run(radio, contacts, begin, finished) -> None:
    """Start ``begin(c)`` for every boat, tick the exchanges, and call ``finished(c,
    exchange)`` as each ends (it may ``begin`` again)."""
    for c in contacts:
        begin(c)
    while any(c.exchange is not None for c in contacts):
        radio.heartbeat(time.time())
        radio.poll(0.01)
        now = time.monotonic()
        for c in contacts:
            if c.exchange is None:
                continue
            c.exchange.tick(now)
            if c.exchange.done:
                done, c.exchange = c.exchange, None
                finished(c, done)


def upload_all(radio, contacts, items_of, mission_type: int) -> dict[int, str | None]:
    """Upload ``items_of(c)`` to every boat in ``contacts`` at once (:mod:`.protocol`);
    an upload that is cancelled or not answered is tried again, :data:`UPLOAD_TRIES` in
    all. Returns each robot's error (None: accepted)."""
    tries, errors = {}, {}

    def begin(c) -> None:
        tries[c.robot] = tries.get(c.robot, 0) + 1
        c.exchange = Upload(c.mav, c.sysid, c.compid, items_of(c), mission_type)
        c.exchange.start(time.monotonic())

    def finished(c, up) -> None:
        error = up.error
        retry = error is not None and ("CANCELLED" in error or error.startswith("did not"))
        if retry and tries[c.robot] < UPLOAD_TRIES:
            begin(c)
        else:
            errors[c.robot] = error

    _run(radio, contacts, begin, finished)
    return errors


def command_until(radio, contacts, command: tuple, done, seconds: float = 3.0) -> None:
    """Send COMMAND_LONG ``command`` (id, params…) to each boat in ``contacts`` every
    half second until ``done(c)`` (its ACK, its heartbeat) or ``seconds`` have passed."""
    pending = list(contacts)
    deadline, sent = time.monotonic() + seconds, -np.inf
    while pending and time.monotonic() < deadline:
        if time.monotonic() - sent > 0.5:
            for c in pending:
                c.acks.pop(command[0], None)
                radio.command(c, *command)
            sent = time.monotonic()
        radio.heartbeat(time.time())
        radio.poll(0.02)
        pending = [c for c in pending if not done(c)]


def read_params(radio, contacts, names, seconds: float = 3.0, enough=None) -> dict[int, list[str]]:
    """Ask each boat for ``names`` (PARAM_REQUEST_READ every half second until each has
    answered, or ``enough(unanswered)`` says the rest need no wait: a firmware that has
    only one of two sets of names); returns each robot's names still unanswered."""
    deadline, sent = time.monotonic() + seconds, -np.inf
    for c in contacts:
        for n in names:
            c.params.pop(n, None)
    missing = {c.robot: list(names) for c in contacts}

    def waiting() -> bool:
        return any(m and not (enough is not None and enough(m)) for m in missing.values())

    while waiting() and time.monotonic() < deadline:
        if time.monotonic() - sent > 0.5:
            for c in contacts:
                for n in missing[c.robot]:
                    c.mav.param_request_read_send(c.sysid, c.compid, n.encode(), -1)
            sent = time.monotonic()
        radio.heartbeat(time.time())
        radio.poll(0.02)
        for c in contacts:
            missing[c.robot] = [n for n in missing[c.robot] if n not in c.params]
    return missing


def download_all(radio, contacts, mission_type: int) -> dict[int, str | None]:
    """Download every boat's items of ``mission_type`` at once; each robot's error (None:
    done, the items in ``c.downloaded``)."""
    errors: dict[int, str | None] = {}

    def begin(c) -> None:
        c.exchange = Download(c.mav, c.sysid, c.compid, mission_type)
        c.exchange.start(time.monotonic())

    def finished(c, down) -> None:
        errors[c.robot], c.downloaded = down.error, list(down.items)

    _run(radio, contacts, begin, finished)
    return errors
