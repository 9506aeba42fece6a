"""Random course families (sim/courses/random_families.py, docs/courses.md) and the walkability proof
(sim/walkability.py): every family's seeds 0-29 keep their ranges and rules, and their proved walks
are checked step by step with the planner's own reachability code."""

import json
import math
from dataclasses import fields

import numpy as np
import pytest

from deploy.cli import main as cli_main
from robot import SOLE_LENGTH_M
from robot.geometry import wrap_angle
from robot.sole import sole_corners
from sim.catalog import load_course
from sim.course import DEFAULT_STEP_TIME_S, Block, Course, parse_course
from sim.courses import BUILTIN, RANDOM_FAMILIES
from sim.courses.random_families import FLOOR_Z, ID_OK, SEGMENTS, draw_course
from sim.walkability import (
    CONTROLLER_LIMITS,
    WalkLimits,
    block_gaps,
    goal_rule_violations,
    path_violations,
    prove_walkable,
    shifted,
    start_stance,
)
from vision_pc.reachability import ReachabilityConfig, StepLimits, step_violations

FAMILIES = list(RANDOM_FAMILIES)
SEEDS = range(30)
CASES = [(f, s) for f in FAMILIES for s in SEEDS]
EPS = 1e-6


def layout(c: Course) -> tuple:
    """What the course file holds: blocks, start, goal, floor, events."""
    return (c.blocks, c.start, c.goal, c.floor_z, c.events)


def gap(a: Block, b: Block) -> float:
    return float(block_gaps([a, b])[0, 1])


def stones_by_segment(d) -> dict[int, list[Block]]:
    out: dict[int, list[Block]] = {}
    for b in d.course.blocks:
        m = d.meta[b.id]
        if m.kind == "stone":
            out.setdefault(m.segment, []).append(b)
    return out


# ---------------------------------------------------------------------------------------------
# The contract with the planner's limits


def test_walk_limits_are_the_planners_reachable_region():
    lim, cfg = WalkLimits(), ReachabilityConfig()
    for f in fields(WalkLimits):
        assert getattr(lim, f.name) == getattr(cfg, f.name), f.name


def test_controller_limits_are_the_step_data_buffers():
    for f in fields(WalkLimits):
        assert getattr(CONTROLLER_LIMITS, f.name) == getattr(StepLimits(), f.name), f.name


