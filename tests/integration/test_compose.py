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
                             "recorder", "supervisor"}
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


def test_compose_services_run_locally_to_a_finished_scenario(tmp_path: Path) -> None:
    scenario = "smoke"
    cfg = compose_config(_clean_env(SCENARIO=scenario, FORCEHIL_RIG="composetest"))
    router_ep = free_tcp_endpoint()
    out = tmp_path / "out"
    procs: dict[str, subprocess.Popen[bytes]] = {}
    with open_session(ZenohOptions(mode="router", listen=(router_ep,))):
        try:
            for name, svc in cfg["services"].items():
                if name == "zenoh":
                    continue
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
