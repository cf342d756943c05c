"""``fly --check``'s reading of the GCS parameters under both generations of names
(``aslap.live.check.gcs_ids``): which names, whether only the GCS is heard, and the
system ids taken for the GCS, case by case."""

from __future__ import annotations

import pytest

from aslap.live.check import gcs_ids


@pytest.mark.parametrize(
    ("answered", "want"),
    [
        ({}, ("", None, None)),
        ({"SYSID_MYGCS": 255.0, "SYSID_ENFORCE": 0.0}, ("4.6", False, range(255, 256))),
        ({"SYSID_MYGCS": 250.0, "SYSID_ENFORCE": 1.0}, ("4.6", True, range(250, 251))),
        ({"SYSID_MYGCS": 255.0}, ("4.6", None, range(255, 256))),
        # 4.7: bit 0 of MAV_OPTIONS; the range only where HI is not below the id.
        ({"MAV_GCS_SYSID": 255.0, "MAV_GCS_SYSID_HI": 0.0, "MAV_OPTIONS": 0.0},
         ("4.7", False, range(255, 256))),
        ({"MAV_GCS_SYSID": 200.0, "MAV_GCS_SYSID_HI": 255.0, "MAV_OPTIONS": 3.0},
         ("4.7", True, range(200, 256))),
        ({"MAV_GCS_SYSID": 250.0, "MAV_GCS_SYSID_HI": 250.0, "MAV_OPTIONS": 2.0},
         ("4.7", False, range(250, 251))),
        ({"MAV_OPTIONS": 1.0}, ("4.7", True, None)),
        # A boat that answers a new name is of the new names, whatever else it says.
        ({"SYSID_MYGCS": 1.0, "MAV_GCS_SYSID": 255.0, "MAV_GCS_SYSID_HI": 0.0},
         ("4.7", None, range(255, 256))),
    ],
)  # fmt: skip
def test_gcs_ids(answered, want):
    assert gcs_ids(answered) == want
