"""Random course families: `--course random-stones --seed 7` is one fixed layout (docs/courses.md).

| family          | what each seed draws                                                               |
|-----------------|------------------------------------------------------------------------------------|
| random-stones   | 8-14 stones 0.24-0.34 x 0.20-0.34 m, yaw ±0.35, tops ±6 cm, 0.15-0.35 m apart along |
|                 | the walking line per footstep, up to 0.22 m off it on alternating sides, >= 3 cm gaps |
| random-moving   | random-stones, one stone after the third shifting 5-12 cm in a random direction,    |
|                 | 0.05-0.2 s after the swing onto it lifts off (over 0.1 s)                           |
| random-narrow   | a 0.25-0.32 m beam, 2-3 m long, yaw ±0.05, offset ±5 cm, 3-8 cm from the platforms; |
|                 | one seed in three two beams at a 10-20 deg bend (3-6 cm gap or >= 3 cm step)        |
| random-stairs   | 3-6 steps up, 3-6 down, rises 4-10 cm, treads 0.28-0.40 m (1.0 m wide, solid boxes), |
|                 | an optional top landing, down to a ground-level end platform                        |
| random-turn     | stones or a chain of beam segments along an arc turning 45-120 deg over 2-4 m       |
| random-mixed    | 2-3 of the above (not mixed) in a row, joined by 0.8 m platforms                    |

Every family starts on a 0.8 x 0.8 m platform (top z = 0) anywhere up to 0.6 m back from its front
edge, start yaw ±0.3 rad, and has a pit floor at z = -0.6. Each draw is checked (block ids, no two
blocks meeting flush, the goal reachable only on the end platform) and proved walkable
(`sim.walkability`); a failed draw is redrawn from the same seed's random stream.
"""

from __future__ import annotations

import math
import re
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from robot.sole import sole_corners
from sim.course import (
    NOMINAL_STEP_WIDTH_M,
    Block,
    Course,
    CourseError,
    Event,
    parse_course,
)
from sim.walkability import (
    CONTROLLER_LIMITS,
    Proof,
    flush_violations,
    goal_rule_violations,
    max_x_in_bands,
    prove_walkable,
    rect_gap,
    shifted,
)

FLOOR_Z = -0.6  # [m] pit floor under every family
MIN_GAP_M = 0.03  # [m] plan-view gap between tops that do not differ by a height step
MIN_STEP_M = 0.03  # [m] height step between tops that touch in plan view
PLATFORM_M = 0.8  # [m] start, intermediate and straight end platforms (square)
TURN_PLATFORM_M = 1.2  # [m] end platform after a turn: room for a goal the rule allows
SLAB_DEPTH_M = 0.1  # [m] platforms, stones and beams are 10 cm slabs
MAX_ATTEMPTS = 60
EDGE_FOOTHOLD_M = 0.12  # [m] a sole at a platform's edge: its centre this far back from the edge
ID_OK = re.compile(r"^[A-Za-z0-9_-]+$")
SEGMENTS = ("stones", "moving", "narrow", "stairs", "turn")


class _Redraw(Exception):
    """This attempt's layout breaks a rule: draw the next one."""


@dataclass(frozen=True)
class Frame:
    """A point on the walking line and the heading there; (s, u) = along, left of it [m]."""

    x: float
    y: float
    h: float

    def at(self, s: float, u: float = 0.0) -> tuple[float, float]:
        """World (x, y) of the point `s` ahead and `u` to the left."""
        c, sn = math.cos(self.h), math.sin(self.h)
        return (self.x + s * c - u * sn, self.y + s * sn + u * c)

    def moved(self, s: float, u: float = 0.0, dh: float = 0.0) -> Frame:
        """The frame at (s, u), turned by `dh`."""
        return Frame(*self.at(s, u), self.h + dh)


@dataclass(frozen=True)
class BlockMeta:
    """How a block was drawn: its kind, the walking line's heading, its place along / across."""

    kind: str  # "platform", "stone", "beam" or "stair"
    heading: float  # [rad] walking direction the block was drawn around
    along: float  # [m] along its segment's walking line
    lateral: float  # [m] left of the walking line
    segment: int  # index of the family segment (mixed: 0, 1, 2)


