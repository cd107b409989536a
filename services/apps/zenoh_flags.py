"""The Zenoh flags every forcehil command shares: ``--mode --connect --listen --cfg``.

One module, so the service CLIs, ``run``, ``suite`` and ``check-controller`` all
spell them alike; the environment (``FORCEHIL_ZENOH_*``) fills what a flag leaves.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping

from services.runtime.zenoh_session import (
    ENV_CONFIG,
    ENV_CONNECT,
    ENV_LISTEN,
    ENV_MODE,
    ZENOH_MODES,
    ZenohOptions,
    from_env,
)

__all__ = ["add_zenoh_args", "zenoh_options"]


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    """Add ``--mode --connect --listen --cfg`` (defaults from the environment)."""
    g = parser.add_argument_group("zenoh")
    g.add_argument("--mode", choices=ZENOH_MODES, default=None,
                   help=f"zenoh mode (default ${ENV_MODE} or peer)")
    g.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help=f"endpoint to connect to, repeatable (default ${ENV_CONNECT})")
    g.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help=f"endpoint to listen on, repeatable (default ${ENV_LISTEN})")
    g.add_argument("--cfg", default=None, metavar="FILE",
                   help=f"zenoh JSON5 config file (default ${ENV_CONFIG})")


def zenoh_options(args: argparse.Namespace, env: Mapping[str, str] | None = None) -> ZenohOptions:
    """Options from :func:`add_zenoh_args` arguments, the environment filling the gaps."""
    _, base = from_env(env)
    return ZenohOptions(
        mode=getattr(args, "mode", None) or base.mode,
        connect=tuple(args.connect) if getattr(args, "connect", None) else base.connect,
        listen=tuple(args.listen) if getattr(args, "listen", None) else base.listen,
        cfg_file=getattr(args, "cfg", None) or base.cfg_file,
        extra=base.extra,
    )
