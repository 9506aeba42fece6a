"""Why a run did not complete, as the summary's `failure` (INTERFACES.md: `stepstone eval` prints it
per failure): the kind, the reason, where the feet were, which step and phase, the newest planner
failure and the landings off their block."""

from __future__ import annotations

from motion_pc.zmp_reference import SINGLE, phase_name
from robot.side import SIDE_NAMES


def failure_record(
    result: str,
    steps_off_block: list[int],
    *,
    fall_reason: str | None,
    stop_reason: str | None,
    sim_time_s: float,
    feet_mid_xy: tuple[float, float],
    liftoffs: int,
    phase: int,
    swing_side: int,
    last_plan_failure: dict | None,
) -> dict | None:
    """None for a completed run with every landing on its block; else the record. `result` is the
    summary's ("completed", "fell", "stopped", "timeout"); a completed run with landings off their
    block is kind "off_block"."""
    if result == "completed" and not steps_off_block:
        return None
    reason = {"fell": fall_reason, "stopped": stop_reason}.get(result)
    return {
        "kind": result if result != "completed" else "off_block",
        "reason": reason or ("time limit" if result == "timeout" else None),
        "sim_time_s": round(sim_time_s, 3),
        "feet_mid_xy": [round(feet_mid_xy[0], 3), round(feet_mid_xy[1], 3)],
        "step": liftoffs,
        "phase": phase_name(phase),
        "swing_side": SIDE_NAMES[swing_side] if phase == SINGLE else None,
        "last_plan_failure": last_plan_failure,
        "steps_off_block": steps_off_block,
    }