@dataclass(frozen=True)
class DrawnCourse:
    """A drawn, checked and proved course with what the draw knows about it."""

    course: Course  # footholds = the proof's path
    line: np.ndarray  # (K, 2) walking line
    meta: dict[str, BlockMeta]
    segments: tuple[str, ...]
    end_block: str
    proof: Proof
    shifted_proof: Proof | None  # moving: with the stone in its shifted place
    attempts: int  # 1 = the first draw was kept


@dataclass
class _Layout:
    """Blocks as they are drawn, the walking line, and id counters."""

    blocks: list[Block] = field(default_factory=list)
    meta: dict[str, BlockMeta] = field(default_factory=dict)
    line: list[tuple[float, float]] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    segment: int = 0
    movable: dict[int, list[str]] = field(default_factory=dict)  # segment -> stones that may move

    def new_id(self, prefix: str) -> str:
        self.counts[prefix] = self.counts.get(prefix, 0) + 1
        return f"{prefix}{self.counts[prefix]}"

    def gap_to_all(self, b: Block) -> float:
        """The smallest plan-view gap from `b` to the blocks drawn so far (inf if none)."""
        if not self.blocks:
            return math.inf
        xy = np.array([o.center[:2] for o in self.blocks])
        yaw = np.array([o.yaw for o in self.blocks])
        half = (
            np.array([o.size[0] / 2 for o in self.blocks]),
            np.array([o.size[1] / 2 for o in self.blocks]),
        )
        return float(
            rect_gap(b.center[:2], b.yaw, (b.size[0] / 2, b.size[1] / 2), xy, yaw, half).min()
        )

    def add(self, b: Block, kind: str, fr: Frame, s: float, u: float) -> None:
        """Keep `b`, drawn at (s, u) of `fr`."""
        self.blocks.append(b)
        self.meta[b.id] = BlockMeta(kind, fr.h, s, u, self.segment)


def _slab(bid: str, xy: tuple[float, float], yaw: float, sx: float, sy: float, top: float) -> Block:
    return Block(bid, (xy[0], xy[1], top - SLAB_DEPTH_M / 2), (sx, sy, SLAB_DEPTH_M), yaw)


def _solid(
    bid: str, xy: tuple[float, float], yaw: float, sx: float, sy: float, top: float
) -> Block:
    """A box from the pit floor up to `top` (stairs: the camera sees solid steps)."""
    return Block(bid, (xy[0], xy[1], (top + FLOOR_Z) / 2), (sx, sy, top - FLOOR_Z), yaw)


# ---------------------------------------------------------------------------------------------
# Platforms and the start


def _platform(
    lay: _Layout, fr: Frame, bid: str, length: float, width: float, gap: float | None
) -> Frame:
    """A platform whose near edge is at `fr` or, with `gap`, slid forward until it is `gap` clear
    of every block drawn so far. Returns the frame at its far edge."""

    def make(d: float) -> Block:
        return _slab(bid, fr.at(d + length / 2), fr.h, length, width, 0.0)

    d = 0.0 if gap is None else _clear_shift(lay, make, gap)
    lay.add(make(d), "platform", fr, d + length / 2, 0.0)
    lay.line += [fr.at(d), fr.at(d + length)]
    return fr.moved(d + length)


def _start(rng: np.random.Generator, lay: _Layout) -> tuple[tuple[float, float, float], Frame]:
    """The start platform (front edge at the origin, heading +x) and a start pose on it: up to
    0.6 m back from the front edge, yaw ±0.3, both soles on the platform with 1 cm to spare."""
    fr = Frame(0.0, 0.0, 0.0)
    lay.line.append(fr.at(-PLATFORM_M))
    _platform(lay, fr.moved(-PLATFORM_M), "start", PLATFORM_M, PLATFORM_M, None)
    plat = lay.blocks[-1]
    yaw, h = rng.uniform(-0.3, 0.3), NOMINAL_STEP_WIDTH_M / 2
    for _ in range(1000):  # rejection: about half the draws fit
        back, u = rng.uniform(0.0, 0.6), rng.uniform(-0.3, 0.3)
        x, y = fr.at(-back, u)
        feet = [(x - sg * h * math.sin(yaw), y + sg * h * math.cos(yaw)) for sg in (1, -1)]
        if all(plat.contains_xy(sole_corners(fx, fy, yaw), 0.01).all() for fx, fy in feet):
            return (x, y, yaw), fr
    raise _Redraw("no start pose fits")


