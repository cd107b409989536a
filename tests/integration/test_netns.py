"""A rig across two network namespaces (two "hosts") over Zenoh TCP on a veth pair.

Namespace A (10.77.0.1/24) runs plant, ft_sensor and robot_server; namespace B
(10.77.0.2/24) runs controller, recorder and the realtime start supervisor
(``forcehil service clock``). Every process is a peer listening on its own address
and connecting to the plant's endpoint; gossip builds the mesh, so every message
between the two groups crosses the veth. Realtime works across namespaces because
they share the host's CLOCK_MONOTONIC (the start tick carries t0 on it).

Needs root and ``ip netns`` (iproute2): without them it is skipped with one line
saying so, except under ``CI=true``, where it fails (CI runs as root and
installs iproute2; tests/support/tools.py). The namespaces (and with them the veth pair) are removed
at the end, also on failure; processes are ended by PID.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from protocol import Event, GroundTruth, RobotState, VelocityCommand, WrenchSample
from services.config.scenario import dump_scenario, load_scenario
from services.recorder.mcap_writer import read_recording
from tests.support.tools import require_root, require_tool

pytestmark = [pytest.mark.integration, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
ADDR_A, ADDR_B = "10.77.0.1", "10.77.0.2"
HUB_PORT = 7447
DURATION_S = 6.0


@dataclass
class Hosts:
    a: str
    b: str


def _ip(*args: str) -> None:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip()}")


@pytest.fixture
def hosts() -> Iterator[Hosts]:
    require_root("test_netns creates network namespaces (CI runs as root)")
    require_tool("ip", "iproute2")
    tag = f"{os.getpid() % 100000}"
    h = Hosts(a=f"fhA{tag}", b=f"fhB{tag}")
    va, vb = f"fhva{tag}", f"fhvb{tag}"  # interface names: at most 15 characters
    made: list[str] = []
    try:
        for ns in (h.a, h.b):
            _ip("netns", "add", ns)
            made.append(ns)
        _ip("link", "add", va, "type", "veth", "peer", "name", vb)
        # Moving each end into its namespace; deleting a namespace deletes its end,
        # and with it the pair.
        _ip("link", "set", va, "netns", h.a)
        _ip("link", "set", vb, "netns", h.b)
        for ns, dev, addr in ((h.a, va, ADDR_A), (h.b, vb, ADDR_B)):
            _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield h
    finally:
        for ns in made:
            with contextlib.suppress(RuntimeError, subprocess.TimeoutExpired):
                _ip("netns", "del", ns)
        # A pair never moved (a failure half-way) is still in our namespace.
        with contextlib.suppress(RuntimeError, subprocess.TimeoutExpired):
            _ip("link", "del", va)


def _service(ns: str, name: str, scenario: Path, listen: str, log: Path,
             *extra: str) -> tuple[subprocess.Popen[bytes], Path]:
    cmd = ["ip", "netns", "exec", ns, sys.executable, "-m", "services.apps.cli", "service", name,
           "--scenario", str(scenario), "--runtime", "realtime", "--mode", "peer",
           "--listen", listen, "--connect", f"tcp/{ADDR_A}:{HUB_PORT}", *extra]
    # `ip netns exec` execs the command, so the PID is the service's own.
    p = subprocess.Popen(cmd, cwd=str(REPO), stdin=subprocess.DEVNULL, stdout=log.open("wb"),
                         stderr=subprocess.STDOUT, start_new_session=True,
                         env={**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(REPO)})
    return p, log


def _end(p: subprocess.Popen[bytes]) -> None:
    if p.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGTERM)
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


def _rx_bytes(ns: str) -> int:
    r = subprocess.run(["ip", "-n", ns, "-j", "-s", "link", "show"], capture_output=True,
                       text=True, timeout=30, check=True)
    return sum(int(d["stats64"]["rx"]["bytes"]) for d in json.loads(r.stdout)
               if d.get("ifname", "").startswith("fhv"))


@pytest.mark.realtime
def test_realtime_rig_across_two_namespaces(hosts: Hosts, tmp_path: Path) -> None:
    rig = f"netns{os.getpid() % 100000}"
    s = load_scenario("default", ["plant=spring1d", f"rig={rig}"], duration_s=DURATION_S)
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(dump_scenario(s), encoding="utf-8")
    out = tmp_path / "out"
    logs = tmp_path / "logs"
    logs.mkdir()
    layout = [  # (namespace, service, port, extra arguments)
        (hosts.a, "plant", HUB_PORT, ()),
        (hosts.a, "ft_sensor", HUB_PORT + 1, ()),
        (hosts.a, "robot_server", HUB_PORT + 2, ()),
        (hosts.b, "recorder", HUB_PORT + 3, ("--out", str(out), "--write-outputs")),
        (hosts.b, "controller", HUB_PORT + 4, ()),
        (hosts.b, "clock", HUB_PORT + 5, ()),
    ]
    procs: dict[str, tuple[subprocess.Popen[bytes], Path]] = {}

    def tails() -> str:
        return "\n".join(f"--- {n} ---\n" + lg.read_text(errors="replace")[-1500:]
                         for n, (_, lg) in procs.items())

    try:
        for ns, name, port, extra in layout:
            addr = ADDR_A if ns == hosts.a else ADDR_B
            procs[name] = _service(ns, name, scenario, f"tcp/{addr}:{port}",
                                   logs / f"{name}.log", *extra)
        clock, _ = procs["clock"]
        try:
            rc = clock.wait(timeout=120 + 5 * DURATION_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the run did not end in time\n{tails()}")
        assert rc == 0, f"the start supervisor failed ({rc})\n{tails()}"
        recorder, _ = procs["recorder"]
        try:
            assert recorder.wait(timeout=60) == 0, tails()
        except subprocess.TimeoutExpired:
            pytest.fail(f"the recorder did not close the recording\n{tails()}")
        for name in ("plant", "ft_sensor", "robot_server", "controller"):
            p, _ = procs[name]
            assert p.wait(timeout=30) == 0, f"{name} exited with {p.returncode}\n{tails()}"
        rx_a, rx_b = _rx_bytes(hosts.a), _rx_bytes(hosts.b)
    finally:
        for p, _ in procs.values():
            _end(p)

    # The traffic crossed the veth both ways (commands A <- B, truth/wrench A -> B).
    assert rx_a > 10_000 and rx_b > 100_000, (rx_a, rx_b)
    rec = read_recording(out / "recording.mcap")
    assert not rec.truncated, rec.tail_error
    by: dict[type, list] = {}
    for it in rec:
        by.setdefault(type(it.message), []).append(it)
    # Sensor 50 ms, robot 8 ms, plant 1 ms, over DURATION_S of realtime (90 % allows
    # for the start tick's margin and a slow first second on a loaded machine).
    n_wrench = len(by.get(WrenchSample, []))
    # The sensor publishes no sample whose truth is more than one period old: a plant
    # that fell 50 ms behind (a loaded machine, default scheduler: 77 of 120 samples in
    # one CI run with two busy processes beside it) rightly costs samples. Only a plant
    # that kept within one sensor period must give 90 % of them.
    m_late = json.loads((out / "metrics.json").read_text()).get("service_period", {})
    plant_late_max_ns = m_late.get("plant", {}).get("lateness_max_ns", 0.0)
    assert n_wrench > 0
    if plant_late_max_ns <= 50_000_000:
        assert n_wrench >= 0.9 * DURATION_S / 0.05, (n_wrench, plant_late_max_ns)
    assert len(by.get(RobotState, [])) >= 0.9 * DURATION_S / 0.008
    assert len(by.get(GroundTruth, [])) >= 0.5 * DURATION_S / 0.001
    cmds = [it.message for it in by.get(VelocityCommand, [])]
    # The controller in B answered the samples from A.
    assert len(cmds) >= 0.9 * n_wrench and max(c.in_reply_to for c in cmds) >= n_wrench - 5
    # Arrival in B of a sample from A, minus its scheduled delivery: the veth hop.
    hops = sorted(it.log_time_ns - it.message.stamp_ns for it in by[WrenchSample])
    assert 0 <= hops[len(hops) // 2] < 20_000_000, hops[len(hops) // 2]
    failed = [it.message for it in by.get(Event, [])
              if it.message.kind in ("run_failed", "service_error")]
    assert not failed, failed
    m = json.loads((out / "metrics.json").read_text())
    assert m["peak_force_N"] is not None and m["peak_force_N"] > 1.0, m["peak_force_N"]  # contact
    assert set(m["services"]) >= {"plant", "ft_sensor", "robot_server"}, list(m["services"])
