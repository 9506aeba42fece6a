"""`stepstone replay LOG.mcap [--json]`: re-run the vision pipeline on a run log's depth frames and
report how the maps and plans differ from the logged ones (INTERFACES.md §1).

Reads the log with `shared.log_reader.LogReader` (also a truncated or damaged one: the report then
has an `INCOMPLETE: ...` line saying what was lost, and the exit code is 1). Needs the `/depth`
channel (16-bit PNG, `/depth/info` with the same log time: scale, intrinsics, VIO camera pose); a
run records it with `--log-depth`. Without it, or for an unreadable log: exit 2.

Maps. Each logged frame is mapped again (`vision_pc.mapping.build_map`, map frame = the torso pose
the camera mount implies). Frames with a logged `/map/summary` of the same `frame_seq` are compared
region by region: regions are paired greedily by the IoU of their outlines (rasterised at
`IOU_CELL_M`), and the report gives the region counts, the unpaired regions, the worst IoU and the
largest plane height difference. A frame is "identical" when both have the same regions, every pair
has IoU >= `SAME_IOU` and heights within `SAME_DZ_M`.

Plans. The log holds the footstep arrays motion received (`/footsteps/received`), not the requests.
For each non-failed array the request is rebuilt: the stance foot is the foot opposite to the first
footstep, at its last `/steps/landed` pose before the array (or its start pose on the course named
in `/summary` or `/config`); goal = the course goal; the planner seed = (run seed, request seq) as
the vision process draws it; the swing state is not logged, so mid-swing requests are replanned as
if from double support. The plan on the newest replayed map at or before the array's sim time is
compared with the logged one (first footstep shift and yaw change); every logged footstep is also
checked against the replayed map (the validity test of paper §V, Fig. 4-a). The logged footsteps are in
motion's frame: each is taken into the map's frame with that map's logged `odom_base` (motion's torso
at capture, `vision_pc/alignment.py`; identity for older logs without it).

Configurations: the `vision` and `camera` sections of the logged `/config`, when it has them,
else the defaults.
"""

from __future__ import annotations

import argparse
import base64
import dataclasses
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.path import Path as Polygon

from robot.geometry import base_pose_of, pose_matrix
from robot.pinhole import Intrinsics
from robot.side import other_side
from shared.config import ConfigError, load
from shared.foxglove import decode_png16
from shared.log_reader import LogReader
from shared.recorder import LogError, json_safe
from shared.stats import summarize_ms
from sim.camera import CameraConfig
from sim.catalog import load_course
from sim.course import CourseError, parse_course
from vision_pc.alignment import FrameAlignment, base4_of
from vision_pc.conversions import depth_u16_to_m, planner_seed
from vision_pc.core import VisionConfig
from vision_pc.grid import SteppableMap
from vision_pc.mapping import build_map
from vision_pc.plan_types import PlanRequest
from vision_pc.planner import FootstepPlanner
from vision_pc.safety import validity_test

EXIT_OK, EXIT_INCOMPLETE, EXIT_BAD_INPUT = 0, 1, 2
IOU_CELL_M = 0.005  # raster of the outline IoU
SAME_IOU = 0.98  # a region pair this similar counts as the same region
SAME_DZ_M = 0.002  # and this close in height
PAIR_MIN_IOU = 0.2  # below this two regions are not paired at all
SAME_STEP_M = 0.02  # first footsteps this close (and SAME_STEP_YAW_RAD) count as the same
SAME_STEP_YAW_RAD = 0.05
MAX_LISTED = 20  # differences listed in full
NO_DEPTH = "log has no /depth channel; record with --log-depth"


# ---------------------------------------------------------------------------------------------
# Reading


@dataclass
class LoggedRun:
    """What replay needs from a log."""

    depth: list[tuple[dict, dict]] = field(default_factory=list)  # (/depth, /depth/info)
    summaries: dict[int, dict] = field(default_factory=dict)  # frame_seq -> /map/summary
    received: list[dict] = field(default_factory=list)  # /footsteps/received
    landed: list[dict] = field(default_factory=list)  # /steps/landed
    config: dict | None = None
    summary: dict | None = None
    counts: dict[str, int] = field(default_factory=dict)
    loss: dict[str, Any] = field(default_factory=dict)  # LogReader.loss()
    incomplete_line: str | None = None  # LogReader.incomplete_line(): None for a whole log


