"""``forcehil unlock``: what an operator does at the pendant after a protective stop.

One Zenoh get on ``forcehil/<rig>/robot/unlock`` (PROTOCOL.md "Protective stop and
unlock"); the robot server's host answers accepted or refused, with the reason.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["EXIT_NO_ANSWER", "EXIT_REFUSED", "unlock_command"]

EXIT_REFUSED = 1
EXIT_NO_ANSWER = 2


def unlock_command(args: argparse.Namespace) -> int:
    """Print the reply; exit 0 accepted, 1 refused, 2 no answer."""
    import zenoh

    from protocol import validate_rig
    from services.apps.zenoh_flags import zenoh_options
    from services.launch.control import UnlockUnanswered, request_unlock
    from services.runtime.zenoh_session import open_session

    try:
        validate_rig(args.rig)
    except ValueError as exc:
        print(f"forcehil unlock: {exc}", file=sys.stderr)
        return EXIT_NO_ANSWER
    try:
        with open_session(zenoh_options(args)) as session:
            reply = request_unlock(session, args.rig, timeout_s=args.timeout)
    except (UnlockUnanswered, zenoh.ZError) as exc:
        print(f"forcehil unlock: {exc}", file=sys.stderr)
        return EXIT_NO_ANSWER
    verdict = "accepted" if reply.accepted else "refused"
    print(f"{verdict} at {reply.stamp_ns / 1e9:.3f} s: {reply.reason}")
    return 0 if reply.accepted else EXIT_REFUSED
