"""The mission protocol's download, both sides (:class:`Download`, :class:`Send`), in
process: two MAVLink encoders writing to byte buffers that lose what they carry with a
probability, stepped by a fake clock (the upload has its own tests in test_link)."""

from __future__ import annotations

import math

import numpy as np

from aslap.live.link import fence_items, mavlink
from aslap.live.protocol import RETRIES, TIMEOUT, Download, Receive, Send, Upload

FENCE = mavlink.MAV_MISSION_TYPE_FENCE
TICK = 0.01


class Side:
    """One end: ``mav`` encodes as (system, component) into ``out``, losing each message
    with probability ``loss``; :meth:`take` decodes what the other end sent to it."""

    def __init__(self, system: int, component: int, rng, loss: float = 0.0):
        self.rng, self.loss, self.out = rng, loss, bytearray()
        self.mav = mavlink.MAVLink(self, srcSystem=system, srcComponent=component)
        self.parser = mavlink.MAVLink(None)

    def write(self, buf: bytes) -> None:
        if self.loss == 0 or self.rng.random() >= self.loss:
            self.out += buf

    def take(self, other: Side) -> list:
        msgs = self.parser.parse_buffer(bytes(other.out)) or []
        other.out.clear()
        return msgs


def polygon_items(n: int = 12) -> list:
    polygon = [[45 + i * 1e-4, -73 - (i % 3) * 1e-4] for i in range(n)]
    return fence_items(1, 1, [{"inclusion": True, "polygon": polygon}])


def download(items, loss=0.0, seed=3, receiving=lambda: False, t_max=120.0):
    """Download ``items`` from a vehicle that keeps them as its fence; the finished
    Download and the time it took (simulated seconds)."""
    rng = np.random.default_rng(seed)
    ground, vehicle = Side(250, 191, rng, loss), Side(1, 1, rng, loss)
    send = Send(vehicle, lambda kind: items if kind == FENCE else None, receiving)
    down = Download(ground.mav, 1, 1, FENCE)
    down.start(0.0)
    t = 0.0
    while not down.done and t < t_max:
        t = round(t + TICK, 9)
        for m in vehicle.take(ground):
            send.on_message(m, t)
        for m in ground.take(vehicle):
            down.on_message(m, t)
        down.tick(t)
    return down, t


def fields(items) -> list:
    return [(i.seq, i.command, i.frame, i.param1, i.x, i.y, i.mission_type) for i in items]


def test_a_download_returns_the_items_one_for_one():
    """Download: every item comes back, in seq order, as stored."""
    items = polygon_items()
    down, _ = download(items)
    assert down.done and down.error is None
    assert fields(down.items) == fields(items)
    assert all(i.target_system == 250 and i.target_component == 191 for i in down.items)


def test_a_download_under_20_percent_loss_completes():
    """Download: 20 % of the messages lost each way, and still every item."""
    # An item asked for 6 times in a row, lost each time, is about 0.2 % per item at 20 %
    # each way; the downloader then gives up and is tried again, three times in all.
    items = polygon_items(30)
    for case in range(4):
        for attempt in range(3):
            down, _ = download(items, loss=0.2, seed=10 * case + attempt)
            if down.error is None:
                break
            assert down.error.startswith("did not answer")
        assert down.error is None, (case, down.error)
        assert fields(down.items) == fields(items)


def test_an_empty_download_is_acknowledged_at_once():
    """Download: a count of 0 ends the download with the ground's MISSION_ACK."""
    down, t = download([])
    assert down.done and down.error is None and down.items == [] and t <= 2 * TICK


def test_a_download_during_an_upload_is_denied():
    """Send: MISSION_REQUEST_LIST while an upload is received is MAV_MISSION_DENIED."""
    down, _ = download(polygon_items(), receiving=lambda: True)
    assert down.error == "refused it (MAV_MISSION_DENIED)" and down.items == []


def test_a_request_beyond_the_list_is_an_invalid_sequence():
    """Send: MISSION_REQUEST_INT for a seq it does not have: MAV_MISSION_INVALID_SEQUENCE."""
    rng = np.random.default_rng(0)
    ground, vehicle = Side(250, 191, rng), Side(1, 1, rng)
    send = Send(vehicle, lambda kind: polygon_items(3), lambda: False)
    ground.mav.mission_request_int_send(1, 1, 3, FENCE)
    for m in vehicle.take(ground):
        send.on_message(m)
    (ack,) = ground.take(vehicle)
    assert ack.get_type() == "MISSION_ACK" and ack.type == mavlink.MAV_MISSION_INVALID_SEQUENCE


def test_a_download_nobody_answers_gives_up_after_five_retries():
    """Download: the list, then 5 retries, 1.5 s each, and a line that says so."""
    rng = np.random.default_rng(0)
    down = Download(Side(250, 191, rng).mav, 1, 1, FENCE)
    down.start(0.0)
    t = 0.0
    while not down.done:
        t += TICK
        down.tick(t)
    assert down.error == f"did not answer (no reply after {RETRIES} retries)"
    assert math.isclose(t, (RETRIES + 1) * TIMEOUT, abs_tol=0.05)


def test_what_is_uploaded_downloads_the_same():
    """Upload then Download through one vehicle: the fence comes back as it went up."""
    rng = np.random.default_rng(0)
    ground, vehicle = Side(250, 191, rng), Side(1, 1, rng)
    kept: list = []
    rx = Receive(vehicle, lambda items, kind: kept.extend(items) or mavlink.MAV_MISSION_ACCEPTED)
    send = Send(vehicle, lambda kind: kept, lambda: rx.active)
    items = polygon_items(5)
    up, down = Upload(ground.mav, 1, 1, items, FENCE), Download(ground.mav, 1, 1, FENCE)
    up.start(0.0)
    t = 0.0
    for job in (up, down):
        if job is down:
            down.start(t)
        while not job.done:
            t = round(t + TICK, 9)
            for m in vehicle.take(ground):
                rx.on_message(m, t)
                send.on_message(m, t)
            for m in ground.take(vehicle):
                job.on_message(m, t)
            rx.tick(t)
            job.tick(t)
    assert up.error is None and down.error is None
    assert fields(down.items) == fields(items)
