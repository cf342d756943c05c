"""The rehearsal boat's parameters (rehearsal/params.py): Rover's defaults and types,
PARAM_REQUEST_READ by name and by index, PARAM_REQUEST_LIST, PARAM_SET, unknown names,
``--param``; and SYSID_ENFORCE (rehearsal/guard.py). One test per behaviour."""

from __future__ import annotations

import pytest

from aslap.errors import InputError
from aslap.live.link import CUSTOM, mavlink
from aslap.rehearsal.params import DEFAULTS, NAMES, Params, parse_param
from tests.field.conftest import centre_start
from tests.rehearsal.test_boats import Ground, command, fleet_of, run

INT8, INT16 = mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_INT16
NONE = 65535  # ArduPilot's param_index −1, a uint16 in PARAM_VALUE
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


def values(g) -> list[tuple]:
    return [
        (m.param_id, m.param_value, m.param_type, m.param_count, m.param_index)
        for m in g.of("PARAM_VALUE")
    ]


def test_the_defaults_are_rovers():
    """FENCE_TYPE 6, FENCE_ACTION 1, FENCE_RADIUS 300, FENCE_MARGIN 2, WP_RADIUS 2,
    ATC_ACCEL_MAX 1 …"""
    p = Params()
    assert {n: (p[n], DEFAULTS[n].type) for n in NAMES} == {
        "ATC_ACCEL_MAX": (1.0, REAL32),
        "ATC_DECEL_MAX": (0.0, REAL32),
        "AVOID_ENABLE": (3, INT8),
        "FENCE_ACTION": (1, INT8),
        "FENCE_ENABLE": (0, INT8),
        "FENCE_MARGIN": (2.0, REAL32),
        "FENCE_OPTIONS": (0, INT16),
        "FENCE_RADIUS": (300.0, REAL32),
        "FENCE_TYPE": (6, INT8),
        "FS_EKF_ACTION": (1, INT8),
        "MIS_DONE_BEHAVE": (0, INT8),
        "MIS_RESTART": (0, INT8),
        "OA_TYPE": (0, INT8),
        "SYSID_ENFORCE": (0, INT8),
        "SYSID_MYGCS": (255, INT16),
        "SYSID_THISMAV": (1, INT16),
        "WP_RADIUS": (2.0, REAL32),
    }


def test_the_spec_feeds_sysid_wp_radius_and_the_union_option(model):
    """SYSID_THISMAV is the boat's id, WP_RADIUS its wp_radius, FENCE_OPTIONS bit 1 the union."""
    (boat,), _, _ = fleet_of(model, sysid_base=7, wp_radius=3.5, fence_union=True)
    assert (boat.params["SYSID_THISMAV"], boat.params["WP_RADIUS"]) == (7, 3.5)
    assert boat.params["FENCE_OPTIONS"] == 2


def test_param_request_read_by_name_and_by_index(model):
    """By name (index −1) and by index: PARAM_VALUE with the value as a float, echoing
    the request's index (−1 as 65535)."""
    (boat,), (g,), _ = fleet_of(model)
    g.mav.param_request_read_send(1, 1, b"FENCE_TYPE", -1)
    i = NAMES.index("FENCE_RADIUS")
    g.mav.param_request_read_send(1, 1, b"", i)
    g.run(0.0, 0.1)
    n = len(NAMES)
    assert values(g) == [("FENCE_TYPE", 6.0, INT8, n, NONE), ("FENCE_RADIUS", 300.0, REAL32, n, i)]


def test_param_request_list_sends_every_parameter_index_by_index(model):
    """PARAM_REQUEST_LIST: all of them, indices 0 … count − 1."""
    (boat,), (g,), _ = fleet_of(model)
    g.mav.param_request_list_send(1, 1)
    g.run(0.0, 0.1)
    got = values(g)
    assert [v[0] for v in got] == NAMES and [v[4] for v in got] == list(range(len(NAMES)))


