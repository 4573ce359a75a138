"""MAVLink JSON schemas and the exact JSON <-> message round trip."""

from __future__ import annotations

import json
import math
import random
from typing import Any

import jsonschema
import numpy as np
import pytest

from groundstation import schemas as S
from qball_common.link import mavlink


def _random_args(name: str, rng: np.random.Generator, pr: random.Random) -> list[Any]:
    args: list[Any] = []
    for _f, t, n in S._field_layout(name):

        def one(t: str = t) -> float | int:
            if t in ("float", "double"):
                r = rng.random()
                if r < 0.1:
                    return math.nan
                if r < 0.15:
                    return math.inf if r < 0.125 else -math.inf
                return float(np.float32(rng.normal()))
            lo, hi = S._INT_RANGES[t]
            return pr.randint(lo, hi)

        if t == "char":
            k = int(rng.integers(0, max(n, 1) + 1))
            args.append(bytes(rng.integers(32, 127, size=k).astype(np.uint8)))
        elif n:
            args.append([one() for _ in range(n)])
        else:
            args.append(one())
    return args


def test_every_common_message_round_trips_byte_identical_and_validates() -> None:
    rng, pr = np.random.default_rng(7), random.Random(7)
    checked = 0
    for cls in mavlink.mavlink_map.values():
        name = cls.msgname
        schema = S.json_schema_for(name)
        jsonschema.Draft202012Validator.check_schema(schema)
        msg = cls(*_random_args(name, rng, pr))
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=25)
        mav.seq = 201
        frame = msg.pack(mav)
        rx = mavlink.MAVLink(None).parse_buffer(frame)[0]
        obj = json.loads(S.message_to_json(rx))
        jsonschema.validate(obj, schema)
        again = S.json_to_message(name, obj)
        assert S.encode_frame(again, 1, 25, 201) == frame, name
        checked += 1
    assert checked == len(mavlink.mavlink_map) == 210


def test_schema_shape_for_debug_float_array() -> None:
    s = S.json_schema_for("DEBUG_FLOAT_ARRAY")
    assert s["title"] == "mavlink.DEBUG_FLOAT_ARRAY"
    assert s["$schema"].endswith("2020-12/schema")
    assert s["properties"]["data"]["minItems"] == 58 == s["properties"]["data"]["maxItems"]
    assert s["properties"]["data"]["items"]["type"] == ["number", "null"]
    assert s["properties"]["name"] == {"type": "string", "maxLength": 10,
                                       "description": "char[10]"}
    assert s["properties"]["array_id"]["maximum"] == 65535
    hb = S.json_schema_for("HEARTBEAT")
    assert "MAV_TYPE_QUADROTOR" in hb["properties"]["type"]["description"]
    assert S.json_schema_for("ATTITUDE")["properties"]["roll"]["description"] == "float; unit rad"

def test_nan_written_as_null_and_inf_kept_exactly() -> None:
    msg = mavlink.MAVLink_local_position_ned_message(5, math.nan, math.inf, -1.5, 0, 0, 0)
    text = S.message_to_json(msg).decode()
    obj = json.loads(text)
    assert "NaN" not in text and "Infinity" not in text
    assert obj["x"] is None and obj["y"] is None and obj["z"] == -1.5
    back = S.json_to_message("LOCAL_POSITION_NED", obj)
    assert math.isnan(back.x) and back.y == math.inf


def test_non_utf8_char_field_kept_exactly() -> None:
    msg = mavlink.MAVLink_statustext_message(6, b"caf\xe9 \xff")
    obj = json.loads(S.message_to_json(msg))
    assert obj["_raw"]["text"] == b"caf\xe9 \xff".hex()
    back = S.json_to_message("STATUSTEXT", obj)
    assert S.encode_frame(back, 1, 1, 0) == S.encode_frame(msg, 1, 1, 0)


def test_bad_input_gives_clear_errors() -> None:
    with pytest.raises(S.SchemaError, match="unknown MAVLink message 'NOPE'"):
        S.json_schema_for("NOPE")
    good = json.loads(S.message_to_json(mavlink.MAVLink_attitude_message(1, 0, 0, 0, 0, 0, 0)))
    with pytest.raises(S.SchemaError, match="missing field 'roll'"):
        S.json_to_message("ATTITUDE", {k: v for k, v in good.items() if k != "roll"})
    with pytest.raises(S.SchemaError, match="'time_boot_ms' must be an integer"):
        S.json_to_message("ATTITUDE", {**good, "time_boot_ms": "x"})
    with pytest.raises(S.SchemaError, match="out of range"):
        S.encode_frame(S.json_to_message("ATTITUDE", {**good, "time_boot_ms": -1}), 1, 1, 0)
    with pytest.raises(S.SchemaError, match="must be an object"):
        S.json_to_message("ATTITUDE", [1, 2])  # type: ignore[arg-type]  # wrong on purpose
