"""Zenoh key expressions of every topic, all under one configurable prefix (default stepstone/gazelle).

| attribute      | key expression (prefix P)    | message        | from -> to                  | QoS (shared.bus)        |
|----------------|------------------------------|----------------|-----------------------------|-------------------------|
| `world_state`  | P/motion/world_state         | WorldState     | motion -> camera, recorder  | DATA_HIGH, express      |
| `plan_request` | P/motion/plan_request        | PlanRequest    | motion -> vision            | INTERACTIVE_HIGH, expr. |
| `depth_frame`  | P/camera/depth               | DepthFrame     | camera -> vision            | DATA_LOW (bulk)         |
| `footsteps`    | P/vision/footsteps           | FootstepArray  | vision -> motion            | INTERACTIVE_HIGH, expr. |
| `map_summary`  | P/vision/map_summary         | MapSummary     | vision -> recorder          | BACKGROUND              |
| `status`       | P/status/<process>           | Status         | any -> any (`status_of`)    | DATA                    |
| `control`      | P/control                    | Control        | any -> all (stop, shutdown) | REAL_TIME, express      |
| `status_all`   | P/status/*                   | (subscription) | every process's Status      |                         |
| `everything`   | P/**                         | (subscription) | the recorder                |                         |

All congestion control is DROP: no publisher ever blocks. Two robots (or two runs) on one network
are kept apart by their prefixes (`Keys.for_robot("other")`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

DEFAULT_ROBOT = "gazelle"
DEFAULT_PREFIX = f"stepstone/{DEFAULT_ROBOT}"

# One chunk of a key expression: no wildcards ('*', '$*'), no '?', '#', no empty chunks.
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")

TOPICS = (
    "world_state",
    "plan_request",
    "depth_frame",
    "footsteps",
    "map_summary",
    "status",
    "control",
)


class KeyExprError(ValueError):
    """A key prefix or process name that is not a plain, wildcard-free key expression."""


def _check_chunks(text: str, what: str) -> str:
    if not text or text.startswith("/") or text.endswith("/"):
        raise KeyExprError(f"{what} {text!r}: must be non-empty chunks separated by '/'")
    for chunk in text.split("/"):
        if not _CHUNK.match(chunk):
            raise KeyExprError(
                f"{what} {text!r}: chunk {chunk!r} may only hold letters, digits, '_', '.', '-'"
            )
    return text


@dataclass(frozen=True)
class Keys:
    """Every topic's key expression under `prefix` (see the module table)."""

    prefix: str = DEFAULT_PREFIX
    world_state: str = field(init=False)
    plan_request: str = field(init=False)
    depth_frame: str = field(init=False)
    footsteps: str = field(init=False)
    map_summary: str = field(init=False)
    status: str = field(init=False)  # the status subtree; one process publishes on status_of(name)
    control: str = field(init=False)
    status_all: str = field(init=False)
    everything: str = field(init=False)

    def __post_init__(self) -> None:
        p = _check_chunks(self.prefix, "key prefix")
        values = {
            "world_state": f"{p}/motion/world_state",
            "plan_request": f"{p}/motion/plan_request",
            "depth_frame": f"{p}/camera/depth",
            "footsteps": f"{p}/vision/footsteps",
            "map_summary": f"{p}/vision/map_summary",
            "status": f"{p}/status",
            "control": f"{p}/control",
            "status_all": f"{p}/status/*",
            "everything": f"{p}/**",
        }
        for name, value in values.items():
            object.__setattr__(self, name, value)

    @classmethod
    def for_robot(cls, robot: str = DEFAULT_ROBOT, root: str = "stepstone") -> Keys:
        """Keys under `root/robot`, e.g. stepstone/gazelle."""
        _check_chunks(robot, "robot name")
        return cls(f"{root}/{robot}")

    def status_of(self, process: str) -> str:
        """The key one process publishes its `Status` on: P/status/<process>."""
        _check_chunks(process, "process name")
        if "/" in process:
            raise KeyExprError(f"process name {process!r}: one chunk only")
        return f"{self.status}/{process}"

    def topic(self, name: str) -> str:
        """The key of a topic by its attribute name (one of `TOPICS`)."""
        if name not in TOPICS:
            raise KeyExprError(f"unknown topic {name!r}; topics: {', '.join(TOPICS)}")
        return getattr(self, name)

    def topic_of_key(self, key: str) -> str | None:
        """The topic name a concrete key belongs to (status/<process> -> "status"), else None."""
        for name in TOPICS:
            k = getattr(self, name)
            if key == k or (name == "status" and key.startswith(k + "/")):
                return name
        return None

    def table(self) -> dict[str, str]:
        """{topic name: key expression} for every topic (README / --help material)."""
        return {name: getattr(self, name) for name in TOPICS}
