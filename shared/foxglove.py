"""Foxglove well-known schemas in JSON-schema form, and builders for their JSON messages.

The MCAP channels that Foxglove shows natively (3D scene, transforms, grids, logs, images) use the
"json" message encoding with a "jsonschema" schema named `foxglove.<Type>`. The schemas here are
written from Foxglove's published message definitions (field names, enums, base64 for bytes,
`{"sec", "nsec"}` for times); every field is required, as in Foxglove's own generated schemas.

Conventions of the builders: positions [m] in the world frame (x forward, y left, z up); quaternions
are given as (w, x, y, z) like MuJoCo and `shared.messages.Pose`, and written as Foxglove's
{x, y, z, w}; timestamps are integer nanoseconds.
"""

from __future__ import annotations

import base64
import io
import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from PIL import Image

# ---------------------------------------------------------------------------------------------
# JSON-schema building blocks


def _obj(title: str | None, props: dict[str, Any], description: str = "") -> dict[str, Any]:
    d: dict[str, Any] = {"type": "object", "properties": props, "required": list(props)}
    if title:
        d["title"] = title
    if description:
        d["description"] = description
    return d


def _num() -> dict[str, Any]:
    return {"type": "number"}


def _uint() -> dict[str, Any]:
    return {"type": "integer", "minimum": 0}


def _str() -> dict[str, Any]:
    return {"type": "string"}


def _bool() -> dict[str, Any]:
    return {"type": "boolean"}


def _bytes() -> dict[str, Any]:
    return {"type": "string", "contentEncoding": "base64"}


