"""`RunLogger`, the typed facade the processes call (one method per channel of `CHANNELS`), the
scene's styling, and `open_run_log`."""

from __future__ import annotations

import collections
import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robot import SOLE_LENGTH_M, SOLE_THICKNESS_M, SOLE_WIDTH_M
from robot.geometry import rows_to_quat
from robot.side import LEFT
from shared import foxglove as fg
from shared.log_schemas import CHANNELS, LATCHED, schema_of
from shared.recorder import Recorder

LANDED_CUBES_MAX = 256  # landed soles drawn in /scene (the newest; bounds a long run's messages)
# colours (r, g, b, a) of the scene
RGBA_BLOCK = (0.55, 0.55, 0.6, 1.0)
RGBA_MOVABLE = (0.75, 0.62, 0.4, 1.0)
RGBA_PLANNED = (0.2, 0.45, 0.95, 0.6)
RGBA_NEXT = (0.1, 0.8, 0.95, 0.8)
RGBA_LANDED = (0.15, 0.75, 0.2, 0.9)
RGBA_LANDED_BAD = (0.9, 0.15, 0.15, 0.9)
_RATE_EPS_S = 1e-6  # [s] tolerance of the rate decimation against float drift of sim time
FOOT_MARK_H_M = 0.01  # height of the footstep boxes drawn in the scene [m]
# the robot in /scene: boxes in the torso and sole frames (robot/biped.xml's torso geom and soles)
TORSO_BOX_CENTER_M = (0.0, 0.0, 0.13)  # torso geom centre in the torso frame
TORSO_BOX_SIZE_M = (0.16, 0.28, 0.30)  # full size of the torso geom
RGBA_TORSO = (0.7, 0.7, 0.75, 0.8)
# the depth camera as a box in its optical frame (z: the viewing axis), the Azure Kinect's size
CAMERA_BOX_SIZE_M = (0.10, 0.04, 0.04)
RGBA_CAMERA = (0.15, 0.15, 0.15, 0.9)
LEG_THICKNESS_M = 0.05  # the legs' links as lines this thick
RGBA_FOOT = {"left": (0.95, 0.55, 0.1, 0.9), "right": (0.6, 0.2, 0.85, 0.9)}
FOOT_FRAMES = ("left_foot", "right_foot")  # /tf children: the soles' bottom centres (world parent)


# ---------------------------------------------------------------------------------------------
# Small converters (writer-thread side unless noted)


def _side_name(s: Any) -> str:
    if isinstance(s, str):
        return "left" if s.lower().startswith("l") else "right"
    return "left" if int(s) == LEFT else "right"


def footstep_rows(steps: Any) -> list[list[Any]]:
    """Footsteps as [[side, x, y, z, yaw], ...] from tuples, `Footstep`-like objects or an
    (n, >= 5) array whose column 0 is the side (0 left, 1 right). Called on the caller's thread
    (copies, so later mutation of the caller's buffers does not change the log)."""
    if steps is None:
        return []
    if isinstance(steps, np.ndarray):
        a = np.atleast_2d(np.asarray(steps, dtype=float))
        if a.size == 0:
            return []
        return [[_side_name(r[0]), float(r[1]), float(r[2]), float(r[3]), float(r[4])] for r in a]
    out = []
    for s in steps:
        if hasattr(s, "as_tuple"):
            s = s.as_tuple()
        elif hasattr(s, "side") and hasattr(s, "x"):
            s = (s.side, s.x, s.y, s.z, s.yaw)
        out.append([_side_name(s[0]), float(s[1]), float(s[2]), float(s[3]), float(s[4])])
    return out


def _copy_vec(v: Any) -> Any:
    """A cheap snapshot of a vector for the queue (real-time side)."""
    if v is None:
        return None
    if type(v) is np.ndarray:
        return v.tolist()
    return list(v)


