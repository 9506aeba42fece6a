"""Course validation of issue 17: safe block ids, sane sizes and coordinates, bounded names and
messages, deep nesting, the walk's hints message; through the command line too (exit 2, one clear
line naming the field, never a traceback)."""

from __future__ import annotations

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
}

DROP = object()
HUGE = "a" * 1_000_000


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


def refused(doc) -> CourseError:
    with pytest.raises(CourseError) as e:
        parse_course(doc)
    return e.value


def assert_short(msg: str) -> None:
    assert len(msg) < 300, msg[:400]
    assert "a" * 81 not in msg  # never more than ~80 characters of a user value


def cli(capsys, argv: list[str]) -> tuple[int, str]:
    rc = cli_main(argv)
    cap = capsys.readouterr()
    return rc, cap.out + cap.err


def walk_file(tmp_path, capsys, doc_or_text, *extra: str) -> tuple[int, str]:
    p = tmp_path / "course.json"
    p.write_text(doc_or_text if isinstance(doc_or_text, str) else json.dumps(doc_or_text))
    return cli(capsys, ["walk", "--course", str(p), *extra])


# ---------------------------------------------------------------------------------- block ids


@pytest.mark.parametrize(
    "bid",
    ['s"1', "<b>", "a b", "s1\n", "é", "x' pos='1", "a/b", "a.b", "x" * 65, "", "&amp;"],
)
def test_block_ids_outside_the_safe_set_are_refused(bid):
    e = refused(mutate(("blocks", 1, "id"), bid))
    assert e.field == "blocks[1].id"
    assert "A-Za-z0-9_-" in str(e) and "64" in str(e)


@pytest.mark.parametrize("bid", ["a", "S_1-b", "x" * 64, "0"])
def test_safe_block_ids_pass(bid):
    d = mutate(("blocks", 1, "id"), bid)
    d["events"][0]["block"] = d["events"][0]["trigger"]["swing_onto"] = bid
    assert parse_course(d).blocks[1].id == bid


def test_walk_refuses_a_quoted_block_id_with_exit_2(tmp_path, capsys):
    d = copy.deepcopy(DOC)
    d["blocks"].append({"id": 's"1', "center": [2.0, 0.0, -0.05], "size": [0.3, 0.3, 0.1]})
    rc, out = walk_file(tmp_path, capsys, d, "--steps", "2")
    assert rc == 2 and "blocks[3].id" in out and "Traceback" not in out


# ------------------------------------------------------------------------ sizes, coordinates


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        (("blocks", 1, "size"), [1e-300, 0.3, 0.1], "blocks[1].size[0]"),
        (("blocks", 1, "size"), [0.3, 0.0009, 0.1], "blocks[1].size[1]"),
        (("blocks", 1, "size"), [0.3, 0.3, 10001.0], "blocks[1].size[2]"),
        (("blocks", 1, "size"), [1e300, 0.3, 0.1], "blocks[1].size[0]"),
        (("blocks", 1, "center"), [10000.5, 0.1, -0.05], "blocks[1].center[0]"),
        (("blocks", 1, "center"), [0.5, -1e300, -0.05], "blocks[1].center[1]"),
        (("start", "x"), 20000.0, "start.x"),
        (("start", "y"), -1e6, "start.y"),
        (("goal", "x"), 1e300, "goal.x"),
        (("goal", "y"), 50000.0, "goal.y"),
        (("floor_z",), -1e5, "floor_z"),
        (("events", 0, "delta"), [0.0, 20000.0, 0.0], "events[0].delta[1]"),
    ],
)
def test_sizes_and_coordinates_out_of_range_are_refused(path, value, field):
    e = refused(mutate(path, value))
    assert e.field == field
    assert_short(str(e))


def test_sizes_and_coordinates_at_the_limits_pass():
    d = mutate(("blocks", 1, "size"), [0.001, 10000.0, 0.001])
    d["blocks"][2]["center"] = [9999.0, -10000.0, -0.05]
    parse_course(d)


# ------------------------------------------------------------------------ names and messages


def test_long_names_are_refused_with_a_short_message():
    e = refused(mutate(("name",), HUGE))
    assert e.field == "name" and "200" in str(e)
    assert_short(str(e))
    refused(mutate(("name",), "n" * 201))
    assert parse_course(mutate(("name",), "n" * 200)).name == "n" * 200


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        (("blocks", 1, "id"), HUGE, "blocks[1].id"),
        (("blocks", 1, "center"), HUGE, "blocks[1].center"),
        (("blocks", 1, "center"), [HUGE, 0.0, 0.0], "blocks[1].center[0]"),
        (("blocks", 1, "size"), [0.3] * 100_000, "blocks[1].size"),
        (("blocks", 1), HUGE, "blocks[1]"),
        (("events", 0, "block"), HUGE, "events[0].block"),
        (("events", 0, "type"), HUGE, "events[0].type"),
        (("events", 0, "trigger"), {"swing_onto": HUGE}, "events[0].trigger.swing_onto"),
        (("start",), [HUGE], "start"),
        (("floor_z",), HUGE, "floor_z"),
        (("blocks", 1, "size"), [-(10**300), 0.3, 0.1], "blocks[1].size[0]"),
        (("events", 0, "delay_s"), -(10**300), "events[0].delay_s"),
        (("start", "x"), 10**400, "start.x"),
    ],
)
def test_messages_echo_at_most_a_short_part_of_a_value(path, value, field):
    e = refused(mutate(path, value))
    assert e.field == field
    assert_short(str(e))