class NoDepthError(ValueError):
    """The log has no depth frames (`NO_DEPTH`); `incomplete_line` says if data was lost."""

    def __init__(self, incomplete_line: str | None = None):
        super().__init__(NO_DEPTH)
        self.incomplete_line = incomplete_line


def read_run(path: str | Path) -> LoggedRun:
    """The channels replay uses, in file order (raises `LogError` for a missing / non-MCAP file)."""
    run = LoggedRun()
    images: dict[int, dict] = {}
    infos: dict[int, dict] = {}
    topics = ["/depth", "/depth/info", "/map/summary", "/footsteps/received", "/steps/landed"]
    reader = LogReader(path)
    for m in reader.messages(topics=[*topics, "/config", "/summary"]):
        run.counts[m.topic] = run.counts.get(m.topic, 0) + 1
        d = m.data
        if not isinstance(d, dict):
            continue
        if m.topic == "/depth":
            images[m.log_time_ns] = d
        elif m.topic == "/depth/info":
            infos[m.log_time_ns] = d
        elif m.topic == "/map/summary" and isinstance(d.get("frame_seq"), int):
            run.summaries[d["frame_seq"]] = d
        elif m.topic == "/footsteps/received":
            run.received.append(d)
        elif m.topic == "/steps/landed":
            run.landed.append(d)
        elif m.topic == "/config":
            run.config = d
        elif m.topic == "/summary":
            run.summary = d
        if m.log_time_ns in images and m.log_time_ns in infos:
            run.depth.append((images.pop(m.log_time_ns), infos.pop(m.log_time_ns)))
    why = reader.unreadable()
    if why:
        raise LogError(why)
    run.loss, run.incomplete_line = reader.loss(), reader.incomplete_line()
    return run


def _section(cls: type, config: dict | None, name: str, notes: list[str]) -> Any:
    if isinstance(config, dict) and isinstance(config.get(name), dict):
        try:
            return load(cls, config, section=name)
        except ConfigError as e:
            notes.append(f"logged [{name}] config unusable ({e}); defaults used")
    return cls()


def frame_inputs(
    image: dict, info: dict, T_torso_cam: np.ndarray
) -> tuple[np.ndarray, Intrinsics, np.ndarray, tuple[float, float, float], int, float]:
    """A logged depth frame as `build_map` inputs (+ frame seq, sim time); ValueError if broken."""
    try:
        png = base64.b64decode(image["data"])
        counts = decode_png16(png)
        depth = depth_u16_to_m(counts, float(info["depth_scale_m"]))
        k = Intrinsics(
            int(info["width"]), int(info["height"]), float(info["fx"]), float(info["fy"]),
            float(info["cx"]), float(info["cy"]),
        )  # fmt: skip
        T_cam = pose_matrix(info["camera_pos"], info["camera_quat_wxyz"])
        seq, t = int(info["frame_seq"]), float(info["sim_time_s"])
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise ValueError(f"unreadable depth frame: {type(e).__name__}: {e}") from None
    base = base_pose_of(T_cam @ np.linalg.inv(T_torso_cam))
    return depth, k, T_cam, base, seq, t


def frame_alignment(info: dict, T_cam: np.ndarray, T_torso_cam: np.ndarray) -> FrameAlignment:
    """The map -> motion frame transform of a logged frame (vision_pc/alignment.py): from the VIO
    torso (camera pose @ inverse mount) and motion's torso at capture; identity if not logged."""
    pos, quat = info.get("odom_base_pos"), info.get("odom_base_quat_wxyz")
    if pos is None or quat is None:
        return FrameAlignment()
    T_vio = T_cam @ np.linalg.inv(T_torso_cam)
    return FrameAlignment.from_bases(base4_of(T_vio), base4_of(pose_matrix(pos, quat)))


# ---------------------------------------------------------------------------------------------
# Map comparison


def _iou(a: np.ndarray, b: np.ndarray, cell_m: float = IOU_CELL_M) -> float:
    """Intersection over union of two polygons (K, 2), by rasterising their joint bounding box."""
    if len(a) < 3 or len(b) < 3:
        return 0.0
    lo = np.minimum(a.min(0), b.min(0))
    hi = np.maximum(a.max(0), b.max(0))
    n = np.maximum(np.ceil((hi - lo) / cell_m).astype(int), 1)
    xs = lo[0] + (np.arange(n[0]) + 0.5) * cell_m
    ys = lo[1] + (np.arange(n[1]) + 0.5) * cell_m
    pts = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    ia = Polygon(a).contains_points(pts)
    ib = Polygon(b).contains_points(pts)
    union = int((ia | ib).sum())
    return float((ia & ib).sum()) / union if union else 0.0


