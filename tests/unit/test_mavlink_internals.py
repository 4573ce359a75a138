"""qball_common.mavlink_internals: what the stack relies on inside pymavlink still holds."""

from __future__ import annotations

import pytest

from qball_common import mavlink_internals as mi
from qball_common.link import mavlink
from qball_common.mavraw import FrameDecoder


def test_installed_pymavlink_still_offers_what_the_fast_paths_rely_on() -> None:
    found = mi.problems()
    assert found == [], (
        f"pymavlink {mi.PYMAVLINK_VERSION} changed what qball_common.mavlink_internals relies "
        f"on: {found}; adapt that module (and the bound in pyproject.toml) before upgrading")


def test_a_lost_private_field_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    decode = mavlink.MAVLink.decode

    def without_crc(self: object, msgbuf: bytearray) -> object:
        m = decode(self, msgbuf)
        del m._crc  # as if a release stopped keeping the received CRC
        return m

    monkeypatch.setattr(mavlink.MAVLink, "decode", without_crc)
    found = mi.problems()
    assert any("_crc" in p for p in found), found


def test_a_changed_class_layout_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    cls = mavlink.MAVLink_attitude_message
    monkeypatch.setattr(cls, "orders", [0])
    mi._layouts.pop(cls, None)
    try:
        found = mi.problems()
    finally:
        mi._layouts.pop(cls, None)
    assert any("ATTITUDE" in p for p in found), found


def test_a_changed_text_decoding_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    """A release that decoded char fields otherwise (here: UTF-8, dropping bad bytes) than
    the WireMessage reads them."""
    init = mavlink.MAVLink_statustext_message.__init__

    def utf8_text(self: object, severity: int, text: bytes, *rest: object) -> None:
        init(self, severity, text, *rest)
        self.text = text.split(b"\x00", 1)[0].decode("utf-8", errors="ignore")  # type: ignore[attr-defined]

    monkeypatch.setattr(mavlink.MAVLink_statustext_message, "__init__", utf8_text)
    found = mi.problems()
    assert any("STATUSTEXT" in p and "WireMessage" in p for p in found), found


def test_layout_positions_match_the_unpacked_payload() -> None:
    lay = mi.layout(mavlink.MAVLink_hil_sensor_message)
    assert lay.wire_fields[0] == "time_usec" and lay.wire_pos["time_usec"] == 0
    lay = mi.layout(mavlink.MAVLink_att_pos_mocap_message)
    # wire order: time_usec, q[4], x ... (q flattened into 4 values)
    assert lay.wire_pos["q"] == 1 and lay.wire_pos["x"] == 5 and lay.length("q") == 4
    assert lay.unpacker.size == mavlink.MAVLink_att_pos_mocap_message.unpacker.size


def test_char_bytes_keep_what_the_text_loses() -> None:
    mav = mavlink.MAVLink(None)
    frame = mavlink.MAVLink_statustext_message(4, b"ok \xff", 0, 0).pack(mav)
    got = FrameDecoder().decode(bytes(frame))
    assert got is not None
    assert mi.char_bytes(got[0], "text") == b"ok \xff"
    assert mi.wire_values(got[0]) is not None
    assert mi.wire_values(mavlink.MAVLink_statustext_message(4, b"x", 0, 0)) is None