# ---------------------------------------------------------------------------------------------
# Every family, seeds 0-29


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_json_round_trip_and_common_rules(name, seed):
    d = draw_course(name, seed)
    c = d.course
    back = parse_course(json.loads(json.dumps(c.to_json())))
    assert layout(back) == layout(c)
    assert load_course(name, seed) is c  # memoised
    assert c.floor_z == FLOOR_Z and all(
        b.center[2] - b.size[2] / 2 >= FLOOR_Z - EPS for b in c.blocks
    )
    assert all(ID_OK.match(b.id) for b in c.blocks)
    assert (c.stride_m, c.step_time_s) == (0.3, DEFAULT_STEP_TIME_S)  # no per-family cadence
    assert d.end_block == "end" and c.blocks[-1].id == "end"
    if name == "random-mixed":
        assert 2 <= len(d.segments) <= 3 and len(set(d.segments)) == len(d.segments)
        assert set(d.segments) <= set(SEGMENTS)
    else:
        assert d.segments == (name.removeprefix("random-"),)


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_no_two_blocks_meet_flush(name, seed):
    c = draw_course(name, seed).course
    for cc in (c, shifted(c)):
        g = block_gaps(cc.blocks)
        top = np.array([b.top_z for b in cc.blocks])
        i, j = np.triu_indices(len(cc.blocks), 1)
        touch = g[i, j] <= EPS
        assert (g[i, j][~touch] >= 0.03 - EPS).all()
        assert (np.abs(top[i] - top[j])[touch] >= 0.03 - EPS).all()


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_start_on_the_platform(name, seed):
    c = draw_course(name, seed).course
    plat = c.block("start")
    assert plat.size[:2] == (0.8, 0.8) and plat.top_z == pytest.approx(0.0) and plat.yaw == 0.0
    x, y, yaw = c.start
    front = plat.center[0] + 0.4  # walking along +x
    assert 0.0 <= front - x <= 0.6 and abs(yaw) <= 0.3
    for _, fx, fy, _, fyaw in start_stance(c):
        assert plat.contains_xy(sole_corners(fx, fy, fyaw)).all()


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_block_ranges(name, seed):
    d = draw_course(name, seed)
    c = d.course
    for b in c.blocks:
        m = d.meta[b.id]
        rel = wrap_angle(b.yaw - m.heading)
        if m.kind == "stone":
            assert 0.24 - EPS <= b.size[0] <= 0.34 + EPS and 0.20 - EPS <= b.size[1] <= 0.34 + EPS
            assert abs(rel) <= 0.35 + EPS and abs(b.top_z) <= 0.06 + EPS
            assert abs(m.lateral) <= 0.22 + EPS
            others = [o for o in c.blocks if o.id != b.id]
            assert min(gap(b, o) for o in others) >= 0.03 - EPS
        elif m.kind == "beam":
            assert 0.25 - EPS <= b.size[1] <= 0.32 + EPS and abs(b.top_z) <= 0.06 + EPS
        elif m.kind == "stair":
            assert b.size[1] == pytest.approx(1.0) and abs(rel) < EPS
            assert 0.28 - EPS <= b.size[0] <= 0.40 + EPS or 0.45 - EPS <= b.size[0] <= 0.70 + EPS
            assert b.center[2] - b.size[2] / 2 == pytest.approx(FLOOR_Z)  # solid to the floor
        else:
            assert m.kind == "platform" and b.top_z == pytest.approx(0.0)
            assert min(b.size[:2]) >= 0.8 - EPS


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_stones_along_the_walking_line(name, seed):
    d = draw_course(name, seed)
    for seg, stones in stones_by_segment(d).items():
        along = [d.meta[b.id].along for b in stones]
        sides = [np.sign(d.meta[b.id].lateral) for b in stones]
        assert 0.15 - EPS <= along[0] <= 0.35 + EPS
        assert all(
            0.15 - EPS <= b - a <= 0.35 + EPS for a, b in zip(along, along[1:], strict=False)
        )
        assert all(
            a == -b for a, b in zip(sides, sides[1:], strict=False)
        )  # around alternating sides
        if d.segments[seg] in ("stones", "moving"):
            assert 8 <= len(stones) <= 14
        # centres up to 0.22 m off the walking line (the drawn line is the arc's chords)
        seg_line = d.line
        for b in stones:
            dist = np.min(np.linalg.norm(_dense(seg_line) - np.array(b.center[:2]), axis=1))
            assert dist <= 0.22 + 0.01


def _dense(line: np.ndarray) -> np.ndarray:
    pts = [line[0]]
    for a, b in zip(line[:-1], line[1:], strict=False):
        n = max(1, int(np.linalg.norm(b - a) / 0.005))
        pts += [a + (b - a) * t for t in np.linspace(0, 1, n + 1)[1:]]
    return np.array(pts)


def _segment_blocks(d, seg: int, kind: str) -> list[Block]:
    return [b for b in d.course.blocks if d.meta[b.id].segment == seg and d.meta[b.id].kind == kind]


def _platform_around(d, seg: int) -> tuple[Block, Block]:
    """The platforms before and after segment `seg`."""
    c = d.course
    ids = [b.id for b in c.blocks]
    segs = [b for b in c.blocks if d.meta[b.id].segment == seg and d.meta[b.id].kind != "platform"]
    first, last = ids.index(segs[0].id), ids.index(segs[-1].id)
    before = next(
        c.blocks[k] for k in range(first - 1, -1, -1) if d.meta[ids[k]].kind == "platform"
    )
    after = next(b for b in c.blocks[last + 1 :] if d.meta[b.id].kind == "platform")
    return before, after


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_narrow_beams(name, seed):
    d = draw_course(name, seed)
    for seg, kind in enumerate(d.segments):
        if kind != "narrow":
            continue
        beams = _segment_blocks(d, seg, "beam")
        before, after = _platform_around(d, seg)
        assert len(beams) in (1, 2)
        assert 2.0 - EPS <= sum(b.size[0] for b in beams) <= 3.0 + EPS
        assert abs(wrap_angle(beams[0].yaw - before.yaw)) <= 0.05 + EPS
        assert 0.03 - EPS <= gap(before, beams[0]) <= 0.08 + EPS
        assert 0.03 - EPS <= gap(beams[-1], after) <= 0.08 + EPS
        if len(beams) == 2:
            bend = abs(wrap_angle(beams[1].yaw - beams[0].yaw))
            assert math.radians(10) - EPS <= bend <= math.radians(20) + EPS
            g, dz = gap(*beams), abs(beams[0].top_z - beams[1].top_z)
            assert 0.03 - EPS <= g <= 0.06 + EPS or (g <= EPS and dz >= 0.03 - EPS)


