"""Course format (INTERFACES.md §2): blocks, pit floor, start, goal, events; validating loader.

A course is pure data. `parse_course` refuses anything malformed with `CourseError`, whose message
names the offending field; `sim.catalog.load_course` finds a course by name or file.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robot.sole import sole_corners

DEFAULT_STEP_TIME_S = 0.8
NOMINAL_STEP_WIDTH_M = (
    0.20  # lateral distance between the feet's centres when standing (hip spacing)
)


class CourseError(ValueError):
    """A course is malformed. `field` is the JSON path of the offending field."""

    def __init__(self, field_path: str, message: str):
        super().__init__(f"{field_path}: {message}")
        self.field = field_path


@dataclass(frozen=True)
class Block:
    """A box; its walking surface is the top face (z = center.z + size.z / 2)."""

    id: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0  # [rad] about z
    movable: bool = False
    tilt: tuple[float, float] = (0.0, 0.0)  # [rad] roll, pitch of the top

    @property
    def top_z(self) -> float:
        return self.center[2] + self.size[2] / 2.0

    def to_local(self, xy: np.ndarray, center_xy: np.ndarray | None = None) -> np.ndarray:
        """World xy (N, 2) into the block's frame (centred, yaw removed)."""
        c = np.asarray(self.center[:2] if center_xy is None else center_xy, dtype=float)
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        d = np.asarray(xy, dtype=float) - c
        return np.stack(
            [cy * d[..., 0] + sy * d[..., 1], -sy * d[..., 0] + cy * d[..., 1]], axis=-1
        )

    def contains_xy(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether world points (N, 2) lie on the top, shrunk by `margin` [m]."""
        loc = self.to_local(xy)
        hx, hy = self.size[0] / 2 - margin, self.size[1] / 2 - margin
        return (np.abs(loc[..., 0]) <= hx) & (np.abs(loc[..., 1]) <= hy)

    def edge_distance_xy(self, xy: np.ndarray) -> np.ndarray:
        """Signed distance of world points to the top's outline (positive inside) [m]."""
        loc = self.to_local(xy)
        return np.minimum(
            self.size[0] / 2 - np.abs(loc[..., 0]), self.size[1] / 2 - np.abs(loc[..., 1])
        )

    def corners_xy(self) -> np.ndarray:
        """(4, 2) world corners of the top, counter-clockwise."""
        hx, hy = self.size[0] / 2, self.size[1] / 2
        loc = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[cy, -sy], [sy, cy]])
        return loc @ rot.T + np.asarray(self.center[:2])


@dataclass(frozen=True)
class Event:
    """`shift_block`: move `block` by `delta` over `duration_s`, `delay_s` after the trigger."""

    type: str
    block: str
    delta: tuple[float, float, float]
    delay_s: float = 0.0
    duration_s: float = 0.1
    swing_onto: str | None = None  # trigger: lift-off of the swing whose landing lies on this block
    time_s: float | None = None  # trigger: sim time