# ---------------------------------------------------------------------------------------------
# Segments: each draws from the front edge `fr` of the platform it starts on and says where the
# next platform begins


@dataclass(frozen=True)
class _Exit:
    """Where a segment leaves off: the next platform's near edge is at `frame`, or slid forward
    until `gap` clear of everything (None: exactly there, touching); `width` at least."""

    frame: Frame
    gap: float | None
    width: float = PLATFORM_M


def _stone(
    rng: np.random.Generator,
    lay: _Layout,
    line_at: Callable[[float], Frame],
    s0: float,
    adv: tuple[float, float],
    side: int,
) -> float:
    """One stone `adv` (a range) along the walking line past `s0`, around `side` of it (0.02-0.22
    m off), >= 3 cm clear of every block; redrawn until it fits. Returns its place along."""
    for _ in range(40):
        s = s0 + rng.uniform(*adv)
        u = side * rng.uniform(0.02, 0.22)
        a, b = rng.uniform(0.24, 0.34), rng.uniform(0.20, 0.34)
        sx, sy = max(a, b), min(a, b)  # a top's longer side along the walking line
        yaw, top = rng.uniform(-0.35, 0.35), rng.uniform(-0.06, 0.06)
        here = line_at(s)
        b = _slab(f"s{lay.counts.get('s', 0) + 1}", here.at(0.0, u), here.h + yaw, sx, sy, top)
        if lay.gap_to_all(b) >= MIN_GAP_M:
            lay.new_id("s")
            lay.blocks.append(b)
            lay.meta[b.id] = BlockMeta("stone", here.h, s, u, lay.segment)
            return s
    raise _Redraw("no room for a stone")


def _stones_segment(rng: np.random.Generator, lay: _Layout, fr: Frame) -> _Exit:
    """8-14 stones, 0.15-0.35 m apart along the line per footstep, around alternating sides."""
    side = 1 if rng.random() < 0.5 else -1
    s = -EDGE_FOOTHOLD_M  # the first stone's advance counts from a sole at the platform's edge
    first = len(lay.blocks)
    for _ in range(int(rng.integers(8, 15))):
        s = _stone(rng, lay, fr.moved, s, (0.15, 0.35), side)
        side = -side
    lay.movable[lay.segment] = [b.id for b in lay.blocks[first + 3 :]]  # after the third
    lay.line.append(fr.at(s))
    return _Exit(fr.moved(s), rng.uniform(0.03, 0.12))


def _beam(lay: _Layout, fr: Frame, s0: float, length: float, width: float, top: float) -> Block:
    """A beam along `fr`'s heading from `s0` to `s0 + length`."""
    b = _slab(lay.new_id("beam"), fr.at(s0 + length / 2), fr.h, length, width, top)
    lay.add(b, "beam", fr, s0 + length / 2, 0.0)
    lay.line += [fr.at(s0), fr.at(s0 + length)]
    return b


def _clear_shift(lay: _Layout, make: Callable[[float], Block], gap: float) -> float:
    """The smallest d >= 0 (to 1 um) with `make(d)` at least `gap` clear of every block, for a
    block `make` slides along its heading (its gap grows at most as fast as d)."""
    d = 0.0
    for _ in range(200):
        short = gap - lay.gap_to_all(make(d))
        if short <= 0.0:
            return d
        d += short + 5e-7  # never past the target: the gap grows no faster than d
    raise _Redraw("nothing slides clear")


