"""Runtimes that drive service cores: in-process (the reference), lockstep, realtime.

See ``docs/runtimes.md``. The same-instant rules all three follow are coded once,
in :mod:`.schedule`. Zenoh is configured only in :mod:`.zenoh_session`;
:mod:`.host` is what the two networked hosts share, :mod:`.service` the child
side of ``forcehil service NAME``.
"""

from services.runtime.host import HostError, HostOptions, ServiceHost
from services.runtime.inprocess import (
    CascadeError,
    InprocessSummary,
    LockstepContractError,
    RuntimeContractError,
    run_inprocess,
)
from services.runtime.local_host import LocalHost, local_hosts
from services.runtime.lockstep import ClockMaster, LockstepSummary
from services.runtime.lockstep_host import LockstepHost
from services.runtime.participants import LockstepError, ParticipantSpec, spec_of
from services.runtime.realtime import RealtimeHost
from services.runtime.zenoh_session import (
    LivelinessWatcher,
    ZenohOptions,
    announce,
    any_port_endpoint,
    free_tcp_endpoint,
    from_env,
    open_session,
)

__all__ = [
    "CascadeError",
    "ClockMaster",
    "HostError",
    "HostOptions",
    "InprocessSummary",
    "LivelinessWatcher",
    "LocalHost",
    "LockstepContractError",
    "LockstepError",
    "LockstepHost",
    "LockstepSummary",
    "ParticipantSpec",
    "RealtimeHost",
    "RuntimeContractError",
    "ServiceHost",
    "ZenohOptions",
    "announce",
    "any_port_endpoint",
    "free_tcp_endpoint",
    "from_env",
    "local_hosts",
    "open_session",
    "run_inprocess",
    "spec_of",
]
