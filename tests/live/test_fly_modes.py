"""Who is in charge: ``--take-control`` (GUIDED, or a holding mission then AUTO with
``--command mission``), a disarmed boat never armed nor commanded, missions flown
through the mission protocol from a fleet file, and ``--until-sd``."""

from __future__ import annotations

import subprocess
import time

import pytest

from aslap.live.link import GUIDED, mavlink
from aslap.live.track import distance_m
from tests.field.conftest import centre_start

from .conftest import Boats, command, fly, free_ports, interrupt
from .test_fly import decided

#: Each test flies: ``aslap boats`` and ``aslap fly`` processes (tests/conftest.py).
pytestmark = pytest.mark.flight


def received(boats: Boats, kind: str, robot: int | None = None) -> list[dict]:
    return [
        d for d in boats.lines() if d.get("type") == kind and (robot is None or d["robot"] == robot)
    ]


def test_missions_from_a_fleet_file_with_take_control(tmp_path, model_dir, model, session_dir):
    """--command mission over four decisions against boats that follow AP_Mission's
    states: each mission stays RUNNING (it ends in LOITER_UNLIM), so making its first
    waypoint current flies it at once."""
    port = free_ports(2)
    fleet = tmp_path / "fleet.toml"
    fleet.write_text(
        "".join(
            f'[[vehicle]]\nrobot = {r}\nconnection = "udpin:127.0.0.1:{port + r}"\n'
            f"sysid = {r + 1}\n"
            for r in (0, 1)
        )
    )
    boats = Boats(tmp_path, model_dir, port, "--mode", "HOLD", start=centre_start(model))
    try:
        res = fly(
            session_dir,
            [],
            "--fleet",
            fleet,
            "--command",
            "mission",
            "--take-control",
            "--steps",
            "4",
        )
    finally:
        boats.stop()
    assert res.returncode == 0, res.stderr + res.stdout
    for r in (0, 1):
        assert (
            f"robot {r} (udpin:127.0.0.1:{port + r}@{r + 1}): switched from HOLD to AUTO"
            in res.stdout
        )
    plans = decided(res.stdout)
    lat, lon = model.cell_degrees(range(model.world.grid.n_cells))
    for r in (0, 1):
        counts = [
            d["fields"]["count"]
            for d in received(boats, "MISSION_COUNT", r)
            if d["fields"]["mission_type"] == mavlink.MAV_MISSION_TYPE_MISSION
        ]
        # The holding mission of --take-control [home, LOITER_UNLIM here], then each
        # decision's [home, waypoint, LOITER_UNLIM there]: it never completes.
        assert counts[0] == 2 and set(counts[1:]) == {3}, counts
        items = [
            d["fields"]
            for d in received(boats, "MISSION_ITEM_INT", r)
            if d["fields"]["mission_type"] == mavlink.MAV_MISSION_TYPE_MISSION
            and d["fields"]["seq"] in (1, 2)
        ]
        assert items[0]["command"] == mavlink.MAV_CMD_NAV_LOITER_UNLIM  # holding
        waypoints = []
        for f, g in zip(items[1::2], items[2::2], strict=False):
            assert f["command"] == mavlink.MAV_CMD_NAV_WAYPOINT and f["seq"] == 1
            assert g["command"] == mavlink.MAV_CMD_NAV_LOITER_UNLIM and g["seq"] == 2
            assert (g["x"], g["y"]) == (f["x"], f["y"])
            if not waypoints or waypoints[-1] != (f["x"], f["y"]):
                waypoints.append((f["x"], f["y"]))
        wanted = [(round(lat[c] * 1e7), round(lon[c] * 1e7)) for c in plans[r]]
        assert waypoints == wanted
        current = [
            d
            for d in received(boats, "COMMAND_LONG", r)
            if d["fields"]["command"] == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT
        ]
        assert current and all(d["fields"]["param1"] == 1 for d in current)
        assert not received(boats, "SET_POSITION_TARGET_GLOBAL_INT", r)
        reached = [d for d in boats.lines() if d.get("robot") == r and d.get("event") == "reached"]
        assert all(d["seq"] == 1 and d["mode"] == "AUTO" for d in reached)
        # The boat flew to every waypoint but the last (a completed mission would have
        # left it standing at the first): fly decides within half a cell of each, and
        # the boat reads along the way.
        half = 0.5 * float(min(model.world.grid.cell))
        seen = [
            (d["lat"], d["lon"])
            for d in boats.lines()
            if d.get("robot") == r and d.get("event") == "reading"
        ]
        for x, y in wanted[:-1]:
            assert min(distance_m(x / 1e7, y / 1e7, a, b) for a, b in seen) <= half + 5.0


def test_take_control_switches_to_guided_once_and_until_sd_stops(
    tmp_path, model_dir, model, session_dir
):
    port = free_ports(2)
    boats = Boats(tmp_path, model_dir, port, "--mode", "HOLD", start=centre_start(model))
    try:
        res = fly(
            session_dir,
            [f"0=udpin:127.0.0.1:{port}", f"1=udpin:127.0.0.1:{port + 1}"],
            "--take-control",
            "--until-sd",
            "100",
        )
    finally:
        boats.stop()
    assert res.returncode == 0, res.stderr + res.stdout
    assert "--until-sd 100: stopping" in res.stdout
    # --until-sd 100 stops after the first decision, which takes the boats whose readings
    # are in by then: one or both, as the readings race. Each boat decided for got its
    # position target; every boat was switched to GUIDED.
    decided = {r for r in (0, 1) if f"robot {r} → (" in res.stdout}
    assert decided
    for r in (0, 1):
        modes = [
            d["fields"]
            for d in received(boats, "COMMAND_LONG", r)
            if d["fields"]["command"] == mavlink.MAV_CMD_DO_SET_MODE
        ]
        assert modes and all(m["param2"] == GUIDED for m in modes)
        targets = received(boats, "SET_POSITION_TARGET_GLOBAL_INT", r)
        assert bool(targets) == (r in decided), (r, decided)


def test_a_disarmed_boat_is_never_armed_nor_commanded(tmp_path, model_dir, model, session_dir):
    port = free_ports(2)
    boats = Boats(tmp_path, model_dir, port, "--disarmed", start=centre_start(model))
    flight = subprocess.Popen(
        command(
            "fly",
            session_dir,
            f"--vehicle=0=udpin:127.0.0.1:{port}",
            f"--vehicle=1=udpin:127.0.0.1:{port + 1}",
            "--take-control",
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    heard: list[float] = []

    def a_while_after_the_first_heartbeat() -> bool:  # readings flow; nothing may be sent
        if not heard and any(d.get("type") == "HEARTBEAT" for d in boats.lines()):
            heard.append(time.monotonic())
        return bool(heard) and time.monotonic() - heard[0] > 2.0

    code, out, err = interrupt(flight, boats, a_while_after_the_first_heartbeat, 60)
    assert code == 0, err + out
    assert "is disarmed; aslap never arms a boat" in out
    sent = {d["type"] for d in boats.lines() if "type" in d}
    arming = [
        d
        for d in received(boats, "COMMAND_LONG")
        if d["fields"]["command"] == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    ]
    assert arming == [] and "SET_POSITION_TARGET_GLOBAL_INT" not in sent
    assert "MISSION_COUNT" in sent  # the fence went up all the same
