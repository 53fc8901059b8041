"""The Python name table (``safeyaw.cf.names``) is the adapter's PARAM/LOG list.

Reference: the entries parsed from ``firmware/app/src/safeyaw_app.c`` by the app test's
parser (``tests/test_app.py``), so the udp fake and the host tools use exactly the
names, types and target fields the firmware registers.
"""

from __future__ import annotations

import re

from safeyaw.cf.names import APP_LOGS, APP_PARAMS, FIRMWARE_LOGS, FIRMWARE_PARAMS
from test_app import NAME_LIMIT, _entries


def test_params_match_the_adapter() -> None:
    assert [tuple(e) for e in APP_PARAMS] == _entries("PARAM")


def test_logs_match_the_adapter() -> None:
    assert [tuple(e) for e in APP_LOGS] == _entries("LOG")


def test_firmware_names_fit_and_are_not_app_names() -> None:
    app = {(e.group, e.name) for e in APP_PARAMS + APP_LOGS}
    for e in FIRMWARE_PARAMS + FIRMWARE_LOGS:
        assert len(e.group) + len(e.name) <= NAME_LIMIT
        # the app's groups are "sy" and a capital (syYaw, ...); the firmware's sys, system not
        assert (e.group, e.name) not in app and not re.match(r"sy[A-Z]", e.group)
    assert all(re.match(r"sy[A-Z]", e.group) for e in APP_PARAMS + APP_LOGS)
