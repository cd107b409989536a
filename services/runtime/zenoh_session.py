"""The one place Zenoh is configured, opened, and liveliness is handled.

Every service CLI takes the same ``--mode``, ``--connect``, ``--listen`` and
``--cfg`` options (:func:`add_zenoh_args`), or reads the same environment
variables (:func:`from_env`, documented in ``docs/runtimes.md``):

``FORCEHIL_RIG``, ``FORCEHIL_ZENOH_MODE``, ``FORCEHIL_ZENOH_CONNECT`` and
``FORCEHIL_ZENOH_LISTEN`` (comma-separated endpoints), ``FORCEHIL_ZENOH_CONFIG``
(a JSON5 config file, applied first; the explicit options override it).

Defaults follow ``notes/zenoh.md``: peer mode, multicast scouting off,
``scouting/delay`` 0 (a peer matches a subscriber in milliseconds instead of
~0.5 s), and explicit ``tcp/127.0.0.1:<port>`` endpoints only.
"""

from __future__ import annotations

import json
import os
import secrets
import socket
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from typing import Any, Literal, Self

import zenoh

from protocol import liveliness_key, liveliness_prefix, validate_rig

__all__ = [
    "ENV_BLOCK_ZIDS",
    "ENV_CONFIG",
    "ENV_CONNECT",
    "ENV_LISTEN",
    "ENV_MODE",
    "ENV_RIG",
    "ENV_ZID",
    "ZENOH_MODES",
    "Declared",
    "LivelinessWatcher",
    "ZenohOptions",
    "announce",
    "any_port_endpoint",
    "free_tcp_endpoint",
    "from_env",
    "new_zid",
    "open_session",
    "rig_block_zids",
    "rig_qos",
]

ENV_RIG = "FORCEHIL_RIG"
ENV_MODE = "FORCEHIL_ZENOH_MODE"
ENV_CONNECT = "FORCEHIL_ZENOH_CONNECT"
ENV_LISTEN = "FORCEHIL_ZENOH_LISTEN"
ENV_CONFIG = "FORCEHIL_ZENOH_CONFIG"
#: The session's own Zenoh id (hex), set by the launcher for the rig's realtime children.
ENV_ZID = "FORCEHIL_ZENOH_ID"
#: Comma-separated Zenoh ids of the rig's own processes (the recorder, the emulated
#: hardware): puts toward them block (congestion control BLOCK, by a ``qos/network``
#: egress overwrite), toward everyone else a realtime publisher drops (:func:`rig_qos`).
ENV_BLOCK_ZIDS = "FORCEHIL_BLOCK_ZIDS"
#: Toward a subscriber that does not read (DROP), how long a put may wait for room (µs)
#: before the message is dropped for it; Zenoh's default is 1000.
DROP_WAIT_US = 100

Mode = Literal["peer", "client", "router"]
ZENOH_MODES: tuple[str, ...] = ("peer", "client", "router")
_SCHEMES = ("tcp/", "udp/", "tls/", "quic/", "unixsock-stream/", "ws/")


def _check_endpoint(field_name: str, ep: str) -> str:
    if not isinstance(ep, str) or not ep.startswith(_SCHEMES) or ep.count("/") < 1:
        raise ValueError(
            f"{field_name}: {ep!r} is not a Zenoh endpoint like 'tcp/127.0.0.1:7447'"
        )
    if ep.startswith(("tcp/", "udp/", "tls/", "quic/", "ws/")):
        host, sep, port = ep.split("/", 1)[1].rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise ValueError(f"{field_name}: {ep!r} needs host:port with a port 0..65535")
    return ep


