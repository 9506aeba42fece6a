"""The course format of INTERFACES.md §2: built-ins, randomisation, and refusal of malformed files."""

import copy
import json
import math

import numpy as np
import pytest

from deploy.cli import main as cli_main
from robot import SOLE_LENGTH_M, SOLE_WIDTH_M
from sim.catalog import load_course
from sim.course import CourseError, parse_course
from sim.courses import BUILTIN, _obb_gap, footholds_from_geometry

EXAMPLE = {
    "name": "my-stones",
    "floor_z": -0.6,
    "start": {"x": 0.0, "y": 0.0, "yaw": 0.0},
    "goal": {"x": 3.6, "y": 0.0},
    "blocks": [
        {"id": "start", "center": [0.0, 0.0, -0.05], "size": [0.8, 0.8, 0.1]},
        {"id": "s1", "center": [0.45, 0.10, -0.03], "size": [0.28, 0.28, 0.1], "yaw": 0.2},
        {"id": "s2", "center": [0.75, -0.08, -0.05], "size": [0.30, 0.26, 0.1], "movable": True},
        {"id": "end", "center": [3.8, 0.0, -0.05], "size": [0.8, 0.8, 0.1]},
    ],
    "events": [
        {
            "type": "shift_block",
            "block": "s2",
            "trigger": {"swing_onto": "s2"},
            "delay_s": 0.1,
            "delta": [0.0, 0.08, 0.0],
            "duration_s": 0.1,
        }
    ],
}


def test_interface_example_parses():
    c = parse_course(copy.deepcopy(EXAMPLE))
    assert c.name == "my-stones" and c.floor_z == -0.6 and len(c.blocks) == 4
    assert c.block("s1").top_z == pytest.approx(0.02)
    assert c.block("s2").movable and not c.block("s1").movable
    (ev,) = c.events
    assert ev.swing_onto == "s2" and ev.delta == (0.0, 0.08, 0.0) and ev.duration_s == 0.1


def _mutate(path, value):
    d = copy.deepcopy(EXAMPLE)
    cur = d
    for k in path[:-1]:
        cur = cur[k]
    if value is KeyError:
        del cur[path[-1]]
    else:
        cur[path[-1]] = value
    return d


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        (("blocks", 1, "size"), [0.28, -0.1, 0.1], "blocks[1].size[1]"),
        (("blocks", 1, "center"), [0.45, float("nan"), 0.0], "blocks[1].center[1]"),
        (("blocks", 1, "center"), [0.45, 0.1], "blocks[1].center"),
        (("blocks", 1, "colour"), "red", "blocks[1].colour"),
        (("blocks", 1, "id"), "start", "blocks[1].id"),
        (("blocks",), [], "blocks"),
        (("start", "x"), 5.0, "start"),
        (("start", "yaw"), "north", "start.yaw"),
        (("goal",), KeyError, "goal"),
        (("floor_z",), "deep", "floor_z"),
        (("events", 0, "type"), "teleport", "events[0].type"),
        (("events", 0, "block"), "s9", "events[0].block"),
        (("events", 0, "block"), "s1", "events[0].block"),
        (("events", 0, "trigger"), {}, "events[0].trigger"),
        (("events", 0, "duration_s"), 0.0, "events[0].duration_s"),
        (("blocks", 1, "tilt"), [0.1, 0.0], "blocks[1].tilt"),
        (("name",), "", "name"),
        (("extra",), 1, "extra"),
    ],
)
def test_malformed_fields_are_named(path, value, field):
    with pytest.raises(CourseError) as e:
        parse_course(_mutate(path, value))
    assert e.value.field == field, str(e.value)


def test_bad_course_file_exits_2_naming_field(tmp_path, capsys):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(_mutate(("blocks", 2, "size"), [0.3, 0.0, 0.1])))
    assert cli_main(["walk", "--course", str(p)]) == 2
    assert "blocks[2].size[1]" in capsys.readouterr().err
    p.write_text("{not json")
    assert cli_main(["walk", "--course", str(p)]) == 2
    assert cli_main(["walk", "--course", "no-such-course"]) == 2


@pytest.mark.parametrize("name", list(BUILTIN))
def test_builtin_courses_are_valid_and_seeded(name):
    a, b, c = load_course(name, 1), load_course(name, 1), load_course(name, 2)
    assert a == b
    if name != "flat":
        assert a.blocks != c.blocks
    # a built-in course survives its own JSON round trip
    again = parse_course(json.loads(json.dumps(a.to_json())))
    assert again.blocks == a.blocks and again.events == a.events


@pytest.mark.parametrize("seed", range(20))
def test_stepping_stones_ranges(seed):
    c = load_course("stepping-stones", seed)
    stones = [b for b in c.blocks if b.id[0] == "s" and b.id[1:].isdigit()]
    assert len(stones) == 11
    for s in stones:
        assert (
            0.28 <= s.size[0] <= 0.34
            and 0.19 <= s.size[1] <= 0.21
            and abs(s.yaw) <= 0.10
            and abs(s.top_z) <= 0.03
        )
    for i, s in enumerate(c.blocks):
        for o in c.blocks[i + 1 :]:
            assert _obb_gap(s, o) >= 0.03 - 1e-9
    xs = [s.center[0] for s in stones]
    assert np.all(np.diff(xs) <= 0.3 + 0.03)


@pytest.mark.parametrize("name", list(BUILTIN))
def test_footholds_are_on_their_blocks(name):
    c = load_course(name, 3)
    fh = footholds_from_geometry(c)
    assert len(fh) >= 4
    sides = [f[0] for f in fh]
    assert all(a != b for a, b in zip(sides, sides[1:], strict=False))
    for side, x, y, z, yaw in fh:
        ca, sa = math.cos(yaw), math.sin(yaw)
        corners = np.array(
            [
                [x + ca * dx - sa * dy, y + sa * dx + ca * dy]
                for dx in (-SOLE_LENGTH_M / 2, SOLE_LENGTH_M / 2)
                for dy in (-SOLE_WIDTH_M / 2, SOLE_WIDTH_M / 2)
            ]
        )
        b = c.block_under(x, y)
        assert b is not None and b.contains_xy(corners).all(), (side, x, y)
        assert z == pytest.approx(b.top_z)
    assert (fh[-1][1] + fh[-2][1]) / 2 > c.goal[0]


def test_geometric_footholds_for_a_file_course():
    c = parse_course(
        copy.deepcopy(EXAMPLE)
        | {
            "events": [],
            "blocks": [
                {"id": "start", "center": [0.0, 0.0, -0.05], "size": [0.8, 0.8, 0.1]},
                {"id": "a", "center": [0.7, 0.1, -0.05], "size": [0.3, 0.3, 0.1]},
                {"id": "b", "center": [1.0, -0.1, -0.05], "size": [0.3, 0.3, 0.1]},
                {"id": "end", "center": [1.7, 0.0, -0.05], "size": [0.8, 0.8, 0.1]},
            ],
            "goal": {"x": 1.6},
        }
    )
    fh = footholds_from_geometry(c)
    blocks = [c.block_under(f[1], f[2]).id for f in fh]
    assert "a" in blocks and "b" in blocks and blocks[-1] == "end"