def test_narrow_bends_one_seed_in_three():
    n_bent = sum(
        len(_segment_blocks(draw_course("random-narrow", s), 0, "beam")) == 2 for s in SEEDS
    )
    assert 4 <= n_bent <= 18


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_stairs(name, seed):
    d = draw_course(name, seed)
    for seg, kind in enumerate(d.segments):
        if kind != "stairs":
            continue
        steps = _segment_blocks(d, seg, "stair")
        before, after = _platform_around(d, seg)
        tops = [before.top_z] + [b.top_z for b in steps] + [after.top_z]
        rises = np.diff(tops)
        n_up = int(np.sum(rises > 0))
        assert (rises[:n_up] > 0).all() and (rises[n_up:] < 0).all()  # up, then down
        assert 3 <= n_up <= 6 and 3 <= len(rises) - n_up <= 6
        assert ((np.abs(rises) >= 0.04 - EPS) & (np.abs(rises) <= 0.10 + EPS)).all()
        assert after.top_z == 0.0
        landings = [k for k, b in enumerate(steps) if b.size[0] > 0.40 + EPS]
        assert landings in ([], [n_up - 1])  # only the top step may be a landing
        seq = [before, *steps, after]
        assert all(
            gap(a, b) == pytest.approx(0.0, abs=1e-9) for a, b in zip(seq, seq[1:], strict=False)
        )


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_turns(name, seed):
    d = draw_course(name, seed)
    for seg, kind in enumerate(d.segments):
        if kind != "turn":
            continue
        before, after = _platform_around(d, seg)
        turn = abs(wrap_angle(after.yaw - before.yaw))
        assert math.radians(45) - EPS <= turn <= math.radians(120) + EPS
        beams = _segment_blocks(d, seg, "beam")
        seq = [before, *beams, after]
        for a, b in zip(seq, seq[1:], strict=False) if beams else []:
            g, dz = gap(a, b), abs(a.top_z - b.top_z)
            assert 0.03 - EPS <= g <= 0.05 + EPS or (g <= EPS and dz >= 0.03 - EPS)
    if "turn" in d.segments and d.segments[-1] == "turn":
        end = d.course.block("end")
        gx, gy = d.course.goal
        local = end.to_local(np.array([[gx, gy]]))[0]
        assert np.abs(local).max() <= 0.4  # near the middle of the 1.2 m platform


@pytest.mark.parametrize(
    ("name", "seed"), [c for c in CASES if c[0] in ("random-moving", "random-mixed")]
)
def test_moving_stone(name, seed):
    d = draw_course(name, seed)
    c = d.course
    if "moving" not in d.segments:
        assert c.events == ()
        return
    (ev,) = c.events
    assert ev.type == "shift_block" and ev.swing_onto == ev.block and ev.duration_s == 0.1
    assert 0.05 - EPS <= ev.delay_s <= 0.2 + EPS and ev.delta[2] == 0.0
    assert 0.05 - EPS <= math.hypot(*ev.delta[:2]) <= 0.12 + EPS
    stones = stones_by_segment(d)[d.segments.index("moving")]
    assert ev.block in [b.id for b in stones[3:]]  # a stone after the third
    assert [b.id for b in c.blocks if b.movable] == [ev.block]
    moved = shifted(c).block(ev.block)
    assert min(gap(moved, o) for o in shifted(c).blocks if o.id != ev.block) >= 0.03 - EPS
    assert d.shifted_proof is not None
    _check_walk(shifted(c), d.shifted_proof.footholds)
    # and the walk goes on from where the move finds it: the proof's footstep before the stone,
    # onto the stone in its new place, within the controller's limits
    k = d.proof.blocks.index(ev.block)
    stance = d.proof.footholds[k - 1]
    on = prove_walkable(
        shifted(c),
        d.line,
        end_block="end",
        limits=CONTROLLER_LIMITS,
        stance=stance,
        first_block=ev.block,
    )
    assert on is not None and on.blocks[0] == ev.block and on.footholds[0][0] != stance[0]
    assert path_violations(shifted(c), on.footholds, "end", CONTROLLER_LIMITS, stance=stance) == []