def _loop_dict(p: tuple) -> dict[str, Any]:
    return {
        "tick": int(p[0]),
        "sim_time_s": float(p[1]),
        "period_ms": float(p[2]),
        "compute_ms": float(p[3]),
        "slack_ms": float(p[4]),
        "overrun": bool(p[5]),
    }


_STATE_KEYS = (
    "sim_time_s",
    "phase",
    "com_ref",
    "com",
    "zmp_ref",
    "zmp",
    "cp_ref",
    "cp",
    "swing_ref",
    "q",
    "q_ref",
)


def _state_dict(p: tuple) -> dict[str, Any]:
    d = dict(zip(_STATE_KEYS, p, strict=True))
    d["sim_time_s"] = float(d["sim_time_s"])
    d["phase"] = str(d["phase"])
    return d


def _latency_dict(p: tuple) -> dict[str, Any]:
    return {"sim_time_s": float(p[0]), "kind": str(p[1]), "ms": float(p[2])}


def _tf_dict(p: tuple) -> dict[str, Any]:
    q = p[4]
    if len(q) == 3:  # a rotation matrix (rows): converted here, off the real-time thread
        q = rows_to_quat(q)
    return fg.frame_transform(p[0], p[1], p[2], p[3], q)


def _depth_png(p: tuple) -> dict[str, Any]:
    t_ns, depth_m, scale = p
    d = np.nan_to_num(np.asarray(depth_m, dtype=float) / scale, nan=0.0, posinf=0.0, neginf=0.0)
    img = np.clip(np.rint(d), 0, 65535).astype(np.uint16)
    return fg.compressed_image(t_ns, fg.encode_png16(img, level=1), "png", frame_id="camera")


def _as_dict(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, Mapping):
        return {str(k): _as_dict(v) for k, v in obj.items()}
    return obj


def _region_row(r: Any) -> dict[str, Any]:
    if isinstance(r, Mapping):
        rid, h, outline = (
            r.get("id", 0),
            r.get("height_m", r.get("height", 0.0)),
            r.get("outline", []),
        )
    else:
        rid, h = getattr(r, "id", 0), getattr(r, "height_m", getattr(r, "height", 0.0))
        outline = getattr(r, "outline", [])
    pts = np.asarray(outline, dtype=float).reshape(
        -1, np.asarray(outline).shape[-1] if len(outline) else 2
    )
    return {"id": int(rid), "height_m": float(h), "outline": pts[:, :2].tolist()}


# ---------------------------------------------------------------------------------------------
# The typed facade


