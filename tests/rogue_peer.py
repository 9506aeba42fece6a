"""A misbehaving peer for the fault tests: answers every other plan request before vision does, with
footsteps the Step Data Buffer must refuse, and sprays random bytes on the footsteps key.

    python tests/rogue_peer.py --connect tcp/127.0.0.1:PORT [--connect ...]
Runs until killed; bounded by --max-s.
"""

from __future__ import annotations

import argparse
import os
import time

from shared.bus import BusConfig, open_session, topic_mailbox
from shared.keys import Keys
from shared.messages import Footstep, FootstepArray


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", action="append", default=[])
    ap.add_argument("--max-s", type=float, default=120.0)
    ns = ap.parse_args()
    session = open_session(BusConfig(connect=tuple(ns.connect)))
    keys = Keys()
    requests = topic_mailbox(session, keys, "plan_request")
    pub = session.declare_publisher(keys.footsteps)
    t_end = time.monotonic() + ns.max_s
    seq = 0
    while time.monotonic() < t_end:
        if not requests.wait(0.5):
            continue
        req, _ = requests.take()
        if req is None:
            continue
        pub.put(os.urandom(64))  # garbage: must be counted, never fatal
        if req.seq % 2:
            continue
        seq += 1
        s = req.stance
        other = "left" if s.side == "right" else "right"
        bad = (  # 0.9 m ahead (beyond the 0.5 m bound), then two on the same side (wrong alternation)
            Footstep(side=other, x=s.x + 0.9, y=s.y, z=s.z, yaw=s.yaw),
            Footstep(side=other, x=s.x + 1.2, y=s.y, z=s.z, yaw=s.yaw),
        )
        msg = FootstepArray(
            seq=seq, stamp_ns=time.monotonic_ns(), sim_time_s=req.sim_time_s, request_seq=req.seq,
            request_stamp_ns=req.stamp_ns, request_sim_time_s=req.sim_time_s, frame_seq=None,
            request_to_publish_ns=0, planning_ns=0, mapping_ns=None, capture_to_map_ns=None,
            frame_age_ns=None, footsteps=bad, safety=(1.0, 1.0), score=2.0, samples=1, status="ok",
        )
        pub.put(msg.encode())
    session.close()


if __name__ == "__main__":
    main()
