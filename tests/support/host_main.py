"""``python -m tests.support.host_main``: one toy (or any) core in its own process.

The tests' way to start a host on a core that no scenario builds: ``--factory
MODULE:CALLABLE --kwargs JSON`` makes the core; the product's own children are
started as ``forcehil service NAME`` (services.runtime.service).
"""

from __future__ import annotations

import argparse
import importlib
import json
import signal
import sys
from collections.abc import Callable, Sequence

from services.apps.zenoh_flags import add_zenoh_args, zenoh_options
from services.core import ServiceCore
from services.runtime.host import DEFAULT_WAIT_TIMEOUT_S, HostOptions, ServiceHost
from services.runtime.lockstep_host import LockstepHost
from services.runtime.realtime import RealtimeHost
from services.runtime.zenoh_session import from_env, open_session


def load_factory(spec: str) -> Callable[..., ServiceCore]:
    """``module:callable`` -> the callable."""
    mod, sep, attr = spec.partition(":")
    if not sep or not mod or not attr:
        raise ValueError(f"--factory: {spec!r} is not MODULE:CALLABLE")
    fn = getattr(importlib.import_module(mod), attr)
    if not callable(fn):
        raise ValueError(f"--factory: {spec!r} is not callable")
    return fn  # type: ignore[no-any-return]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="test service host: one core over Zenoh")
    ap.add_argument("--factory", required=True, help="MODULE:CALLABLE returning the core")
    ap.add_argument("--kwargs", default="{}", help="JSON object of factory keyword arguments")
    ap.add_argument("--rig", default=None, help="rig name (default $FORCEHIL_RIG)")
    ap.add_argument("--runtime", choices=("lockstep", "realtime"), default="lockstep")
    ap.add_argument("--wait-timeout-s", type=float, default=DEFAULT_WAIT_TIMEOUT_S)
    ap.add_argument("--t0-ns", type=int, default=None,
                    help="realtime: CLOCK_MONOTONIC ns of time 0 shared by the rig")
    ap.add_argument("--until-ns", type=int, default=None, help="realtime: stop at this time")
    add_zenoh_args(ap)
    a = ap.parse_args(argv)
    rig = a.rig or from_env()[0]
    if rig is None:
        print("host_main: no rig: pass --rig or set FORCEHIL_RIG", file=sys.stderr)
        return 2
    core = load_factory(a.factory)(**json.loads(a.kwargs))
    # Realtime without --t0-ns waits for a start tick, as the product's services do.
    opts = HostOptions(rig=rig, runtime=a.runtime, wait_timeout_s=a.wait_timeout_s,
                       t0_ns=a.t0_ns, until_ns=a.until_ns,
                       wait_start=a.runtime == "realtime" and a.t0_ns is None)
    with open_session(zenoh_options(a)) as session:
        # Not services.runtime.service: it loads the scenario machinery, seconds on a
        # loaded machine, and a realtime toy host must be up before its t0.
        host: ServiceHost = (LockstepHost if a.runtime == "lockstep" else RealtimeHost)(
            core, session, opts)
        signal.signal(signal.SIGTERM, lambda *_: host.request_stop())
        signal.signal(signal.SIGINT, lambda *_: host.request_stop())
        return host.run()


if __name__ == "__main__":
    sys.exit(main())
