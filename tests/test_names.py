"""Slugs of quantity names (issue 16): the hand-worked examples of aslap.names' rules,
clashes resolved by a hash of the name, and properties every slug keeps."""

import hashlib
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from aslap.names import MAX_LENGTH, slug, slugs, variable_stem, variable_stems


@pytest.mark.parametrize(
    "name, expected",
    [
        ("Temp °C", "temp-c"),  # ° dropped, the space a dash
        ("Cond µS/cm", "cond-us-cm"),  # micro sign spelled u, / a dash
        ("Cond μS/cm", "cond-us-cm"),  # the Greek mu too
        ("O₂ %", "o2"),  # NFKD: subscript two is 2; the trailing dash stripped
        ("temp_c", "temp_c"),  # YSI's names are their own slugs
        ("phi", "phi"),
        ("pH", "ph"),
        ("ODO % sat", "odo-sat"),
        ("Fémur", "femur"),  # the accent dropped, not a dash
        ("Straße", "strasse"),
        ("../../etc/passwd", "etc-passwd"),
        ("/", "quantity"),
        ("°", "quantity"),
        ('<a href="http://x">bad</a>', "a-href-http-x-bad-a"),
        ("  --x--  ", "x"),
        ("2nd", "2nd"),
    ],
)
def test_slug_of_hand_worked_names(name, expected):
    assert slug(name) == expected


def test_variable_stems_are_cf_names():
    assert variable_stem("Temp °C") == "temp_c"
    assert variable_stem("Cond µS/cm") == "cond_us_cm"
    assert variable_stem("O₂ %") == "o2"
    assert variable_stem("2nd") == "q_2nd"  # CF: a letter first


def _suffix(name: str, k: int = 6) -> str:
    return hashlib.sha256(name.encode("utf-8")).hexdigest()[:k]


def test_a_clash_gives_each_name_that_is_not_its_own_slug_a_hash_suffix():
    got = slugs(["ph", "pH", "PH", "Temp °C"])
    assert got == {
        "ph": "ph",  # its own slug keeps it
        "pH": f"ph-{_suffix('pH')}",
        "PH": f"ph-{_suffix('PH')}",
        "Temp °C": "temp-c",  # no clash, no suffix
    }
    # Two names neither of which is its own slug: both get a suffix.
    got = slugs(["Temp °C", "temp °c"])
    assert got == {
        "Temp °C": f"temp-c-{_suffix('Temp °C')}",
        "temp °c": f"temp-c-{_suffix('temp °c')}",
    }
    # The same names give the same slugs, whatever their order.
    assert slugs(["temp °c", "Temp °C"]) == got
    # NetCDF stems: temp_c is its own stem, the sonde's column gets the suffix.
    assert variable_stems(["temp_c", "Temp °C", "phi"]) == {
        "temp_c": "temp_c",
        "Temp °C": f"temp_c_{_suffix('Temp °C')}",
        "phi": "phi",
    }


def test_a_name_that_spells_out_another_names_suffixed_slug_does_not_take_it():
    taken = f"ph-{_suffix('pH')}"
    got = slugs(["ph", "pH", taken])
    assert got["ph"] == "ph" and got[taken] == taken
    assert got["pH"] == f"ph-{_suffix('pH', 8)}"
    assert len(set(got.values())) == 3


@given(st.lists(st.text(max_size=80), max_size=8))
def test_slugs_are_safe_distinct_and_deterministic(names):
    got = slugs(names)
    assert set(got) == set(names)
    assert len(set(got.values())) == len(got)  # distinct names, distinct slugs
    assert slugs(reversed(names)) == got
    for s in got.values():
        assert re.fullmatch(r"[a-z0-9](?:[a-z0-9_-]*[a-z0-9])?(?:-[0-9a-f]{6,})?", s), s
        assert len(s) <= MAX_LENGTH + 1 + 64
    stems = variable_stems(names)
    assert len(set(stems.values())) == len(stems)
    for s in stems.values():
        assert re.fullmatch(r"[a-z][a-z0-9_]*", s), s
