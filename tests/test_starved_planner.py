"""A failed or starved plan may cost speed or a stop, never a fall (issue 17, finding 7).

Real processes over Zenoh on loopback. The planner is starved by its config, as CPU starvation
would starve it: in lockstep, sample budgets too small for a path (every plan fails: the robot must
stand and end `stopped`) and barely enough (some plans fail, the held ones carry it); in realtime,
a time budget of 10 microseconds (every plan runs out of time).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from deploy.evaluate import Task, failure_cause, run_local, run_task

pytestmark = pytest.mark.slow


def _config(tmp: Path, name: str, text: str) -> str:
    p = tmp / f"{name}.toml"
    p.write_text(text)
    return str(p)


@pytest.fixture(scope="module")
def starved(tmp_path_factory) -> dict[int, dict]:
    tmp = tmp_path_factory.mktemp("starved")
    tasks = []
    for budget in (4, 24):
        cfg = _config(
            tmp,
            f"b{budget}",
            "[vision.planner]\n"
            f"sample_budget = {budget}\nsample_budget_max = {budget}\nbatch_size = 4\n",
        )
        tasks.append(Task("random-stones", 1, config=cfg))
    return {b: r for b, r in zip((4, 24), run_local(tasks, 2, lambda r: None), strict=True)}


@pytest.mark.parametrize("budget", [4, 24])
def test_a_starved_lockstep_planner_costs_a_stop_never_a_fall(starved, budget) -> None:
    r = starved[budget]
    assert r["result"] in ("completed", "stopped"), failure_cause(r)
    assert r["motion"]["fall_reason"] is None
    assert all(st["block"] is not None and st["edge_margin_m"] >= 0 for st in r["steps"])
    if budget == 4:  # no plan can be found: the robot never leaves its stand
        assert r["result"] == "stopped" and r["motion"]["plans_failed"] > 0


def test_a_planner_out_of_time_in_realtime_stops_the_robot_standing(tmp_path) -> None:
    cfg = _config(tmp_path, "t", "[vision]\nrealtime_time_budget_ms = 0.01\n")
    r = run_task(Task("stepping-stones", 0, config=cfg, mode="realtime"))
    assert r["result"] == "stopped", failure_cause(r)
    assert r["motion"]["fall_reason"] is None and r["steps"] == []
