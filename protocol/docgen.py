"""Generates the reference section of PROTOCOL.md from the code.

``python -m protocol.docgen`` prints it; ``python -m protocol.docgen --write``
replaces the text between the markers in ``protocol/PROTOCOL.md``. A test
checks the file is current, so the document cannot drift from the code.
"""

from __future__ import annotations

import dataclasses
import inspect
import sys
from pathlib import Path

from protocol.codec import encode, wire_fields
from protocol.keys import RECORDER_COUNTS, ROBOT_UNLOCK, TOPIC_TYPES, Topic
from protocol.messages import (
    ClockTick,
    Event,
    GroundTruth,
    JointTargets,
    Message,
    RobotState,
    ServiceStats,
    StepDone,
    UnlockReply,
    VelocityCommand,
    WrenchSample,
)

__all__ = ["BEGIN", "END", "EXAMPLES", "render", "write"]

BEGIN = "<!-- BEGIN GENERATED: python -m protocol.docgen --write -->"
END = "<!-- END GENERATED -->"

_Q = (1.0, 0.0, 0.0, 0.0)

#: One worked example per message type (small values so the hex stays short).
EXAMPLES: dict[type[Message], Message] = {
    WrenchSample: WrenchSample(
        seq=7,
        stamp_ns=351_000_000,
        source="ft_sensor",
        sample_ns=350_000_000,
        force_N=(0.25, -0.5, -10.0),
        torque_Nm=(0.0, 0.125, 0.0),
    ),
    VelocityCommand: VelocityCommand(
        seq=7,
        stamp_ns=351_000_000,
        source="controller",
        twist=(0.005, 0.0, -0.0005, 0.0, 0.0, 0.0),
        accel_m_s2=0.5,
        watchdog_ns=100_000_000,
        in_reply_to=7,
    ),
    RobotState: RobotState(
        seq=43,
        stamp_ns=352_000_000,
        source="robot_server",
        measured_ns=352_000_000,
        mode="running",
        q_rad=(0.0, -1.5, 1.5),
        qdot_rad_s=(0.0, 0.0, 0.0),
        tool_position_m=(0.5, 0.0, 0.25),
        tool_orientation_xyzw=_Q,
        tool_twist=(0.005, 0.0, 0.0, 0.0, 0.0, 0.0),
        commanded_twist=(0.005, 0.0, 0.0, 0.0, 0.0, 0.0),
        last_command_seq=6,
    ),
    GroundTruth: GroundTruth(
        seq=352,
        stamp_ns=352_000_000,
        source="plant",
        sim_ns=352_000_000,
        q_rad=(0.0, -1.5, 1.5),
        qdot_rad_s=(0.0, 0.0, 0.0),
        tool_position_m=(0.5, 0.0, 0.25),
        tool_orientation_xyzw=_Q,
        tool_twist=(0.0,) * 6,
        wrench_sensor=(0.0, 0.0, -10.0, 0.0, 0.0, 0.0),
        wrench_base=(0.0, 0.0, 10.0, 0.0, 0.0, 0.0),
        contact=True,
        penetration_m=0.002,
        at_position_limit=(False, False, False),
        at_effort_limit=(False, False, False),
    ),
    JointTargets: JointTargets(
        seq=44,
        stamp_ns=352_000_000,
        source="robot_server",
        apply_ns=352_000_000,
        qdot_rad_s=(0.0, 0.01, -0.01),
    ),
    ClockTick: ClockTick(
        seq=100,
        stamp_ns=352_000_000,
        source="clock",
        round=100,
        time_ns=352_000_000,
        manifest={"plant/plant/truth": 351},
    ),
    StepDone: StepDone(
        seq=100,
        stamp_ns=352_000_000,
        source="robot_server",
        round=100,
        next_wakeup_ns=360_000_000,
        published={"robot/state": 43},
    ),
    Event: Event(
        seq=0,
        stamp_ns=2_000_000_000,
        source="robot_server",
        kind="watchdog_stop",
        severity="warning",
        detail="no valid command for 0.1 s",
        values={"since_ns": 1.9e9},
    ),
    ServiceStats: ServiceStats(
        seq=0,
        stamp_ns=1_000_000_000,
        source="ft_sensor",
        values={"overruns": 0.0},
        notes=("realtime",),
    ),
    UnlockReply: UnlockReply(
        seq=0,
        stamp_ns=13_300_000_000,
        source="robot_server",
        accepted=False,
        reason="refused: 2.0 s since the stop, the minimum is 5.0 s",
    ),
}


