"""Course loader validation beyond tests/sim/test_course_format.py: every malformed input is
refused with a CourseError naming the offending field, and the CLI maps it to exit code 2."""

import copy
import json

import pytest

from deploy.cli import main as cli_main
from sim.catalog import load_course
from sim.course import CourseError, parse_course

DOC = {
    "name": "t",
    "floor_z": -0.6,
    "start": {"x": 0.0, "y": 0.0, "yaw": 0.0},
    "goal": {"x": 1.0, "y": 0.0},
    "blocks": [
        {"id": "start", "center": [0.0, 0.0, -0.05], "size": [0.8, 0.8, 0.1]},
        {"id": "s1", "center": [0.5, 0.1, -0.05], "size": [0.3, 0.3, 0.1], "movable": True},
        {"id": "end", "center": [1.3, 0.0, -0.05], "size": [0.8, 0.8, 0.1]},
    ],
    "events": [
        {
            "type": "shift_block",
            "block": "s1",
            "trigger": {"swing_onto": "s1"},
            "delay_s": 0.1,
            "delta": [0.0, 0.08, 0.0],
            "duration_s": 0.1,
        }
    ],
    "hints": {"stride_m": 0.3},
}

DROP = object()


def mutate(path, value):
    d = copy.deepcopy(DOC)
    cur = d
    for k in path[:-1]:
        cur = cur[k]
    if value is DROP:
        del cur[path[-1]]
    else:
        cur[path[-1]] = value
    return d


def test_reference_document_parses():
    c = parse_course(copy.deepcopy(DOC))
    assert [b.id for b in c.blocks] == ["start", "s1", "end"] and c.events[0].swing_onto == "s1"


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        (("blocks",), {"a": 1}, "blocks"),
        (("blocks", 1), 5, "blocks[1]"),
        (("blocks", 1, "size"), DROP, "blocks[1].size"),
        (("blocks", 1, "size"), [0.3, 0.3], "blocks[1].size"),
        (("blocks", 1, "size"), [True, 0.3, 0.1], "blocks[1].size[0]"),
        (("blocks", 1, "yaw"), float("inf"), "blocks[1].yaw"),
        (("blocks", 1, "movable"), "yes", "blocks[1].movable"),
        (("blocks", 1, "id"), 3, "blocks[1].id"),
        (("blocks", 1, "id"), DROP, "blocks[1].id"),
        (("blocks", 1, "center"), [0.5, 0.1, -0.6], "blocks[1].center"),
        (("events",), {}, "events"),
        (("events", 0), "x", "events[0]"),
        (("events", 0, "trigger"), "s1", "events[0].trigger"),
        (("events", 0, "trigger"), {"swing_onto": "s1", "time": 1.0}, "events[0].trigger"),
        (("events", 0, "trigger"), {"time": -1.0}, "events[0].trigger.time"),
        (("events", 0, "trigger"), {"swing_onto": "zz"}, "events[0].trigger.swing_onto"),
        (("events", 0, "trigger"), {"when": 1}, "events[0].trigger.when"),
        (("events", 0, "delta"), [0.1, 0.2], "events[0].delta"),
        (("events", 0, "delta"), [0.0, float("nan"), 0.0], "events[0].delta[1]"),
        (("events", 0, "delta"), DROP, "events[0].delta"),
        (("events", 0, "delay_s"), -0.1, "events[0].delay_s"),
        (("events", 0, "type"), 3, "events[0].type"),
        (("start",), 3, "start"),
        (("start", "x"), DROP, "start.x"),
        (("goal",), [1], "goal"),
        (("goal", "y"), "a", "goal.y"),
        (("hints",), {"speed": 1}, "hints.speed"),
        (("hints",), {"stride_m": -0.3}, "hints.stride_m"),
        (("name",), DROP, "name"),
        (("name",), 5, "name"),
        (("floor_z",), float("nan"), "floor_z"),
        (("blocks", 0, "size"), [0.3, 0.1, 0.1], "start"),  # the start stance does not fit
    ],
)
def test_malformed_input_names_its_field(path, value, field):
    with pytest.raises(CourseError) as e:
        parse_course(mutate(path, value))
    assert e.value.field == field
    assert str(e.value).startswith(field + ":")


def test_non_object_document_is_refused_as_course():
    with pytest.raises(CourseError) as e:
        parse_course([1, 2])
    assert e.value.field == "course" and "expected an object" in str(e.value)


def test_file_courses_load_and_bad_files_are_named(tmp_path):
    good = tmp_path / "good.json"
    good.write_text(json.dumps(DOC))
    assert load_course(str(good)).name == "t"
    for name, data in (("binary.json", b"\xff\xfe\x00"), ("trunc.json", b'{"name": ')):
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(CourseError) as e:
            load_course(str(p))
        assert e.value.field == "course" and name in str(e.value)


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        (("blocks", 1, "size"), [0.3, -0.3, 0.1], "blocks[1].size[1]"),
        (("events", 0, "trigger"), {"swing_onto": "zz"}, "events[0].trigger.swing_onto"),
    ],
)
def test_walk_exits_2_on_a_bad_course_file(tmp_path, capsys, path, value, field):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(mutate(path, value)))
    assert cli_main(["walk", "--course", str(p), "--steps", "2"]) == 2
    assert field in capsys.readouterr().err