@dataclass(frozen=True)
class Course:
    name: str
    blocks: tuple[Block, ...]
    start: tuple[float, float, float]  # x, y, yaw of the feet's midpoint
    goal: tuple[float, float]
    floor_z: float | None = None
    events: tuple[Event, ...] = ()
    # Optional hints of the built-in courses (not part of the file format's contract).
    stride_m: float = 0.3
    # [s] one step (single + double support): the built-in stones' cadence, for every course that
    # names none: 0.64 s swings leave a moving stone time to be seen and the landing to follow it
    step_time_s: float = DEFAULT_STEP_TIME_S
    step_width_m: float = NOMINAL_STEP_WIDTH_M
    footholds: tuple[tuple[str, float, float, float, float], ...] = field(
        default=()
    )  # side,x,y,z,yaw

    def block(self, block_id: str) -> Block:
        for b in self.blocks:
            if b.id == block_id:
                return b
        raise KeyError(block_id)

    def block_under(self, x: float, y: float) -> Block | None:
        """The highest block whose top contains (x, y), or None."""
        best = None
        p = np.array([[x, y]])
        for b in self.blocks:
            if b.contains_xy(p)[0] and (best is None or b.top_z > best.top_z):
                best = b
        return best

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "name": self.name,
            "start": {"x": self.start[0], "y": self.start[1], "yaw": self.start[2]},
            "goal": {"x": self.goal[0], "y": self.goal[1]},
            "blocks": [
                {
                    "id": b.id,
                    "center": list(b.center),
                    "size": list(b.size),
                    "yaw": b.yaw,
                    "movable": b.movable,
                }
                for b in self.blocks
            ],
            "events": [],
        }
        if self.floor_z is not None:
            d["floor_z"] = self.floor_z
        for e in self.events:
            trig: dict[str, Any] = (
                {"swing_onto": e.swing_onto} if e.swing_onto else {"time": e.time_s}
            )
            d["events"].append(
                {
                    "type": e.type,
                    "block": e.block,
                    "trigger": trig,
                    "delay_s": e.delay_s,
                    "delta": list(e.delta),
                    "duration_s": e.duration_s,
                }
            )
        return d


# ---------------------------------------------------------------------------------------------
# Validation

# Block ids become MuJoCo element names, log keys and summary fields: a safe character set only.
BLOCK_ID_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")
MAX_NAME_CHARS = 200
MIN_SIZE_M = 0.001  # [m] a block's smallest side
MAX_SIZE_M = 10_000.0  # [m] a block's largest side (a soak slab of an hour is ~2 km)
MAX_COORD_M = 10_000.0  # [m] |x|, |y|, |z| of any position (centres, start, goal, floor, shifts)
ECHO_CHARS = 80  # at most this much of a user value is repeated in a message


def clip_text(text: str, limit: int = ECHO_CHARS, tail: int = 15) -> str:
    """`text`, or its head and `tail` characters around an ellipsis when longer than `limit`."""
    if len(text) <= limit:
        return text
    return f"{text[: limit - tail - 10]}...{text[-tail:]} ({len(text)} characters)"


def _show(v: Any) -> str:
    """A user value for a message: its JSON, clipped (never the whole of a huge or deep value)."""
    if isinstance(v, str):
        return (
            json.dumps(clip_text(v, ECHO_CHARS - 2)) if len(v) > ECHO_CHARS - 2 else json.dumps(v)
        )
    if isinstance(v, list | dict) and len(v) > ECHO_CHARS:
        return f"an {'array' if isinstance(v, list) else 'object'} of {len(v)} items"
    try:
        text = json.dumps(v)
    except (RecursionError, TypeError, ValueError):
        text = f"a nested {type(v).__name__}"
    return clip_text(text)


def _num(
    v: Any,
    where: str,
    *,
    positive: bool = False,
    nonneg: bool = False,
    lo: float | None = None,
    hi: float | None = None,
) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise CourseError(where, f"expected a number, got {_show(v)}")
    try:
        f = float(v)
    except OverflowError:  # an int beyond any float
        raise CourseError(where, f"must be finite, got {_show(v)}") from None
    if not math.isfinite(f):
        raise CourseError(where, f"must be finite, got {f}")
    if positive and f <= 0:
        raise CourseError(where, f"must be > 0, got {f:g}")  # :g never echoes 300 digits
    if nonneg and f < 0:
        raise CourseError(where, f"must be >= 0, got {f:g}")
    if lo is not None and f < lo:
        raise CourseError(where, f"must be >= {lo:g}, got {f:g}")
    if hi is not None and f > hi:
        raise CourseError(where, f"must be <= {hi:g}, got {f:g}")
    return f


def _coord(v: Any, where: str) -> float:
    """A position [m]: finite and within +-MAX_COORD_M."""
    f = _num(v, where)
    if abs(f) > MAX_COORD_M:
        raise CourseError(where, f"must be within +-{MAX_COORD_M:g} m, got {f:g}")
    return f


