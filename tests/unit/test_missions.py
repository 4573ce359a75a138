"""MissionItem and QGC WPL 110 load/save."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from groundstation import missions as M
from groundstation.missions import MissionFileError, MissionItem, load_qgc_wpl, save_qgc_wpl
from qball_common.link import mavlink


def test_constants_match_pymavlink() -> None:
    assert M.FRAME_LOCAL_NED == mavlink.MAV_FRAME_LOCAL_NED
    assert M.FRAME_LOCAL_ENU == mavlink.MAV_FRAME_LOCAL_ENU
    assert M.FRAME_MISSION == mavlink.MAV_FRAME_MISSION
    assert M.FRAME_GLOBAL_RELATIVE_ALT == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    assert M.CMD_NAV_WAYPOINT == mavlink.MAV_CMD_NAV_WAYPOINT
    assert M.CMD_NAV_TAKEOFF == mavlink.MAV_CMD_NAV_TAKEOFF
    assert M.CMD_NAV_LAND == mavlink.MAV_CMD_NAV_LAND
    assert M.CMD_DO_GRIPPER == mavlink.MAV_CMD_DO_GRIPPER


def _mission() -> list[MissionItem]:
    return [
        MissionItem(0, 1, 22, current=1, z=-0.8),
        MissionItem(1, 1, 16, param1=10.0, x=1.25, y=-0.5, z=-0.8),
        MissionItem(2, 1, 16, param1=0.1, x=1.0 / 3.0, y=2e-7, z=-0.8),
        MissionItem(3, 2, 211, param1=1.0, param2=0.0, param4=math.nan),
        MissionItem(4, 1, 21, autocontinue=0),
    ]


def test_wpl_round_trip(tmp_path: Path) -> None:
    items = _mission()
    path = save_qgc_wpl(tmp_path / "m.waypoints", items)
    text = path.read_text()
    assert text.startswith("QGC WPL 110\n")
    assert text.splitlines()[2].split("\t") == [
        "1", "0", "1", "16", "10.0", "0.0", "0.0", "0.0", "1.25", "-0.5", "-0.8", "1"
    ]
    back = load_qgc_wpl(path)
    assert len(back) == len(items)
    for a, b in zip(back, items, strict=True):
        assert a.seq == b.seq and a.frame == b.frame and a.command == b.command
        assert (a.x, a.y, a.z) == (b.x, b.y, b.z)  # exact: repr round-trips floats
        assert a.param1 == b.param1
    assert math.isnan(back[3].param4)
    assert back[4].autocontinue == 0


def test_file_from_another_tool_loads(tmp_path: Path) -> None:
    # As QGroundControl writes it: CRLF, tabs, 6-decimal floats, DO_ in the MISSION frame,
    # plus one item in LOCAL_ENU (east 2, north 1, up 0.8) and a DO_ in a global frame.
    lines = [
        "QGC WPL 110",
        "0\t1\t1\t22\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t-0.700000\t1",
        "1\t0\t1\t16\t5.000000\t0.000000\t0.000000\t0.000000\t1.500000\t0.000000\t-0.700000\t1",
        "2\t0\t4\t16\t0.000000\t0.000000\t0.000000\t0.000000\t2.000000\t1.000000\t0.800000\t1",
        "3\t0\t2\t211\t1.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1",
        "4\t0\t3\t211\t1.000000\t1.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1",
        "5\t0\t1\t21\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1",
    ]
    path = tmp_path / "qgc.waypoints"
    path.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    items = load_qgc_wpl(path)
    assert [it.command for it in items] == [22, 16, 16, 211, 211, 21]
    assert items[0].z == -0.7 and items[0].current == 1
    assert items[1].param1 == 5.0 and items[1].x == 1.5
    enu = items[2]
    assert enu.frame == 1 and (enu.x, enu.y, enu.z) == (1.0, 2.0, -0.8)  # ENU -> NED
    assert items[4].frame == 2  # a DO_ command in a global frame carries no position
    assert items[4].param2 == 1.0


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        ("QGC WPL 100\n", "line 1: header"),
        ("QGC WPL 110\n0\t1\t1\t22\t0\t0\t0\t0\t0\t0\n", "line 2: 10 fields"),
        (
            "QGC WPL 110\n0\t1\t1\t22\t0\t0\t0\t0\t0\tabc\t-1\t1\n",
            "line 2: y 'abc' is not a number",
        ),
        ("QGC WPL 110\n1\t1\t1\t22\t0\t0\t0\t0\t0\t0\t-1\t1\n", "line 2: index 1, expected 0"),
        ("QGC WPL 110\n0\t1\t1\t183\t0\t0\t0\t0\t0\t0\t-1\t1\n", "line 2: command 183"),
        (
            "QGC WPL 110\n0\t1\t1\t22\t0\t0\t0\t0\t0\t0\t-1\t1\n"
            "1\t0\t10\t16\t0\t0\t0\t0\t47.39\t8.54\t10\t1\n",
            "line 3: frame 10 is terrain-relative",
        ),
        (
            "QGC WPL 110\n0\t1\t1\t22\t0\t0\t0\t0\t0\t0\t-1\t1\n"
            "1\t0\t3\t16\t0\t0\t0\t0\t97.39\t8.54\t10\t1\n",
            "line 3: latitude 97.39",
        ),
        ("QGC WPL 110\n0\t1\t9\t16\t0\t0\t0\t0\t0\t0\t-1\t1\n", "line 2: frame 9 is not supported"),
        ("QGC WPL 110\n0\t1\t1\t16\t0\t0\t0\t0\tinf\t0\t-1\t1\n", "line 2: MissionItem.x"),
        ("QGC WPL 110\n0\t2\t1\t16\t0\t0\t0\t0\t0\t0\t-1\t1\n", "line 2: MissionItem.current"),
        ("", "empty file"),
    ],
)
def test_bad_files_name_the_line(tmp_path: Path, body: str, needle: str) -> None:
    path = tmp_path / "bad.waypoints"
    path.write_text(body)
    with pytest.raises(MissionFileError) as info:
        load_qgc_wpl(path)
    assert needle in str(info.value)
    assert str(path) in str(info.value)


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(MissionFileError, match="cannot read"):
        load_qgc_wpl(tmp_path / "nope.waypoints")


def test_item_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="MissionItem.seq"):
        MissionItem(-1, 1, 16)
    with pytest.raises(ValueError, match="MissionItem.z"):
        MissionItem(0, 1, 16, z=math.nan)
    with pytest.raises(ValueError, match="MissionItem.param1"):
        MissionItem(0, 1, 16, param1=math.inf)
    with pytest.raises(ValueError, match="seq 2"):
        M.dumps_qgc_wpl([MissionItem(0, 1, 22), MissionItem(2, 1, 21)])


def test_a_qgc_home_line_at_index_0_is_dropped_and_the_rest_renumbered() -> None:
    from groundstation.missions import loads_qgc_wpl

    text = ("QGC WPL 110\n"
            "0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.0\t1\n"  # QGC's home line
            "1\t0\t1\t22\t0\t0\t0\t0\t0\t0\t-0.8\t1\n"
            "2\t0\t1\t16\t1\t0\t0\t0\t1\t0\t-0.8\t1\n")
    items = loads_qgc_wpl(text)
    assert [(i.seq, i.command, i.frame) for i in items] == [(0, 22, 1), (1, 16, 1)]
    # a global waypoint anywhere else goes as it is: the vehicle converts it through its origin
    items = loads_qgc_wpl(text.replace("2\t0\t1\t16\t1\t0\t0\t0\t1\t0",
                                       "2\t0\t0\t16\t1\t0\t0\t0\t45.5\t-73.6"))
    assert [(i.seq, i.command, i.frame, i.x, i.y) for i in items] == [
        (0, 22, 1, 0.0, 0.0), (1, 16, 0, 45.5, -73.6)]


def test_the_shipped_qgc_plan_is_the_square_in_the_global_frame() -> None:
    """groundstation/missions/square.plan (QGC JSON) holds the square of square.waypoints at
    the lab origin: its corners, converted back through the origin, are the local corners."""
    from groundstation.missions import load_mission
    from qball_common.geo import GeoOrigin, ned_from_geodetic

    here = Path(M.__file__).parent / "missions"
    plan, wpl = load_mission(here / "square.plan"), load_mission(here / "square.waypoints")
    assert [i.command for i in plan] == [i.command for i in wpl] == [22, 16, 16, 16, 16, 21]
    assert {i.frame for i in plan} == {M.FRAME_GLOBAL_RELATIVE_ALT} and plan[0].current == 1
    lab = GeoOrigin(45.4973, -73.579, 50.0)
    for p, w in zip(plan[1:5], wpl[1:5], strict=True):
        n, e, _ = ned_from_geodetic(lab, p.x, p.y, 50.0)
        assert (n, e, -p.z) == pytest.approx((w.x, w.y, w.z), abs=1e-3)
        assert p.param1 == w.param1 == 5.0


@pytest.mark.parametrize(
    ("doc", "needle"),
    [
        ("{", "not JSON"),
        ('{"fileType": "Mission"}', "not a QGC plan"),
        ('{"fileType": "Plan", "mission": {}}', "no mission.items"),
        ('{"fileType": "Plan", "mission": {"items": [{"type": "ComplexItem"}]}}',
         "mission.items[0]: 'ComplexItem' items are not supported"),
        ('{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "command": 16, '
         '"frame": 3, "params": [0, 0, 0, null, null, null, 1]}]}}', "needs a latitude"),
        ('{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "command": 16, '
         '"frame": 3, "params": [0, 0, 0]}]}}', "7 values"),
    ],
)
def test_bad_plans_name_the_item(tmp_path: Path, doc: str, needle: str) -> None:
    from groundstation.missions import load_mission

    path = tmp_path / "bad.plan"
    path.write_text(doc)
    with pytest.raises(MissionFileError) as info:
        load_mission(path)
    assert needle in str(info.value) and str(path) in str(info.value)


def test_a_plan_do_change_speed_and_delay_carry_no_position() -> None:
    doc = ('{"fileType": "Plan", "mission": {"items": ['
           '{"type": "SimpleItem", "command": 178, "frame": 2, "params": [1, 0.5, -1, 0, 0, 0, 0]},'
           '{"type": "SimpleItem", "command": 93, "frame": 3, '
           '"params": [2, -1, -1, -1, null, null, null]}]}}')
    items = M.loads_qgc_plan(doc)
    assert [(i.command, i.frame, i.param1, i.param2, i.current) for i in items] == [
        (178, 2, 1.0, 0.5, 1), (93, 2, 2.0, -1.0, 0)]
