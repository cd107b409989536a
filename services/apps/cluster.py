"""Suite and paper cases on a Dask cluster (``--cluster ADDRESS`` or ``FORCEHIL_CLUSTER``).

The suite and paper runners hand their cases to an executor: locally the
:class:`~services.launch.children.InterruptiblePool` of ``--jobs`` processes, on a
cluster a :class:`ClusterExecutor`. Both run the same function with the same
arguments, so a case is the same complete rig (``run_scenario``, its children on
the machine's loopback) wherever it runs.

On a worker, each case runs in a child process of its own
(``python -m services.apps.cluster IN OUT``): a Dask task runs in a worker
thread, but a run starts children and is stopped by SIGINT, which only a main
thread can take. The task polls a Dask ``Event`` so that Ctrl-C on the client
(:meth:`ClusterExecutor.interrupt`) stops the cases already running, as it does
locally; the queued ones are cancelled.

Failures: a case whose process dies is retried once (``retries=1``); a worker
that dies is the scheduler's business (``distributed.scheduler.allowed-failures``;
the compose profile sets it to 1), after which the case is reported as failed,
with the error, by ``on_failure``. Deterministic failures (a run that does not
complete) are results, not retried.

Files: a case writes its outputs under the client's ``--out`` path on the
worker. On a ``LocalCluster``, a shared filesystem (SLURM home, NFS) or the
compose profile (``./out`` mounted at ``/out`` everywhere) the client sees them
there. With ``fetch_dir`` (``--fetch-recordings``) the task also returns every
file of the case's folder as bytes and the client writes the ones it does not
already have, so recordings arrive even when the workers' disks are their own
(the path must still be writable on the worker; every byte passes through the
scheduler, ~6 MB per 60 s recording).

Dask is imported only here, and only when a cluster is used.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import pickle
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from pathlib import Path
from typing import Any, Protocol, TypeVar

from services.launch.children import InterruptiblePool, stop_group

__all__ = [
    "CLUSTER_ENV",
    "LOCAL_WORKER",
    "CaseExecutor",
    "CaseProcessDied",
    "ClusterExecutor",
    "cluster_address",
    "make_executor",
    "paper_case_dir",
    "paper_lost_case",
    "with_worker",
]

T = TypeVar("T")

CLUSTER_ENV = "FORCEHIL_CLUSTER"
#: The ``worker`` of a case run by ``--jobs`` on this machine.
LOCAL_WORKER = "local"
#: How often a running case checks for an interrupt (s).
POLL_S = 0.5
#: How long an interrupted case gets to stop its rig before it is killed (s).
STOP_GRACE_S = 20.0

#: (args, kwargs, why, worker) -> the failed case's result.
OnFailure = Callable[[tuple[Any, ...], Mapping[str, Any], str, str], Any]
#: (args, kwargs) -> the case's output folder, to fetch back.
FetchDir = Callable[[tuple[Any, ...], Mapping[str, Any]], str]


class CaseExecutor(Protocol):
    """What the suite and paper runners need of a pool (InterruptiblePool fits)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]: ...

    def interrupt(self) -> None: ...

    def shutdown(self, *, wait: bool = True, cancel_futures: bool = False) -> None: ...


class CaseProcessDied(RuntimeError):
    """A case's process on ``worker`` ended without a result (killed, crashed)."""

    def __init__(self, message: str, worker: str = "") -> None:
        super().__init__(message, worker)  # both in args: it pickles back to the client
        self.worker = worker

    def __str__(self) -> str:
        return str(self.args[0])


def cluster_address(arg: str | None) -> str | None:
    """``--cluster`` if given, else ``$FORCEHIL_CLUSTER``, else None (run locally)."""
    return arg or os.environ.get(CLUSTER_ENV) or None


def make_executor(jobs: int, cluster: str | None, *, mp_context: Any = None,
                  fetch_dir: FetchDir | None = None,
                  on_failure: OnFailure | None = None) -> CaseExecutor:
    """The local pool of ``jobs`` processes, or a :class:`ClusterExecutor` on ``cluster``."""
    if cluster:
        return ClusterExecutor(cluster, fetch_dir=fetch_dir, on_failure=on_failure)
    return InterruptiblePool(jobs, mp_context=mp_context)


