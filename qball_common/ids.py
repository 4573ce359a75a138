"""Identities on the links and the flight-mode numbers (ArduCopter's, so stock tools name them)."""

from __future__ import annotations

from typing import Any

VEHICLE_SYSID = 1
AUTOPILOT_COMPID = 1  # MAV_COMP_ID_AUTOPILOT1: the onboard process
SIM_COMPID = 25  # MAV_COMP_ID_USER1: the vehicle emulator, behind the onboard router
GCS_SYSID = 255
GCS_COMPID = 190  # MAV_COMP_ID_MISSIONPLANNER

# custom_mode numbers, as ArduCopter
MODES: dict[str, int] = {"STABILIZE": 0, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9}
MODE_NAMES: dict[int, str] = {v: k for k, v in MODES.items()}

# HIL_ACTUATOR_CONTROLS
HIL_MODE_ARMED = 128  # bit in `mode`
HIL_FLAG_LOCKSTEP = 1  # bit 0 of `flags`


def param_id(raw: Any) -> str:
    """A PARAM_* message's ``param_id`` as a name: bytes decoded, cut at the first NUL, stripped."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()
