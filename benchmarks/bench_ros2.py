"""The ROS 2 bridge's own hop: sample-to-command round trips, bridge against Zenoh.

Two controllers with the same PI law answer wrench samples side by side, each on a rig
of its own: ``tests/support/controllers/pi_state.py`` speaking PROTOCOL.md over Zenoh,
and ``tests/support/ros2/pi_force_node.py``, a plain rclpy node, behind the bridge
(``forcehil ros2-bridge``, realtime: it relays as messages arrive). This script plays
the sensor: it publishes a sample to one rig, then the other, alternately, at a fixed
wall period, and times each sample until its command arrives (``in_reply_to``).
The difference of the medians is what the bridge adds (Zenoh -> ROS 2 -> Zenoh, two
DDS hops and two conversions), beside the links' configured latency.

    .venv/bin/python benchmarks/bench_ros2.py [--n 400] [--period-ms 10]

Run as root: it confines DDS to a private network namespace (``unshare -n``, as the
tests do) and re-runs itself there.
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

_INSIDE = "FORCEHIL_BENCH_ROS2_NETNS"


def _reexec_in_netns() -> None:
    if os.environ.get(_INSIDE) or os.geteuid() != 0 or shutil.which("unshare") is None:
        return
    env = dict(os.environ, **{_INSIDE: "1", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                              "ROS_DOMAIN_ID": str(random.SystemRandom().randint(1, 101))})
    argv = ["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$@"', "sh",
            sys.executable, *sys.argv]
    raise SystemExit(subprocess.call(argv, env=env))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=400, help="samples per controller")
    ap.add_argument("--period-ms", type=float, default=10.0, help="wall gap between samples")
    args = ap.parse_args()
    _reexec_in_netns()
    if not os.environ.get(_INSIDE):
        print("bench_ros2: not root (or no unshare): DDS discovery would leave this "
              "machine; run it as root", file=sys.stderr)
        return 2
    import numpy as np
    import zenoh

    from protocol import Topic, VelocityCommand, WrenchSample, decode, encode, key
    from services.config.scenario import load_scenario
    from services.launch.children import start_command, stop_group
    from services.launch.environment import task_env
    from services.ros2 import bridged_command
    from services.runtime.zenoh_session import (
        LivelinessWatcher,
        ZenohOptions,
        free_tcp_endpoint,
        open_session,
    )

    s = load_scenario("default")
    ep = free_tcp_endpoint()
    rigs = {"zenoh": "benchz", "ros2": "benchr"}
    cmds = {"zenoh": f"{sys.executable} {REPO}/tests/support/controllers/pi_state.py",
            "ros2": bridged_command(f"{sys.executable} {REPO}/tests/support/ros2/"
                                    "pi_force_node.py", "default")}
    got: dict[str, dict[int, int]] = {n: {} for n in rigs}
    cond = threading.Condition()

    def on_reply(name: str):  # type: ignore[no-untyped-def]
        def cb(sample: zenoh.Sample) -> None:
            t = time.perf_counter_ns()
            c = decode(sample.payload.to_bytes(), VelocityCommand)
            with cond:
                got[name].setdefault(c.in_reply_to, t)
                cond.notify_all()
        return cb

    procs = []
    with open_session(ZenohOptions(mode="peer", listen=(ep,))) as session:
        subs = [session.declare_subscriber(key(r, Topic.COMMAND), on_reply(n))
                for n, r in rigs.items()]
        pubs = {n: session.declare_publisher(key(r, Topic.WRENCH),
                                             congestion_control=zenoh.CongestionControl.BLOCK)
                for n, r in rigs.items()}
        try:
            for n, r in rigs.items():
                env = dict(os.environ, FORCEHIL_RIG=r, FORCEHIL_ZENOH_MODE="peer",
                           FORCEHIL_ZENOH_CONNECT=ep, FORCEHIL_ZENOH_LISTEN="",
                           FORCEHIL_RUNTIME="realtime", **task_env(s))
                procs.append(start_command(cmds[n], env, subprocess.DEVNULL))
            for n, r in rigs.items():
                with LivelinessWatcher(session, r) as w:
                    if not w.wait_for(["controller"], 60.0):
                        print(f"bench_ros2: the {n} controller never came up", file=sys.stderr)
                        return 1
            time.sleep(0.5)  # routes after the tokens
            sent: dict[str, dict[int, int]] = {n: {} for n in rigs}
            period_ns = round(s.robot.sensor.period_ms * 1e6)
            for i in range(args.n):
                for n in rigs:
                    msg = WrenchSample(seq=i, stamp_ns=i * period_ns + 1_000_000,
                                       source="ft_sensor", sample_ns=i * period_ns,
                                       force_N=(0.0, 0.0, -9.5), torque_Nm=(0.0, 0.0, 0.0))
                    sent[n][i] = time.perf_counter_ns()
                    pubs[n].put(encode(msg))
                    with cond:  # one sample in flight: the next waits for this reply
                        cond.wait_for(lambda n=n, i=i: i in got[n], timeout=1.0)
                    time.sleep(args.period_ms / 2e3)
        finally:
            for p in procs:
                stop_group(p, 5.0)
            for sub in subs:
                sub.undeclare()
    print(f"bench_ros2: {args.n} samples per controller, alternating, "
          f"{args.period_ms:g} ms apart (rclpy {_rclpy_version()}, Fast DDS)")
    med = {}
    for n in rigs:
        rtt = np.array([(got[n][i] - t) / 1e6 for i, t in sent[n].items() if i in got[n]])
        lost = args.n - len(rtt)
        med[n] = float(np.median(rtt)) if len(rtt) else float("nan")
        print(f"  {n:5s}: round trip median {med[n]:.3f} ms, p90 "
              f"{np.percentile(rtt, 90):.3f} ms, p99 {np.percentile(rtt, 99):.3f} ms, "
              f"max {rtt.max():.3f} ms; {lost} unanswered")
    print(f"  the bridge's hop (median difference): {med['ros2'] - med['zenoh']:.3f} ms; "
          f"ratio {med['ros2'] / med['zenoh']:.2f}x")
    return 0


def _rclpy_version() -> str:
    from importlib.metadata import version

    try:
        return version("ros-jazzy-rclpy")
    except Exception:
        return "?"


if __name__ == "__main__":
    raise SystemExit(main())
