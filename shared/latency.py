"""The latencies of INTERFACES.md §3 from the messages' stamps, never comparing two hosts' clocks.

Clocks. Every message carries ``stamp_ns``, the time it was made on its *sender's* clock
(`time.monotonic_ns`), and the simulation time ``sim_time_s``. Two hosts' clocks are never compared:
the latencies of INTERFACES.md §3 are built from round trips and from durations measured where they
happen, unless both ends read the *same* clock (one kernel: `clock_domain()` equal), see
`link_one_way_ns` and `replan_latency_ns`:

- mapping  = `MapSummary.mapping_ns` (vision clock: depth frame in -> map out),
- planning = `FootstepArray.planning_ns` (vision clock: map + request in -> array out),
- link     = on one clock (vision and motion on one host): motion's receive - `stamp_ns`, the
             one-way transport itself; otherwise (motion's receive - `request_stamp_ns` -
             `request_to_publish_ns`) / 2, half of the request/answer round trip on the motion
             clock minus the time vision held the request,
- replan   = `frame_age_ns` (vision clock: capture -> publish) + link + (SDB apply - receive,
             motion clock).
"""

from __future__ import annotations

import os

from shared.codec import MAX_NAME_LEN
from shared.messages import FootstepArray

# ---------------------------------------------------------------------------------------------
# Latencies on one clock (INTERFACES.md §3)
# ---------------------------------------------------------------------------------------------


def clock_domain() -> str:
    """Which `time.monotonic_ns` this process reads: equal strings = one clock, comparable stamps.

    Linux: the kernel's boot id and the time namespace (CLOCK_MONOTONIC is one per boot and time
    namespace, shared by every process in it, network namespaces included); "" (never equal) where
    that cannot be read."""
    try:
        with open("/proc/sys/kernel/random/boot_id") as fh:
            boot = fh.read().strip()
    except OSError:
        return ""
    try:
        ns = os.stat("/proc/self/ns/time").st_ino
    except OSError:
        ns = 0  # kernels before 5.6 have no time namespaces: one monotonic clock per boot
    return f"linux:{boot}:{ns}"[: MAX_NAME_LEN * 2]


def link_half_rtt_ns(reply: FootstepArray, receive_stamp_ns: int) -> int:
    """One-way vision -> motion transport [ns] from the request/answer round trip, motion clock.

    (receive - request_stamp_ns - request_to_publish_ns) / 2: the round trip less the time the
    request spent inside vision, halved (the two ways assumed equal). Clamped at 0.
    """
    rtt = receive_stamp_ns - reply.request_stamp_ns - reply.request_to_publish_ns
    return max(0, rtt // 2)


def link_one_way_ns(
    reply: FootstepArray, receive_stamp_ns: int, own_clock_domain: str = ""
) -> tuple[int, bool]:
    """(One-way vision -> motion transport of `reply` [ns], whether it was measured on one clock).

    When `reply.clock_domain` is `own_clock_domain` (vision and motion read one monotonic clock):
    receive - `reply.stamp_ns`, the answer's own way, provided it fits in the round trip less
    vision's hold time, as it must on one clock. Otherwise (other hosts, unknown or inconsistent
    stamps): `link_half_rtt_ns`, which assumes the two ways equal.
    """
    if own_clock_domain and reply.clock_domain == own_clock_domain:
        one_way = receive_stamp_ns - reply.stamp_ns
        back = receive_stamp_ns - reply.request_stamp_ns - reply.request_to_publish_ns
        if 0 <= one_way <= back + 1000:  # 1 us for the stamps' rounding
            return one_way, True
    return link_half_rtt_ns(reply, receive_stamp_ns), False


def replan_latency_ns(
    reply: FootstepArray, receive_stamp_ns: int, applied_stamp_ns: int, own_clock_domain: str = ""
) -> int | None:
    """Depth-frame capture -> its footstep applied in the Step Data Buffer [ns], without clock sync.

    frame_age_ns (vision clock) + one-way link (`link_one_way_ns`) + (applied - receive) (motion
    clock). None if the answer was built from no frame.
    """
    if reply.frame_age_ns is None:
        return None
    return (
        reply.frame_age_ns
        + link_one_way_ns(reply, receive_stamp_ns, own_clock_domain)[0]
        + max(0, applied_stamp_ns - receive_stamp_ns)
    )