def _narrow_segment(rng: np.random.Generator, lay: _Layout, fr: Frame) -> _Exit:
    """A beam 0.25-0.32 m wide, 2-3 m long, yaw ±0.05, offset ±5 cm, 3-8 cm from the platforms;
    one seed in three two beams at a 10-20 deg bend (3-6 cm gap or 3-5 cm step between them)."""
    width, length = rng.uniform(0.25, 0.32), rng.uniform(2.0, 3.0)
    axis = fr.moved(0.0, rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05))
    bend = rng.random() < 1 / 3
    first = length * rng.uniform(0.4, 0.6) if bend else length
    g0 = rng.uniform(0.03, 0.08)
    d = _clear_shift(lay, lambda d: _slab("p", axis.at(d + first / 2), axis.h, first, width, 0), g0)
    _beam(lay, axis, d, first, width, 0.0)
    end = axis.moved(d + first)
    if not bend:
        return _Exit(Frame(end.x, end.y, fr.h), rng.uniform(0.03, 0.08))
    turn = (1 if rng.random() < 0.5 else -1) * math.radians(rng.uniform(10.0, 20.0))
    end = _next_beam(rng, lay, end, turn, length - first, width, (0.03, 0.06))
    return _Exit(end, rng.uniform(0.03, 0.08))


def _next_beam(
    rng: np.random.Generator,
    lay: _Layout,
    end: Frame,
    turn: float,
    length: float,
    width: float,
    gap_range: tuple[float, float],
) -> Frame:
    """The beam after the one ending at `end`, turned by `turn`: a gap in `gap_range` between the
    two, or (half the time) a 3-5 cm height step with them touching. Returns its far end."""
    fr = end.moved(0.0, 0.0, turn)
    top = lay.blocks[-1].top_z
    if rng.random() < 0.5:
        gap = rng.uniform(*gap_range)
        d = _clear_shift(
            lay, lambda d: _slab("p", fr.at(d + length / 2), fr.h, length, width, top), gap
        )
    else:
        d, step = 0.0, rng.uniform(0.03, 0.05)
        up = top + step <= 0.06 and (top - step < -0.06 or rng.random() < 0.5)
        top = top + step if up else top - step
    _beam(lay, fr, d, length, width, top)
    return fr.moved(d + length)


def _split_drops(rng: np.random.Generator, total: float, n: int) -> list[float]:
    """`n` drops in [0.04, 0.10] m summing to `total` (0.04 n <= total <= 0.10 n)."""
    drops = np.full(n, 0.04)
    w = rng.dirichlet(np.ones(n))
    for _ in range(n + 1):  # pour the rest in by the weights, capped at 0.10 each
        rest = total - drops.sum()
        if rest < 1e-12:
            break
        drops = np.minimum(drops + w * rest, 0.10)
        w = np.where(drops < 0.10 - 1e-12, w, 0.0)
        w = w / w.sum() if w.sum() > 0 else w
    return drops.tolist()


def _stairs_segment(rng: np.random.Generator, lay: _Layout, fr: Frame) -> _Exit:
    """3-6 steps up and 3-6 down (rises 4-10 cm, treads 0.28-0.40 m, 1.0 m wide, solid boxes
    from the pit floor), half the time a 0.45-0.70 m top landing; the last step down reaches the
    next platform (z = 0), which touches it."""
    n_up = int(rng.integers(3, 7))
    rises = rng.uniform(0.04, 0.10, n_up)
    height = float(rises.sum())
    downs = [n for n in range(3, 7) if 0.04 * n <= height + 1e-12 and height <= 0.10 * n + 1e-12]
    drops = _split_drops(rng, height, int(rng.choice(downs)))
    landing = rng.uniform(0.45, 0.70) if rng.random() < 0.5 else None
    tops = list(np.cumsum(rises)) + list(height - np.cumsum(drops)[:-1])
    s = 0.0
    for k, z in enumerate(tops):
        tread = landing if landing is not None and k == n_up - 1 else rng.uniform(0.28, 0.40)
        bid = lay.new_id("up" if k < n_up else "down")
        b = _solid(bid, fr.at(s + tread / 2), fr.h, tread, 1.0, float(z))
        lay.add(b, "stair", fr, s + tread / 2, 0.0)
        s += tread
    lay.line.append(fr.at(s))
    return _Exit(fr.moved(s), None, 1.0)