def test_param_set_sets_and_answers_with_the_new_value(model):
    """PARAM_SET: kept as ArduPilot keeps it (an INT8 rounded, a REAL32 float32) and sent
    back with index −1 (65535); NaN is ignored and the old value sent back."""
    (boat,), (g,), _ = fleet_of(model)
    g.mav.param_set_send(1, 1, b"FENCE_ACTION", 2.0, INT8)
    g.mav.param_set_send(1, 1, b"FENCE_RADIUS", 30.1, REAL32)
    g.mav.param_set_send(1, 1, b"FENCE_TYPE", 3.999, INT8)
    g.mav.param_set_send(1, 1, b"FENCE_MARGIN", float("nan"), REAL32)
    g.run(0.0, 0.1)
    n = len(NAMES)
    got = values(g)
    assert got[0] == ("FENCE_ACTION", 2.0, INT8, n, NONE)
    assert got[1][0] == "FENCE_RADIUS" and got[1][1] == pytest.approx(30.1, rel=1e-7)
    assert got[2:] == [("FENCE_TYPE", 4.0, INT8, n, NONE), ("FENCE_MARGIN", 2.0, REAL32, n, NONE)]
    assert (boat.params["FENCE_ACTION"], boat.params["FENCE_TYPE"]) == (2, 4)


def test_unknown_names_and_indices_are_not_answered(model):
    """An unknown name (read or set) or index: no PARAM_VALUE at all."""
    (boat,), (g,), _ = fleet_of(model)
    g.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    g.mav.param_request_read_send(1, 1, b"", len(NAMES))
    g.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, INT8)
    g.run(0.0, 0.5)
    assert values(g) == [] and "NO_SUCH_PARAM" not in boat.params


def test_param_set_of_fence_enable_enables_the_configured_types(model):
    """FENCE_ENABLE 1 by PARAM_SET: every configured type on (AC_Fence::update)."""
    (boat,), (g,), _ = fleet_of(model)
    g.mav.param_set_send(1, 1, b"FENCE_ENABLE", 1.0, INT8)
    g.run(0.0, 0.3)
    assert boat.fencing.active() == 2  # the circle: no polygon stored


def test_sysid_enforce_ignores_system_250_and_obeys_255(model):
    """SYSID_ENFORCE 1: a command from 250 dropped unanswered, the same from 255 obeyed."""
    (boat,), (g,), _ = fleet_of(model, params=(("SYSID_ENFORCE", 1),))
    command(g, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, mavlink.ROVER_MODE_HOLD)
    g.run(0.0, 0.5)
    assert boat.mode == mavlink.ROVER_MODE_GUIDED and not g.of("COMMAND_ACK")
    gcs = Ground(boat, g.wire)
    gcs.mav = mavlink.MAVLink(gcs.out, srcSystem=255, srcComponent=190)
    command(gcs, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, mavlink.ROVER_MODE_HOLD)
    gcs.run(0.5, 1.0)
    assert boat.mode == mavlink.ROVER_MODE_HOLD
    assert [(m.result, m.target_system) for m in gcs.of("COMMAND_ACK")] == [(0, 255)]
    g.mav.radio_status_send(200, 190, 100, 0, 0, 0, 0)  # RADIO_STATUS: from anyone
    assert boat.guard.accepts(g.out.take()[0])


@pytest.mark.parametrize(
    "text,named",
    [
        ("NO_SUCH=1", "unknown parameter"),
        ("FENCE_RADIUS=far", "must be a number"),
        ("FENCE_TYPE=2.5", "must be an integer"),
        ("FENCE_ACTION=300", "must be an integer -128..127"),
        ("FENCE_RADIUS", "expected NAME=VALUE"),
        ("FENCE_MARGIN=inf", "must be finite"),
    ],
)
def test_param_option_refuses_unknown_names_and_bad_values(text, named):
    """--param: one InputError naming the option and what is wrong."""
    with pytest.raises(InputError, match=named) as err:
        parse_param(text)
    assert str(err.value).startswith("--param")