def test_a_huge_unknown_key_is_named_briefly():
    d = copy.deepcopy(DOC)
    d["blocks"][0][HUGE] = 1
    e = refused(d)
    assert e.field.startswith("blocks[0].aaa")
    assert_short(str(e))


def test_a_missing_file_with_a_huge_name_is_named_briefly():
    """A path may be shown a little longer (120 characters, its file name last), never whole."""
    with pytest.raises(CourseError) as e:
        load_course("b" * 5000 + ".json")
    assert e.value.field == "course" and ".json" in str(e.value)
    assert len(str(e.value)) < 500 and "b" * 121 not in str(e.value)


def test_walk_with_a_huge_name_exits_2_with_a_short_line(tmp_path, capsys):
    rc, out = walk_file(tmp_path, capsys, mutate(("name",), "a" * 5_000_000), "--steps", "2")
    assert rc == 2 and "name" in out and "Traceback" not in out
    assert_short(out)


# ------------------------------------------------------------------------------ deep nesting


@pytest.mark.parametrize("kind", ["array", "object", "inside"])
def test_deep_nesting_is_refused_not_a_recursion_error(tmp_path, kind):
    n = 100_000
    if kind == "array":
        text = "[" * n + "]" * n
    elif kind == "object":
        text = '{"a":' * n + "1" + "}" * n
    else:
        doc = json.dumps(DOC)
        text = doc[:-1] + ', "hints": {"stride_m": ' + "[" * n + "]" * n + "}}"
    p = tmp_path / "deep.json"
    p.write_text(text)
    with pytest.raises(CourseError) as e:
        load_course(str(p))
    assert e.value.field == "course" and "deep" in str(e.value)


@pytest.mark.parametrize("depth", [300, 900, 990, 5000])
def test_nesting_just_below_the_decoders_limit_is_still_a_clear_error(tmp_path, depth):
    d = copy.deepcopy(DOC)
    v: object = []
    for _ in range(depth):
        v = [v]
    d["blocks"][1]["center"] = v
    with pytest.raises(CourseError):
        parse_course(d)  # the message's echo of the value must not recurse without end
    p = tmp_path / "deep.json"
    p.write_text(json.dumps(DOC)[:-1] + ', "x": ' + "[" * depth + "]" * depth + "}")
    with pytest.raises(CourseError):
        load_course(str(p))


def test_walk_exits_2_on_deep_nesting(tmp_path, capsys):
    rc, out = walk_file(tmp_path, capsys, "[" * 100_000 + "]" * 100_000)
    assert rc == 2 and "course" in out and "Traceback" not in out
    assert_short(out.replace(str(tmp_path), ""))


# ---------------------------------------------------------------------- walk's hints message


def test_walk_names_the_hint_not_a_flag_never_passed(tmp_path, capsys):
    rc, out = walk_file(tmp_path, capsys, dict(DOC, hints={"stride_m": 5}), "--steps", "2")
    assert rc == 2 and "hints.stride_m" in out and "--stride" not in out
    rc, out = walk_file(tmp_path, capsys, dict(DOC, hints={"step_time_s": 10}), "--steps", "2")
    assert rc == 2 and "hints.step_time_s" in out and "--step-time" not in out
    # the flag, when given, is still what the message names
    rc, out = walk_file(tmp_path, capsys, DOC, "--steps", "2", "--stride", "5")
    assert rc == 2 and "--stride" in out


# ----------------------------------------------------------------------- stepstone courses


@pytest.mark.parametrize(
    "argv",
    [
        ["courses", "--course", "flat", "--out", "{dir}"],  # a directory
        ["courses", "--course", "flat", "--out", "{file}/x.json"],  # under a file
        ["courses", "--course", "flat", "--out", "{dir}/missing/x.json"],
        ["courses", "--course", "{file}", "--out", "{dir}/x.json"],  # a file is not a name
        ["courses", "--course", 's"1<b>', "--out", "{dir}/x.json"],
        ["courses", "--course", "flat", "--seed", "-1", "--out", "{dir}/x.json"],
        ["courses", "--out", "{dir}/x.json"],
    ],
)
def test_courses_out_bad_input_exits_2(tmp_path, capsys, argv):
    f = tmp_path / "file.json"
    f.write_text(json.dumps(DOC))
    argv = [a.format(dir=tmp_path, file=f) for a in argv]
    rc, out = cli(capsys, argv)
    assert rc == 2 and "Traceback" not in out and out.strip()


def test_run_refuses_a_quoted_block_id_before_any_process_starts(tmp_path, capsys):
    d = copy.deepcopy(DOC)
    d["blocks"].append({"id": 'x" pos="9 9 9', "center": [2.0, 0.0, -0.05], "size": [0.3] * 3})
    p = tmp_path / "course.json"
    p.write_text(json.dumps(d))
    rc, out = cli(capsys, ["run", "--course", str(p), "--mode", "lockstep", "--no-log"])
    assert rc == 2 and "blocks[3].id" in out and "Traceback" not in out
