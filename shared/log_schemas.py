"""The run log's channels: their JSON schemas (Foxglove's for the foxglove.* ones, from
`shared.foxglove`), the event names and which channels are latched across rotated parts."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from shared import foxglove as fg

# ---------------------------------------------------------------------------------------------
# Channel schemas of the run log

_SCHEMA_URI = "https://json-schema.org/draft/2020-12/schema"
_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_SIDE = {"type": "string", "enum": ["left", "right"]}


def _vecn(n: int | None, nullable: bool = True) -> dict[str, Any]:
    d: dict[str, Any] = {"type": "array", "items": _NUM_OR_NULL if nullable else _NUM}
    if n is not None:
        d["minItems"] = d["maxItems"] = n
    return d


def _schema(
    title: str,
    props: dict[str, Any],
    required: Sequence[str] | None = None,
    description: str = "",
    additional: bool = True,
) -> dict[str, Any]:
    d: dict[str, Any] = {
        "$schema": _SCHEMA_URI,
        "title": title,
        "type": "object",
        "properties": props,
        "required": list(props if required is None else required),
    }
    if description:
        d["description"] = description
    if not additional:
        d["additionalProperties"] = False
    return d


_FOOTSTEP = {
    "type": "array",
    "prefixItems": [_SIDE, _NUM, _NUM, _NUM, _NUM],
    "minItems": 5,
    "maxItems": 5,
    "description": "[side, x, y, z, yaw] in the world frame [m, rad]",
}
_FOOTSTEPS = {"type": "array", "items": _FOOTSTEP}
_MS_OR_NULL = {"type": ["number", "null"], "minimum": 0}

SCHEMAS: dict[str, dict[str, Any]] = {
    "stepstone.LoopTick": _schema(
        "stepstone.LoopTick",
        {
            "tick": _INT,
            "sim_time_s": _NUM,
            "period_ms": _NUM,
            "compute_ms": _NUM,
            "slack_ms": _NUM,
            "overrun": _BOOL,
        },
        description="One 500 Hz motion-loop tick: measured period, compute, slack",
    ),
    "stepstone.RobotState": _schema(
        "stepstone.RobotState",
        {
            "sim_time_s": _NUM,
            "phase": _STR,
            "com_ref": _vecn(3),
            "com": _vecn(3),
            "zmp_ref": _vecn(2),
            "zmp": _vecn(2),
            "cp_ref": _vecn(2),
            "cp": _vecn(2),
            "swing_ref": {"type": ["array", "null"], "items": _NUM_OR_NULL},
            "q": _vecn(None),
            "q_ref": _vecn(None),
        },
        description="CoM, ZMP, capture point (reference and measured) [m], swing-foot reference, "
        "joint positions and targets [rad]",
    ),
    "stepstone.SdbWrite": _schema(
        "stepstone.SdbWrite",
        {
            "sim_time_s": _NUM,
            "source": _STR,
            "ok": _BOOL,
            "reason": _STR,
            "index0_changed": _BOOL,
            "mid_swing": _BOOL,
            "footsteps": _FOOTSTEPS,
            "attempted": _FOOTSTEPS,
            "index0_shift_m": _NUM_OR_NULL,
            "plan_seq": {"type": ["integer", "null"]},
            "request_seq": {"type": ["integer", "null"]},
        },
        description="One Step Data Buffer write; `footsteps` is the content after it; "
        "`plan_seq` / `request_seq`: the footstep array it came from (null if none)",
    ),
    "stepstone.FootstepsReceived": _schema(
        "stepstone.FootstepsReceived",
        {
            "sim_time_s": _NUM,
            "seq": _INT,
            "request_seq": _INT,
            "status": _STR,
            "footsteps": _FOOTSTEPS,
            "scores": _vecn(None),
            "stamps": _schema(
                "stepstone.FootstepStamps",
                {
                    "mapping_ms": _MS_OR_NULL,
                    "planning_ms": _MS_OR_NULL,
                    "link_ms": _MS_OR_NULL,
                    "replan_ms": _MS_OR_NULL,
                    "frame_age_ms": _MS_OR_NULL,
                },
            ),
        },
        description="A footstep array received by motion, with its stage stamps [ms]",
    ),
    "stepstone.Latency": _schema(
        "stepstone.Latency",
        {
            "sim_time_s": _NUM,
            "kind": {"type": "string", "minLength": 1},
            "ms": {"type": "number", "minimum": 0},
        },
        description="One latency sample [ms]: mapping, planning, link, replan (INTERFACES §3)",
    ),
    "stepstone.StepLanded": _schema(
        "stepstone.StepLanded",
        {
            "index": _INT,
            "foot": _SIDE,
            "block": {"type": ["string", "null"]},
            "target": _vecn(4),
            "landed": _vecn(4),
            "edge_margin_m": _NUM_OR_NULL,
            "replanned_mid_swing": _BOOL,
            "landing_error_m": _NUM_OR_NULL,
            "sim_time_s": _NUM,
        },
        description="A touchdown: the summary's step record plus landing error [m]",
    ),
    "stepstone.MapSummary": _schema(
        "stepstone.MapSummary",
        {
            "sim_time_s": _NUM,
            "frame_seq": _INT,
            "n_regions": _INT,
            "timings": {"type": "object", "additionalProperties": _NUM},
            "regions": {
                "type": "array",
                "items": _schema(
                    "stepstone.Region",
                    {
                        "id": _INT,
                        "height_m": _NUM,
                        "outline": {"type": "array", "items": _vecn(2, nullable=False)},
                    },
                ),
            },
        },
        description="What mapping made of one depth frame: regions and stage timings [ms]",
    ),
    "stepstone.Config": {
        "$schema": _SCHEMA_URI,
        "title": "stepstone.Config",
        "type": "object",
        "description": "The full configuration of the run",
    },
    "stepstone.RunSummary": _schema(
        "stepstone.RunSummary",
        {
            "result": {"type": "string", "enum": ["completed", "fell", "timeout", "stopped"]},
            "course": _STR,
            "seed": _INT,
            "mode": _STR,
            "sim_time_s": _NUM,
            "steps": {"type": "array"},
            "latency_ms": {"type": "object"},
            "loop": {"type": "object"},
        },
        required=["result"],
        description="The run's summary JSON (INTERFACES.md §3)",
    ),
    "stepstone.DepthInfo": _schema(
        "stepstone.DepthInfo",
        {
            "sim_time_s": _NUM,
            "frame_seq": _INT,
            "width": _INT,
            "height": _INT,
            "depth_scale_m": {"type": "number", "exclusiveMinimum": 0},
            "fx": _NUM,
            "fy": _NUM,
            "cx": _NUM,
            "cy": _NUM,
            "camera_pos": _vecn(3, nullable=False),
            "camera_quat_wxyz": _vecn(4, nullable=False),
            # motion's own torso pose at capture (its footstep frame; vision_pc/alignment.py)
            "odom_base_pos": {
                "type": ["array", "null"],
                "items": _NUM,
                "minItems": 3,
                "maxItems": 3,
            },
            "odom_base_quat_wxyz": {
                "type": ["array", "null"],
                "items": _NUM,
                "minItems": 4,
                "maxItems": 4,
            },
        },
        required=[
            "sim_time_s",
            "frame_seq",
            "width",
            "height",
            "depth_scale_m",
            "fx",
            "fy",
            "cx",
            "cy",
            "camera_pos",
            "camera_quat_wxyz",
        ],  # fmt: skip
        description="Metadata of the /depth image with the same log time: uint16 depth * scale = m",
    ),
}

# topic -> schema name: the run log's channels (the contract the processes call through RunLogger)
CHANNELS: dict[str, str] = {
    "/loop": "stepstone.LoopTick",
    "/robot/state": "stepstone.RobotState",
    "/sdb": "stepstone.SdbWrite",
    "/footsteps/received": "stepstone.FootstepsReceived",
    "/footsteps/poses": "foxglove.PosesInFrame",
    "/latency": "stepstone.Latency",
    "/steps/landed": "stepstone.StepLanded",
    "/map/summary": "stepstone.MapSummary",
    "/map/grid": "foxglove.Grid",
    "/scene": "foxglove.SceneUpdate",
    "/tf": "foxglove.FrameTransform",
    "/events": "foxglove.Log",
    "/config": "stepstone.Config",
    "/summary": "stepstone.RunSummary",
    "/depth": "foxglove.CompressedImage",
    "/depth/info": "stepstone.DepthInfo",
}

EVENT_NAMES = (
    "start",
    "stop",
    "fall",
    "block_moved",
    "sdb_rejected",
    "vision_lost",
    "vision_back",
    "footsteps_rejected",
    "bad_input",
    "internal_error",
)


def _scene_latch(obj: Any) -> str | None:
    """/scene: one latch slot per entity set (course, planned, landed)."""
    try:
        return ",".join(str(e["id"]) for e in obj["entities"]) or None
    except (KeyError, TypeError):
        return None


# channels whose newest message (per key) starts every rotated part again
LATCHED: dict[str, Callable[[Any], str | None]] = {
    "/config": lambda _obj: "config",
    "/scene": _scene_latch,
}


def schema_of(topic: str) -> dict[str, Any]:
    name = CHANNELS[topic]
    return fg.SCHEMAS[name] if name.startswith("foxglove.") else SCHEMAS[name]
