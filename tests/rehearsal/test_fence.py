"""The rehearsal boat's geofence as Rover enforces it (rehearsal/fencing.py): the circle
round home, the stored polygons, DO_FENCE_ENABLE's type mask, the breach action and
its 10 s recovery window, fence avoidance, and the fence downloaded as stored. One test
per behaviour, as ArduPilot's Tools/autotest/rover.py; stepped by the fake clock of
test_boats."""

from __future__ import annotations

import math

import pytest

from aslap.live.link import CUSTOM, fence_items, mavlink
from aslap.live.protocol import Download, Upload
from aslap.rehearsal.fencing import CIRCLE, POLYGON
from tests.field.conftest import centre_start
from tests.rehearsal.test_boats import TICK, command, fleet_of, square, target

FENCE_ENABLE = mavlink.MAV_CMD_DO_FENCE_ENABLE
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
RTL, HOLD, MANUAL = mavlink.ROVER_MODE_RTL, mavlink.ROVER_MODE_HOLD, mavlink.ROVER_MODE_MANUAL
GUIDED = mavlink.ROVER_MODE_GUIDED


def params(**values) -> tuple:
    return tuple(values.items())


def out_to(g, boat, north: float, t0: float = 0.0) -> float:
    """Drive to ``north`` metres north in GUIDED and wait there; the time after. A boat
    at cruise speed v stops 0.5 v² / ATC_ACCEL_MAX on from where it came within
    WP_RADIUS (it loiters at its stopping point: ModeGuided::update → start_loiter), so
    the target is set that much farther on, for the boat to stop at ``north``."""
    v, r = boat.spec.speed, boat.params["WP_RADIUS"]
    on = max(r - 0.5 * v * v / boat.params["ATC_ACCEL_MAX"], 0.0)
    way = 1.0 if north >= boat.y else -1.0
    target(g, *boat.to_latlon(0.0, north + way * on))
    t1 = t0 + abs(north - boat.y) / v + v / boat.params["ATC_ACCEL_MAX"] + 2.0  # + slowing
    g.run(t0, t1)
    # within a step (v × TICK) of where it came within WP_RADIUS, and 1e-7 degrees
    assert boat.y == pytest.approx(north, abs=v * TICK + 0.01)
    return t1


def breaches(events) -> list[dict]:
    return [e for e in events if e.get("event") == "fence-breach"]


def acks_of(g, cmd) -> list[int]:
    return [m.result for m in g.of("COMMAND_ACK") if m.command == cmd]


def test_the_default_circle_enabled_by_do_fence_enable_trips_rtl(model):
    """FENCE_TYPE 6, FENCE_RADIUS 30: enabled 31 m from home, an armed boat goes RTL."""
    (boat,), (g,), events = fleet_of(model, params=params(FENCE_RADIUS=30))
    t = out_to(g, boat, 31.0)
    command(g, FENCE_ENABLE, 1)
    g.run(t, t + 0.2)
    assert acks_of(g, FENCE_ENABLE) == [mavlink.MAV_RESULT_ACCEPTED]
    (b,) = breaches(events)
    assert (b["types"], b["action"], b["mode"], b["distance"]) == (["circle"], "RTL", "RTL", 1.0)
    assert boat.mode == RTL
    g.run(t + 0.2, t + 0.2 + 31.0 / 1.5 + 1.0)  # RTL drives home, at the boat's speed
    assert {m.custom_mode for m in g.of("HEARTBEAT", t + 0.2)} == {RTL}
    assert math.hypot(boat.x, boat.y) < 1e-6 and len(breaches(events)) == 1


def test_a_breach_switches_a_boat_in_manual_too(model):
    """Rover::fence_check acts in any mode: MANUAL 31 m out, enabled, goes RTL."""
    (boat,), (g,), events = fleet_of(model, params=params(FENCE_RADIUS=30))
    t = out_to(g, boat, 31.0)
    command(g, SET_MODE, CUSTOM, MANUAL)
    g.run(t, t + 1.0)
    command(g, FENCE_ENABLE, 1)
    g.run(t + 1.0, t + 1.2)
    assert boat.mode == RTL and breaches(events)[0]["mode"] == "RTL"


