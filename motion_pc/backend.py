"""The robot's body as the motion loop sees it: a `Backend` (the simulator, `sim.world.World`; or
the hardware) that takes joint set points and gives the sensors' `Observation`, and an optional
`LandingReferee` that measures each landing from outside (the simulator's ground truth, for the
summary only). The loop imports neither the simulator nor MuJoCo: the process shell injects them."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from robot.observation import Observation

__all__ = ["Backend", "LandingReferee", "MeasuredLanding", "Observation"]


@runtime_checkable
class Backend(Protocol):
    """Stepped once per control tick of `tick_s`; the returned `Observation` is updated in place."""

    @property
    def tick_s(self) -> float: ...

    @property
    def fallen(self) -> bool:
        """The robot is down (the run ends `fell`)."""
        ...

    def reset(self, q_joints: np.ndarray) -> Observation:
        """Stand the robot with joint angles `q_joints` at its start."""
        ...

    def step(self, joint_targets: np.ndarray) -> Observation:
        """Hold `joint_targets` [rad] for one tick, then read the sensors."""
        ...

    def notify_liftoff(self, side: str, target_xy: tuple[float, float]) -> None:
        """The `side` foot lifted off towards `target_xy` (the simulator fires course events)."""
        ...

    def close(self) -> None: ...


class MeasuredLanding(Protocol):
    """A landed sole as measured from outside: pose (x, y, z, yaw), block id, edge margin [m]."""

    @property
    def pose(self) -> tuple[float, float, float, float]: ...

    @property
    def block(self) -> str | None: ...

    @property
    def edge_margin_m(self) -> float | None: ...


class LandingReferee(Protocol):
    def landing(self, side: str) -> MeasuredLanding:
        """The `side` sole now, just after its touchdown."""
        ...
