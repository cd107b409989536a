"""Sample messages of every protocol type, and a tiny JSON Schema checker.

The checker covers exactly the keywords the recorder's schemas use; it exists
because no JSON Schema library is installed in the project environment.
"""

from __future__ import annotations

from typing import Any

import protocol
from protocol import (
    ROBOT_UNLOCK,
    ClockTick,
    Event,
    GroundTruth,
    JointTargets,
    Message,
    RobotState,
    ServiceStats,
    StepDone,
    Topic,
    UnlockReply,
    VelocityCommand,
    WrenchSample,
    key,
    rig_key,
)

__all__ = ["RIG", "SUPPORTED_KEYWORDS", "check_schema", "google_class", "sample_messages",
           "validate"]

RIG = "default"


def google_class(schema_data: bytes, name: str) -> Any:
    """The message class Google's protobuf runtime builds from an MCAP protobuf schema
    (a FileDescriptorSet), as Foxglove reads it: an independent decoder."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def sample_messages() -> list[tuple[str, Message]]:
    """(key, message) for every message type, with awkward values on purpose."""
    q = (0.1, -1.2, 1.5e-9, 3.0, -0.0, 2.5)
    out: list[tuple[str, Message]] = [
        (key(RIG, Topic.WRENCH), WrenchSample(
            seq=7, stamp_ns=1_050_000_000, source="ft_sensor", sample_ns=1_000_000_000,
            force_N=(0.25, -1e-12, -10.000000000000002), torque_Nm=(1e300, -3.5, 0.0),
            saturated=True, frame="sensor")),
        (key(RIG, Topic.COMMAND), VelocityCommand(
            seq=3, stamp_ns=1_060_000_000, source="controller",
            twist=(0.0, 0.0, -0.01, 0.0, 0.0, 0.125), accel_m_s2=0.5, watchdog_ns=24_000_000,
            in_reply_to=7)),
        (key(RIG, Topic.ROBOT_STATE), RobotState(
            seq=11, stamp_ns=1_064_000_000, source="robot_server", measured_ns=1_064_000_000,
            mode="protective_stop", q_rad=q, qdot_rad_s=tuple(-x for x in q),
            tool_position_m=(0.4, -0.1, 0.3), tool_orientation_xyzw=(0.0, 1.0, 0.0, 0.0),
            tool_twist=(0.0,) * 6, commanded_twist=(0.0, 0.0, -0.01, 0.0, 0.0, 0.0),
            last_command_seq=3)),
        (key(RIG, Topic.TRUTH), GroundTruth(
            seq=1064, stamp_ns=1_064_000_000, source="plant", sim_ns=1_064_000_000, q_rad=q,
            qdot_rad_s=q, tool_position_m=(0.4, -0.1, 0.3),
            tool_orientation_xyzw=(0.0, 1.0, 0.0, 0.0), tool_twist=(1e-3,) * 6,
            wrench_sensor=(0.0, 0.0, -9.5, 0.0, 0.0, 0.0), wrench_base=(0.0, 0.0, 9.5, 0, 0, 0),
            contact=True, penetration_m=9.5e-4,
            at_position_limit=(False, True, False, False, False, False),
            at_effort_limit=(False,) * 6)),
        (key(RIG, Topic.JOINT_TARGETS), JointTargets(
            seq=133, stamp_ns=1_064_000_000, source="robot_server", apply_ns=1_065_000_000,
            qdot_rad_s=q)),
        (key(RIG, Topic.CLOCK_TICK), ClockTick(
            seq=5, stamp_ns=1_064_000_000, source="clock", round=5, time_ns=1_064_000_000,
            manifest={"plant/plant/truth": 1063, "ft_sensor/ft/wrench": 6})),
        (key(RIG, Topic.CLOCK_DONE, "plant"), StepDone(
            seq=5, stamp_ns=1_064_000_000, source="plant", round=5, next_wakeup_ns=-1,
            published={"plant/truth": 1064})),
        (key(RIG, Topic.EVENTS), Event(
            seq=0, stamp_ns=1_070_000_000, source="robot_server", kind="protective_stop",
            severity="error", detail="force 152.0 N > 150 N — stopped \"now\"\n",
            values={"force_N": 152.0})),
        (key(RIG, Topic.STATS, "controller"), ServiceStats(
            seq=1, stamp_ns=2_000_000_000, source="controller",
            values={"period_p50_ns": 8e6, "link.sensor_to_controller.latency_p99_ns": 1.2e6},
            notes=("ünïcode note", ""))),
        # Not published on the bus (a query's reply), but every type has an encoding.
        (rig_key(RIG, ROBOT_UNLOCK), UnlockReply(
            seq=2, stamp_ns=2_000_000_000, source="robot_server", accepted=False,
            reason="refused: 2.0 s since the stop, the minimum is 5.0 s")),
    ]
    assert {type(m) for _, m in out} == set(protocol.MESSAGE_TYPES.values())
    return out


SUPPORTED_KEYWORDS = {
    "$schema", "title", "description", "type", "properties", "required",
    "additionalProperties", "items", "minItems", "maxItems", "enum", "minimum", "maximum",
    "maxLength", "maxProperties",
}
_TYPES = {"object", "array", "string", "number", "integer", "boolean"}


def check_schema(schema: dict[str, Any], path: str = "#") -> None:
    """Structural checks of a JSON Schema node (draft 2020-12 rules for the used keywords)."""
    assert isinstance(schema, dict), path
    unknown = set(schema) - SUPPORTED_KEYWORDS
    assert not unknown, f"{path}: unknown keywords {unknown}"
    assert schema.get("type") in _TYPES, f"{path}: bad type {schema.get('type')!r}"
    for kw in ("minItems", "maxItems", "maxLength", "maxProperties"):
        if kw in schema:
            assert isinstance(schema[kw], int) and schema[kw] >= 0, f"{path}.{kw}"
    if "enum" in schema:
        assert isinstance(schema["enum"], list) and schema["enum"], f"{path}.enum"
    if "properties" in schema:
        assert schema["type"] == "object"
        for name, sub in schema["properties"].items():
            check_schema(sub, f"{path}/properties/{name}")
    if "required" in schema:
        req = schema["required"]
        assert isinstance(req, list) and len(set(req)) == len(req), f"{path}.required"
        assert set(req) <= set(schema.get("properties", {})), f"{path}.required"
    ap = schema.get("additionalProperties")
    if isinstance(ap, dict):
        check_schema(ap, f"{path}/additionalProperties")
    else:
        assert ap in (None, True, False), f"{path}.additionalProperties"
    if "items" in schema:
        assert schema["type"] == "array"
        check_schema(schema["items"], f"{path}/items")


def validate(instance: Any, schema: dict[str, Any], path: str = "$") -> None:
    """Raise AssertionError if ``instance`` does not satisfy ``schema``."""
    t = schema["type"]
    if t == "object":
        assert isinstance(instance, dict), f"{path}: not an object"
        props = schema.get("properties", {})
        for r in schema.get("required", []):
            assert r in instance, f"{path}: missing {r}"
        if "maxProperties" in schema:
            assert len(instance) <= schema["maxProperties"], path
        ap = schema.get("additionalProperties", True)
        for k, v in instance.items():
            if k in props:
                validate(v, props[k], f"{path}.{k}")
            elif ap is False:
                raise AssertionError(f"{path}: unexpected property {k}")
            elif isinstance(ap, dict):
                validate(v, ap, f"{path}.{k}")
    elif t == "array":
        assert isinstance(instance, list), f"{path}: not an array"
        assert len(instance) >= schema.get("minItems", 0), path
        assert len(instance) <= schema.get("maxItems", len(instance)), path
        for i, v in enumerate(instance):
            validate(v, schema["items"], f"{path}[{i}]")
    elif t == "string":
        assert isinstance(instance, str), f"{path}: not a string"
        assert len(instance) <= schema.get("maxLength", len(instance)), path
    elif t == "number":
        assert isinstance(instance, (int, float)) and not isinstance(instance, bool), path
    elif t == "integer":
        assert isinstance(instance, int) and not isinstance(instance, bool), path
    elif t == "boolean":
        assert isinstance(instance, bool), path
    if "enum" in schema:
        assert instance in schema["enum"], f"{path}: {instance!r} not in enum"
    if "minimum" in schema:
        assert instance >= schema["minimum"], path
    if "maximum" in schema:
        assert instance <= schema["maximum"], path