class RunLogger:
    """One method per channel of the run log: the contract the motion and vision sides call.

    Time axis: every message's log time is `t0_ns + sim_time_s * 1e9` (sim time, so lockstep and
    realtime runs plot alike; `t0_ns` defaults to the wall clock at creation so Foxglove shows a
    date). Methods whose `sim_time_s` is omitted use the latest sim time seen (from `log_tick`).
    Every method returns whether the message was queued and never raises: a bad argument counts
    as an error in `stats()`. The 500 Hz methods (`log_tick`, `log_state`, `log_tf`) only snapshot
    their arguments and queue a tuple; JSON encoding happens on the recorder's thread.
    `state_rate_hz` decimates `log_state` and `log_tf`; `depth_every` keeps every Nth depth frame
    (0 = depth logging off, the default).
    """

    def __init__(
        self,
        recorder: Recorder,
        *,
        t0_ns: int | None = None,
        state_rate_hz: float = 100.0,
        depth_every: int = 0,
    ) -> None:
        self.rec = recorder
        self.t0_ns = time.time_ns() if t0_ns is None else int(t0_ns)
        self._state_period_s = 1.0 / state_rate_hz if state_rate_hz > 0 else 0.0
        self._next_state_s = -math.inf
        self._next_tf_s = -math.inf
        self.depth_every = int(depth_every)
        self._depth_calls = 0
        self._t_s = 0.0
        self.errors = 0
        self._blocks: dict[str, dict[str, Any]] = {}
        self._block_home: dict[str, tuple[float, float, float]] = {}
        self._landed_cubes: collections.deque = collections.deque(maxlen=LANDED_CUBES_MAX)
        self._last_sdb: list[list[Any]] = []
        self._robot_drawn: bool | None = None  # None: not drawn; else whether with the feet
        conv: dict[str, Callable[[Any], Any]] = {
            "/loop": _loop_dict,
            "/robot/state": _state_dict,
            "/latency": _latency_dict,
            "/tf": _tf_dict,
            "/depth": _depth_png,
        }
        self._cid = {
            topic: recorder.add_channel(
                topic,
                CHANNELS[topic],
                schema_of(topic),
                to_dict=conv.get(topic),
                latch=LATCHED.get(topic),
            )
            for topic in CHANNELS
        }
        self._c_loop, self._c_state, self._c_tf = (
            self._cid["/loop"],
            self._cid["/robot/state"],
            self._cid["/tf"],
        )
        recorder.add_metadata(
            "run_logger",
            {
                "t0_ns": self.t0_ns,
                "time_axis": "sim",
                "state_rate_hz": state_rate_hz,
                "depth_every": self.depth_every,
            },
        )

    def _t(self, sim_time_s: float | None) -> int:
        if sim_time_s is not None:
            self._t_s = sim_time_s
        return self.t0_ns + int(self._t_s * 1e9 + 0.5)

    def _put(self, topic: str, sim_time_s: float | None, payload: Any) -> bool:
        return self.rec.record_id(self._cid[topic], self._t(sim_time_s), payload)

    def _fail(self) -> bool:
        self.errors += 1
        return False

    # -- 500 Hz ---------------------------------------------------------------------------------

    def log_tick(
        self,
        sim_time_s: float,
        period_ms: float,
        compute_ms: float,
        slack_ms: float,
        overrun: bool,
        tick: int,
    ) -> bool:
        """`/loop`: one motion-loop tick (period, compute, slack [ms], overrun flag, tick count)."""
        try:
            self._t_s = sim_time_s
            return self.rec.record_id(
                self._c_loop,
                self.t0_ns + int(sim_time_s * 1e9 + 0.5),
                (tick, sim_time_s, period_ms, compute_ms, slack_ms, overrun),
            )
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_state(
        self,
        sim_time_s: float,
        *,
        com_ref: Any,
        com: Any,
        zmp_ref: Any,
        zmp: Any,
        cp_ref: Any,
        cp: Any,
        swing_ref: Any,
        phase: str,
        q: Any,
        q_ref: Any,
        force: bool = False,
    ) -> bool:
        """`/robot/state` at `state_rate_hz`: CoM (3), ZMP (2), capture point (2), reference and
        measured [m]; swing-foot reference (3, or None in double support); gait phase; joint
        positions and targets [rad]. Calls between two rate ticks return False at once."""
        try:
            if not force and sim_time_s < self._next_state_s - _RATE_EPS_S:
                return False
            nxt = self._next_state_s + self._state_period_s  # keeps the rate free of drift
            self._next_state_s = nxt if nxt > sim_time_s else sim_time_s + self._state_period_s
            self._t_s = sim_time_s
            cp_ = _copy_vec
            return self.rec.record_id(
                self._c_state,
                self.t0_ns + int(sim_time_s * 1e9 + 0.5),
                (
                    sim_time_s,
                    phase,
                    cp_(com_ref),
                    cp_(com),
                    cp_(zmp_ref),
                    cp_(zmp),
                    cp_(cp_ref),
                    cp_(cp),
                    cp_(swing_ref),
                    cp_(q),
                    cp_(q_ref),
                ),
            )
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_tf(
        self,
        sim_time_s: float,
        torso_pos: Any,
        torso_quat_wxyz: Any,
        camera_pos_in_torso: Any = None,
        camera_quat_in_torso_wxyz: Any = None,
        force: bool = False,
        *,
        feet_pos: Any = None,
        feet_rot: Any = None,
    ) -> bool:
        """`/tf` at `state_rate_hz`: world -> torso (rotation as a quaternion wxyz or a 3x3
        matrix, as the feet's), (if given) torso -> camera and (if given)
        world -> left_foot / right_foot, the soles' bottom centres: `feet_pos` (2, 3) [m] and
        `feet_rot` (2, 3, 3) rotation matrices or (2, 4) quaternions wxyz, left then right. The
        first call also draws the robot in `/scene` (boxes locked to these frames, latched)."""
        try:
            if not force and sim_time_s < self._next_tf_s - _RATE_EPS_S:
                return False
            nxt = self._next_tf_s + self._state_period_s
            self._next_tf_s = nxt if nxt > sim_time_s else sim_time_s + self._state_period_s
            t = self._t(sim_time_s)
            ok = self.rec.record_id(
                self._c_tf,
                t,
                (t, "world", "torso", _copy_vec(torso_pos), _copy_vec(torso_quat_wxyz)),
            )
            if camera_pos_in_torso is not None:
                qc = (
                    camera_quat_in_torso_wxyz
                    if camera_quat_in_torso_wxyz is not None
                    else (1, 0, 0, 0)
                )
                ok &= self.rec.record_id(
                    self._c_tf,
                    t,
                    (t, "torso", "camera", _copy_vec(camera_pos_in_torso), _copy_vec(qc)),
                )
            if feet_pos is not None and feet_rot is not None:
                for k, child in enumerate(FOOT_FRAMES):
                    ok &= self.rec.record_id(
                        self._c_tf,
                        t,
                        (
                            t,
                            "world",
                            child,
                            _copy_vec(feet_pos[k]),
                            _copy_vec(feet_rot[k]),
                        ),
                    )
            feet = feet_pos is not None and feet_rot is not None
            if self._robot_drawn is None or (feet and not self._robot_drawn):
                self._robot_drawn = feet  # drawn once (again if the feet come later)
                self._scene_robot(t, feet=feet, camera=camera_pos_in_torso is not None)
            return ok
        except Exception:  # noqa: BLE001
            return self._fail()

    # -- event-rate -----------------------------------------------------------------------------

    def log_sdb(
        self,
        source: str,
        ok: bool,
        reason: str,
        index0_changed: bool,
        footsteps: Any,
        mid_swing: bool,
        sim_time_s: float | None = None,
        *,
        attempted: Any = None,
        previous_index0: Sequence[Any] | None = None,
        plan_seq: int | None = None,
        request_seq: int | None = None,
    ) -> bool:
        """`/sdb`: one Step Data Buffer write. `footsteps` = buffer content after the write
        ([[side, x, y, z, yaw], ...], `Footstep`s or the SDB's (n, 7) array); `attempted` = what was
        offered (for a rejected write); `plan_seq` / `request_seq` = the footstep array written. `index0_shift_m` is the xy distance the landing target
        moved: from `previous_index0` if given (preferred), else from the nearest footstep of the
        same side in the previous accepted content. A rejected write also logs an `sdb_rejected`
        event; an accepted one updates the planned footsteps in `/scene`."""
        try:
            rows = footstep_rows(footsteps)
            shift = None
            if index0_changed and rows:
                if previous_index0 is not None:
                    prev = [footstep_rows([previous_index0])[0]]
                else:  # the previous content's nearest footstep of the same side
                    prev = [r for r in self._last_sdb if r[0] == rows[0][0]]
                if prev:
                    shift = min(math.hypot(rows[0][1] - r[1], rows[0][2] - r[2]) for r in prev)
            t = self._t(sim_time_s)
            msg = {
                "sim_time_s": self._t_s,
                "source": str(source),
                "ok": bool(ok),
                "reason": str(reason),
                "index0_changed": bool(index0_changed),
                "mid_swing": bool(mid_swing),
                "footsteps": rows,
                "attempted": footstep_rows(attempted),
                "index0_shift_m": shift,
                "plan_seq": None if plan_seq is None else int(plan_seq),
                "request_seq": None if request_seq is None else int(request_seq),
            }
            queued = self.rec.record_id(self._cid["/sdb"], t, msg)
            if ok:
                self._last_sdb = rows
                self._scene_planned(t, rows)
            else:
                self.log_event(
                    "sdb_rejected", f"SDB write from {source} rejected: {reason}", level="warning"
                )
            return queued
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_footsteps_received(
        self,
        seq: int,
        request_seq: int,
        footsteps: Any,
        scores: Any,
        *,
        mapping_ms: float | None = None,
        planning_ms: float | None = None,
        link_ms: float | None = None,
        replan_ms: float | None = None,
        frame_age_ms: float | None = None,
        status: str = "ok",
        sim_time_s: float | None = None,
    ) -> bool:
        """`/footsteps/received` (and `/footsteps/poses` for Foxglove): one footstep array."""
        try:
            rows = footstep_rows(footsteps)
            t = self._t(sim_time_s)

            def ms(v: float | None) -> float | None:
                return None if v is None else float(v)

            msg = {
                "sim_time_s": self._t_s,
                "seq": int(seq),
                "request_seq": int(request_seq),
                "status": str(status),
                "footsteps": rows,
                "scores": [float(s) for s in (scores if scores is not None else [])],
                "stamps": {
                    "mapping_ms": ms(mapping_ms),
                    "planning_ms": ms(planning_ms),
                    "link_ms": ms(link_ms),
                    "replan_ms": ms(replan_ms),
                    "frame_age_ms": ms(frame_age_ms),
                },
            }
            ok = self.rec.record_id(self._cid["/footsteps/received"], t, msg)
            poses = [fg.pose((r[1], r[2], r[3]), fg.quat_yaw(r[4])) for r in rows]
            self.rec.record_id(self._cid["/footsteps/poses"], t, fg.poses_in_frame(t, poses))
            return ok
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_latency(self, kind: str, ms: float, sim_time_s: float | None = None) -> bool:
        """`/latency`: one sample [ms] of a stage (mapping, planning, link, replan)."""
        try:
            return self._put(
                "/latency", sim_time_s, (self._t_s if sim_time_s is None else sim_time_s, kind, ms)
            )
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_step_landed(self, step: Mapping[str, Any], sim_time_s: float | None = None) -> bool:
        """`/steps/landed`: the summary's step record (index, foot, block, target, landed,
        edge_margin_m, replanned_mid_swing) plus `landing_error_m` (xy distance target -> landed,
        computed if absent) and sim time; also adds the landed sole to `/scene` (which shows the
        newest `LANDED_CUBES_MAX`)."""
        try:
            target, landed = [float(v) for v in step["target"]], [float(v) for v in step["landed"]]
            err = step.get("landing_error_m")
            if err is None:
                err = math.hypot(landed[0] - target[0], landed[1] - target[1])
            margin = step.get("edge_margin_m")
            t = self._t(sim_time_s)
            msg = {
                "index": int(step["index"]),
                "foot": _side_name(step["foot"]),
                "block": None if step.get("block") is None else str(step["block"]),
                "target": target,
                "landed": landed,
                "edge_margin_m": None if margin is None else float(margin),
                "replanned_mid_swing": bool(step.get("replanned_mid_swing", False)),
                "landing_error_m": float(err),
                "sim_time_s": self._t_s,
            }
            ok = self.rec.record_id(self._cid["/steps/landed"], t, msg)
            rgba = RGBA_LANDED if (margin is None or margin >= 0) else RGBA_LANDED_BAD
            self._landed_cubes.append(
                fg.cube(
                    (landed[0], landed[1], landed[2] + FOOT_MARK_H_M / 2),
                    (SOLE_LENGTH_M, SOLE_WIDTH_M, FOOT_MARK_H_M),
                    landed[3],
                    rgba,
                )
            )
            self.rec.record_id(
                self._cid["/scene"],
                t,
                fg.scene_update([fg.scene_entity("landed", t, cubes=list(self._landed_cubes))]),
            )
            return ok
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_map_summary(
        self,
        frame_seq: int,
        timings_ms: Mapping[str, float],
        regions: Iterable[Any],
        sim_time_s: float | None = None,
    ) -> bool:
        """`/map/summary`: one mapped frame: stage timings [ms] and regions (id, height_m, outline
        [[x, y], ...]) from dicts or `shared.messages.Region`-like objects."""
        try:
            rows = [_region_row(r) for r in regions]
            msg = {
                "sim_time_s": self._t_s if sim_time_s is None else float(sim_time_s),
                "frame_seq": int(frame_seq),
                "n_regions": len(rows),
                "timings": {str(k): float(v) for k, v in timings_ms.items()},
                "regions": rows,
            }
            return self._put("/map/summary", sim_time_s, msg)
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_grid(
        self,
        heights_xy: Any,
        origin_xy: Sequence[float],
        resolution_m: float,
        sim_time_s: float | None = None,
    ) -> bool:
        """`/map/grid` (`foxglove.Grid`): steppable heights [m], NaN = not steppable; cell (i, j)
        centred at origin + (i + 0.5, j + 0.5) * resolution (the MapSummary convention)."""
        try:
            t = self._t(sim_time_s)
            return self.rec.record_id(
                self._cid["/map/grid"],
                t,
                fg.grid(t, np.array(heights_xy, dtype=np.float32), origin_xy, resolution_m),
            )
        except Exception:  # noqa: BLE001
            return self._fail()

    # -- scene ----------------------------------------------------------------------------------

    def _course_entity(self, t: int) -> dict[str, Any]:
        cubes, texts = [], []
        for bid, b in self._blocks.items():
            cubes.append(
                fg.cube(
                    b["center"], b["size"], b["yaw"], RGBA_MOVABLE if b["movable"] else RGBA_BLOCK
                )
            )
            top = (b["center"][0], b["center"][1], b["center"][2] + b["size"][2] / 2 + 0.03)
            texts.append(fg.text(top, bid, (1.0, 1.0, 1.0, 0.9)))
        movable = ",".join(bid for bid, b in self._blocks.items() if b["movable"])
        return fg.scene_entity(
            "course",
            t,
            cubes=cubes,
            texts=texts,
            metadata={"blocks": ",".join(self._blocks), "movable": movable},
        )

    def log_course(self, course: Any, sim_time_s: float | None = None) -> bool:
        """`/scene`: the course's blocks as cubes (movable ones orange), from a `sim.course.Course`,
        a list of `Block`s or of dicts with id, center, size[, yaw, movable]."""
        try:
            blocks = getattr(course, "blocks", course)
            for b in blocks:
                get = b.get if isinstance(b, Mapping) else lambda k, d=None, b=b: getattr(b, k, d)
                bid = str(get("id"))
                self._blocks[bid] = {
                    "center": [float(v) for v in get("center")],
                    "size": [float(v) for v in get("size")],
                    "yaw": float(get("yaw", 0.0) or 0.0),
                    "movable": bool(get("movable", False)),
                }
                self._block_home[bid] = tuple(self._blocks[bid]["center"])
            t = self._t(sim_time_s)
            return self.rec.record_id(
                self._cid["/scene"], t, fg.scene_update([self._course_entity(t)])
            )
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_block_moved(
        self,
        block_id: str,
        center: Sequence[float],
        yaw: float | None = None,
        sim_time_s: float | None = None,
        *,
        event: bool = True,
    ) -> bool:
        """A block's new pose: republishes the course in `/scene` and (if `event`) logs a
        `block_moved` event with the displacement from its start pose."""
        try:
            b = self._blocks[block_id]
            b["center"] = [float(v) for v in center]
            if yaw is not None:
                b["yaw"] = float(yaw)
            t = self._t(sim_time_s)
            ok = self.rec.record_id(
                self._cid["/scene"], t, fg.scene_update([self._course_entity(t)])
            )
            if event:
                home = self._block_home[block_id]
                d = [b["center"][i] - home[i] for i in range(3)]
                self.log_event(
                    "block_moved",
                    f"block {block_id} moved by [{d[0]:.3f}, {d[1]:.3f}, {d[2]:.3f}] m",
                )
            return ok
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_legs(self, sim_time_s: float, legs: Any) -> bool:
        """The legs in `/scene`: per leg (left, right) its hip, knee and ankle (3, 3) [m] in the
        torso frame, drawn as a thick line locked to the torso's `/tf` frame (the caller picks
        the rate; each call replaces the last)."""
        try:
            t = self._t(sim_time_s)
            lines = [
                fg.line([_copy_vec(p) for p in pts], RGBA_FOOT[side], LEG_THICKNESS_M)
                for side, pts in zip(("left", "right"), legs, strict=True)
            ]
            ent = fg.scene_entity("robot_legs", t, frame_id="torso", frame_locked=True, lines=lines)
            return self.rec.record_id(self._cid["/scene"], t, fg.scene_update([ent]))
        except Exception:  # noqa: BLE001
            return self._fail()

    def _scene_robot(self, t: int, *, feet: bool, camera: bool = False) -> None:
        """The robot's torso, soles and camera as boxes locked to their `/tf` frames: one message,
        which Foxglove moves with the transforms (and the latch repeats in every rotated part)."""
        ents = [
            fg.scene_entity(
                "robot_torso",
                t,
                frame_id="torso",
                frame_locked=True,
                cubes=[fg.cube(TORSO_BOX_CENTER_M, TORSO_BOX_SIZE_M, 0.0, RGBA_TORSO)],
            )
        ]
        if camera:
            box = fg.cube((0.0, 0.0, 0.0), CAMERA_BOX_SIZE_M[::-1], 0.0, RGBA_CAMERA)
            ents.append(
                fg.scene_entity(
                    "robot_camera", t, frame_id="camera", frame_locked=True, cubes=[box]
                )
            )
        if feet:
            sole = (SOLE_LENGTH_M, SOLE_WIDTH_M, SOLE_THICKNESS_M)
            for side, frame in zip(("left", "right"), FOOT_FRAMES, strict=True):
                box = fg.cube((0.0, 0.0, SOLE_THICKNESS_M / 2), sole, 0.0, RGBA_FOOT[side])
                ents.append(
                    fg.scene_entity(
                        f"robot_{frame}", t, frame_id=frame, frame_locked=True, cubes=[box]
                    )
                )
        self.rec.record_id(self._cid["/scene"], t, fg.scene_update(ents))

    def _scene_planned(self, t: int, rows: list[list[Any]]) -> None:
        cubes = [
            fg.cube(
                (r[1], r[2], r[3] + FOOT_MARK_H_M / 2),
                (SOLE_LENGTH_M, SOLE_WIDTH_M, FOOT_MARK_H_M),
                r[4],
                RGBA_NEXT if i == 0 else RGBA_PLANNED,
            )
            for i, r in enumerate(rows)
        ]
        path = (
            [fg.line([(r[1], r[2], r[3] + FOOT_MARK_H_M) for r in rows], RGBA_PLANNED, 0.01)]
            if len(rows) > 1
            else []
        )
        self.rec.record_id(
            self._cid["/scene"],
            t,
            fg.scene_update([fg.scene_entity("planned", t, cubes=cubes, lines=path)]),
        )

    # -- once / rare ----------------------------------------------------------------------------

    def log_event(
        self, name: str, message: str = "", *, level: str = "info", sim_time_s: float | None = None
    ) -> bool:
        """`/events` (`foxglove.Log`): `name` is one of `EVENT_NAMES` (start, stop, fall,
        block_moved, sdb_rejected, vision_lost, vision_back) or any other short word."""
        try:
            t = self._t(sim_time_s)
            return self.rec.record_id(
                self._cid["/events"], t, fg.log(t, level, message or name, name)
            )
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_config(self, config: Any, sim_time_s: float | None = 0.0) -> bool:
        """`/config`: the whole configuration (a mapping or dataclass tree), once at the start."""
        try:
            return self._put("/config", sim_time_s, _as_dict(config))
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_summary(self, summary: Mapping[str, Any], sim_time_s: float | None = None) -> bool:
        """`/summary`: the run's summary JSON (INTERFACES.md §3), once at the end."""
        try:
            return self._put("/summary", sim_time_s, _as_dict(summary))
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_depth(
        self,
        depth_m: Any,
        *,
        frame_seq: int,
        intrinsics: Sequence[float],
        camera_pos: Sequence[float],
        camera_quat_wxyz: Sequence[float],
        sim_time_s: float | None = None,
        depth_scale_m: float = 0.001,
        odom_base_pos: Sequence[float] | None = None,
        odom_base_quat_wxyz: Sequence[float] | None = None,
    ) -> bool:
        """`/depth` (`foxglove.CompressedImage`, 16-bit PNG of depth / `depth_scale_m`) and
        `/depth/info` (scale, intrinsics fx, fy, cx, cy [px], camera pose in world, and motion's
        torso pose at capture when the frame carries it: `DepthFrame.odom_base`). Off unless
        `depth_every` > 0; then every `depth_every`-th call is kept. The PNG is encoded on the
        recorder's thread from a copy of `depth_m`."""
        try:
            if self.depth_every <= 0:
                return False
            self._depth_calls += 1
            if (self._depth_calls - 1) % self.depth_every:
                return False
            img = np.array(depth_m, dtype=np.float32)
            t = self._t(sim_time_s)
            fx, fy, cx, cy = (float(v) for v in intrinsics[:4])
            info = {
                "sim_time_s": self._t_s,
                "frame_seq": int(frame_seq),
                "width": int(img.shape[1]),
                "height": int(img.shape[0]),
                "depth_scale_m": float(depth_scale_m),
                "fx": fx,
                "fy": fy,
                "cx": cx,
                "cy": cy,
                "camera_pos": [float(v) for v in camera_pos],
                "camera_quat_wxyz": [float(v) for v in camera_quat_wxyz],
                "odom_base_pos": None,
                "odom_base_quat_wxyz": None,
            }
            if odom_base_pos is not None and odom_base_quat_wxyz is not None:
                info["odom_base_pos"] = [float(v) for v in odom_base_pos]
                info["odom_base_quat_wxyz"] = [float(v) for v in odom_base_quat_wxyz]
            ok = self.rec.record_id(self._cid["/depth"], t, (t, img, float(depth_scale_m)))
            return self.rec.record_id(self._cid["/depth/info"], t, info) and ok
        except Exception:  # noqa: BLE001
            return self._fail()

    def stats(self) -> dict[str, Any]:
        return {**self.rec.stats(), "logger_errors": self.errors}

    def close(self) -> dict[str, Any]:
        """Close the recorder (drain, index, footer); the final stats."""
        st = self.rec.close()
        return {**st, "logger_errors": self.errors}


def open_run_log(
    path: str | Path,
    *,
    state_rate_hz: float = 100.0,
    depth_every: int = 0,
    t0_ns: int | None = None,
    **recorder_kw: Any,
) -> RunLogger:
    """A `RunLogger` on a new `Recorder` at `path` (keyword arguments go to `Recorder`)."""
    return RunLogger(
        Recorder(path, **recorder_kw),
        t0_ns=t0_ns,
        state_rate_hz=state_rate_hz,
        depth_every=depth_every,
    )