def _field_docs(cls: type[Message]) -> dict[str, str]:
    """Meaning of each field, parsed from ``name[, name]: text`` lines of the docstrings."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        current: list[str] = []
        for line in (inspect.getdoc(klass) or "").splitlines():
            stripped = line.strip()
            head, sep, rest = stripped.partition(":")
            names = [n.strip() for n in head.replace("/", ",").split(",")]
            if sep and line == line.lstrip() and all(n.replace("_", "").isalnum() for n in names):
                current = names
                for n in current:
                    out[n] = rest.strip()
            elif current and stripped:
                for n in current:
                    out[n] = (out[n] + " " + stripped).strip()
            else:
                current = []
    return out


def _hex(data: bytes) -> str:
    lines = []
    for i in range(0, len(data), 16):
        chunk = data[i : i + 16]
        lines.append(f"{i:04x}  " + " ".join(f"{b:02x}" for b in chunk))
    return "\n".join(lines)


def render() -> str:
    parts = [
        BEGIN,
        "",
        "## Keys",
        "",
        "| key | message type | published by | read by |",
        "|---|---|---|---|",
    ]
    who = {
        Topic.WRENCH: ("ft_sensor", "controller, robot_server, recorder"),
        Topic.ROBOT_STATE: ("robot_server", "controller, recorder"),
        Topic.COMMAND: ("controller", "robot_server, recorder"),
        Topic.TRUTH: ("plant", "ft_sensor, robot_server, recorder"),
        Topic.JOINT_TARGETS: ("robot_server", "plant, recorder"),
        Topic.CLOCK_TICK: ("lockstep clock master", "lockstep participants"),
        Topic.CLOCK_DONE: ("lockstep participants", "lockstep clock master"),
        Topic.EVENTS: ("any service", "launcher, recorder"),
        Topic.STATS: ("any service", "launcher, recorder"),
    }
    for topic, cls in TOPIC_TYPES.items():
        suffix = "/<service>" if topic in (Topic.CLOCK_DONE, Topic.STATS) else ""
        pub, sub = who[topic]
        k = f"forcehil/<rig>/{topic.value}{suffix}"
        parts.append(f"| `{k}` | `{cls.TYPE}` ({cls.__name__}) | {pub} | {sub} |")
    parts += ["", "Liveliness tokens: `forcehil/<rig>/alive/<service>`.", "",
              "In lockstep the launcher hosts the emulated hardware and records in its own "
              "process (unless `--recorder-process`), so `plant/truth` and "
              "`plant/joint_targets`, which only the emulated hardware reads, do not go on "
              "Zenoh then; the controller's inputs, its commands, the clock, `events` and "
              "`stats/<service>` always do. A controller reads wrench and state only.", "",
              f"A recorder process (realtime; lockstep with `--recorder-process`) answers a "
              f"Zenoh get on `forcehil/<rig>/{RECORDER_COUNTS}` with a "
              "MessagePack map `{\"counts\": {key: messages recorded}, \"invalid\": "
              "{key: undecodable payloads}, \"alive\": [services it sees]}` (the launcher "
              "starts a run once the recorder sees every service, and ends it once the "
              "recorder holds every message).", "",
              f"The robot server answers a Zenoh get on `forcehil/<rig>/{ROBOT_UNLOCK}` "
              "(no payload) with one `unlock_reply` (UnlockReply): the operator's request to "
              "release a protective stop, accepted or refused with the reason (section "
              "\"Protective stop and unlock\").", "", "## Messages", ""]
    for cls, example in EXAMPLES.items():
        docs = _field_docs(cls)
        summary = (inspect.getdoc(cls) or "").split("\n\n")[0].replace("\n", " ")
        parts += [f"### `{cls.TYPE}` — {cls.__name__}", "", summary, ""]
        parts += ["| field | wire type | required | meaning |", "|---|---|---|---|"]
        parts.append("| `v` | array of 2 int | yes | protocol version `[major, minor]` |")
        parts.append(f'| `type` | str | yes | always `"{cls.TYPE}"` |')
        for name, wt, required in wire_fields(cls):
            default = ""
            if not required:
                f = next(f for f in dataclasses.fields(cls) if f.name == name)
                dv = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc,operator]
                default = f" (default `{dv!r}`)"
            meaning = docs.get(name, "").replace("|", "\\|")
            parts.append(
                f"| `{name}` | {wt.doc} | {'yes' if required else 'no' + default} | {meaning} |"
            )
        data = encode(example)
        parts += [
            "",
            f"Example ({len(data)} bytes): `{example!r}`".replace("|", "\\|"),
            "",
            "```",
            _hex(data),
            "```",
            "",
        ]
    parts.append(END)
    return "\n".join(parts)


def write(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    head, _, rest = text.partition(BEGIN)
    _, _, tail = rest.partition(END)
    path.write_text(head + render() + tail, encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    """``python -m protocol.docgen [--write]``: print the generated part, or (``--write``)
    update protocol/PROTOCOL.md in place. (No argparse: the protocol package stays
    free of the applications' concerns.)"""
    args = sys.argv[1:] if argv is None else argv
    if args not in ([], ["--write"]):
        print("usage: python -m protocol.docgen [--write]", file=sys.stderr)
        return 2
    if args:
        write(Path(__file__).with_name("PROTOCOL.md"))
    else:
        sys.stdout.write(render() + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