def compare_regions(logged: list[dict], replayed: SteppableMap) -> dict[str, Any]:
    """Pair logged /map/summary regions with a replayed map's regions (greedy by outline IoU)."""
    la = [
        (
            np.asarray(r.get("outline", []), dtype=float).reshape(-1, 2),
            float(r.get("height_m", 0.0)),
        )
        for r in logged
    ]
    rb = [
        (np.asarray(r.outline_xy, float).reshape(-1, 2), float(r.height_m))
        for r in replayed.regions
    ]
    pairs = sorted(
        ((_iou(a, b), i, j) for i, (a, _) in enumerate(la) for j, (b, _) in enumerate(rb)),
        reverse=True,
    )
    used_a: set[int] = set()
    used_b: set[int] = set()
    ious, dzs = [], []
    for iou, i, j in pairs:
        if iou < PAIR_MIN_IOU:
            break
        if i in used_a or j in used_b:
            continue
        used_a.add(i)
        used_b.add(j)
        ious.append(iou)
        dzs.append(abs(la[i][1] - rb[j][1]))
    unpaired_logged, unpaired_replayed = len(la) - len(used_a), len(rb) - len(used_b)
    same = (
        unpaired_logged == 0
        and unpaired_replayed == 0
        and all(v >= SAME_IOU for v in ious)
        and all(v <= SAME_DZ_M for v in dzs)
    )
    return {
        "logged_regions": len(la),
        "replayed_regions": len(rb),
        "paired": len(ious),
        "unpaired_logged": unpaired_logged,
        "unpaired_replayed": unpaired_replayed,
        "min_iou": round(min(ious), 4) if ious else None,
        "max_dz_m": round(max(dzs), 5) if dzs else None,
        "identical": same,
    }


# ---------------------------------------------------------------------------------------------
# Plan comparison


def _course_of(run: LoggedRun) -> tuple[Any, int, str | None]:
    """(course or None, run seed, why not) from /summary, else /config."""
    for src in (run.summary, run.config):
        if not isinstance(src, dict) or not isinstance(src.get("course"), str | dict):
            continue
        seed = src.get("seed", 0)
        seed = seed if isinstance(seed, int) else 0
        try:  # a course name (the summary) or the course document itself (motion's /config)
            c = src["course"]
            return (load_course(c, seed) if isinstance(c, str) else parse_course(c)), seed, None
        except CourseError as e:
            return None, seed, f"course of the log unusable: {e}"
    return None, 0, "the log names no course (/summary, /config)"


def start_feet(course: Any) -> dict[str, tuple[float, float, float, float]]:
    """Both soles' (x, y, z, yaw) at the course start (feet `step_width_m` apart)."""
    x, y, yaw = course.start
    h = course.step_width_m / 2
    out = {}
    for side, s in (("left", 1.0), ("right", -1.0)):
        fx, fy = x - s * h * math.sin(yaw), y + s * h * math.cos(yaw)
        b = course.block_under(fx, fy)
        out[side] = (fx, fy, b.top_z if b is not None else 0.0, yaw)
    return out


def _stance_at(
    side: str, t: float, landed: list[dict], start: dict[str, tuple] | None
) -> tuple[float, ...] | None:
    pose = start.get(side) if start else None
    for s in landed:
        ts = s.get("sim_time_s")
        if s.get("foot") == side and isinstance(ts, int | float) and ts <= t + 1e-9:
            pose = tuple(float(v) for v in s["landed"][:4])
    return pose


def _footsteps(rows: Any) -> list[tuple[str, float, float, float, float]]:
    out = []
    for r in rows or []:
        if isinstance(r, list | tuple) and len(r) >= 5 and r[0] in ("left", "right"):
            vals = [float(v) for v in r[1:5]]
            if all(math.isfinite(v) for v in vals):
                out.append((r[0], *vals))
    return out


# ---------------------------------------------------------------------------------------------
# Replay