def _arc(fr: Frame, radius: float, sign: int, s: float) -> Frame:
    """The frame `s` along an arc of `radius` from `fr`, turning left (`sign` +1) or right."""
    a = s / radius
    return fr.moved(radius * math.sin(a), sign * radius * (1 - math.cos(a)), sign * a)


def _turn_segment(rng: np.random.Generator, lay: _Layout, fr: Frame) -> _Exit:
    """Stones or a chain of straight beam segments along an arc turning 45-120 deg left or right
    over 2-4 m of path."""
    angle = math.radians(rng.uniform(45.0, 120.0))
    sign = 1 if rng.random() < 0.5 else -1
    path = rng.uniform(2.0, 4.0)
    radius = path / angle
    if rng.random() < 0.5:
        return _beam_arc(rng, lay, fr, radius, sign, path)
    lay.line += [_arc(fr, radius, sign, s).at(0.0) for s in np.linspace(0.0, path, 41)]
    side = 1 if rng.random() < 0.5 else -1
    s = _stone(rng, lay, lambda s: _arc(fr, radius, sign, s), -EDGE_FOOTHOLD_M, (0.15, 0.35), side)
    while s < path - 0.45:
        side = -side
        s = _stone(rng, lay, lambda s: _arc(fr, radius, sign, s), s, (0.15, 0.35), side)
    return _Exit(_arc(fr, radius, sign, path), rng.uniform(0.03, 0.12))


def _beam_arc(
    rng: np.random.Generator, lay: _Layout, fr: Frame, radius: float, sign: int, path: float
) -> _Exit:
    """Beam segments 0.25-0.32 m wide along the arc's chords (<= 30 deg of turn, <= 1 m each),
    3-5 cm gaps or height steps between them: as few joints as the arc allows, since every joint
    of a beam walked one foot before the other is a place where a sole must land on one plank."""
    n = max(math.ceil(math.degrees(path / radius) / 30.0), math.ceil(path))
    width, step = rng.uniform(0.25, 0.32), path / n
    chord = 2 * radius * math.sin(step / (2 * radius))
    first = fr.moved(0.0, 0.0, sign * step / (2 * radius))
    g0 = rng.uniform(0.03, 0.05)
    d = _clear_shift(
        lay, lambda d: _slab("p", first.at((chord + d) / 2), first.h, chord - d, width, 0), g0
    )
    _beam(lay, first, d, chord - d, width, 0.0)
    end = first.moved(chord)
    for _ in range(n - 1):
        end = _next_beam(rng, lay, end, sign * step / radius, chord, width, (0.03, 0.05))
    return _Exit(end.moved(0.0, 0.0, sign * step / (2 * radius)), rng.uniform(0.03, 0.05))


SEGMENT_DRAW: dict[str, Callable[[np.random.Generator, _Layout, Frame], _Exit]] = {
    "stones": _stones_segment,
    "moving": _stones_segment,
    "narrow": _narrow_segment,
    "stairs": _stairs_segment,
    "turn": _turn_segment,
}


# ---------------------------------------------------------------------------------------------
# The goal, the checks, the moving stone


