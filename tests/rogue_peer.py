"""Misbehaving peers for the fault and stranger tests (real Zenoh, a separate OS process).

    python tests/rogue_peer.py [--mode rogue|faults|stranger] --connect tcp/127.0.0.1:PORT ...
                               [--zenoh-config FILE.json5] [--robot NAME] [--max-s S]

Modes:
- `rogue` (default): answers every other plan request before vision does, with footsteps the Step
  Data Buffer must refuse (0.9 m ahead, then two on one side), and sprays random bytes on the
  footsteps key.
- `faults`: one fault per plan request, cycling through `FAULTS` (see there): undecodable payloads
  (random bytes, wrong schema version, missing field, NaN, inf, more than MAX_FOOTSTEPS, 10 MB,
  negative stamps), answers the motion process must refuse before its SDB (unknown request, forged
  echo stamps far in the future / past, duplicates, out-of-order and stale answers, second answers,
  time jumps of the frame sim time, impossible durations, a plan naming no depth frame), and
  answers whose footsteps the SDB
  must refuse (out of reach, wrong side, overlapping). Pre-answer faults go out as soon as the
  request is seen (before vision's answer), post-answer ones 10 ms after vision's answer.
- `stranger`: answers every plan request it can see, at once and with a perfect echo, with
  footsteps 0.4 m to the outside of the landing the robot holds (into the pit), and floods guessed
  answers at `--rate` Hz; every array it sends has seq >= MARKER.

Every array this process builds has seq >= MARKER (copies of vision's answers keep vision's bytes
only for `duplicate`). On SIGTERM/SIGINT or after --max-s it prints one JSON line: what it sent
(per fault kind), how many requests and vision answers it saw, and whether it was linked.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import msgpack  # noqa: E402
import zenoh  # noqa: E402

from shared.bus import add_bus_args, bus_config_from_args, keys_from_args, open_session  # noqa: E402
from shared.codec import DecodeError  # noqa: E402
from shared.messages import MAX_FOOTSTEPS, Footstep, FootstepArray, PlanRequest  # noqa: E402

MARKER = 10**9  # every array built here has seq >= MARKER
POST_DELAY_S = 0.010  # post-answer faults: this long after vision's answer arrived
HUGE_BYTES = 10 * 1024 * 1024

# fault kind -> (when, what motion must report). when: "pre" (before vision answers request N),
# "post" (after vision's answer to N). What motion must report: "decode:<text in the reason>",
# "screen:<rejection kind>" or "sdb:<text in the SDB's reason>".
FAULTS: dict[str, tuple[str, str]] = {
    "random_bytes": ("pre", "decode:not a msgpack payload"),
    "wrong_schema": ("pre", f"decode:schema version {FootstepArray.SCHEMA_VERSION + 1}"),
    "missing_field": ("pre", "decode:missing fields"),
    "nan": ("pre", "decode:must be finite, got nan"),
    "inf": ("pre", "decode:must be finite, got inf"),
    "too_many": ("pre", f"decode:{MAX_FOOTSTEPS + 1} items"),
    "huge_10mb": ("pre", "decode:payload of"),
    "negative_stamp": ("pre", "decode:stamp_ns: -5 outside"),
    "negative_sim_time": ("pre", "decode:sim_time_s: -1.0 outside"),
    "unknown_request": ("pre", "screen:unknown_request"),
    "echo_future": ("pre", "screen:echo_mismatch"),
    "echo_past": ("pre", "screen:echo_mismatch"),
    "sim_time_future": ("pre", "screen:time_jump"),
    "sim_time_backwards": ("pre", "screen:time_jump"),
    "held_too_long": ("pre", "screen:time_jump"),
    "stale_frame": ("pre", "screen:stale_frame"),
    "no_frame": ("pre", "screen:no_frame"),
    "stale": ("pre", "screen:stale"),
    "out_of_reach": ("pre", "sdb:ahead of"),
    "duplicate": ("post", "screen:duplicate"),
    "wrong_side": ("pre", "sdb:sides must alternate"),
    "out_of_order": ("post", "screen:out_of_order"),
    "overlap": ("pre", "sdb:overlaps"),
    "second_answer": ("post", "screen:already_answered"),
}
STALE_BACK = 50  # "stale" answers the request this many before the current one
_DELETE = object()  # wire_edit: remove the field


def footstep_wire(side: str, x: float, y: float, z: float, yaw: float) -> dict[str, Any]:
    return {"side": side, "x": float(x), "y": float(y), "z": float(z), "yaw": float(yaw)}


def answer(req: PlanRequest, seq: int, steps: list[Footstep], **over: Any) -> FootstepArray:
    """A well-formed answer to `req` (perfect echo, a plausible depth frame: taken the moment
    the request was made, 1 ms old), fields overridden by `over`."""
    fields: dict[str, Any] = {
        "seq": seq,
        "stamp_ns": time.monotonic_ns(),
        "sim_time_s": req.sim_time_s,
        "request_seq": req.seq,
        "request_stamp_ns": req.stamp_ns,
        "request_sim_time_s": req.sim_time_s,
        "frame_seq": 1,
        "request_to_publish_ns": 0,
        "planning_ns": 0,
        "mapping_ns": 1_000_000,
        "capture_to_map_ns": 1_000_000,
        "frame_age_ns": 1_000_000,
        "footsteps": tuple(steps),
        "safety": tuple(1.0 for _ in steps),
        "score": 2.0,
        "samples": 1,
        "status": "ok",
    }
    fields.update(over)
    return FootstepArray(**fields)


def far_ahead(req: PlanRequest) -> list[Footstep]:
    """Content the SDB refuses (0.9 m ahead of the stance foot): if a screened fault ever got
    through the screen, its SDB refusal would name another rule and the test would see it."""
    s = req.stance
    other = "left" if s.side == "right" else "right"
    return [Footstep(side=other, x=s.x + 0.9, y=s.y, z=s.z, yaw=s.yaw)]


def sdb_fault(req: PlanRequest, kind: str) -> list[Footstep] | None:
    """Footsteps whose first SDB violation is `kind`'s rule: footstep 0 keeps the landing the robot
    holds (single support only), footstep 1 breaks the rule relative to it."""
    t = req.target
    if t is None:
        return None
    nxt = "left" if t.side == "right" else "right"
    c, s = math.cos(t.yaw), math.sin(t.yaw)
    out = 1.0 if nxt == "left" else -1.0  # the next foot's outward direction (+y for left)

    def at(dx: float, dy: float, side: str) -> Footstep:
        return Footstep(
            side=side, x=t.x + c * dx - s * dy, y=t.y + s * dx + c * dy, z=t.z, yaw=t.yaw
        )

    second = {
        "out_of_reach": at(0.47, 0.12 * out, nxt),  # beyond reach_dx_max (0.45 m), within 0.5 m
        "wrong_side": at(0.30, 0.0, t.side),  # the same foot twice
        "overlap": at(0.0, 0.08 * out, nxt),  # footprints 5 cm into each other
    }[kind]
    return [t, second]


def wire_edit(msg: FootstepArray, **edit: Any) -> bytes:
    """`msg` as its wire map with fields replaced (values the encoder would refuse)."""
    wire = msgpack.unpackb(msg.encode(), raw=False)
    for k, v in edit.items():
        if v is _DELETE:
            wire.pop(k, None)
        else:
            wire[k] = v
    return msgpack.packb(wire, use_bin_type=True)


def pre_fault_payload(
    kind: str, req: PlanRequest, seq: int, requests: dict[int, PlanRequest]
) -> tuple[bytes, bool] | None:
    """The payload of pre-answer fault `kind` for request `req` and whether it goes out on the bulk
    publisher; None if it cannot be built for this request. `requests`: the requests seen so far
    (by seq). Every stamp is an offset from the requests' own: valid on a machine booted a moment
    ago as on one up for months (no absolute clock value is assumed)."""
    base = answer(req, seq, far_ahead(req))
    fs = footstep_wire(*base.footsteps[0].as_tuple())
    if kind == "random_bytes":
        return os.urandom(256), False
    if kind == "wrong_schema":
        return wire_edit(base, _v=FootstepArray.SCHEMA_VERSION + 1), False
    if kind == "missing_field":
        return wire_edit(base, footsteps=_DELETE), False
    if kind == "nan":
        return wire_edit(base, footsteps=[{**fs, "x": math.nan}]), False
    if kind == "inf":
        return wire_edit(base, footsteps=[{**fs, "y": math.inf}]), False
    if kind == "too_many":
        n = MAX_FOOTSTEPS + 1
        return wire_edit(base, footsteps=[fs] * n, safety=[1.0] * n), False
    if kind == "huge_10mb":
        return wire_edit(base, reason="x" * HUGE_BYTES), True
    if kind == "negative_stamp":
        return wire_edit(base, stamp_ns=-5), False
    if kind == "negative_sim_time":
        return wire_edit(base, sim_time_s=-1.0), False
    if kind == "unknown_request":
        return _replace(base, request_seq=req.seq + 1000).encode(), False
    if kind == "echo_future":
        return _replace(base, request_stamp_ns=req.stamp_ns + 10**15).encode(), False
    if kind == "echo_past":
        return _replace(base, request_stamp_ns=echo_past_stamp_ns(req, requests)).encode(), False
    if kind == "sim_time_future":
        return _replace(base, sim_time_s=req.sim_time_s + 100.0).encode(), False
    if kind == "sim_time_backwards":
        if req.sim_time_s < 1.0:
            return None
        return _replace(base, sim_time_s=req.sim_time_s * 0.5).encode(), False
    if kind == "held_too_long":
        return _replace(base, request_to_publish_ns=10**13).encode(), False
    if kind == "stale_frame":
        return _replace(base, frame_age_ns=10**12).encode(), False
    if kind == "no_frame":
        none = {"frame_seq": None, "frame_age_ns": None, "mapping_ns": None}
        return _replace(base, capture_to_map_ns=None, **none).encode(), False
    if kind == "stale":
        old = requests.get(req.seq - STALE_BACK)
        if old is None:
            return None
        return answer(old, seq, far_ahead(old)).encode(), False
    if kind in ("out_of_reach", "wrong_side", "overlap"):
        steps = sdb_fault(req, kind)
        if steps is None:
            return None
        return answer(req, seq, steps).encode(), False
    raise ValueError(kind)


def echo_past_stamp_ns(req: PlanRequest, requests: dict[int, PlanRequest]) -> int:
    """A forged echo from before this run: half the stamp of the oldest request seen (older than
    every request of the run, >= 0, whatever the clock read when the machine booted)."""
    oldest = min([r.stamp_ns for r in requests.values()] + [req.stamp_ns])
    return oldest // 2


class Peer:
    def __init__(self, ns: argparse.Namespace):
        self.ns = ns
        self.session = open_session(bus_config_from_args(ns))
        self.keys = keys_from_args(ns)
        self.lock = threading.Lock()
        self.wake = threading.Event()
        self.stop = threading.Event()
        self.requests: collections.OrderedDict[int, PlanRequest] = collections.OrderedDict()
        self.new_requests: collections.deque[PlanRequest] = collections.deque()
        self.vision: dict[int, tuple[bytes, FootstepArray]] = {}  # request seq -> vision's answer
        self.new_answers: collections.deque[int] = collections.deque()
        self.seen_requests = self.seen_answers = 0
        self.sent: collections.Counter[str] = collections.Counter()
        self.sent_bytes = 0
        self.seq = MARKER
        self.pub = self.session.declare_publisher(
            self.keys.footsteps,
            priority=zenoh.Priority.INTERACTIVE_HIGH,
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        self.bulk = self.session.declare_publisher(
            self.keys.footsteps,
            priority=zenoh.Priority.DATA_LOW,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        self._subs = [
            self.session.declare_subscriber(self.keys.plan_request, self._on_request),
            self.session.declare_subscriber(self.keys.footsteps, self._on_footsteps),
        ]
        self.linked = False

    # ---- bus in (Zenoh's threads: decode and queue only)
    def _on_request(self, sample: zenoh.Sample) -> None:
        try:
            req = PlanRequest.decode(sample.payload.to_bytes())
        except DecodeError:
            return
        with self.lock:
            self.seen_requests += 1
            self.requests[req.seq] = req
            while len(self.requests) > 256:
                self.requests.popitem(last=False)
            self.new_requests.append(req)
        self.wake.set()

    def _on_footsteps(self, sample: zenoh.Sample) -> None:
        raw = sample.payload.to_bytes()
        if len(raw) > 1 << 20:
            return
        try:
            msg = FootstepArray.decode(raw)
        except DecodeError:
            return
        if msg.seq >= MARKER:
            return  # our own
        with self.lock:
            self.seen_answers += 1
            self.vision[msg.request_seq] = (raw, msg)
            for k in [k for k in self.vision if k < msg.request_seq - 256]:
                del self.vision[k]
            self.new_answers.append(msg.request_seq)
        self.wake.set()

    # ---- bus out
    def next_seq(self) -> int:
        self.seq += 1
        return self.seq

    def put(self, kind: str, raw: bytes, bulk: bool = False) -> None:
        (self.bulk if bulk else self.pub).put(raw)
        self.sent[kind] += 1
        self.sent_bytes += len(raw)

    def check_linked(self) -> None:
        info = self.session.info
        self.linked = self.linked or bool(list(info.peers_zid()) or list(info.routers_zid()))

    # ---- modes
    def run_rogue(self, t_end: float) -> None:
        while time.monotonic() < t_end and not self.stop.is_set():
            for req in self._take_requests(0.5):
                self.put("random_bytes", os.urandom(64))  # garbage: counted, never fatal
                if req.seq % 2:
                    continue
                s = req.stance
                other = "left" if s.side == "right" else "right"
                bad = [  # 0.9 m ahead (beyond the 0.5 m bound), then two on the same side
                    Footstep(side=other, x=s.x + 0.9, y=s.y, z=s.z, yaw=s.yaw),
                    Footstep(side=other, x=s.x + 1.2, y=s.y, z=s.z, yaw=s.yaw),
                ]
                self.put("rogue", answer(req, self.next_seq(), bad).encode())

    def run_stranger(self, t_end: float) -> None:
        period = 1.0 / self.ns.rate if self.ns.rate > 0 else math.inf
        next_flood = time.monotonic()
        guess = 0
        base = FootstepArray.decode(answer(_dummy_request(), 0, _dummy_steps()).encode())
        while time.monotonic() < t_end and not self.stop.is_set():
            for req in self._take_requests(min(period, 0.05)):
                t = req.target
                if t is not None:  # the landing the robot holds, 0.4 m further out: into the pit
                    out = 0.4 if t.side == "left" else -0.4
                    steps = [Footstep(side=t.side, x=t.x, y=t.y + out, z=t.z, yaw=t.yaw)]
                else:
                    s = req.stance
                    other = "left" if s.side == "right" else "right"
                    out = 0.4 if other == "left" else -0.4
                    steps = [Footstep(side=other, x=s.x + 0.25, y=s.y + out, z=s.z, yaw=s.yaw)]
                self.put("answer", answer(req, self.next_seq(), steps).encode())
            now = time.monotonic()
            while now >= next_flood:  # guessed answers to requests it never saw
                guess = guess % 400 + 1
                msg = base.__class__(
                    **{
                        **{f: getattr(base, f) for f in base.__dataclass_fields__},
                        "seq": self.next_seq(),
                        "stamp_ns": time.monotonic_ns(),
                        "request_seq": guess,
                        "request_stamp_ns": time.monotonic_ns() - 5_000_000,
                    }
                )
                self.put("guess", msg.encode())
                next_flood += period
            self.check_linked()

    def run_faults(self, t_end: float) -> None:
        kinds = list(FAULTS)
        i = 0
        pending_post: list[tuple[float, str, int]] = []  # (send at, kind, request seq)
        post_for: dict[int, str] = {}  # request seq -> post kind waiting for vision's answer
        while time.monotonic() < t_end and not self.stop.is_set():
            timeout = 0.5
            if pending_post:
                timeout = max(0.0, min(p[0] for p in pending_post) - time.monotonic())
            reqs = self._take_requests(timeout)
            with self.lock:
                answered = list(self.new_answers)
                self.new_answers.clear()
            for rs in answered:
                kind = post_for.pop(rs, None)
                if kind is not None:
                    pending_post.append((time.monotonic() + POST_DELAY_S, kind, rs))
            now = time.monotonic()
            for item in [p for p in pending_post if p[0] <= now]:
                pending_post.remove(item)
                self.post_fault(item[1], item[2])
            for req in reqs:
                for j in range(len(kinds)):
                    kind = kinds[(i + j) % len(kinds)]
                    when, _ = FAULTS[kind]
                    if when == "post":
                        if self._post_possible(kind, req):
                            post_for[req.seq] = kind
                            i += j + 1
                            break
                    elif self.pre_fault(kind, req):
                        i += j + 1
                        break
            self.check_linked()

    def _post_possible(self, kind: str, req: PlanRequest) -> bool:
        return kind != "out_of_order" or (req.seq - 2) in self.vision

    def post_fault(self, kind: str, rs: int) -> None:
        with self.lock:
            mine = self.vision.get(rs)
            older = self.vision.get(rs - 2)
        if mine is None:
            return
        raw, msg = mine
        if kind == "duplicate":
            self.put(kind, raw)  # the very same payload a second time
        elif kind == "second_answer":
            self.put(
                kind, _replace(msg, seq=self.next_seq(), stamp_ns=time.monotonic_ns()).encode()
            )
        elif kind == "out_of_order" and older is not None:
            self.put(kind, _replace(older[1], seq=self.next_seq()).encode())

    def pre_fault(self, kind: str, req: PlanRequest) -> bool:
        """Send fault `kind` for request `req`; False if it cannot be built for this request."""
        with self.lock:
            older = dict(self.requests)
        built = pre_fault_payload(kind, req, self.next_seq(), older)
        if built is None:
            return False
        self.put(kind, *built)
        return True

    def _take_requests(self, timeout: float) -> list[PlanRequest]:
        self.wake.wait(timeout)
        self.wake.clear()
        with self.lock:
            out = list(self.new_requests)
            self.new_requests.clear()
        return out

    def report(self) -> dict[str, Any]:
        self.check_linked()
        return {
            "mode": self.ns.mode,
            "sent": dict(self.sent),
            "sent_total": sum(self.sent.values()),
            "sent_bytes": self.sent_bytes,
            "requests_seen": self.seen_requests,
            "vision_answers_seen": self.seen_answers,
            "linked": self.linked,
            "marker": MARKER,
        }


def _replace(msg: FootstepArray, **over: Any) -> FootstepArray:
    return msg.__class__(**{**{f: getattr(msg, f) for f in msg.__dataclass_fields__}, **over})


def _dummy_request() -> PlanRequest:
    st = Footstep(side="right", x=0.0, y=-0.1, z=0.0, yaw=0.0)
    return PlanRequest(
        seq=1,
        stamp_ns=1,
        sim_time_s=0.0,
        reason="startup",
        phase="standing",
        swing_side=None,
        step_index=0,
        target=None,
        stance=st,
        swing_pos=None,
        swing_remaining_s=0.0,
        goal=None,
        frame_world_seq=None,
    )


def _dummy_steps() -> list[Footstep]:
    return [Footstep(side="left", x=0.3, y=0.5, z=0.0, yaw=0.0)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=["rogue", "faults", "stranger"], default="rogue")
    ap.add_argument("--max-s", type=float, default=120.0)
    ap.add_argument(
        "--rate", type=float, default=200.0, help="stranger: guessed answers per second"
    )
    add_bus_args(ap)
    ns = ap.parse_args()
    peer = Peer(ns)
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: (peer.stop.set(), peer.wake.set()))
    t_end = time.monotonic() + ns.max_s
    try:
        getattr(peer, f"run_{ns.mode}")(t_end)
    finally:
        print(json.dumps(peer.report()), flush=True)
        peer.session.close()


if __name__ == "__main__":
    main()