def _check_walk(c: Course, footholds) -> None:
    """Each footstep inside the planner's reachable region from the one before (its own code),
    the sole on a top with 1 cm to spare, the completion rule met at the last touchdown only."""
    lim = ReachabilityConfig()
    stance = {f[0]: f for f in start_stance(c)}
    prev = stance["right" if footholds[0][0] == "left" else "left"]
    gx, gy = c.goal
    for k, f in enumerate(footholds):
        assert f[0] != prev[0]
        assert step_violations(prev, f, lim) == [], (k, step_violations(prev, f, lim))
        on = [b for b in c.blocks if abs(b.top_z - f[3]) < EPS]
        assert any(b.contains_xy(sole_corners(f[1], f[2], f[4]), 0.01 - EPS).all() for b in on)
        mx, my = (f[1] + prev[1]) / 2, (f[2] + prev[2]) / 2
        met = mx > gx and abs(my - gy) <= 0.5
        assert met == (k == len(footholds) - 1), k
        prev = f
    end = c.block("end")
    for f in footholds[-2:]:
        assert end.contains_xy(sole_corners(f[1], f[2], f[4])).all()


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_proved_walk(name, seed):
    d = draw_course(name, seed)
    c = d.course
    assert c.footholds == d.proof.footholds and len(c.footholds) >= 4
    assert path_violations(c, c.footholds, "end") == []
    _check_walk(c, c.footholds)


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_goal_only_on_the_end_platform(name, seed):
    c = draw_course(name, seed).course
    for cc in (c, shifted(c)):
        assert goal_rule_violations(cc, "end") == []
    # the end platform does hold a double support that meets the rule: the walk's last one
    (a, b) = c.footholds[-2:]
    assert (a[1] + b[1]) / 2 > c.goal[0] and abs((a[2] + b[2]) / 2 - c.goal[1]) <= 0.5
    if "turn" not in draw_course(name, seed).segments:  # straight: 0.2-0.3 m into the platform
        end = c.block("end")
        depth = end.to_local(np.array([c.goal]))[0][0] + end.size[0] / 2
        assert 0.2 - EPS <= depth <= 0.3 + EPS


@pytest.mark.parametrize("name", FAMILIES)
def test_same_seed_same_course(name):
    for seed in (0, 1, 2):
        a, b = draw_course.__wrapped__(name, seed), draw_course(name, seed)
        assert a.course == b.course and a.attempts == b.attempts
    assert layout(draw_course(name, 0).course) != layout(draw_course(name, 1).course)


def test_bad_seed_and_name():
    from sim.course import CourseError

    with pytest.raises(CourseError, match="seed"):
        load_course("random-stones", -1)
    with pytest.raises(CourseError, match="random family"):
        load_course("random-nope", 0)


# ---------------------------------------------------------------------------------------------
# The proof on hand-made courses


def _course(*blocks: Block, goal_x: float) -> Course:
    return Course("t", tuple(blocks), (-0.3, 0.0, 0.0), (goal_x, 0.0), FLOOR_Z)


def _slab(bid: str, x0: float, x1: float, width: float = 0.8) -> Block:
    return Block(bid, ((x0 + x1) / 2, 0.0, -0.05), (x1 - x0, width, 0.1))


def test_proof_accepts_a_builtin_course():
    c = load_course("stepping-stones", 0)
    proof = prove_walkable(c)
    assert proof is not None and proof.blocks[-2:] == ("end", "end")
    assert path_violations(c, proof.footholds, "end") == []
    _check_walk(c, proof.footholds)
    stones = {b for b in proof.blocks if b.startswith("s")}
    assert len(stones) >= 8  # the stones are needed: 0.3 m apart per footstep