def _place_goal(rng: np.random.Generator, blocks: list[Block], turned: bool) -> tuple[float, float]:
    """A goal on the end platform (the last block): 0.2-0.3 m into it on the centre line, or near
    its middle after a turn; moved as little as needed (5 cm grid) so that no earlier top point has
    x > goal.x - 0.05 within 0.7 m of goal.y, and that the centre line, 0.1 m before the goal's
    depth, lies past goal.x (by 3 cm) and within 0.4 m of goal.y."""
    end, earlier = blocks[-1], blocks[:-1]
    corners = np.array([b.corners_xy() for b in earlier])
    length, width = end.size[0], end.size[1]
    c, s = math.cos(end.yaw), math.sin(end.yaw)
    near = np.array(end.center[:2]) - length / 2 * np.array([c, s])
    t0 = length / 2 if turned else rng.uniform(0.2, 0.3)
    ts = np.arange(0.15, length - 0.15 + 1e-9, 0.05)
    us = np.arange(-(width / 2 - 0.2), width / 2 - 0.2 + 1e-9, 0.05)
    cand = [(t0, 0.0)] + sorted(
        ((float(t), float(u)) for t in ts for u in us), key=lambda q: (q[0] - t0) ** 2 + q[1] ** 2
    )
    for t, u in cand:
        gx, gy = near + t * np.array([c, s]) + u * np.array([-s, c])
        px, py = near + min(max(t - 0.1, 0.3), length - 0.3) * np.array([c, s])
        if px <= gx + 0.03 or abs(py - gy) > 0.4:
            continue
        if (max_x_in_bands(corners, gy - 0.7, gy + 0.7) <= gx - 0.05).all():
            return float(gx), float(gy)
    raise _Redraw("no goal on the end platform that only it reaches")


def _check(course: Course) -> None:
    """The rules every emitted course keeps (ids, no flush contact, the goal rule, the format)."""
    bad = [b.id for b in course.blocks if not ID_OK.match(b.id)]
    if bad:
        raise AssertionError(f"block ids {bad} use characters outside [A-Za-z0-9_-]")
    for c in (course, shifted(course)):
        if flush_violations(c.blocks, MIN_GAP_M, MIN_STEP_M) or goal_rule_violations(c, "end"):
            raise _Redraw("blocks meet flush or the goal is reached early")
    try:
        parse_course(course.to_json())
    except CourseError as e:
        raise _Redraw(str(e)) from None


def _add_shift(
    rng: np.random.Generator, course: Course, candidates: list[str], proof: Proof, line: np.ndarray
) -> tuple[Course, Proof]:
    """One stone of `candidates` that the walk steps on becomes movable and shifts 5-12 cm in a
    random direction, 0.05-0.2 s after the swing onto it lifts off; >= 3 cm clear of the others,
    walkable in its shifted place, and walkable on from where the move finds the walk: from the
    proof's footstep before the stone, onto the stone in its new place, within the controller's own
    limits (a stone that moves back out of reach of the platform after it leaves a dead end there:
    docs/2026-12-21-knife-edge-seeds.md)."""
    used = [b for b in candidates if b in proof.blocks]
    if not used:
        raise _Redraw("the walk steps on no stone after the third")
    for _ in range(20):
        bid = str(rng.choice(used))
        ang, mag = rng.uniform(0.0, 2 * math.pi), rng.uniform(0.05, 0.12)
        delta = (mag * math.cos(ang), mag * math.sin(ang), 0.0)
        ev = Event("shift_block", bid, delta, rng.uniform(0.05, 0.2), 0.1, swing_onto=bid)
        blocks = tuple(replace(b, movable=True) if b.id == bid else b for b in course.blocks)
        moving = replace(course, blocks=blocks, events=(ev,))
        moved = shifted(moving)
        stone = moved.block(bid)
        if _Layout([b for b in moved.blocks if b.id != bid]).gap_to_all(stone) < MIN_GAP_M:
            continue
        if goal_rule_violations(moved, "end"):
            continue
        sp = prove_walkable(moved, line, end_block="end")
        if sp is None:
            continue
        k = proof.blocks.index(bid)
        stance = proof.footholds[k - 1] if k else None
        on = prove_walkable(
            moved, line, end_block="end", limits=CONTROLLER_LIMITS, stance=stance, first_block=bid
        )
        if on is not None:
            return moving, sp
    raise _Redraw("no shift of a stone keeps the course walkable")


# ---------------------------------------------------------------------------------------------
# Families


def _plan(name: str, rng: np.random.Generator) -> list[str]:
    """The segments of a family's course."""
    if name == "random-mixed":
        return [str(k) for k in rng.choice(SEGMENTS, size=int(rng.integers(2, 4)), replace=False)]
    return [name.removeprefix("random-")]