def _vec(v: Any, n: int, where: str, *, coord: bool = False, **kw: Any) -> tuple[float, ...]:
    if not isinstance(v, list) or len(v) != n:
        raise CourseError(where, f"expected an array of {n} numbers, got {_show(v)}")
    if coord:
        return tuple(_coord(x, f"{where}[{i}]") for i, x in enumerate(v))
    return tuple(_num(x, f"{where}[{i}]", **kw) for i, x in enumerate(v))


def _keys(d: Any, where: str, allowed: set[str], required: set[str]) -> dict[str, Any]:
    if not isinstance(d, dict):
        raise CourseError(where or "course", f"expected an object, got {_show(d)}")
    for k in d:
        if k not in allowed:
            k = clip_text(str(k), 40)
            raise CourseError(f"{where}.{k}" if where else k, "unknown field")
    for k in required:
        if k not in d:
            raise CourseError(f"{where}.{k}" if where else k, "missing")
    return d


def parse_course(data: Any, *, allow_tilt: bool = False) -> Course:
    """Validate a course document (already parsed JSON) and build the `Course`."""
    d = _keys(
        data,
        "",
        {"name", "floor_z", "start", "goal", "blocks", "events", "hints"},
        {"name", "start", "goal", "blocks"},
    )
    name = d["name"]
    if not isinstance(name, str) or not name.strip():
        raise CourseError("name", "expected a non-empty string")
    if len(name) > MAX_NAME_CHARS:
        raise CourseError(
            "name",
            f"at most {MAX_NAME_CHARS} characters, got {len(name)} ({json.dumps(name[:40])}...)",
        )
    floor_z = None if d.get("floor_z") is None else _coord(d["floor_z"], "floor_z")
    st = _keys(d["start"], "start", {"x", "y", "yaw"}, {"x", "y"})
    start = (
        _coord(st["x"], "start.x"),
        _coord(st["y"], "start.y"),
        _num(st.get("yaw", 0.0), "start.yaw"),
    )
    gl = _keys(d["goal"], "goal", {"x", "y"}, {"x"})
    goal = (_coord(gl["x"], "goal.x"), _coord(gl.get("y", 0.0), "goal.y"))
    if not isinstance(d["blocks"], list) or not d["blocks"]:
        raise CourseError("blocks", "expected a non-empty array")
    blocks: list[Block] = []
    ids: set[str] = set()
    for i, bd in enumerate(d["blocks"]):
        w = f"blocks[{i}]"
        bd = _keys(
            bd, w, {"id", "center", "size", "yaw", "movable", "tilt"}, {"id", "center", "size"}
        )
        bid = bd["id"]
        if not isinstance(bid, str) or not BLOCK_ID_RE.fullmatch(bid):
            raise CourseError(
                f"{w}.id",
                f"expected 1-64 characters of A-Za-z0-9_- (letters, digits, _ and -), "
                f"got {_show(bid)}",
            )
        if bid in ids:
            raise CourseError(f"{w}.id", f"duplicate block id {bid!r}")
        ids.add(bid)
        center = _vec(bd["center"], 3, f"{w}.center", coord=True)
        size = _vec(bd["size"], 3, f"{w}.size", positive=True, lo=MIN_SIZE_M, hi=MAX_SIZE_M)
        yaw = _num(bd.get("yaw", 0.0), f"{w}.yaw")
        movable = bd.get("movable", False)
        if not isinstance(movable, bool):
            raise CourseError(f"{w}.movable", "expected true or false")
        tilt = (0.0, 0.0)
        if "tilt" in bd:
            tilt = _vec(bd["tilt"], 2, f"{w}.tilt")  # type: ignore[assignment]
            if any(abs(t) > 1e-9 for t in tilt) and not allow_tilt:
                raise CourseError(f"{w}.tilt", "slanted tops are not supported yet")
        if floor_z is not None and center[2] - size[2] / 2 < floor_z - 1e-9:
            raise CourseError(f"{w}.center", f"block reaches below floor_z={floor_z}")
        blocks.append(Block(bid, center, size, yaw, movable, tilt))  # type: ignore[arg-type]
    events: list[Event] = []
    evs = d.get("events", [])
    if not isinstance(evs, list):
        raise CourseError("events", "expected an array")
    for i, ed in enumerate(evs):
        w = f"events[{i}]"
        ed = _keys(
            ed,
            w,
            {"type", "block", "trigger", "delay_s", "delta", "duration_s"},
            {"type", "block", "trigger", "delta"},
        )
        if ed["type"] != "shift_block":
            raise CourseError(
                f"{w}.type", f"unknown event type {_show(ed['type'])} (known: shift_block)"
            )
        if not isinstance(ed["block"], str) or ed["block"] not in ids:
            raise CourseError(f"{w}.block", f"no block with id {_show(ed['block'])}")
        if not next(b for b in blocks if b.id == ed["block"]).movable:
            raise CourseError(f"{w}.block", f"block {ed['block']!r} is not movable")
        tr = _keys(ed["trigger"], f"{w}.trigger", {"swing_onto", "time"}, set())
        if len(tr) != 1:
            raise CourseError(f"{w}.trigger", "expected exactly one of swing_onto, time")
        swing_onto = tr.get("swing_onto")
        time_s = None
        if swing_onto is not None and (not isinstance(swing_onto, str) or swing_onto not in ids):
            raise CourseError(f"{w}.trigger.swing_onto", f"no block with id {_show(swing_onto)}")
        if "time" in tr:
            time_s = _num(tr["time"], f"{w}.trigger.time", nonneg=True)
        events.append(
            Event(
                "shift_block",
                ed["block"],
                _vec(ed["delta"], 3, f"{w}.delta", coord=True),  # type: ignore[arg-type]
                _num(ed.get("delay_s", 0.0), f"{w}.delay_s", nonneg=True),
                _num(ed.get("duration_s", 0.1), f"{w}.duration_s", positive=True),
                swing_onto,
                time_s,
            )
        )
    hints = d.get("hints", {})
    hints = _keys(hints, "hints", {"stride_m", "step_time_s", "step_width_m"}, set())
    course = Course(
        name=name.strip(),
        blocks=tuple(blocks),
        start=start,
        goal=goal,
        floor_z=floor_z,
        events=tuple(events),
        stride_m=_num(hints.get("stride_m", 0.3), "hints.stride_m", positive=True),
        step_time_s=_num(
            hints.get("step_time_s", DEFAULT_STEP_TIME_S), "hints.step_time_s", positive=True
        ),
        step_width_m=_num(
            hints.get("step_width_m", NOMINAL_STEP_WIDTH_M), "hints.step_width_m", positive=True
        ),
    )
    _check_start(course)
    return course


def _check_start(course: Course) -> None:
    """Both soles at the start must lie on one block."""
    x, y, yaw = course.start
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        cx = x - sgn * course.step_width_m / 2 * math.sin(yaw)
        cy = y + sgn * course.step_width_m / 2 * math.cos(yaw)
        pts = sole_corners(cx, cy, yaw)
        if not any(b.contains_xy(pts).all() for b in course.blocks):
            raise CourseError(
                "start", f"the {side} sole at ({cx:.2f}, {cy:.2f}) does not fit on any block"
            )
    # both soles on the same block
    cxl = x - course.step_width_m / 2 * math.sin(yaw)
    cyl = y + course.step_width_m / 2 * math.cos(yaw)
    cxr = x + course.step_width_m / 2 * math.sin(yaw)
    cyr = y - course.step_width_m / 2 * math.cos(yaw)
    pts = np.vstack([sole_corners(cxl, cyl, yaw), sole_corners(cxr, cyr, yaw)])
    if not any(b.contains_xy(pts).all() for b in course.blocks):
        raise CourseError("start", "both soles must fit on one block")