def test_a_disarmed_boat_is_not_switched(model):
    """Disarmed, the breach is recorded but nothing acts, nor later when armed again."""
    (boat,), (g,), events = fleet_of(model, params=params(FENCE_RADIUS=30))
    t = out_to(g, boat, 31.0)
    command(g, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    command(g, FENCE_ENABLE, 1)
    g.run(t, t + 1.0)
    assert boat.mode == GUIDED and not breaches(events) and boat.fencing.breached == CIRCLE
    command(g, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    g.run(t + 1.0, t + 3.0)  # the breach is not new: no action (AC_Fence::check)
    assert boat.mode == GUIDED and not breaches(events)


@pytest.mark.parametrize(
    "action,mode,armed", [(2, HOLD, True), (0, GUIDED, True), (5, GUIDED, False)]
)
def test_fence_action_2_holds_0_reports_only_and_5_disarms(model, action, mode, armed):
    """FENCE_ACTION 2: HOLD; 0: the breach reported, the mode kept; 5: disarmed."""
    p = params(FENCE_RADIUS=30, FENCE_ACTION=action)
    (boat,), (g,), events = fleet_of(model, params=p)
    t = out_to(g, boat, 31.0)
    command(g, FENCE_ENABLE, 1)
    g.run(t, t + 0.2)
    assert (boat.mode, boat.armed) == (mode, armed)
    (b,) = breaches(events)
    assert b["action"] == {2: "HOLD", 0: "report", 5: "terminate"}[action]


def test_more_than_100_m_outside_the_fence_always_holds(model):
    """AC_FENCE_GIVE_UP_DISTANCE: enabled 110 m outside, FENCE_ACTION 1 gives HOLD."""
    (boat,), (g,), events = fleet_of(model, speed=5.0, params=params(FENCE_RADIUS=30))
    t = out_to(g, boat, 140.0)
    command(g, FENCE_ENABLE, 1)
    g.run(t, t + 0.2)
    assert boat.mode == HOLD and breaches(events)[0]["distance"] == 110.0


def test_the_recovery_window_ignores_breaches_for_10_s_after_a_mode_change(model):
    """A mode change while breached: 10 s of breaches ignored (and not new after)."""
    p = params(FENCE_RADIUS=30, FENCE_ACTION=2)
    (boat,), (g,), events = fleet_of(model, speed=3.0, params=p)
    t = out_to(g, boat, 31.0)
    command(g, FENCE_ENABLE, 1)
    g.run(t, t + 1.0)  # breached at 31 m: HOLD; the circle is breached again at 51 m
    assert boat.mode == HOLD and len(breaches(events)) == 1
    command(g, SET_MODE, CUSTOM, GUIDED)  # the crew takes over: the window opens
    g.run(t + 1.0, t + 1.1)
    target(g, *boat.to_latlon(0.0, 60.0))  # 51 m after 6.7 s: within the window
    g.run(t + 1.1, t + 16.0)
    assert (
        boat.mode == GUIDED
        and boat.y == pytest.approx(60.0, abs=0.01)
        and len(breaches(events)) == 1
    )
    target(g, *boat.to_latlon(0.0, 100.0))  # its new backup radius (≈ 71 m) is a breach
    g.run(t + 16.0, t + 40.0)
    assert boat.mode == HOLD and 71.0 <= boat.y <= 71.0 + 0.2 + 3.0 * 0.1
    assert len(breaches(events)) == 2


def test_a_polygon_breach_trips_rtl(model):
    """Outside the uploaded inclusion polygon when enabled: RTL (types: polygon)."""
    (boat,), (g,), events = fleet_of(model)
    up = Upload(g.mav, 1, 1, fence_items(1, 1, square(boat, 20.0)), mavlink.MAV_MISSION_TYPE_FENCE)
    up.start(0.0)
    g.run(0.0, 1.0, up)
    assert up.error is None
    t = out_to(g, boat, 25.0, 1.0)
    command(g, FENCE_ENABLE, 1)
    g.run(t, t + 0.2)
    assert boat.mode == RTL and breaches(events)[0]["types"] == ["polygon"]


def test_do_fence_enable_with_param2_4_leaves_the_circle_off(model):
    """DO_FENCE_ENABLE 1, 4: the polygon only; 31 m out is no breach until 1, 2."""
    (boat,), (g,), events = fleet_of(model, params=params(FENCE_RADIUS=30))
    up = Upload(g.mav, 1, 1, fence_items(1, 1, square(boat, 100.0)), mavlink.MAV_MISSION_TYPE_FENCE)
    up.start(0.0)
    g.run(0.0, 1.0, up)
    t = out_to(g, boat, 31.0, 1.0)
    command(g, FENCE_ENABLE, 1, 4)
    g.run(t, t + 1.0)
    assert boat.fencing.active() == POLYGON and boat.mode == GUIDED and not breaches(events)
    command(g, FENCE_ENABLE, 1, 2)
    g.run(t + 1.0, t + 1.2)
    assert boat.fencing.active() == CIRCLE | POLYGON and boat.mode == RTL
    assert acks_of(g, FENCE_ENABLE) == [mavlink.MAV_RESULT_ACCEPTED] * 2


def test_do_fence_enable_of_a_type_not_present_fails(model):
    """DO_FENCE_ENABLE 1, 4 with no fence stored: MAV_RESULT_FAILED; 3: FAILED too."""
    (boat,), (g,), _ = fleet_of(model)
    command(g, FENCE_ENABLE, 1, 4)
    command(g, FENCE_ENABLE, 3)
    g.run(0.0, 0.5)
    assert acks_of(g, FENCE_ENABLE) == [mavlink.MAV_RESULT_FAILED] * 2
    assert boat.fencing.active() == 0


def test_fence_enable_1_at_boot_enables_the_configured_types(model):
    """--param FENCE_ENABLE=1: the circle on from the start (AC_Fence's constructor)."""
    (boat,), (g,), events = fleet_of(model, params=params(FENCE_ENABLE=1, AVOID_ENABLE=0,
                                                          FENCE_RADIUS=30))  # fmt: skip
    target(g, *boat.to_latlon(0.0, 40.0))
    g.run(0.0, 30.0)
    (b,) = breaches(events)
    assert b["mode"] == "RTL" and 30.0 <= b["distance"] + 30.0 <= 30.0 + 1.5 * 0.1 + 1e-9


def test_avoidance_stops_a_guided_boat_its_margin_short_of_the_circle(model):
    """AVOID_ENABLE 3, FENCE_MARGIN 2: held at 28 m of a 30 m circle, never breached."""
    (boat,), (g,), events = fleet_of(model, params=params(FENCE_RADIUS=30))
    command(g, FENCE_ENABLE, 1)
    g.run(0.0, 0.5)
    target(g, *boat.to_latlon(0.0, 50.0))
    g.run(0.5, 60.0)
    assert boat.y == pytest.approx(28.0, abs=0.005) and boat.mode == GUIDED  # a 256-gon
    assert not breaches(events)


def test_a_crews_fence_downloads_item_for_item(model):
    """--crew-fence-circle: stored at boot, downloaded as 5003 items; an upload replaces it."""
    lat, lon = centre_start(model)
    circles = ((lat, lon, 150.0), (lat + 1e-4, lon - 2e-4, 80.5))
    (boat,), (g,), _ = fleet_of(model, crew_fence=circles)
    down = Download(g.mav, 1, 1, mavlink.MAV_MISSION_TYPE_FENCE)
    down.start(0.0)
    g.run(0.0, 1.0, down)
    assert down.error is None
    got = [(i.seq, i.command, i.param1, i.x, i.y) for i in down.items]
    cmd = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
    assert got == [
        (s, cmd, r, round(a * 1e7), round(b * 1e7)) for s, (a, b, r) in enumerate(circles)
    ]
    items = fence_items(1, 1, square(boat, 20.0))
    up = Upload(g.mav, 1, 1, items, mavlink.MAV_MISSION_TYPE_FENCE)
    up.start(1.0)
    g.run(1.0, 2.0, up)
    down = Download(g.mav, 1, 1, mavlink.MAV_MISSION_TYPE_FENCE)
    down.start(2.0)
    g.run(2.0, 3.0, down)
    assert [(i.command, i.param1, i.x, i.y) for i in down.items] == [
        (i.command, i.param1, i.x, i.y) for i in items
    ]


def test_home_position_is_sent_at_the_start_and_on_request(model):
    """HOME_POSITION (242): once at the start, and on MAV_CMD_REQUEST_MESSAGE 242."""
    (boat,), (g,), _ = fleet_of(model)
    g.run(0.0, 2.0)
    command(g, mavlink.MAV_CMD_REQUEST_MESSAGE, 242)
    g.run(2.0, 3.0)
    homes = g.of("HOME_POSITION")
    assert len(homes) == 2 and len(g.of("HOME_POSITION", 2.0)) == 1
    lat, lon = boat.spec.start
    assert all((h.latitude, h.longitude) == (round(lat * 1e7), round(lon * 1e7)) for h in homes)
    assert acks_of(g, mavlink.MAV_CMD_REQUEST_MESSAGE) == [mavlink.MAV_RESULT_ACCEPTED]
