"""The compose file and the launcher must not drift.

No Docker engine runs here, so the test takes each service's command and
environment from ``docker-compose config`` (the real compose implementation,
which also validates the file against the compose schema) and runs them as
local processes, with the eclipse/zenoh router replaced by a Python Zenoh
session in router mode on loopback, to a finished scenario.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from services.recorder.mcap_writer import read_recording
from services.runtime.zenoh_session import ZenohOptions, free_tcp_endpoint, open_session
from tests.support.tools import require_tool

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker-compose.yml"
FORCEHIL = [sys.executable, "-m", "services.apps.cli"]  # the image's ENTRYPOINT ["forcehil"]


OVERRIDE_EXAMPLE = ROOT / "docker-compose.controller.example.yml"
RIG_SERVICES = ("plant", "ft_sensor", "robot_server", "recorder", "supervisor")
#: The ``cluster`` profile: a Dask scheduler, its workers and a suite client.
CLUSTER_SERVICES = ("scheduler", "worker", "client")


def compose_config(env: dict[str, str], *overrides: Path) -> dict:
    exe = require_tool("docker-compose", "docker-compose")
    files = [a for f in (COMPOSE, *overrides) for a in ("-f", str(f))]
    res = subprocess.run([exe, *files, "config"], capture_output=True, text=True,
                         env=env, cwd=ROOT, timeout=60, check=False)
    assert res.returncode == 0, res.stderr
    return yaml.safe_load(res.stdout)


def _clean_env(**extra: str) -> dict[str, str]:
    """os.environ without the compose variables the file reads, plus ``extra``."""
    names = ("SCENARIO", "FORCEHIL_RIG", "CONTROLLER_IMAGE", "CONTROLLER_CMD", "CONTROLLER_DIR",
             "DESIRED_FORCE_N", "TANGENTIAL_VELOCITY_M_S", "NORMAL")
    env = {k: v for k, v in os.environ.items() if k not in names}
    env.update(extra)
    return env


def _mounts(svc: dict) -> dict[str, tuple[str, str]]:
    """Container path -> (host path, mode) of a service's volumes (short syntax)."""
    out = {}
    for v in svc.get("volumes", []):
        host, target, mode = v.rsplit(":", 2)
        out[target] = (host, mode)
    return out


def _floats(v: object) -> tuple[float, ...]:
    return tuple(float(x) for x in str(v).split(","))


def test_compose_file_is_valid_and_has_every_service() -> None:
    cfg = compose_config(_clean_env(SCENARIO="group2_flat"))
    services = cfg["services"]
    assert set(services) == {"zenoh", "plant", "ft_sensor", "robot_server", "controller",
                             "recorder", "supervisor", "ros2", *CLUSTER_SERVICES}
    # The cluster services start only with --profile cluster, the bridge only with
    # --profile ros2; the rig's without either.
    for name, svc in services.items():
        want = ["cluster"] if name in CLUSTER_SERVICES else ["ros2"] if name == "ros2" else []
        assert svc.get("profiles", []) == want, name
    for name in CLUSTER_SERVICES:
        svc = services[name]
        assert svc["image"] == "forcehil:latest" and svc["pull_policy"] == "build", name
        assert list(svc["networks"]) == ["cluster"], name
    assert services["client"]["command"][:3] == ["suite", "--cluster", "tcp://scheduler:8786"]
    assert services["worker"]["command"][:2] == ["worker", "tcp://scheduler:8786"]
    assert services["scheduler"]["command"][:1] == ["scheduler"]
    assert services["zenoh"]["image"].startswith("eclipse/zenoh")
    for name in ("plant", "ft_sensor", "robot_server", "recorder"):
        cmd = services[name]["command"]
        assert cmd[:2] == ["service", name] and "group2_flat" in cmd
        env = services[name]["environment"]
        assert env["FORCEHIL_ZENOH_MODE"] == "client"
        assert env["FORCEHIL_ZENOH_CONNECT"] == "tcp/zenoh:7447"
        assert services[name]["networks"] == services["zenoh"]["networks"]
    # The rig's services build forcehil:latest and never pull it first (pull_policy build);
    # the controller runs that image without a build section of its own and never pulls it.
    for name in RIG_SERVICES:
        svc = services[name]
        assert svc["image"] == "forcehil:latest" and svc["build"]["context"] == str(ROOT)
        assert svc["pull_policy"] == "build"
    c = services["controller"]
    assert c["image"] == "forcehil:latest" and "build" not in c
    assert c["pull_policy"] == "never"
    assert _mounts(c)["/controller"] == (str(ROOT / "controller"), "ro")
    assert _mounts(c)["/out"][0] == str(ROOT / "out")
    bad = ROOT / "tests" / "integration" / "_bad_compose.yml"
    try:
        bad.write_text(COMPOSE.read_text().replace("image: forcehil:latest", "imagee: x", 1))
        res = subprocess.run([shutil.which("docker-compose") or "docker-compose", "-f", str(bad),
                              "config"], capture_output=True, text=True, timeout=60, check=False)
        assert res.returncode != 0 and "imagee" in res.stderr
    finally:
        bad.unlink(missing_ok=True)