@dataclass(frozen=True)
class ZenohOptions:
    """How a service joins the rig's Zenoh network.

    mode: ``peer`` (default), ``client`` or ``router``.
    connect / listen: endpoints (``tcp/127.0.0.1:7447``). A peer that should be
        reachable by other peers needs a listen endpoint (gossip tells the
        others where it is; without one they cannot reach it).
    cfg_file: a JSON5 Zenoh config file applied before the fields above.
    multicast_scouting: off by default so a rig never leaks onto the LAN.
    scouting_delay_ms: 0 for quick peer matching.
    extra: further ``path -> JSON5 value`` config entries (validated by Zenoh).
    """

    mode: Mode = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    cfg_file: str | None = None
    multicast_scouting: bool = False
    scouting_delay_ms: int = 0
    extra: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in ZENOH_MODES:
            raise ValueError(f"mode: {self.mode!r} is not one of {list(ZENOH_MODES)}")
        for name in ("connect", "listen"):
            v = getattr(self, name)
            if isinstance(v, str) or not isinstance(v, (tuple, list)):
                raise ValueError(f"{name}: expected a sequence of endpoints, got {v!r}")
            object.__setattr__(self, name, tuple(_check_endpoint(name, e) for e in v))
        if self.cfg_file is not None and not os.path.isfile(self.cfg_file):
            raise ValueError(f"cfg_file: {self.cfg_file!r} does not exist")
        if isinstance(self.scouting_delay_ms, bool) or not isinstance(self.scouting_delay_ms, int) \
                or self.scouting_delay_ms < 0:
            raise ValueError(f"scouting_delay_ms: {self.scouting_delay_ms!r} must be an int >= 0")

    def config_entries(self) -> dict[str, str]:
        """The ``path -> JSON5 value`` entries inserted into the Zenoh config, in order."""
        out = {
            "mode": json.dumps(self.mode),
            "scouting/multicast/enabled": json.dumps(self.multicast_scouting),
            "scouting/delay": json.dumps(self.scouting_delay_ms),
        }
        if self.connect:
            out["connect/endpoints"] = json.dumps(list(self.connect))
        # Always explicit: a peer listens on every interface by default.
        out["listen/endpoints"] = json.dumps(list(self.listen))
        out.update(self.extra)
        return out

    def to_config(self) -> zenoh.Config:
        """A ``zenoh.Config``; a bad entry raises ``ValueError`` naming it."""
        if self.cfg_file is not None:
            try:
                cfg = zenoh.Config.from_file(self.cfg_file)
            except Exception as exc:  # zenoh raises its own ZError type
                raise ValueError(f"cfg_file: {self.cfg_file!r}: {exc}") from None
        else:
            cfg = zenoh.Config()
        for path, value in self.config_entries().items():
            try:
                cfg.insert_json5(path, value)
            except Exception as exc:  # zenoh.ZError: unknown key or bad value
                raise ValueError(f"zenoh config {path} = {value}: {exc}") from None
        return cfg


def _split(v: str | None) -> tuple[str, ...]:
    return tuple(e.strip() for e in v.split(",") if e.strip()) if v else ()


def new_zid() -> str:
    """A random Zenoh id: 16 lowercase hex digits, no leading zero (Zenoh refuses one)."""
    return f"{secrets.randbits(63) | (1 << 60):x}"


def rig_block_zids(env: Mapping[str, str] | None = None) -> tuple[str, ...]:
    """The rig's own processes' Zenoh ids from :data:`ENV_BLOCK_ZIDS` (empty: none set)."""
    e = os.environ if env is None else env
    return _split(e.get(ENV_BLOCK_ZIDS))


def rig_qos(own_zid: str | None, block_zids: Sequence[str]) -> dict[str, str]:
    """Config entries for a realtime rig process (issue 27): its own id, and puts that
    block only toward the rig's own processes (``block_zids``: the recorder, the emulated
    hardware), so the recording holds everything; toward any other subscriber (a
    controller, a monitor) a put of a ``DROP`` publisher waits at most
    :data:`DROP_WAIT_US` and is dropped for that subscriber alone, which its sequence
    numbers show. Measured with zenoh 1.10.2: a subscriber asleep 8 s in its callback
    lost messages, a slow one whose id was listed got every one of 11,549."""
    out: dict[str, str] = {}
    if own_zid:
        out["id"] = json.dumps(own_zid)
    if block_zids:
        out["qos/network"] = json.dumps([{
            "zids": list(block_zids), "flows": ["egress"], "messages": ["put"],
            "overwrite": {"congestion_control": "block"}}])
        out["transport/link/tx/queue/congestion_control/drop/wait_before_drop"] = \
            str(DROP_WAIT_US)
    return out


def from_env(env: Mapping[str, str] | None = None) -> tuple[str | None, ZenohOptions]:
    """``(rig or None, options)`` from the ``FORCEHIL_*`` environment variables."""
    e = os.environ if env is None else env
    rig = e.get(ENV_RIG)
    if rig is not None:
        validate_rig(rig)
    mode = e.get(ENV_MODE, "peer")
    return rig, ZenohOptions(
        mode=mode,  # type: ignore[arg-type]  # validated by __post_init__
        connect=_split(e.get(ENV_CONNECT)),
        listen=_split(e.get(ENV_LISTEN)),
        cfg_file=e.get(ENV_CONFIG) or None,
        extra=rig_qos(e.get(ENV_ZID) or None, rig_block_zids(e)),
    )