def test_param_option_is_one_error_line_and_exit_2(model_dir, model):
    """aslap boats --param NO_SUCH=1: one error line, exit 2."""
    lat, lon = centre_start(model)
    code, _, err = run(["boats", "--model", str(model_dir), "--team", "z1:1", "--start",
                        f"{lat},{lon}", "--param", "NO_SUCH=1", "--duration", "0"])  # fmt: skip
    assert code == 2 and len(err) == 1 and "--param" in err[0]


def test_param_option_values_reach_the_boats(model):
    """--param FENCE_RADIUS=30 (as parsed) is every boat's FENCE_RADIUS."""
    boats, _, _ = fleet_of(model, team="z1:1,z2:1", params=(parse_param("fence_radius=30"),))
    assert [b.params["FENCE_RADIUS"] for b in boats] == [30.0, 30.0]


def test_ardupilot_47s_names_replace_the_sysid_ones(model):
    """--param-names 4.7: MAV_SYSID, MAV_GCS_SYSID (255), MAV_GCS_SYSID_HI (0) and
    MAV_OPTIONS (0) answered; SYSID_MYGCS and SYSID_ENFORCE unanswered, as unknown
    names are; the boat's system id lands in MAV_SYSID."""
    (boat,), (g,), _ = fleet_of(model, sysid_base=3, param_names="4.7")
    for name in (b"MAV_SYSID", b"MAV_GCS_SYSID", b"MAV_GCS_SYSID_HI", b"MAV_OPTIONS"):
        g.mav.param_request_read_send(3, 1, name, -1)
    for name in (b"SYSID_MYGCS", b"SYSID_ENFORCE", b"SYSID_THISMAV"):
        g.mav.param_request_read_send(3, 1, name, -1)
    g.run(0.0, 0.5)
    got = {v[0]: v[1] for v in values(g)}
    assert got == {"MAV_SYSID": 3, "MAV_GCS_SYSID": 255, "MAV_GCS_SYSID_HI": 0, "MAV_OPTIONS": 0}


@pytest.mark.parametrize(
    ("params", "heard"),
    [
        ((("MAV_OPTIONS", 1),), {255}),  # bit 0: the GCS (255) and the boat itself only
        ((("MAV_OPTIONS", 2),), {200, 250, 255}),  # another bit: no enforcement
        ((("MAV_OPTIONS", 1), ("MAV_GCS_SYSID", 200), ("MAV_GCS_SYSID_HI", 250)), {200, 250}),
        ((("MAV_OPTIONS", 1), ("MAV_GCS_SYSID", 250), ("MAV_GCS_SYSID_HI", 200)), {250}),
        ((("SYSID_ENFORCE", 1), ("SYSID_MYGCS", 200)), {200}),  # old names, stored anew
    ],
)
def test_mav_options_bit_0_and_the_gcs_range_decide_who_is_heard(model, params, heard):
    """Under 4.7's names: a packet from 200, 250 or 255 is handled where MAV_OPTIONS
    bit 0 is clear, or its sender lies in MAV_GCS_SYSID..MAV_GCS_SYSID_HI (HI below the
    id: the id alone)."""
    (boat,), (g,), _ = fleet_of(model, param_names="4.7", params=params)
    got = set()
    for sysid in (200, 250, 255):
        sender = mavlink.MAVLink(g.out, srcSystem=sysid, srcComponent=190)
        sender.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if boat.guard.accepts(g.out.take()[0]):
            got.add(sysid)
    assert got == heard


def test_a_name_of_the_other_generation_is_one_error(model_dir, model):
    """MAV_OPTIONS on 4.6's names (and SYSID_* is stored anew on 4.7's): one error line,
    exit 2, naming the parameter and the option that has it."""
    lat, lon = centre_start(model)
    code, _, err = run(["boats", "--model", str(model_dir), "--team", "z1:1", "--start",
                        f"{lat},{lon}", "--param", "MAV_OPTIONS=1", "--duration", "0"])  # fmt: skip
    assert code == 2 and len(err) == 1
    assert "MAV_OPTIONS" in err[0] and "--param-names 4.7" in err[0]