def replay(path: str | Path) -> dict[str, Any]:
    """Re-run mapping (and planning) on the log's frames; the comparison report (JSON-able).

    Raises `LogError` if the log cannot be read and `NoDepthError` (a `ValueError(NO_DEPTH)`)
    without depth frames. `incomplete` / `incomplete_line` say what of a damaged log was lost."""
    run = read_run(path)
    if not run.depth:
        raise NoDepthError(run.incomplete_line)
    notes: list[str] = []
    vcfg: VisionConfig = _section(VisionConfig, run.config, "vision", notes)
    ccfg: CameraConfig = _section(CameraConfig, run.config, "camera", notes)
    T_torso_cam = ccfg.T_torso_cam()
    course, run_seed, why = _course_of(run)
    if why:
        notes.append(why)
    start = start_feet(course) if course is not None else None
    goal = (float(course.goal[0]), float(course.goal[1])) if course is not None else None
    planner = FootstepPlanner(dataclasses.replace(vcfg.planner, time_budget_ms=0.0))

    # one timeline: frames and received arrays by sim time (a frame first at equal times)
    timeline: list[tuple[float, int, int]] = []
    infos = []
    for i, (img, info) in enumerate(run.depth):
        t = info.get("sim_time_s")
        infos.append((img, info))
        timeline.append((float(t) if isinstance(t, int | float) else 0.0, 0, i))
    for i, r in enumerate(run.received):
        t = r.get("sim_time_s")
        timeline.append((float(t) if isinstance(t, int | float) else 0.0, 1, i))
    timeline.sort()

    map_rows, map_ms, unreadable = [], [], 0
    logged_ms = []
    plan_rows: list[dict[str, Any]] = []
    shifts, yaw_changes = [], []
    counts = dict.fromkeys(
        ("logged", "compared", "failed_logged", "no_frame", "no_stance", "replan_failed", "same"),
        0,
    )
    invalid_steps = checked_steps = 0
    newest: SteppableMap | None = None
    align = FrameAlignment()  # the newest map's: logged footsteps are in motion's frame
    for _t, kind, i in timeline:
        if kind == 0:
            img, info = infos[i]
            try:
                depth, k, T_cam, base, seq, t_frame = frame_inputs(img, info, T_torso_cam)
            except ValueError:
                unreadable += 1
                continue
            grid = build_map(depth, k, T_cam, base, vcfg.mapping, frame_seq=seq)
            newest = grid
            align = frame_alignment(info, T_cam, T_torso_cam)
            map_ms.append(grid.timings_ms.get("total", math.nan))
            logged = run.summaries.get(seq)
            if logged is not None:
                row = {"frame_seq": seq, "sim_time_s": t_frame}
                row.update(compare_regions(list(logged.get("regions", [])), grid))
                map_rows.append(row)
                tot = (logged.get("timings") or {}).get("total")
                if isinstance(tot, int | float):
                    logged_ms.append(float(tot))
            continue
        r = run.received[i]
        steps = [(f[0], *align.to_map(*f[1:])) for f in _footsteps(r.get("footsteps"))]
        if r.get("status") == "failed" or not steps:
            counts["failed_logged"] += 1
            continue
        counts["logged"] += 1
        if newest is None:
            counts["no_frame"] += 1
            continue
        ok, _, _ = validity_test(
            newest,
            np.array([s[1] for s in steps]),
            np.array([s[2] for s in steps]),
            np.array([s[4] for s in steps]),
            vcfg.planner.safety,
        )
        checked_steps += len(steps)
        invalid_steps += int((~ok).sum())
        side0 = steps[0][0]
        stance_side = other_side(side0)
        t_recv = float(r.get("sim_time_s", 0.0))
        stance = _stance_at(stance_side, t_recv, run.landed, start)
        if stance is None:
            counts["no_stance"] += 1
            continue
        rs = r.get("request_seq", 0)
        req = PlanRequest(
            stance_side,
            stance,
            None,
            goal,
            planner_seed(run_seed, rs if isinstance(rs, int) else 0),
        )
        plan = planner.plan(newest, req)
        counts["compared"] += 1
        row: dict[str, Any] = {"request_seq": rs, "sim_time_s": t_recv, "logged": list(steps[0])}
        if not plan.found:
            counts["replan_failed"] += 1
            row["replayed"] = None
            row["reason"] = plan.reason
        else:
            f = plan.footsteps[0]
            d = math.hypot(f.x - steps[0][1], f.y - steps[0][2])
            dyaw = abs((f.yaw - steps[0][4] + math.pi) % (2 * math.pi) - math.pi)
            shifts.append(d * 1e3)
            yaw_changes.append(dyaw)
            same = f.side == side0 and d <= SAME_STEP_M and dyaw <= SAME_STEP_YAW_RAD
            counts["same"] += same
            row.update(
                replayed=[f.side, f.x, f.y, f.z, f.yaw],
                shift_m=round(d, 4),
                dyaw_rad=round(dyaw, 4),
            )
            if same:
                continue
        plan_rows.append(row)

    diff_maps = [m for m in map_rows if not m["identical"]]
    ious = [m["min_iou"] for m in map_rows if m["min_iou"] is not None]
    dzs = [m["max_dz_m"] for m in map_rows if m["max_dz_m"] is not None]
    return json_safe(
        {
            "log": str(path),
            "incomplete": run.loss if run.incomplete_line else None,
            "incomplete_line": run.incomplete_line,
            "frames": len(run.depth),
            "unreadable_frames": unreadable,
            "course": course.name if course is not None else None,
            "seed": run_seed,
            "notes": notes,
            "maps": {
                "replayed": len(map_ms),
                "compared": len(map_rows),
                "identical": len(map_rows) - len(diff_maps),
                "region_count_differs": sum(
                    m["logged_regions"] != m["replayed_regions"] for m in map_rows
                ),
                "worst_iou": round(min(ious), 4) if ious else None,
                "max_dz_m": round(max(dzs), 5) if dzs else None,
                "mapping_ms": summarize_ms(map_ms),
                "logged_mapping_ms": summarize_ms(logged_ms),
                "differences": diff_maps[:MAX_LISTED],
            },
            "plans": {
                **counts,
                "first_footstep_shift_mm": summarize_ms(shifts),
                "logged_footsteps_checked": checked_steps,
                "logged_footsteps_invalid_on_replayed_map": invalid_steps,
                "differences": plan_rows[:MAX_LISTED],
            },
        }
    )


