"""`stepstone stop`: an operator's Control "stop" on the robot's bus (issue 17.8).

Motion finishes the step it is in, stands in double support and ends `stopped`, with the sender and
the reason in its log and summary; vision and camera keep running. On the authenticated bus only the
operator user may publish on P/control (`deploy/zenoh/auth-operator.json5`)."""

from __future__ import annotations

import argparse
import getpass
import socket
import sys
import time

from shared.bus import (
    BusError,
    bus_config_from_args,
    keys_from_args,
    open_session,
    topic_publisher,
    wait_for_peers,
)
from shared.messages import Control

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
REPEATS = 3  # Control goes out with DROP congestion control: say it three times
LINK_WAIT_S = 5.0  # [s] for a link to a peer before the stop is sent


def main(ns: argparse.Namespace) -> int:
    sender = ns.sender or f"operator@{getpass.getuser()}@{socket.gethostname()}"[:64]
    if len(ns.reason) > 200:
        print("stepstone stop: --reason must be at most 200 characters", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        session = open_session(bus_config_from_args(ns))
    except BusError as e:
        print(f"stepstone stop: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        if not wait_for_peers(session, 1, LINK_WAIT_S):
            print(
                f"stepstone stop: no peer linked within {LINK_WAIT_S:g} s (check --connect)",
                file=sys.stderr,
            )
            return EXIT_FAILED
        pub = topic_publisher(session, keys_from_args(ns), "control")
        try:
            for seq in range(1, REPEATS + 1):
                pub.put(
                    Control(
                        seq=seq,
                        stamp_ns=time.monotonic_ns(),
                        sender=sender,
                        command="stop",
                        reason=ns.reason,
                    )
                )
                time.sleep(0.05)
        finally:
            pub.close()
    finally:
        session.close()
    print(f"[stop] sent a stop as {sender!r}: {ns.reason}", flush=True)
    return EXIT_OK