def test_controller_is_overridable(tmp_path: Path) -> None:
    cfg = compose_config(_clean_env(CONTROLLER_CMD="exec python /controller/mine.py",
                                    CONTROLLER_IMAGE="me/ctl:1", CONTROLLER_DIR=str(tmp_path)))
    services = cfg["services"]
    c = services["controller"]
    # The user's image is used as is: not built (so --build cannot tag forcehil's image
    # with its name), not pulled; the rig's services still build forcehil:latest.
    assert c["image"] == "me/ctl:1" and "build" not in c and c["pull_policy"] == "never"
    assert c["entrypoint"] == ["/bin/sh", "-c"]
    assert c["command"] == ["exec python /controller/mine.py"]
    assert _mounts(c)["/controller"] == (str(tmp_path), "ro")
    for name in RIG_SERVICES:
        assert services[name]["image"] == "forcehil:latest" and "build" in services[name]


def test_controller_override_example_replaces_only_the_controller() -> None:
    example = yaml.safe_load(OVERRIDE_EXAMPLE.read_text())
    assert set(example["services"]) == {"controller"}
    mine = example["services"]["controller"]
    assert mine["pull_policy"] == "if_not_present" and "build" not in mine
    base = compose_config(_clean_env())["services"]
    cfg = compose_config(_clean_env(), OVERRIDE_EXAMPLE)["services"]
    c = cfg["controller"]
    assert c["image"] == mine["image"] and "build" not in c
    assert c["entrypoint"] == mine["entrypoint"] and c["command"] == []
    # Environment, network and mounts come from docker-compose.yml.
    assert c["environment"] == base["controller"]["environment"]
    assert c["networks"].keys() == base["controller"]["networks"].keys()
    assert _mounts(c) == _mounts(base["controller"])
    # docker-compose v1 drops pull_policy (and rewrites networks) when it merges two
    # files, so compare what v1 merges faithfully; the single-file checks cover the rest.
    keys = ("image", "build", "command", "entrypoint", "environment", "volumes")
    for name in set(cfg) - {"controller"}:
        assert {k: cfg[name].get(k) for k in keys} == {k: base[name].get(k) for k in keys}, name


def test_compose_ros2_profile_runs_the_launchers_bridge() -> None:
    """The ros2 service is the command the launcher starts for --ros2-controller, in
    realtime, on the rig's network; forcehil's own parser accepts it."""
    from services.apps.cli import build_parser

    svc = compose_config(_clean_env(SCENARIO="group2_flat"))["services"]["ros2"]
    cmd = svc["command"]
    assert cmd[:1] == ["ros2-bridge"] and "group2_flat" in cmd
    args = build_parser().parse_args(cmd)
    assert args.command == "ros2-bridge" and args.runtime == "realtime"
    assert svc["image"] == "forcehil:latest" and svc["pull_policy"] == "build"
    env = svc["environment"]
    assert env["FORCEHIL_ZENOH_CONNECT"] == "tcp/zenoh:7447"
    assert env["ROS_DOMAIN_ID"] == "0" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    assert list(svc["networks"]) == ["rig"]


def test_compose_scenario_values_default_to_the_default_scenario() -> None:
    from services.config.scenario import load_scenario

    s = load_scenario("default")
    env = compose_config(_clean_env())["services"]["controller"]["environment"]
    assert float(env["FORCEHIL_DESIRED_FORCE_N"]) == s.desired_force_N
    v = tuple(s.motion.tangential_velocity_m_s)
    assert _floats(env["FORCEHIL_TANGENTIAL_VELOCITY_M_S"]) == v
    assert _floats(env["FORCEHIL_NORMAL"]) == tuple(s.motion.normal)
    env = compose_config(_clean_env(SCENARIO="group3_flat", DESIRED_FORCE_N="12.5",
                                    TANGENTIAL_VELOCITY_M_S="0.0065,0.0,0.0",
                                    NORMAL="0.0,0.0,1.0"))["services"]["controller"]["environment"]
    assert env["FORCEHIL_SCENARIO"] == "group3_flat"
    assert env["FORCEHIL_DESIRED_FORCE_N"] == "12.5"
    assert _floats(env["FORCEHIL_TANGENTIAL_VELOCITY_M_S"]) == (0.0065, 0.0, 0.0)