#: Ports :func:`free_tcp_endpoint` handed out in this process (never handed out twice).
_HANDED_OUT: set[int] = set()
_HANDED_OUT_LOCK = threading.Lock()


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """``tcp/<host>:<port>`` with a port the OS just reported free (bind-port-0 trick).

    For an endpoint others must know before it is bound (a rig's hub). The port is
    free only until someone binds it, so a process that merely needs *a* listener
    should use :func:`any_port_endpoint` instead. The same port is never returned
    twice in one process: bind(0) does return a just-released port again now and
    then (measured: 28 of 20,000 groups of 5 calls held a duplicate), and two
    processes told to listen on one port make the second one fail to start.
    """
    with _HANDED_OUT_LOCK:
        for _ in range(100):
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                s.bind((host, 0))
                port = int(s.getsockname()[1])
            if port not in _HANDED_OUT:
                _HANDED_OUT.add(port)
                return f"tcp/{host}:{port}"
    raise OSError(f"no fresh free TCP port on {host} after 100 tries")


def any_port_endpoint(host: str = "127.0.0.1") -> str:
    """``tcp/<host>:0``: listen on a port the OS picks when the listener binds.

    No window between choosing the port and binding it, so no clash with another
    process or test; peers learn the bound port by gossip from the hub they connect to.
    """
    return f"tcp/{host}:0"


@contextmanager
def open_session(options: ZenohOptions) -> Iterator[zenoh.Session]:
    """An open Zenoh session, closed on exit."""
    session = zenoh.open(options.to_config())
    try:
        yield session
    finally:
        session.close()


@contextmanager
def announce(session: zenoh.Session, rig: str, service: str) -> Iterator[Any]:
    """Hold the liveliness token ``forcehil/<rig>/alive/<service>`` for the block."""
    token = session.liveliness().declare_token(liveliness_key(rig, service))
    try:
        yield token
    finally:
        token.undeclare()


class Declared(ABC):
    """A context manager for what a participant declares on a session (subscribers,
    queryables, tokens): :meth:`_declare` enters them on an ``ExitStack``, which is
    undone at exit, and at once if declaring fails halfway."""

    _stack: ExitStack | None = None

    @abstractmethod
    def _declare(self, stack: ExitStack) -> None:
        """Declare, each with its undoing on ``stack``."""

    def __enter__(self) -> Self:
        stack = ExitStack()
        try:
            self._declare(stack)
        except BaseException:
            stack.close()
            raise
        self._stack = stack
        return self

    def __exit__(self, *exc: object) -> None:
        if self._stack is not None:
            self._stack.close()
            self._stack = None


class LivelinessWatcher:
    """Tracks which services of a rig are alive; calls ``on_change(service, alive)``.

    Use as a context manager. ``wait_for(names, timeout_s)`` blocks until all
    ``names`` are alive (bounded); ``alive()`` is the current set.
    """

    def __init__(self, session: zenoh.Session, rig: str,
                 on_change: Callable[[str, bool], None] | None = None) -> None:
        validate_rig(rig)
        self._session = session
        self._prefix = liveliness_prefix(rig)
        self._on_change = on_change
        self._alive: set[str] = set()
        self._cond = threading.Condition()
        self._sub: Any = None

    def __enter__(self) -> LivelinessWatcher:
        self._sub = self._session.liveliness().declare_subscriber(
            self._prefix + "*", self._handle, history=True
        )
        return self

    def __exit__(self, *exc: object) -> None:
        if self._sub is not None:
            self._sub.undeclare()
            self._sub = None

    def _handle(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr)[len(self._prefix):]
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._cond:
            changed = (name in self._alive) != alive
            if alive:
                self._alive.add(name)
            else:
                self._alive.discard(name)
            self._cond.notify_all()
        if changed and self._on_change is not None:
            self._on_change(name, alive)

    def alive(self) -> set[str]:
        with self._cond:
            return set(self._alive)

    def wait_for(self, names: Sequence[str], timeout_s: float) -> bool:
        """True once every name is alive, False after ``timeout_s``."""
        with self._cond:
            return self._cond.wait_for(lambda: set(names) <= self._alive, timeout=timeout_s)
