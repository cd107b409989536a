"""``--cluster``: a suite on a Dask LocalCluster gives what ``--jobs`` gives, case by case.

The LocalCluster's workers are processes (each case starts children and is
stopped by signals), on loopback. The suite is a cut-down ``--quick`` grid on
spring1d (two sweeps, a 1x2 map, both bisections), each run a few simulated
seconds: the verdicts are then mostly unstable, but every run's metrics (mean,
std, peaks, stops) are compared exactly, so a case that ran differently, or not
at all, shows. Both suites go through ``Runner`` / ``run_suite`` /
``write_report``, the path ``forcehil suite`` takes after parsing its flags.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import time
from pathlib import Path
from typing import Any

import pytest

from services.apps.suite.suite import run_suite
from services.apps.suite.sweeps import QUICK_GRID, Runner

pytestmark = pytest.mark.integration

distributed = pytest.importorskip("distributed")

#: Fields that depend on the machine, the moment or where the case ran.
WALL = {"wall_s", "rtf", "worker"}


#: Eight distinct runs besides the bisections' (the UR5 sensor period is 50 ms).
GRID = dataclasses.replace(QUICK_GRID, sweeps={"latency.sensor": (20, 50, 200),
                                               "period.sensor": (4, 16)},
                           map_periods_ms=(4,), map_latencies_ms=(50, 200),
                           latency_resolution_ms=64.0, period_resolution_ms=32.0,
                           max_bisect_iter=2)


def _suite(out: Path, **kw: Any) -> dict[str, Any]:
    from services.apps.suite.report import write_report

    with Runner("default", out, base_overrides=["plant=spring1d"], duration_s=3.0, **kw) as r:
        result = run_suite(r, GRID)
    doc: dict[str, Any] = json.loads(write_report(result, out)["json"].read_text())
    return doc


def _norm(x: Any) -> Any:
    """Without the wall-time and worker fields; out_dir without its folder and run number
    (the two bisections submit concurrently, so numbers may swap)."""
    if isinstance(x, dict):
        return {k: (re.sub(r"^\d+_", "", Path(v).name) if k == "out_dir" else _norm(v))
                for k, v in x.items() if k not in WALL}
    if isinstance(x, list):
        return [_norm(v) for v in x]
    return x


def _points(doc: dict[str, Any]) -> list[dict[str, Any]]:
    return [doc["baseline"], *(p for pts in doc["sweeps"].values() for p in pts),
            *doc["stability_map"]]


@pytest.fixture(scope="module")
def cluster() -> Any:
    import dask

    # "Retried once": the scheduler gives up on a task after one worker died running it
    # (the compose profile sets the same on its scheduler).
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}), \
            distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                     host="127.0.0.1", dashboard_address=None) as c:
        yield c


def _attempt(log: str, how: str) -> str:
    """A case that notes each attempt, then dies the way ``how`` says (in the case process)."""
    with open(log, "a") as f:
        f.write(f"{os.getpid()}\n")
    if how == "exit":
        os._exit(3)  # the case process dies
    if how == "kill-worker":
        os.kill(os.getppid(), signal.SIGKILL)  # the worker process dies
        time.sleep(30)
    return f"ok {how}"


def _lost(args: tuple[Any, ...], kwargs: Any, why: str, worker: str) -> dict[str, str]:
    return {"lost": why, "worker": worker}


@pytest.mark.parametrize("how", ["exit", "kill-worker"])
def test_a_dying_case_is_retried_once_then_reported_failed(tmp_path: Path, cluster: Any,
                                                           how: str) -> None:
    from services.apps.cluster import ClusterExecutor

    log = tmp_path / "attempts"
    ex = ClusterExecutor(cluster.scheduler_address, on_failure=_lost)
    try:
        ok = ex.submit(_attempt, str(tmp_path / "ok"), "none").result(timeout=60)
        failed = ex.submit(_attempt, str(log), how).result(timeout=120)
    finally:
        ex.shutdown(wait=False)
    assert ok == "ok none"
    assert len(log.read_text().split()) == 2, "one attempt and one retry"
    if how == "exit":
        assert "CaseProcessDied" in failed["lost"] and "status 3" in failed["lost"], failed
    else:
        assert "KilledWorker" in failed["lost"], failed
    assert failed["worker"].startswith("tcp://127.0.0.1:"), failed


def test_suite_on_a_local_cluster_equals_jobs_2(tmp_path: Path, cluster: Any) -> None:
    local = _suite(tmp_path / "local", jobs=2)
    remote = _suite(tmp_path / "cluster", cluster=cluster.scheduler_address)
    assert local["runs"] == remote["runs"] >= 8
    pl, pr = _points(local), _points(remote)
    assert len(pl) == len(pr)
    for a, b in zip(pl, pr, strict=True):
        assert a["worker"] == "local"
        assert b["worker"] in cluster.scheduler_info["workers"], b["worker"]
        assert a["error"] is None and b["error"] is None
        assert a["metrics"]["std_force_N"] is not None
        assert _norm(a) == _norm(b), a["out_dir"]
    assert _norm(local) == _norm(remote)
    # Both workers took cases (2 workers, 1 thread each, >= 8 cases).
    assert len({p["worker"] for p in pr}) == 2
    # The outputs are under --out (a LocalCluster shares the filesystem).
    assert all((Path(p["out_dir"]) / "metrics.json").exists() for p in pr)