def test_proof_rejects_a_wide_gap():
    c = _course(_slab("start", -0.8, 0.0), _slab("end", 0.6, 1.4), goal_x=0.85)
    assert prove_walkable(c) is None
    near = _course(_slab("start", -0.8, 0.0), _slab("end", 0.15, 0.95), goal_x=0.4)
    assert prove_walkable(near) is not None


def test_proof_needs_a_stone_the_sole_fits_on():
    ends = (_slab("start", -0.8, 0.0), _slab("end", 0.5, 1.3))
    big = Block("s1", (0.25, 0.0, -0.05), (0.30, 0.30, 0.1))
    small = Block("s1", (0.25, 0.0, -0.05), (SOLE_LENGTH_M + 0.01, 0.30, 0.1))  # < sole + 2 cm
    proof = prove_walkable(_course(ends[0], big, ends[1], goal_x=0.75))
    assert proof is not None and "s1" in proof.blocks
    assert prove_walkable(_course(ends[0], small, ends[1], goal_x=0.75)) is None


def test_proof_goes_on_from_a_stance_onto_a_named_block():
    s1 = Block("s1", (0.25, 0.0, -0.05), (0.30, 0.30, 0.1))
    c = _course(_slab("start", -0.8, 0.0), s1, _slab("end", 0.5, 1.3), goal_x=0.75)
    stance = ("right", -0.1, -0.1, 0.0, 0.0)
    assert prove_walkable(c, stance=stance) is not None
    proof = prove_walkable(c, stance=stance, first_block="s1")
    assert proof is not None and proof.blocks[0] == "s1" and proof.footholds[0][0] == "left"
    assert path_violations(c, proof.footholds, "end", stance=stance) == []
    # the end platform is out of reach of the first footstep from that stance
    assert prove_walkable(c, stance=stance, first_block="end") is None


def test_goal_rule_flags_earlier_tops_near_the_goal():
    start, end = _slab("start", -0.8, 0.0), _slab("end", 0.5, 1.3)
    beside = Block("side", (0.9, 0.75, -0.05), (0.3, 0.3, 0.1))  # past goal.x, 0.75 m off
    c = _course(start, beside, end, goal_x=0.75)
    assert goal_rule_violations(c, "end") == ["side: top point at x=1.050 > goal.x - 0.05"]
    far = Block("side", (0.9, 0.90, -0.05), (0.3, 0.3, 0.1))  # its top stays 0.75 m off
    assert goal_rule_violations(_course(start, far, end, goal_x=0.75), "end") == []
    assert goal_rule_violations(_course(start, end, goal_x=0.03), "end") != []  # start too


# ---------------------------------------------------------------------------------------------
# stepstone courses


def test_cli_lists_builtins_and_families(capsys):
    assert cli_main(["courses"]) == 0
    out = capsys.readouterr().out.splitlines()
    for name in [*BUILTIN, *RANDOM_FAMILIES]:
        assert sum(line.split()[0] == name for line in out) == 1, name


@pytest.mark.parametrize(
    ("name", "seed"), [("random-turn", 3), ("random-moving", 5), ("stepping-stones", 2)]
)
def test_cli_writes_a_course_file(tmp_path, capsys, name, seed):
    p = tmp_path / "c.json"
    assert cli_main(["courses", "--course", name, "--seed", str(seed), "--out", str(p)]) == 0
    assert layout(load_course(p)) == layout(load_course(name, seed))


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["--course", "random-stones", "--seed", "-1", "--out", "x.json"], "--seed"),
        (["--course", "no-such-course", "--out", "x.json"], "--course"),
        (["--out", "x.json"], "--course"),
    ],
)
def test_cli_bad_input_exits_2(tmp_path, monkeypatch, capsys, argv, flag):
    monkeypatch.chdir(tmp_path)
    assert cli_main(["courses", *argv]) == 2
    err = capsys.readouterr().err
    assert flag in err and "Traceback" not in err
    assert not (tmp_path / "x.json").exists()
