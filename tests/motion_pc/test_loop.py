"""The 500 Hz loop: lockstep is deterministic, realtime pacing survives stalls by its catch-up
policy, per-tick records are kept, lift-offs reach the world's events, and the bench entry."""

import time

import numpy as np
import pytest

from motion_pc.loop import Loop, LoopConfig
from motion_pc.loop_bench import bench_loop
from sim.referee import Referee
from tests.motion_pc.walking import Walk


def trace(n_ticks: int) -> tuple[np.ndarray, list]:
    w = Walk.straight(3, 0.25, 0.5)
    out = np.zeros((n_ticks, 12))
    for i in range(n_ticks):
        w.loop.tick()
        out[i] = w.controller.q_cmd
    return out, [(s.foot, s.landed) for s in w.loop.steps]


def test_lockstep_is_deterministic():
    a, sa = trace(900)
    b, sb = trace(900)
    assert np.array_equal(a, b)
    assert sa == sb and len(sa) >= 1


def test_realtime_skips_missed_ticks_after_a_stall_and_keeps_going():
    w = Walk.standing()
    loop = Loop(
        w.controller, w.world, LoopConfig(mode="realtime", max_ticks=1000), Referee(w.world)
    )
    loop.obs = w.loop.obs
    stalled = []

    def stall(lp: Loop) -> None:
        if lp.ticks == 50 and not stalled:
            stalled.append(True)
            time.sleep(0.03)  # a 30 ms hiccup of the machine

    loop.pre_tick = stall
    t_end = loop.obs.t_s + 0.4
    assert loop.run(lambda lp: lp.obs.t_s >= t_end, 10.0) == "completed"
    st = loop.stats
    assert st.n == 200  # every sim tick ran once: nothing was bunched or dropped from the sim
    assert st.overruns >= 1 and st.skipped >= 5
    assert np.all(st.period_ms[1 : st.n] > 0.0) and np.all(st.compute_ms[: st.n] > 0.0)


def test_lockstep_records_every_tick_and_reports_liftoffs():
    w = Walk.straight(2, 0.25, 0.5)
    notified = []
    orig = w.world.notify_liftoff
    w.world.notify_liftoff = lambda side, xy: (notified.append((side, xy)), orig(side, xy))
    assert w.run() == "completed"
    st = w.loop.stats
    assert st.n == w.loop.ticks and np.all(st.compute_ms[: st.n] > 0.0)
    assert [s for s, _ in notified] == ["left", "right"]
    assert notified[0][1] == pytest.approx((0.25, 0.1))
    assert w.loop.first_liftoff_s < w.loop.last_touchdown_s


def test_bench_entry_shape():
    e = bench_loop(n=300, seed=1, warmup=10)
    assert e["n"] == 300 and 0.0 < e["p50_ms"] <= e["p99_ms"] <= e["max_ms"]
    assert e["walking_fell"] is False
    assert e["controller_only_p50_ms"] > 0.0 and e["controller_only_p99_ms"] > 0.0


@pytest.mark.parametrize("spin_s", [-1e-4, 0.002, float("nan")])
def test_a_spin_outside_the_period_is_refused(spin_s):
    with pytest.raises(ValueError, match="spin_s"):
        LoopConfig(mode="realtime", spin_s=spin_s)


def test_the_motion_config_sets_the_loop_spin_and_refuses_a_bad_one(tmp_path):
    from motion_pc.node_config import MotionNodeConfig
    from shared import config as shared_config

    p = tmp_path / "c.toml"
    p.write_text("[motion]\nloop_spin_s = 0.00015\n")
    cfg = shared_config.load(MotionNodeConfig, str(p), section="motion")
    assert cfg.loop_spin_s == 0.00015 and LoopConfig(spin_s=cfg.loop_spin_s).spin_s == 0.00015
    p.write_text("[motion]\nloop_spin_s = 0.01\n")
    with pytest.raises(ValueError, match="loop_spin_s"):
        shared_config.load(MotionNodeConfig, str(p), section="motion")