def with_worker(result: Any, worker: str) -> Any:
    """``result`` with the worker that ran it: a dataclass with a ``worker`` field, or a dict."""
    if dataclasses.is_dataclass(result) and not isinstance(result, type) and \
            any(f.name == "worker" for f in dataclasses.fields(result)):
        return dataclasses.replace(result, worker=worker)
    if isinstance(result, dict):
        return {**result, "worker": worker}
    return result


# -- the client side ------------------------------------------------------------------


class ClusterExecutor:
    """Runs cases on the Dask scheduler at ``address``, one case per worker task."""

    def __init__(self, address: str, *, fetch_dir: FetchDir | None = None,
                 on_failure: OnFailure | None = None, retries: int = 1,
                 timeout_s: float = 30.0) -> None:
        from distributed import Client, Event

        self.address = address
        self._client = Client(address, timeout=timeout_s, set_as_default=False)
        self._abort_name = f"forcehil-abort-{uuid.uuid4().hex}"
        self._abort = Event(self._abort_name, client=self._client)
        self._fetch_dir = fetch_dir
        self._on_failure = on_failure
        self._retries = retries
        self._lock = threading.Lock()
        self._futures: list[Any] = []

    def submit(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> Future[T]:
        out: Future[T] = Future()
        fetch = self._fetch_dir(args, kwargs) if self._fetch_dir is not None else None
        name = getattr(fn, "__name__", "case")
        df = self._client.submit(run_case, fn, args, kwargs, self._abort_name, fetch,
                                 key=f"forcehil-{name}-{uuid.uuid4().hex}", pure=False,
                                 retries=self._retries)
        with self._lock:
            self._futures.append(df)
        df.add_done_callback(lambda d: self._settle(d, out, args, kwargs))
        return out

    def _settle(self, d: Any, out: Future[Any], args: tuple[Any, ...],
                kwargs: Mapping[str, Any]) -> None:
        if out.done():
            return
        try:
            if d.status == "cancelled":
                out.cancel()
                return
            if d.status == "finished":
                value, worker, files = d.result()
                _write_files(files)
                out.set_result(with_worker(value, worker))
                return
            exc = d.exception()
            why = f"{type(exc).__name__}: {exc}"
            if self._on_failure is None:
                out.set_exception(exc)
            else:
                out.set_result(self._on_failure(args, kwargs, why, _failed_worker(exc)))
        except BaseException as exc:  # the waiting thread must hear of it
            if not out.done():
                out.set_exception(exc)

    def interrupt(self) -> None:
        """Cancel the queued cases and tell the running ones to stop (their rigs stop)."""
        with contextlib.suppress(Exception):
            self._abort.set()
        with self._lock:
            pending = [f for f in self._futures if f.status == "pending"]
        with contextlib.suppress(Exception):
            self._client.cancel(pending)

    def shutdown(self, *, wait: bool = True, cancel_futures: bool = False) -> None:
        from distributed import wait as dask_wait

        if cancel_futures:
            self.interrupt()
        with self._lock:
            futures = list(self._futures)
        if wait and futures:
            # A running case that was told to stop ends within STOP_GRACE_S.
            with contextlib.suppress(Exception):
                dask_wait(futures, timeout=STOP_GRACE_S + 30.0 if cancel_futures else None)
        with contextlib.suppress(Exception):
            self._client.close()


def _failed_worker(exc: BaseException) -> str:
    if isinstance(exc, CaseProcessDied) and exc.worker:
        return exc.worker
    # KilledWorker names the last worker that died running the task.
    last = getattr(exc, "last_worker", None)
    addr = getattr(last, "address", None)
    return str(addr) if addr else "unknown"


def _write_files(files: Mapping[str, bytes]) -> None:
    """Write fetched files the client does not already have (same path, same size)."""
    for path, data in files.items():
        p = Path(path)
        with contextlib.suppress(OSError):
            if p.exists() and p.stat().st_size == len(data):
                continue
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".part")
        tmp.write_bytes(data)
        os.replace(tmp, p)