def _draw_once(name: str, rng: np.random.Generator) -> DrawnCourse:
    """One attempt: start, segments joined by platforms, end platform, goal, checks, proof."""
    lay = _Layout()
    start, fr = _start(rng, lay)
    kinds = _plan(name, rng)
    for i, kind in enumerate(kinds):
        lay.segment = i
        ex = SEGMENT_DRAW[kind](rng, lay, fr)
        last = i == len(kinds) - 1
        size = TURN_PLATFORM_M if last and "turn" in kinds else PLATFORM_M
        bid = "end" if last else lay.new_id("mid")
        fr = _platform(lay, ex.frame, bid, size, max(size, ex.width), ex.gap)
    goal = _place_goal(rng, lay.blocks, "turn" in kinds)
    course = Course(name, tuple(lay.blocks), start, goal, FLOOR_Z)
    _check(course)
    line = np.array(lay.line)
    proof = prove_walkable(course, line, end_block="end")
    if proof is None:
        raise _Redraw("not walkable")
    sp = None
    if "moving" in kinds:
        course, sp = _add_shift(rng, course, lay.movable[kinds.index("moving")], proof, line)
        _check(course)
    course = replace(course, footholds=proof.footholds)
    return DrawnCourse(course, line, dict(lay.meta), tuple(kinds), "end", proof, sp, 0)


@lru_cache(maxsize=512)
def draw_course(name: str, seed: int) -> DrawnCourse:
    """Course `seed` of family `name`: the first draw of the seed's random stream that keeps the
    rules and is proved walkable."""
    if name not in RANDOM_FAMILIES:
        raise CourseError("course", f"unknown random family {name!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise CourseError("seed", f"must be an integer >= 0, got {seed!r}")
    rng = np.random.default_rng([zlib.crc32(name.encode()), int(seed)])
    for attempt in range(1, MAX_ATTEMPTS + 1):
        try:
            return replace(_draw_once(name, rng), attempts=attempt)
        except _Redraw:
            continue
    raise CourseError("seed", f"{name}: no walkable layout in {MAX_ATTEMPTS} draws for seed {seed}")


def random_stones(seed: int = 0) -> Course:
    """Stepping stones off an alternating walking line, then an end platform."""
    return draw_course("random-stones", seed).course


def random_moving(seed: int = 0) -> Course:
    """random-stones with one stone shifting when the swing onto it lifts off."""
    return draw_course("random-moving", seed).course


def random_narrow(seed: int = 0) -> Course:
    """A narrow beam (sometimes two at a bend) between two platforms."""
    return draw_course("random-narrow", seed).course


def random_stairs(seed: int = 0) -> Course:
    """Stairs up, then down to a ground-level end platform."""
    return draw_course("random-stairs", seed).course


def random_turn(seed: int = 0) -> Course:
    """Stones or beam segments along an arc; the goal off to the side."""
    return draw_course("random-turn", seed).course


def random_mixed(seed: int = 0) -> Course:
    """2-3 of the other families in a row, joined by platforms."""
    return draw_course("random-mixed", seed).course


RANDOM_FAMILIES: dict[str, Callable[[int], Course]] = {
    "random-stones": random_stones,
    "random-moving": random_moving,
    "random-narrow": random_narrow,
    "random-stairs": random_stairs,
    "random-turn": random_turn,
    "random-mixed": random_mixed,
}

DESCRIPTIONS: dict[str, str] = {
    "random-stones": "8-14 stones 0.24-0.34 x 0.20-0.34 m, yaw ±0.35, tops ±6 cm, >= 3 cm apart",
    "random-moving": "random-stones, one stone after the third shifts 5-12 cm mid-swing",
    "random-narrow": "a 0.25-0.32 m beam, 2-3 m (1 in 3: two beams at a 10-20 deg bend)",
    "random-stairs": "3-6 steps up and down, rises 4-10 cm, treads 0.28-0.40 m",
    "random-turn": "stones or beam segments along a 45-120 deg arc over 2-4 m",
    "random-mixed": "2-3 of the families above in a row, joined by platforms",
}
