"""The Zenoh topology of a networked run: the user's options, and what each process gets."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from services.runtime.zenoh_session import ZenohOptions, any_port_endpoint, free_tcp_endpoint

__all__ = ["NetworkOptions", "Topology", "topology"]


@dataclass(frozen=True)
class NetworkOptions:
    """The user's Zenoh topology for a run (``--mode --connect --listen --cfg``).

    Empty (the default): every process is a peer listening on its own loopback
    port and connecting to the launcher's. ``connect`` or ``mode="client"``
    (a router, other hosts) replace that; ``cfg_file`` reaches every child.
    """

    mode: Literal["peer", "client", "router"] | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    cfg_file: str | None = None


@dataclass(frozen=True)
class Topology:
    launcher: ZenohOptions
    child_mode: str
    connect: tuple[str, ...]
    listen_for: Callable[[], str | None]


def topology(net: NetworkOptions) -> Topology:
    if net.connect or net.mode == "client":
        mode = net.mode or "peer"
        listen: Callable[[], str | None] = (
            (lambda: None) if mode == "client" else any_port_endpoint)
        return Topology(ZenohOptions(mode=mode, connect=net.connect,  # type: ignore[arg-type]
                                      listen=net.listen, cfg_file=net.cfg_file),
                         mode, net.connect, listen)
    ep = free_tcp_endpoint()
    return Topology(ZenohOptions(mode="peer", connect=(ep,), listen=(ep,),
                                  cfg_file=net.cfg_file), "peer", (ep,), any_port_endpoint)