def _arr(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


def _enum(title: str, values: dict[str, int]) -> dict[str, Any]:
    return {"title": title, "oneOf": [{"title": k, "const": v} for k, v in values.items()]}


def _time() -> dict[str, Any]:
    return {
        "type": "object",
        "title": "time",
        "required": ["sec", "nsec"],
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
    }


def _duration() -> dict[str, Any]:
    return {
        "type": "object",
        "title": "duration",
        "required": ["sec", "nsec"],
        "properties": {
            "sec": {"type": "integer"},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
    }


def _vec2() -> dict[str, Any]:
    return _obj("foxglove.Vector2", {"x": _num(), "y": _num()})


def _vec3() -> dict[str, Any]:
    return _obj("foxglove.Vector3", {"x": _num(), "y": _num(), "z": _num()})


def _point3() -> dict[str, Any]:
    return _obj("foxglove.Point3", {"x": _num(), "y": _num(), "z": _num()})


def _quat() -> dict[str, Any]:
    return _obj("foxglove.Quaternion", {"x": _num(), "y": _num(), "z": _num(), "w": _num()})


def _pose() -> dict[str, Any]:
    return _obj("foxglove.Pose", {"position": _vec3(), "orientation": _quat()})


def _color() -> dict[str, Any]:
    return _obj("foxglove.Color", {"r": _num(), "g": _num(), "b": _num(), "a": _num()})


LINE_TYPE = {"LINE_STRIP": 0, "LINE_LOOP": 1, "LINE_LIST": 2}
LOG_LEVEL = {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}
NUMERIC_TYPE = {
    "UNKNOWN": 0,
    "UINT8": 1,
    "INT8": 2,
    "UINT16": 3,
    "INT16": 4,
    "UINT32": 5,
    "INT32": 6,
    "FLOAT32": 7,
    "FLOAT64": 8,
}
DELETION_TYPE = {"MATCHING_ID": 0, "ALL": 1}


def _packed_field() -> dict[str, Any]:
    return _obj(
        "foxglove.PackedElementField",
        {"name": _str(), "offset": _uint(), "type": _enum("foxglove.NumericType", NUMERIC_TYPE)},
    )


def _scene_entity() -> dict[str, Any]:
    arrow = _obj(
        "foxglove.ArrowPrimitive",
        {
            "pose": _pose(),
            "shaft_length": _num(),
            "shaft_diameter": _num(),
            "head_length": _num(),
            "head_diameter": _num(),
            "color": _color(),
        },
    )
    cube = _obj("foxglove.CubePrimitive", {"pose": _pose(), "size": _vec3(), "color": _color()})
    sphere = _obj("foxglove.SpherePrimitive", {"pose": _pose(), "size": _vec3(), "color": _color()})
    cylinder = _obj(
        "foxglove.CylinderPrimitive",
        {
            "pose": _pose(),
            "size": _vec3(),
            "bottom_scale": _num(),
            "top_scale": _num(),
            "color": _color(),
        },
    )
    line = _obj(
        "foxglove.LinePrimitive",
        {
            "type": _enum("foxglove.LineType", LINE_TYPE),
            "pose": _pose(),
            "thickness": _num(),
            "scale_invariant": _bool(),
            "points": _arr(_point3()),
            "color": _color(),
            "colors": _arr(_color()),
            "indices": _arr(_uint()),
        },
    )
    triangles = _obj(
        "foxglove.TriangleListPrimitive",
        {
            "pose": _pose(),
            "points": _arr(_point3()),
            "color": _color(),
            "colors": _arr(_color()),
            "indices": _arr(_uint()),
        },
    )
    text = _obj(
        "foxglove.TextPrimitive",
        {
            "pose": _pose(),
            "billboard": _bool(),
            "font_size": _num(),
            "scale_invariant": _bool(),
            "color": _color(),
            "text": _str(),
        },
    )
    model = _obj(
        "foxglove.ModelPrimitive",
        {
            "pose": _pose(),
            "scale": _vec3(),
            "color": _color(),
            "override_color": _bool(),
            "url": _str(),
            "media_type": _str(),
            "data": _bytes(),
        },
    )
    kv = _obj("foxglove.KeyValuePair", {"key": _str(), "value": _str()})
    return _obj(
        "foxglove.SceneEntity",
        {
            "timestamp": _time(),
            "frame_id": _str(),
            "id": _str(),
            "lifetime": _duration(),
            "frame_locked": _bool(),
            "metadata": _arr(kv),
            "arrows": _arr(arrow),
            "cubes": _arr(cube),
            "spheres": _arr(sphere),
            "cylinders": _arr(cylinder),
            "lines": _arr(line),
            "triangles": _arr(triangles),
            "texts": _arr(text),
            "models": _arr(model),
        },
        "A visual element in a 3D scene",
    )


def _build_schemas() -> dict[str, dict[str, Any]]:
    deletion = _obj(
        "foxglove.SceneEntityDeletion",
        {
            "timestamp": _time(),
            "type": _enum("foxglove.SceneEntityDeletionType", DELETION_TYPE),
            "id": _str(),
        },
    )
    s = {
        "foxglove.SceneUpdate": _obj(
            "foxglove.SceneUpdate",
            {"deletions": _arr(deletion), "entities": _arr(_scene_entity())},
            "An update to the entities displayed in a 3D scene",
        ),
        "foxglove.FrameTransform": _obj(
            "foxglove.FrameTransform",
            {
                "timestamp": _time(),
                "parent_frame_id": _str(),
                "child_frame_id": _str(),
                "translation": _vec3(),
                "rotation": _quat(),
            },
            "A transform between two reference frames in 3D space",
        ),
        "foxglove.Grid": _obj(
            "foxglove.Grid",
            {
                "timestamp": _time(),
                "frame_id": _str(),
                "pose": _pose(),
                "column_count": _uint(),
                "cell_size": _vec2(),
                "row_stride": _uint(),
                "cell_stride": _uint(),
                "fields": _arr(_packed_field()),
                "data": _bytes(),
            },
            "A 2D grid of data",
        ),
        "foxglove.PointCloud": _obj(
            "foxglove.PointCloud",
            {
                "timestamp": _time(),
                "frame_id": _str(),
                "pose": _pose(),
                "point_stride": _uint(),
                "fields": _arr(_packed_field()),
                "data": _bytes(),
            },
            "A collection of N-dimensional points",
        ),
        "foxglove.Log": _obj(
            "foxglove.Log",
            {
                "timestamp": _time(),
                "level": _enum("foxglove.LogLevel", LOG_LEVEL),
                "message": _str(),
                "name": _str(),
                "file": _str(),
                "line": _uint(),
            },
            "A log message",
        ),
        "foxglove.PosesInFrame": _obj(
            "foxglove.PosesInFrame",
            {"timestamp": _time(), "frame_id": _str(), "poses": _arr(_pose())},
            "An array of timestamped poses for an object or reference frame in 3D space",
        ),
        "foxglove.CompressedImage": _obj(
            "foxglove.CompressedImage",
            {"timestamp": _time(), "frame_id": _str(), "data": _bytes(), "format": _str()},
            "A compressed image",
        ),
    }
    for name, schema in s.items():
        schema["$comment"] = "foxglove well-known schema, JSON-schema form (written for stepstone)"
        schema["title"] = name
    return s


SCHEMAS: dict[str, dict[str, Any]] = _build_schemas()

# ---------------------------------------------------------------------------------------------
# Message builders


def timestamp(t_ns: int) -> dict[str, int]:
    """Foxglove `time` of integer nanoseconds (clamped at 0)."""
    t = max(int(t_ns), 0)
    return {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000}


def quat_yaw(yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation by `yaw` [rad] about z."""
    return (math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0))


def vec3(v: Sequence[float]) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def quat(q_wxyz: Sequence[float]) -> dict[str, float]:
    """Foxglove quaternion {x, y, z, w} of a (w, x, y, z) sequence."""
    return {
        "x": float(q_wxyz[1]),
        "y": float(q_wxyz[2]),
        "z": float(q_wxyz[3]),
        "w": float(q_wxyz[0]),
    }


def pose(
    position: Sequence[float], q_wxyz: Sequence[float] = (1.0, 0.0, 0.0, 0.0)
) -> dict[str, Any]:
    return {"position": vec3(position), "orientation": quat(q_wxyz)}


def color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": float(r), "g": float(g), "b": float(b), "a": float(a)}


def cube(
    center: Sequence[float], size: Sequence[float], yaw: float, rgba: Sequence[float]
) -> dict[str, Any]:
    """A box primitive centred at `center` with full `size`, rotated by `yaw` about z."""
    return {"pose": pose(center, quat_yaw(yaw)), "size": vec3(size), "color": color(*rgba)}


def text(
    position: Sequence[float], label: str, rgba: Sequence[float], font_size: float = 0.05
) -> dict[str, Any]:
    return {
        "pose": pose(position),
        "billboard": True,
        "font_size": float(font_size),
        "scale_invariant": False,
        "color": color(*rgba),
        "text": label,
    }


def line(
    points: Iterable[Sequence[float]],
    rgba: Sequence[float],
    thickness: float = 0.01,
    kind: str = "LINE_STRIP",
) -> dict[str, Any]:
    """A polyline (`LINE_STRIP`), closed outline (`LINE_LOOP`) or segments (`LINE_LIST`)."""
    return {
        "type": LINE_TYPE[kind],
        "pose": pose((0.0, 0.0, 0.0)),
        "thickness": float(thickness),
        "scale_invariant": False,
        "points": [vec3(p) for p in points],
        "color": color(*rgba),
        "colors": [],
        "indices": [],
    }


def scene_entity(
    entity_id: str,
    t_ns: int,
    *,
    frame_id: str = "world",
    frame_locked: bool = False,
    cubes: list | None = None,
    lines: list | None = None,
    texts: list | None = None,
    metadata: dict[str, str] | None = None,
) -> dict[str, Any]:
    """A `foxglove.SceneEntity` that stays until replaced (lifetime 0); `frame_locked` makes it
    follow `frame_id` as that frame's `/tf` moves (else it stays where it was first drawn)."""
    return {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": bool(frame_locked),
        "metadata": [{"key": k, "value": str(v)} for k, v in (metadata or {}).items()],
        "arrows": [],
        "cubes": cubes or [],
        "spheres": [],
        "cylinders": [],
        "lines": lines or [],
        "triangles": [],
        "texts": texts or [],
        "models": [],
    }


def scene_update(
    entities: list[dict[str, Any]], deletions: list[dict[str, Any]] | None = None
) -> dict[str, Any]:
    return {"deletions": deletions or [], "entities": entities}


def frame_transform(
    t_ns: int, parent: str, child: str, translation: Sequence[float], q_wxyz: Sequence[float]
) -> dict[str, Any]:
    """`foxglove.FrameTransform`: the pose of `child` in `parent`."""
    return {
        "timestamp": timestamp(t_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": vec3(translation),
        "rotation": quat(q_wxyz),
    }


def log(
    t_ns: int, level: str, message: str, name: str, file: str = "", line_no: int = 0
) -> dict[str, Any]:
    """`foxglove.Log`; `level` is one of DEBUG, INFO, WARNING, ERROR, FATAL (case-insensitive)."""
    return {
        "timestamp": timestamp(t_ns),
        "level": LOG_LEVEL.get(level.upper(), 0),
        "message": message,
        "name": name,
        "file": file,
        "line": int(line_no),
    }


def poses_in_frame(
    t_ns: int, poses: Iterable[dict[str, Any]], frame_id: str = "world"
) -> dict[str, Any]:
    return {"timestamp": timestamp(t_ns), "frame_id": frame_id, "poses": list(poses)}


def grid(
    t_ns: int,
    heights_xy: np.ndarray,
    origin_xy: Sequence[float],
    resolution_m: float,
    frame_id: str = "world",
    origin_z: float = 0.0,
) -> dict[str, Any]:
    """`foxglove.Grid` of one float32 field "height" [m]; NaN marks a not-steppable cell.

    `heights_xy[i, j]` is the cell whose centre is at x = origin_x + (i + 0.5) * res,
    y = origin_y + (j + 0.5) * res (the `shared.messages.MapSummary` convention). Foxglove stores
    rows along y and columns along x, so the array is written transposed.
    """
    h = np.ascontiguousarray(np.asarray(heights_xy, dtype="<f4").T)
    ny, nx = h.shape
    return {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "pose": pose((float(origin_xy[0]), float(origin_xy[1]), float(origin_z))),
        "column_count": int(nx),
        "cell_size": {"x": float(resolution_m), "y": float(resolution_m)},
        "row_stride": int(4 * nx),
        "cell_stride": 4,
        "fields": [{"name": "height", "offset": 0, "type": NUMERIC_TYPE["FLOAT32"]}],
        "data": base64.b64encode(h.tobytes()).decode("ascii"),
    }


def grid_heights(msg: dict[str, Any]) -> tuple[np.ndarray, tuple[float, float], float]:
    """Inverse of `grid`: (heights_xy, origin_xy, resolution_m) of a logged `foxglove.Grid`."""
    raw = np.frombuffer(base64.b64decode(msg["data"]), dtype="<f4")
    nx = int(msg["column_count"])
    h = raw.reshape(-1, nx).T.astype(float)
    p = msg["pose"]["position"]
    return h, (float(p["x"]), float(p["y"])), float(msg["cell_size"]["x"])


def point_cloud(t_ns: int, points: np.ndarray, frame_id: str = "world") -> dict[str, Any]:
    """`foxglove.PointCloud` of (N, 3) float32 x, y, z."""
    p = np.ascontiguousarray(np.asarray(points, dtype="<f4").reshape(-1, 3))
    f = NUMERIC_TYPE["FLOAT32"]
    return {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "pose": pose((0.0, 0.0, 0.0)),
        "point_stride": 12,
        "fields": [
            {"name": "x", "offset": 0, "type": f},
            {"name": "y", "offset": 4, "type": f},
            {"name": "z", "offset": 8, "type": f},
        ],
        "data": base64.b64encode(p.tobytes()).decode("ascii"),
    }


def compressed_image(
    t_ns: int, data: bytes, fmt: str = "png", frame_id: str = "camera"
) -> dict[str, Any]:
    return {
        "timestamp": timestamp(t_ns),
        "frame_id": frame_id,
        "data": base64.b64encode(data).decode("ascii"),
        "format": fmt,
    }


# ---------------------------------------------------------------------------------------------
# 16-bit grayscale PNG, for depth images (Pillow; Foxglove's CompressedImage "png")

_PNG16_MODES = ("I;16", "I;16B", "I;16L", "I")  # Pillow's modes of a 16-bit grayscale PNG
_Z_RLE = 3  # zlib strategy: depth rows are runs of close values; faster and smaller than default


def encode_png16(img: np.ndarray, level: int = 6) -> bytes:
    """A 16-bit grayscale PNG of a 2-D uint16 array, zlib `level` 0-9."""
    a = np.asarray(img)
    if a.ndim != 2 or a.dtype != np.uint16:
        raise ValueError(f"encode_png16 needs a 2-D uint16 array, got {a.dtype} {a.shape}")
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(a)).save(
        buf, "PNG", compress_level=level, compress_type=_Z_RLE
    )
    return buf.getvalue()


def decode_png16(data: bytes) -> np.ndarray:
    """A 16-bit grayscale PNG as a 2-D uint16 array; ValueError for anything else (8-bit, colour)."""
    try:
        with Image.open(io.BytesIO(data)) as im:
            if im.format != "PNG":
                raise ValueError(f"not a PNG ({im.format})")
            if im.mode not in _PNG16_MODES:
                raise ValueError(f"not a 16-bit grayscale PNG (mode {im.mode})")
            a = np.asarray(im)
    except (OSError, SyntaxError) as e:  # Pillow's "cannot identify image file", a broken chunk
        raise ValueError(f"not a readable PNG: {e}") from None
    if a.ndim != 2:
        raise ValueError(f"not a 2-D image: shape {a.shape}")
    return a.astype(np.uint16)