# -- the worker side ------------------------------------------------------------------


def run_case(fn: Callable[..., Any], args: Sequence[Any], kwargs: Mapping[str, Any],
             abort_name: str, fetch_dir: str | None) -> tuple[Any, str, dict[str, bytes]]:
    """Dask task: run ``fn(*args, **kwargs)`` in a child process on this worker.

    Returns (the result, this worker's address, the fetched files by absolute path)."""
    from distributed import Event, get_worker

    worker = str(get_worker().address)
    abort = Event(abort_name)
    with tempfile.TemporaryDirectory(prefix="forcehil-case-") as td:
        tdir = Path(td)
        inp, outp, log_path = tdir / "case.pkl", tdir / "result.pkl", tdir / "case.log"
        inp.write_bytes(pickle.dumps((fn, tuple(args), dict(kwargs))))
        with log_path.open("wb") as log:
            # The child imports what this worker imports (its sys.path), so a worker
            # started from a checkout runs that checkout's code.
            env = dict(os.environ)
            env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p and os.path.isdir(p))
            p = subprocess.Popen([sys.executable, "-m", "services.apps.cluster", str(inp),
                                  str(outp)], stdin=subprocess.DEVNULL, stdout=log,
                                 stderr=subprocess.STDOUT, env=env, start_new_session=True)
            try:
                _wait_case(p, abort)
            finally:
                if p.poll() is None:
                    stop_group(p, 5.0)
        if p.returncode != 0 or not outp.exists():
            tail = "\n".join(log_path.read_text(errors="replace").splitlines()[-20:])
            raise CaseProcessDied(f"the case process on {worker} exited with status "
                                  f"{p.returncode}; its log ends:\n{tail}", worker)
        value = pickle.loads(outp.read_bytes())
    files: dict[str, bytes] = {}
    if fetch_dir is not None:
        root = Path(fetch_dir).resolve()
        for f in sorted(root.rglob("*")):
            if f.is_file():
                files[str(f)] = f.read_bytes()
    return value, worker, files


def _wait_case(p: subprocess.Popen[bytes], abort: Any) -> None:
    while p.poll() is None:
        stop = False
        with contextlib.suppress(Exception):  # a scheduler gone away is not an abort
            stop = bool(abort.is_set())
        if stop:
            # As locally: SIGINT -> KeyboardInterrupt -> run_scenario stops its rig.
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(signal.SIGINT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=STOP_GRACE_S)
            raise InterruptedError("the suite was interrupted")
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(timeout=POLL_S)


def _watch_parent(parent: int) -> None:
    # A worker that dies must not leave its case's rig running: interrupt ourselves.
    while os.getppid() == parent:
        time.sleep(1.0)
    os.kill(os.getpid(), signal.SIGINT)


def _case_main(argv: Sequence[str]) -> int:
    inp, outp = Path(argv[0]), Path(argv[1])
    signal.signal(signal.SIGINT, signal.default_int_handler)
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()
    fn, args, kwargs = pickle.loads(inp.read_bytes())
    value = fn(*args, **kwargs)
    tmp = outp.with_name(outp.name + ".part")
    tmp.write_bytes(pickle.dumps(value))
    os.replace(tmp, outp)
    return 0


# -- what the suite and the paper pass ------------------------------------------------


def paper_case_dir(args: tuple[Any, ...], kwargs: Mapping[str, Any]) -> str:
    """The folder of a paper ``_run_one(scenario, runtime, out_dir)`` call."""
    return str(Path(args[2]) / "cases" / args[0].name)


def paper_lost_case(args: tuple[Any, ...], kwargs: Mapping[str, Any], why: str,
                    worker: str) -> dict[str, Any]:
    """A failed paper case result for a case the cluster lost."""
    return {"name": args[0].name, "metrics": {}, "t": [], "f": [], "wall_s": 0.0,
            "error": why, "worker": worker}


if __name__ == "__main__":
    sys.exit(_case_main(sys.argv[1:]))