@pytest.mark.realtime
def test_compose_services_run_locally_to_a_finished_scenario(tmp_path: Path) -> None:
    scenario = "smoke"
    cfg = compose_config(_clean_env(SCENARIO=scenario, FORCEHIL_RIG="composetest"))
    router_ep = free_tcp_endpoint()
    out = tmp_path / "out"
    procs: dict[str, subprocess.Popen[bytes]] = {}
    with open_session(ZenohOptions(mode="router", listen=(router_ep,))):
        try:
            for name, svc in cfg["services"].items():
                if name == "zenoh" or svc.get("profiles"):
                    continue  # compose up without --profile cluster / ros2 starts neither
                env = dict(os.environ)
                env.update({k: str(v) for k, v in svc["environment"].items()})
                env["FORCEHIL_ZENOH_CONNECT"] = router_ep  # the router's address here
                env["FORCEHIL_OUT"] = env["FORCEHIL_OUT"].replace("/out", str(out), 1)
                env["PYTHONUNBUFFERED"] = "1"
                cmd = [c.replace("/out", str(out), 1) if c.startswith("/out") else c
                       for c in svc["command"]]
                if svc.get("entrypoint") == ["/bin/sh", "-c"]:
                    shell_cmd = cmd[0].replace("exec forcehil ", "exec " + " ".join(FORCEHIL) + " ")
                    argv = ["/bin/sh", "-c", shell_cmd]
                else:
                    argv = FORCEHIL + cmd
                log = (tmp_path / f"{name}.log").open("wb")
                procs[name] = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT,
                                               cwd=ROOT, start_new_session=True)
            # --abort-on-container-exit: the run ends when the supervisor exits.
            sup = procs["supervisor"]
            rc = sup.wait(timeout=240)
            assert rc == 0, (tmp_path / "supervisor.log").read_text()
            rec = procs["recorder"]
            assert rec.wait(timeout=60) == 0, (tmp_path / "recorder.log").read_text()
        finally:
            for p in procs.values():
                if p.poll() is None:
                    p.terminate()
            deadline = time.monotonic() + 10
            for p in procs.values():
                try:
                    p.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    run_dir = out / scenario
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["runtime"] == "realtime"
    assert (run_dir / "force.png").stat().st_size > 0
    rec = read_recording(run_dir / "recording.mcap")
    keys = {m.topic for m in rec}
    for topic in ("ft/wrench", "robot/command", "robot/state", "plant/truth"):
        assert f"forcehil/composetest/{topic}" in keys
    assert metrics["peak_force_N"] > 1.0  # the tool reached the surface within the run


def test_compose_cluster_profile_runs_locally_to_a_suite(tmp_path: Path) -> None:
    """The cluster profile's commands, as local processes on loopback: a scheduler, two
    workers (``--scale worker=2``) and the client's ``forcehil suite --cluster``."""
    pytest.importorskip("distributed")
    port = int(free_tcp_endpoint().rsplit(":", 1)[1])
    cfg = compose_config(_clean_env(SCENARIO="smoke", DASK_SCHEDULER_HOST="127.0.0.1",
                                    DASK_SCHEDULER_PORT=str(port),
                                    DASK_SCHEDULER=f"127.0.0.1:{port}"))
    services = cfg["services"]
    out = tmp_path / "out"
    procs: list[tuple[str, subprocess.Popen[bytes]]] = []

    def start(name: str, n: int = 0) -> subprocess.Popen[bytes]:
        svc = services[name]
        env = dict(os.environ)
        env.pop("FORCEHIL_CLUSTER", None)
        env.update({k: str(v) for k, v in (svc.get("environment") or {}).items()})
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
        cmd = [c.replace("/out", str(out), 1) if c.startswith("/out") else c
               for c in svc["command"]]
        # The image's ENTRYPOINT is forcehil; the Dask services set theirs to dask.
        exe = [sys.executable, "-m", "dask"] if svc.get("entrypoint") == ["dask"] else FORCEHIL
        log = (tmp_path / f"{name}{n}.log").open("wb")
        p = subprocess.Popen([*exe, *cmd], env=env, stdout=log, stderr=subprocess.STDOUT,
                             cwd=ROOT, start_new_session=True)
        procs.append((f"{name}{n}", p))
        return p

    try:
        start("scheduler")
        start("worker", 0)
        start("worker", 1)
        client = start("client")
        rc = client.wait(timeout=300)
        assert rc == 0, (tmp_path / "client0.log").read_text()[-4000:]
    finally:
        for _, p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        deadline = time.monotonic() + 15
        for _, p in procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    doc = json.loads((out / "suite-smoke" / "suite.json").read_text())
    points = [doc["baseline"], *(p for pts in doc["sweeps"].values() for p in pts)]
    workers = {p["worker"] for p in points}
    assert "local" not in workers and len(workers) == 2, workers
    assert all(p["error"] is None for p in points)
    assert all((Path(p["out_dir"]) / "metrics.json").exists() for p in points)
