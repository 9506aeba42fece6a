"""A machine booted seconds ago (issue 14): nothing in the suite may depend on the machine's uptime.

The fault injector's stamps are built from offsets of the requests' own stamps. On a machine up for
less than 16.7 minutes the old injector never built its "echo_past" fault (it wanted a stamp 10^12 ns
before the request, and skipped it when that would have been negative), so four fault tests failed
on every young machine. Here the injector's fault builder (`Peer.pre_fault`, without a Zenoh session) runs in
a time namespace whose monotonic and boot clocks read about 30 s, and must build every pre-answer
fault it knows.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from procs import ENV, young_clock  # noqa: E402

BUILD = textwrap.dedent(
    """
    import json, sys, time
    sys.path.insert(0, sys.argv[1])
    import threading
    from rogue_peer import FAULTS, STALE_BACK, Peer
    from shared.codec import DecodeError
    from shared.messages import Footstep, FootstepArray, PlanRequest

    class Injector:  # the fault injector's state without its Zenoh session
        lock = threading.Lock()
        seq = 10**9
        put_wire = getattr(Peer, "put_wire", None)
        def __init__(self, requests):
            self.requests, self.sent = requests, {}
        def next_seq(self):
            self.seq += 1
            return self.seq
        def put(self, kind, raw, bulk=False):
            self.sent[kind] = raw

    def request(seq, t_s):
        stance = Footstep(side="right", x=0.3, y=-0.1, z=0.0, yaw=0.0)
        target = Footstep(side="left", x=0.6, y=0.1, z=0.0, yaw=0.0)
        return PlanRequest(seq=seq, stamp_ns=time.monotonic_ns(), sim_time_s=t_s, reason="liftoff",
                           phase="single", swing_side="left", step_index=seq, target=target,
                           stance=stance, swing_pos=(0.2, 0.1, 0.05), swing_remaining_s=0.3,
                           goal=None, frame_world_seq=None)

    seen = {k: request(k, 0.04 * k) for k in range(1, STALE_BACK + 2)}
    req = seen[STALE_BACK + 1]
    out = {"clock_s": time.monotonic(), "boot_s": time.clock_gettime(time.CLOCK_BOOTTIME),
           "request_stamps_ns": [r.stamp_ns for r in seen.values()], "built": {}}
    for kind, (when, _) in FAULTS.items():
        if when != "pre":
            continue
        inj = Injector(seen)
        ok = Peer.pre_fault(inj, kind, req)
        entry = {"built": bool(ok) and kind in inj.sent}
        if entry["built"]:
            try:
                entry["echo_stamp_ns"] = FootstepArray.decode(inj.sent[kind]).request_stamp_ns
            except DecodeError:
                entry["echo_stamp_ns"] = None
        out["built"][kind] = entry
    print(json.dumps(out))
    """
)


def test_every_pre_answer_fault_is_built_on_a_machine_booted_30_s_ago() -> None:
    prefix, why = young_clock(30)
    if prefix is None:
        pytest.skip(f"no time namespace here: {why}")
    r = subprocess.run(
        [*prefix, sys.executable, "-c", BUILD, str(ROOT / "tests")],
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["clock_s"] < 120 and out["boot_s"] < 120, out  # the namespace did read young
    built = out["built"]
    assert built and all(v["built"] for v in built.values()), built
    # the forged past echo is older than every request of the run, and a valid stamp
    past = built["echo_past"]["echo_stamp_ns"]
    assert past is not None and 0 <= past < min(out["request_stamps_ns"])
    # the future one is ahead of them all
    assert built["echo_future"]["echo_stamp_ns"] > max(out["request_stamps_ns"])