def print_report(rep: dict[str, Any]) -> None:
    m, p = rep["maps"], rep["plans"]
    print(
        f"replay {rep['log']}: {rep['frames']} depth frames ({rep['unreadable_frames']} unreadable)"
    )
    if rep.get("incomplete_line"):
        print(f"  {rep['incomplete_line']}")
    for n in rep["notes"]:
        print(f"  note: {n}")
    mm = m["mapping_ms"]
    print(
        f"  maps: {m['replayed']} rebuilt (p50 {mm['p50']:.1f} ms), {m['compared']} with a logged "
        f"summary: {m['identical']} identical, {m['region_count_differs']} with another region "
        f"count, worst IoU {m['worst_iou']}, largest height change {m['max_dz_m']} m"
    )
    for d in m["differences"][:5]:
        print(
            f"    frame {d['frame_seq']}: regions {d['logged_regions']} logged / "
            f"{d['replayed_regions']} replayed, min IoU {d['min_iou']}, max dz {d['max_dz_m']} m"
        )
    s = p["first_footstep_shift_mm"]
    print(
        f"  plans: {p['logged']} logged arrays, {p['compared']} replanned: {p['same']} same first "
        f"footstep, {p['replan_failed']} failed; first-footstep shift p50 {s['p50']:.1f} mm, "
        f"max {s['max']:.1f} mm; {p['logged_footsteps_invalid_on_replayed_map']} of "
        f"{p['logged_footsteps_checked']} logged footsteps invalid on the replayed maps"
    )
    if p["no_frame"] or p["no_stance"]:
        print(
            f"    not replanned: {p['no_frame']} before any frame, {p['no_stance']} without a stance"
        )


def main(ns: argparse.Namespace) -> int:
    """`stepstone replay LOG.mcap [--json]`: 0 with a report; 1 with a report of what could be
    read when the log is damaged or truncated (an `INCOMPLETE:` line says what was lost); 2 for
    an unreadable log or one without depth frames."""
    try:
        rep = replay(ns.log)
    except LogError as e:
        print(f"stepstone replay: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except NoDepthError as e:
        print(f"stepstone replay: {ns.log}: {NO_DEPTH}", file=sys.stderr)
        if e.incomplete_line:
            print(f"stepstone replay: {e.incomplete_line}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if getattr(ns, "json", False):
        print(json.dumps(rep, indent=1))
        if rep.get("incomplete_line"):  # stdout stays JSON
            print(f"stepstone replay: {rep['incomplete_line']}", file=sys.stderr)
    else:
        print_report(rep)
    return EXIT_INCOMPLETE if rep.get("incomplete_line") else EXIT_OK
