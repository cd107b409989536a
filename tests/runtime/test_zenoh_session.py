"""Zenoh options, config validation, environment, CLI arguments and liveliness."""

from __future__ import annotations

import argparse
import json
import threading
from pathlib import Path

import pytest

from services.apps.zenoh_flags import add_zenoh_args
from services.apps.zenoh_flags import zenoh_options as from_args
from services.runtime.zenoh_session import (
    LivelinessWatcher,
    ZenohOptions,
    announce,
    any_port_endpoint,
    free_tcp_endpoint,
    from_env,
    open_session,
)


def test_defaults_to_config_entries() -> None:
    e = ZenohOptions(listen=("tcp/127.0.0.1:7447",)).config_entries()
    assert json.loads(e["mode"]) == "peer"
    assert json.loads(e["scouting/multicast/enabled"]) is False
    assert json.loads(e["scouting/delay"]) == 0
    assert json.loads(e["listen/endpoints"]) == ["tcp/127.0.0.1:7447"]
    assert "connect/endpoints" not in e
    # no listen given: explicitly none, never the all-interfaces default
    assert json.loads(ZenohOptions().config_entries()["listen/endpoints"]) == []
    ZenohOptions(mode="client", connect=("tcp/127.0.0.1:7447",)).to_config()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mode": "banana"}, "mode: 'banana' is not one of"),
        ({"connect": ("127.0.0.1:7447",)}, "connect: '127.0.0.1:7447' is not a Zenoh endpoint"),
        ({"listen": ("tcp/127.0.0.1:99999",)}, "listen: .* port 0..65535"),
        ({"listen": "tcp/127.0.0.1:1"}, "listen: expected a sequence"),
        ({"cfg_file": "/nonexistent/zenoh.json5"}, "cfg_file: .* does not exist"),
        ({"scouting_delay_ms": -1}, "scouting_delay_ms"),
    ],
)
def test_bad_options_rejected(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ZenohOptions(**kwargs)  # type: ignore[arg-type]


def test_unknown_key_and_bad_value_rejected_by_zenoh() -> None:
    with pytest.raises(ValueError, match="zenoh config bogus/key"):
        ZenohOptions(extra={"bogus/key": "1"}).to_config()
    with pytest.raises(ValueError, match="zenoh config scouting/delay"):
        ZenohOptions(extra={"scouting/delay": '"soon"'}).to_config()


def test_cfg_file_is_applied_then_overridden(tmp_path: Path) -> None:
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "client", transport: { unicast: { lowlatency: false } } }')
    ZenohOptions(cfg_file=str(f), connect=("tcp/127.0.0.1:7447",)).to_config()
    bad = tmp_path / "bad.json5"
    bad.write_text("{ nonsense: [ }")
    with pytest.raises(ValueError, match="cfg_file"):
        ZenohOptions(cfg_file=str(bad)).to_config()


def test_from_env_and_args() -> None:
    env = {"FORCEHIL_RIG": "rig_7", "FORCEHIL_ZENOH_MODE": "client",
           "FORCEHIL_ZENOH_CONNECT": "tcp/127.0.0.1:7000, tcp/127.0.0.1:7001",
           "FORCEHIL_ZENOH_LISTEN": ""}
    rig, o = from_env(env)
    assert rig == "rig_7" and o.mode == "client"
    assert o.connect == ("tcp/127.0.0.1:7000", "tcp/127.0.0.1:7001") and o.listen == ()
    with pytest.raises(ValueError, match="rig name"):
        from_env({"FORCEHIL_RIG": "bad/rig"})
    ap = argparse.ArgumentParser()
    add_zenoh_args(ap)
    a = ap.parse_args(["--listen", "tcp/127.0.0.1:7100", "--mode", "peer"])
    o2 = from_args(a, env)
    assert o2.mode == "peer" and o2.listen == ("tcp/127.0.0.1:7100",)
    assert o2.connect == o.connect  # the environment fills what the CLI leaves


def test_liveliness_appear_and_disappear() -> None:
    ep = free_tcp_endpoint()
    changes: list[tuple[str, bool]] = []
    gone = threading.Event()

    def on_change(name: str, alive: bool) -> None:
        changes.append((name, alive))
        if not alive:
            gone.set()

    with open_session(ZenohOptions(listen=(ep,))) as a, \
            open_session(ZenohOptions(connect=(ep,), listen=(any_port_endpoint(),))) as b, \
            LivelinessWatcher(a, "lv", on_change) as w:
        with announce(b, "lv", "ft_sensor"):
            assert w.wait_for(["ft_sensor"], 10.0)
            assert w.alive() == {"ft_sensor"}
        assert gone.wait(10.0)
    assert changes == [("ft_sensor", True), ("ft_sensor", False)]


def test_free_tcp_endpoint_never_repeats_a_port() -> None:
    # bind(0) hands a just-released port out again now and then (28 of 20,000
    # groups of 5 calls, measured); two hosts told to listen on one port make the
    # second exit with "Address already in use" while the master waits for it
    # (issue 18: "participants ['controller'] not alive within 30.0 s").
    eps = [free_tcp_endpoint() for _ in range(3000)]
    assert len(set(eps)) == len(eps)


def test_two_port_zero_listeners_reach_each_other_through_the_hub() -> None:
    """Listeners on port 0 bind atomically (no port to clash over); gossip from the
    hub tells the peers each other's bound port, so they still connect directly."""
    ep = free_tcp_endpoint()
    got = threading.Event()
    with open_session(ZenohOptions(listen=(ep,))) as hub, \
            open_session(ZenohOptions(connect=(ep,), listen=(any_port_endpoint(),))) as b, \
            open_session(ZenohOptions(connect=(ep,), listen=(any_port_endpoint(),))) as c:
        sub = c.declare_subscriber("t/port0", lambda _s: got.set())
        hub_zid = str(hub.info.zid())
        for _ in range(100):
            b.put("t/port0", b"x")
            peers_b = {str(z) for z in b.info.peers_zid()}
            if got.is_set() and str(c.info.zid()) in peers_b and hub_zid in peers_b:
                break
            got.wait(0.05)
        assert got.is_set()
        assert str(c.info.zid()) in {str(z) for z in b.info.peers_zid()}  # a direct link
        sub.undeclare()
